"""CompressorDynamics FMU: the compressor_dynamics library as an FMI 2.0 co-simulation slave.

A thin facade: it maps FMI variables to the library's parameters
(``parameters.PARAMETER_INFO``), inputs (``simulation.Inputs``) and outputs
(``simulation.OUTPUT_NAMES``), and holds one ``simulation.SimState`` as the
facade's ``state``. All physics, input validation and parameter validation are
the library's; the variable tables below are built from the library's tables.
See docs/fmu_interface.md (generated from this FMU's modelDescription.xml).
"""
from __future__ import annotations

import inspect

import numpy as np

from compressor_dynamics import gas, parameters, simulation
from compressor_dynamics.flexible import FIXED, Frame
from compressor_dynamics.stepping import StepFailure
from fmu_support import UNITS, DefaultExperiment, SimulatorFacade, fmi_message, register_unit

for _name, _base in (("m/s3", dict(m=1, s=-3)), ("rad/s3", dict(rad=1, s=-3))):  # the block-motion rates
    if _name not in UNITS:
        register_unit(_name, **_base)

_DEFAULT = parameters.preset("kurka2012")
_AXES = "xyz"

# (name, start, unit, description, (min, max)); the order is the order of the key given to
# build_inputs(). The bounds are the library's input limits (simulation.Simulator.check_inputs;
# pressure: 1 Pa, the floor of a pressure ramp, to 1000 bar, inside its (0, 1e9) Pa);
# tests/test_declared_ranges.py takes each bound and refuses a value just outside.
INPUTS = (
    ("speed", _DEFAULT.speed, "rad/s", "shaft speed imposed by the motor (drive = speed)", (0.0, 2e3)),
    ("pressure", _DEFAULT.cycle.suction_pressure, "Pa",
     "cylinder gas pressure, absolute (used when pressure_source = input)", (1.0, 1e8)),
    ("torque", 0.0, "N.m", "drive torque the motor applies to the shaft about +z (drive = torque)", (-1e3, 1e3)),
    *((f"block.acceleration.{a}", 0.0, "m/s2",
       f"linear acceleration of the block (housing) origin, {a} component, block axes", (-1e4, 1e4)) for a in _AXES),
    *((f"block.angular_velocity.{a}", 0.0, "rad/s",
       f"angular velocity of the block, {a} component, block axes (flexible model only)", (-1e3, 1e3)) for a in _AXES),
    *((f"block.angular_acceleration.{a}", 0.0, "rad/s2",
       f"angular acceleration of the block, {a} component, block axes (flexible model only)", (-1e6, 1e6))
      for a in _AXES),
    # First-order hold: FMI 2.0's fmi2SetRealInputDerivatives as plain inputs (pythonfmu
    # cannot receive input derivatives). 0 holds the value over the step.
    ("speed_rate", 0.0, "rad/s2",
     "rate of the speed input over the coming step (crank acceleration; 0 = speed held)", (-1e6, 1e6)),
    ("pressure_rate", 0.0, "Pa/s",
     "rate of the pressure input over the coming step (0 = pressure held; see docs/coupling.md)", (-1e12, 1e12)),
    ("torque_rate", 0.0, "N.m/s", "rate of the torque input over the coming step (0 = torque held)", (-1e7, 1e7)),
    # the block motion's first-order hold (simulation.Inputs.frame_rate): value + rate (t - t_step_start)
    *((f"block.acceleration_rate.{a}", 0.0, "m/s3",
       f"rate of block.acceleration.{a} over the coming step (jerk; 0 = held)", (-1e8, 1e8)) for a in _AXES),
    *((f"block.angular_velocity_rate.{a}", 0.0, "rad/s2",
       f"rate of block.angular_velocity.{a} over the coming step (0 = held; its own input, not "
       f"block.angular_acceleration.{a}: a master sets the slope of its own prediction)", (-1e6, 1e6)) for a in _AXES),
    *((f"block.angular_acceleration_rate.{a}", 0.0, "rad/s3",
       f"rate of block.angular_acceleration.{a} over the coming step (0 = held)", (-1e10, 1e10)) for a in _AXES),
)
INPUT_NAMES = tuple(i[0] for i in INPUTS)
BLOCK_INPUTS = INPUT_NAMES[3:12]
BLOCK_RATE_INPUTS = INPUT_NAMES[15:24]

# Direct feedthrough (union over model, drive and pressure source): outputs()
# evaluates the pressure, the torque and the block motion of the current inputs;
# everything else (speed included: it is imposed at the start of a step) comes
# from the state. tests/test_fmu_compressor.py checks this table numerically.
_LOADS = ("pin.force.", "shaft.torque", "shaft.load_torque", "block.force.", "block.moment.")


def _feedthrough(output: str) -> tuple:
    deps = []
    if output.startswith(_LOADS) or (output.startswith("bearing.") and ".force." in output):
        deps += ["pressure", "torque", "pressure_rate", "torque_rate", "speed_rate"]  # pinned / torque drive / ramps
    if output == "cylinder.pressure":
        deps += ["pressure", "pressure_rate"]
    if output.startswith(_LOADS):
        deps += BLOCK_INPUTS + BLOCK_RATE_INPUTS  # flexible model: inertia loads in the moving block frame
    return tuple(deps)


OUTPUT_DEPENDENCIES = {n: _feedthrough(n) for n in simulation.OUTPUT_NAMES}

# Library parameter names whose FMI name differs (the input "speed" takes the plain name).
_RENAMED = {"speed": "nominal_speed"}
# ... and the Simulator's own keywords, as error messages name them
_MESSAGE_NAMES = {**_RENAMED, "crank_angle": "initial_crank_angle", "solver": "solver.method", "n_grid": "solver.grid_steps", "start": "initial_state",
                  "input_response": "solver.input_response"}
_INPUT_MESSAGE_NAMES = {k: v for k, v in _MESSAGE_NAMES.items() if k not in _RENAMED}


PARAMETERS = tuple((_RENAMED.get(i.name, i.name), i) for i in parameters.PARAMETER_INFO)  # (FMI name, info)

PRESSURE_SOURCES = ("input", "table", "cycle")
_SIM_DEFAULTS = {k: p.default for k, p in inspect.signature(simulation.Simulator).parameters.items()}
SOLVER = (  # name, Simulator keyword, start (the library's default), unit, description, bounds (inclusive)
    ("solver.rtol", "rtol", _SIM_DEFAULTS["rtol"], "1", "integrator relative tolerance", 1e-10, 1e-2),
    ("solver.atol", "atol", _SIM_DEFAULTS["atol"], "1",
     "integrator absolute tolerance, relative to each state's natural scale", 1e-10, 1.0),
    ("solver.max_step", "max_step", _SIM_DEFAULTS["max_step"], "s", "largest internal integrator step", 1e-6, 1.0),
)


class CompressorDynamics(SimulatorFacade):
    description = ("Dynamic loads of a hermetic reciprocating compressor with flexible bearings "
                   "(Kurka, Izuka & Paulino 2012): bearing, pin and block loads, shaft torque")
    author = "compressor_dynamics team"
    version = "0.1"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=0.2, step_size=1e-4)
    max_communication_step = 1.0  # s; a longer doStep is discarded (see docs/fmu_interface.md)
    input_names = INPUT_NAMES
    output_names = simulation.OUTPUT_NAMES
    library_errors = (ValueError, StepFailure)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = self.declare
        defaults = _DEFAULT.to_flat()
        for name, info in PARAMETERS:
            desc = info.description + (" (initial speed in torque drive; tolerance scaling)"
                                       if info.name == "speed" else "")
            if info.fixed:
                desc += f" (fixed: {info.fixed})"
            if info.is_string:  # (the bearing laws)
                d(name, "parameter", defaults[info.name], None, desc)
            else:
                d(name, "parameter", float(defaults[info.name]), info.unit, desc, min=info.min, max=info.max)
        d("model", "parameter", "flexible", None,
          "mechanism model: 'flexible' (11 DOF, bearings as springs/dampers) or 'pinned' (rigid joints)")
        d("drive", "parameter", "speed", None,
          "'speed': the speed input is imposed; 'torque': the torque input drives the shaft")
        d("pressure_source", "parameter", "cycle", None,
          "cylinder pressure from: 'cycle' (default: the ideal refrigeration cycle of the cycle.* parameters), "
          "'input' (the pressure input: set it to 'input' when a gas model feeds it), 'table' (pressure_table)")
        d("pressure_table", "parameter", "", None,
          "CSV file crank_angle_deg,pressure_Pa (absolute Pa, one cycle, periodic) used when "
          "pressure_source = table; empty = the shipped kurka2012 ideal-cycle table")
        d("initial_crank_angle", "parameter", 0.0, "rad", "crank angle at the start time (0 = top dead centre)",
          min=-simulation.MAX_CRANK_ANGLE, max=simulation.MAX_CRANK_ANGLE)
        for name, _, start, unit, desc, lo, hi in SOLVER:
            d(name, "parameter", start, unit, desc, min=lo, max=hi)
        d("solver.method", "parameter", "auto", None,
          "'auto' (default): 'periodic' where it applies (flexible model, speed drive, numba), its grid or "
          "tables at a speed held for a third of a revolution (or the start speed), the adaptive Radau "
          "elsewhere, each switch logged; 'radau': adaptive Radau IIA (every case); 'periodic' (flexible model, speed drive): at a "
          "constant speed, with pressure_source cycle or table a crank-angle grid with the periodic "
          "orbit, with the pressure input the response linearised around the ideal "
          "cycle's orbit, checked against the exact model every 32 to 128 steps and where the deviation grows "
          "(exact fixed-size steps where a check fails; the costs against Radau: docs/performance.md); steps with a speed ramp or block motion, "
          "and speeds without a converged orbit, fall back to Radau")
        d("solver.input_response", "parameter", _SIM_DEFAULTS["input_response"], None,
          "periodic method with pressure_source = input: 'linear' (the response linearised around the "
          "ideal cycle's orbit, checked against the exact model; exact steps where a check fails) or "
          "'exact' (exact fixed-size steps throughout)")
        d("solver.grid_steps", "parameter", _SIM_DEFAULTS["n_grid"], None,
          "periodic method: grid steps per revolution (refined at the pressure kinks, and with a film "
          "bearing law where its orbit needs it; with the pressure input, steps of at most 1/(2 grid_steps) "
          "revolution)", min=8, max=4096)  # (the library's n_grid range)
        d("initial_state", "parameter", "quasi-static", None,
          "start: 'quasi-static' (bearings deflected under the rigid loads), 'rigid' (undeflected) "
          "or 'periodic' (on the periodic orbit at the start speed; periodic method only)")
        for name, start, unit, desc, (lo, hi) in INPUTS:
            d(name, "input", start, unit, desc, min=lo, max=hi)
        for name, unit, desc in zip(simulation.OUTPUT_NAMES, simulation.OUTPUT_UNITS,
                                    simulation.OUTPUT_DESCRIPTIONS):
            d(name, "output", 0.0, unit, desc, depends_on=OUTPUT_DEPENDENCIES[name])

    # ------------------------------------------------------------------ SimulatorFacade hooks
    def build_simulator(self) -> simulation.Simulator:
        v = self.values
        try:
            params = parameters.from_flat({i.name: v[name] for name, i in PARAMETERS})
        except ValueError as exc:  # name the FMI variable, not the library's
            raise ValueError(fmi_message(exc, _MESSAGE_NAMES)) from None
        source = v["pressure_source"]
        if source == "input":
            pressure = None
        elif source == "cycle":
            pressure = gas.IdealCycle(params)
        elif source == "table":
            pressure = gas.CrankAngleTable.from_csv(  # the shipped table: from this instance's resources
                v["pressure_table"] or gas.data_file(gas.IDEAL_CYCLE_NAME, self.shipped_dir(gas)))
        else:
            raise ValueError(f"pressure_source must be one of {', '.join(map(repr, PRESSURE_SOURCES))}, "
                             f"got {source!r}")
        try:
            return simulation.Simulator(params, model=v["model"], drive=v["drive"], pressure=pressure,
                                        solver=v["solver.method"], n_grid=v["solver.grid_steps"],
                                        input_response=v["solver.input_response"],
                                        **{kw: v[name] for name, kw, *_ in SOLVER})
        except ValueError as exc:
            raise ValueError(fmi_message(exc, _MESSAGE_NAMES)) from None

    def build_inputs(self, key: tuple) -> simulation.Inputs:
        sim = self.sim
        speed_drive, input_pressure = sim.drive == "speed", sim.source is None
        held = (key[0] if speed_drive else None, key[2] if not speed_drive else 0.0,  # speed, torque,
                key[1] if input_pressure else None, key[12] if speed_drive else 0.0,  # pressure, speed_rate,
                key[14] if not speed_drive else 0.0, key[13] if input_pressure else 0.0)  # torque_rate, pressure_rate
        moving, ramped = any(key[3:12]), any(key[15:24])
        if not (moving or ramped):  # a fixed housing (every step of most runs): the library's FIXED frame
            return simulation.Inputs.held_housing(*held)
        frame = Frame(np.array(key[3:6]), np.array(key[6:9]), np.array(key[9:12])) if moving else FIXED
        frame_rate = Frame(np.array(key[15:18]), np.array(key[18:21]), np.array(key[21:24])) if ramped else FIXED
        speed, torque, pressure, speed_rate, torque_rate, pressure_rate = held
        return simulation.Inputs(speed=speed, torque=torque, pressure=pressure, frame=frame, speed_rate=speed_rate,
                                 pressure_rate=pressure_rate, torque_rate=torque_rate, frame_rate=frame_rate)

    def _log_notes(self) -> None:
        notes = self.sim.notes
        while notes:
            self.log(notes.popleft())

    def advance(self, state, t_end: float, inputs: simulation.Inputs):
        new = self.sim.advance(state, t_end, inputs)
        if self.sim.notes:  # solver auto: a switch between the periodic solver and the adaptive Radau
            self._log_notes()
        return new

    def lane_advance(self):
        sim = self.sim
        if sim.steps_pressure_in_place:  # the pressure input's steady step
            return sim.advance_pressure, ("pressure", "pressure_rate")
        if sim.steps_held_in_place:  # an internal source's: nothing set, or set to the same values
            return sim.advance_held, ()
        return None

    def initial_state(self, inputs: simulation.Inputs) -> simulation.SimState:
        if self.sim.notes:  # (the solver's choice, where auto cannot take the periodic solver)
            self._log_notes()
        try:
            return self.sim.initial_state(inputs, t0=self.time, crank_angle=self.values["initial_crank_angle"],
                                          start=self.values["initial_state"])
        except ValueError as exc:  # (a "speed" here is the input's, not nominal_speed)
            raise ValueError(fmi_message(exc, _INPUT_MESSAGE_NAMES)) from None
