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
from compressor_dynamics.flexible import Frame
from compressor_dynamics.stepping import StepFailure
from fmu_support import DefaultExperiment, Facade, FmuError

_DEFAULT = parameters.preset("kurka2012")
_AXES = "xyz"

# (name, start, unit, description); the order is the order of the key in _input_key()
INPUTS = (
    ("speed", _DEFAULT.speed, "rad/s",
     "shaft speed imposed by the motor (drive = speed); must be >= 0"),
    ("pressure", _DEFAULT.cycle.suction_pressure, "Pa",
     "cylinder gas pressure, absolute (used when pressure_source = input); 0 < p < 1e9 Pa"),
    ("torque", 0.0, "N.m", "drive torque the motor applies to the shaft about +z (drive = torque)"),
    *((f"block.acceleration.{a}", 0.0, "m/s2",
       f"linear acceleration of the block (housing) origin, {a} component, block axes") for a in _AXES),
    *((f"block.angular_velocity.{a}", 0.0, "rad/s",
       f"angular velocity of the block, {a} component, block axes (flexible model only)") for a in _AXES),
    *((f"block.angular_acceleration.{a}", 0.0, "rad/s2",
       f"angular acceleration of the block, {a} component, block axes (flexible model only)") for a in _AXES),
    # First-order hold: FMI 2.0's fmi2SetRealInputDerivatives as plain inputs (pythonfmu
    # cannot receive input derivatives). 0 holds the value over the step.
    ("speed_rate", 0.0, "rad/s2",
     "rate of the speed input over the coming step (crank acceleration; 0 = speed held)"),
    ("pressure_rate", 0.0, "Pa/s",
     "rate of the pressure input over the coming step (0 = pressure held; see docs/coupling.md)"),
    ("torque_rate", 0.0, "N.m/s", "rate of the torque input over the coming step (0 = torque held)"),
)
INPUT_NAMES = tuple(i[0] for i in INPUTS)
BLOCK_INPUTS = INPUT_NAMES[3:12]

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
        deps += BLOCK_INPUTS  # flexible model: inertia loads in the moving block frame
    return tuple(deps)


OUTPUT_DEPENDENCIES = {n: _feedthrough(n) for n in simulation.OUTPUT_NAMES}

# Library parameter names whose FMI name differs (the input "speed" takes the plain name).
_RENAMED = {"speed": "nominal_speed"}
PARAMETERS = tuple((_RENAMED.get(i.name, i.name), i) for i in parameters.PARAMETER_INFO)  # (FMI name, info)

PRESSURE_SOURCES = ("input", "table", "cycle")
_SIM_DEFAULTS = {k: p.default for k, p in inspect.signature(simulation.Simulator).parameters.items()}
SOLVER = (  # name, Simulator keyword, start (the library's default), unit, description, bounds (exclusive)
    ("solver.rtol", "rtol", _SIM_DEFAULTS["rtol"], "1", "integrator relative tolerance", 0.0, 1.0),
    ("solver.atol", "atol", _SIM_DEFAULTS["atol"], "1",
     "integrator absolute tolerance, relative to each state's natural scale", 0.0, None),
    ("solver.max_step", "max_step", _SIM_DEFAULTS["max_step"], "s", "largest internal integrator step", 0.0, None),
)


class CompressorDynamics(Facade):
    description = ("Dynamic loads of a hermetic reciprocating compressor with flexible bearings "
                   "(Kurka, Izuka & Paulino 2012): bearing, pin and block loads, shaft torque")
    author = "compressor_dynamics team"
    version = "0.1"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=0.2, step_size=1e-4)
    max_communication_step = 1.0  # s; a longer doStep is discarded (see docs/fmu_interface.md)
    time_tolerance = 1e-9  # s, relative to max(1, |t|): currentCommunicationPoint vs the FMU's time
    copy_state_on_step = False  # Simulator.advance returns a new SimState; step() only rebinds

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = self.declare
        defaults = _DEFAULT.to_flat()
        for name, info in PARAMETERS:
            desc = info.description + (" (initial speed in torque drive; tolerance scaling)"
                                       if info.name == "speed" else "")
            d(name, "parameter", float(defaults[info.name]), info.unit, desc, min=info.min, max=info.max)
        d("model", "parameter", "flexible", None,
          "mechanism model: 'flexible' (11 DOF, bearings as springs/dampers) or 'pinned' (rigid joints)")
        d("drive", "parameter", "speed", None,
          "'speed': the speed input is imposed; 'torque': the torque input drives the shaft")
        d("pressure_source", "parameter", "input", None,
          "cylinder pressure from: 'input' (the pressure input), 'table' (pressure_table), "
          "'cycle' (the ideal refrigeration cycle of the cycle.* parameters)")
        d("pressure_table", "parameter", "", None,
          "CSV file crank_angle_deg,pressure_Pa (absolute Pa, one cycle, periodic) used when "
          "pressure_source = table; empty = the shipped kurka2012 ideal-cycle table")
        d("initial_crank_angle", "parameter", 0.0, "rad", "crank angle at the start time (0 = top dead centre)")
        for name, _, start, unit, desc, lo, hi in SOLVER:
            d(name, "parameter", start, unit, desc, min=lo, max=hi, strict=True)
        for name, start, unit, desc in INPUTS:
            d(name, "input", start, unit, desc)
        for name, unit, desc in zip(simulation.OUTPUT_NAMES, simulation.OUTPUT_UNITS,
                                    simulation.OUTPUT_DESCRIPTIONS):
            d(name, "output", 0.0, unit, desc, depends_on=OUTPUT_DEPENDENCIES[name])
        self._param_names = tuple(n for n, s in self.specs.items() if s.causality == "parameter")
        self.sim = None
        self._sim_key = None  # parameter values self.sim was built from
        self._inputs_key = None  # input values self._inputs was built from
        self._inputs = None
        self._outputs_key = None  # input values the published outputs were computed with

    # ------------------------------------------------------------------ parameters
    def _build_simulator(self) -> simulation.Simulator:
        v = self.values
        try:
            try:
                params = parameters.from_flat({i.name: v[name] for name, i in PARAMETERS})
            except ValueError as exc:  # name the FMI variable, not the library's
                msg = str(exc)
                for lib, fmi in _RENAMED.items():
                    if msg.startswith(lib + " "):
                        msg = fmi + msg[len(lib):]
                raise ValueError(msg) from None
            source = v["pressure_source"]
            if source == "input":
                pressure = None
            elif source == "cycle":
                pressure = gas.IdealCycle(params)
            elif source == "table":
                pressure = gas.CrankAngleTable.from_csv(v["pressure_table"] or gas.IDEAL_CYCLE_CSV)
            else:
                raise ValueError(f"pressure_source must be one of {', '.join(map(repr, PRESSURE_SOURCES))}, "
                                 f"got {source!r}")
            return simulation.Simulator(params, model=v["model"], drive=v["drive"], pressure=pressure,
                                        **{kw: v[name] for name, kw, *_ in SOLVER})
        except ValueError as exc:
            raise FmuError(str(exc)) from None

    def _sync_simulator(self) -> None:
        key = tuple(self.values[n] for n in self._param_names)
        if key != self._sim_key:
            self.sim = self._build_simulator()
            self._sim_key = key

    # ------------------------------------------------------------------ inputs / outputs
    def _input_key(self) -> tuple:
        v = self.values
        return tuple(v[n] for n in INPUT_NAMES)

    def _current_inputs(self, key: tuple) -> simulation.Inputs:
        if key != self._inputs_key:  # rebuilt only when an input changed
            sim = self.sim
            frame = Frame(np.array(key[3:6]), np.array(key[6:9]), np.array(key[9:12]))
            self._inputs = simulation.Inputs(
                speed=key[0] if sim.drive == "speed" else None,
                torque=key[2] if sim.drive == "torque" else 0.0,
                pressure=key[1] if sim.source is None else None, frame=frame,
                speed_rate=key[12] if sim.drive == "speed" else 0.0,
                pressure_rate=key[13] if sim.source is None else 0.0,
                torque_rate=key[14] if sim.drive == "torque" else 0.0)
            self._inputs_key = key
        return self._inputs

    def _publish(self, out: np.ndarray, key: tuple) -> None:
        self.values.update(zip(simulation.OUTPUT_NAMES, out.tolist()))
        self._outputs_key = key

    # ------------------------------------------------------------------ Facade hooks
    def initialize(self) -> None:
        self._sync_simulator()
        key = self._input_key()
        inputs = self._current_inputs(key)
        try:
            state = self.sim.initial_state(inputs, t0=self.time, crank_angle=self.values["initial_crank_angle"])
            out = self.sim.outputs(state, inputs)
        except (ValueError, StepFailure) as exc:
            raise FmuError(str(exc)) from None
        self.state = state
        self._publish(out, key)

    def step(self, t: float, dt: float) -> None:
        if dt > self.max_communication_step:
            raise FmuError(f"communication step size {dt:g} s exceeds the maximum of "
                           f"{self.max_communication_step:g} s")
        if abs(t - self.state.t) > self.time_tolerance * max(1.0, abs(t)):
            raise FmuError(f"currentCommunicationPoint {t!r} s does not match the FMU's time "
                           f"{self.state.t!r} s")
        key = self._input_key()
        inputs = self._current_inputs(key)
        try:
            state = self.sim.advance(self.state, t + dt, inputs)
            out = self.sim.outputs(state, inputs)
        except (ValueError, StepFailure) as exc:
            raise FmuError(str(exc)) from None
        self.state = state  # the base class rolls back values and state if a check fails later
        self._publish(out, key)

    # ------------------------------------------------------------------ FMI overrides
    def _refresh_outputs(self) -> None:
        """Direct feedthrough: after fmi2SetReal of an input, outputs reflect it (no step)."""
        if self._outputs_key is not None and self.state is not None:
            key = self._input_key()
            if key != self._outputs_key:
                try:
                    inputs = self.sim.check_inputs(self._current_inputs(key))
                    # the new values hold from now: evaluate them at the current time
                    self._publish(self.sim.outputs(self.state, inputs, t_in=self.state.t), key)
                except (ValueError, StepFailure):
                    pass  # invalid inputs: keep the outputs; the next fmi2DoStep reports the problem

    def get_real(self, vrs):
        self._refresh_outputs()
        return super().get_real(vrs)

    def _get_fmu_state(self) -> dict:
        self._refresh_outputs()  # saved outputs always match the saved inputs
        return super()._get_fmu_state()

    def _set_fmu_state(self, state: dict) -> None:
        before = self._snapshot()
        super()._set_fmu_state(state)
        try:
            # a state from another instance (deserialized) may carry other parameters
            if self.state is not None:
                self._sync_simulator()
            self._outputs_key = self._input_key() if self.state is not None else None
        except Exception as exc:
            self._restore(before)
            self._fail("fmi2SetFMUstate", exc)
