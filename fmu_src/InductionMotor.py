"""InductionMotor FMU: the compressor's drive motor as an FMI 2.0 co-simulation slave.

A thin facade over ``compressor_dynamics.motor``: FMI parameters are the fields of
``motor.MotorParams`` (table ``motor.MOTOR_PARAMETER_INFO``), outputs are
``motor.OUTPUT_NAMES``; the facade's ``state`` is one ``motor.MotorState``. All physics
and validation are the library's. See docs/motor.md.

Coupling: the motor carries the rotor's polar inertia. Feed ``load_torque`` from the
compressor's ``shaft.load_torque`` (speed-driven compressor) and the compressor's
``speed`` from this FMU's ``speed``. No output has direct feedthrough from
``load_torque`` (all are functions of the state), so the loop has no algebraic loop.
"""
from __future__ import annotations

import inspect

from compressor_dynamics import motor
from compressor_dynamics.stepping import StepFailure
from fmu_support import UNITS, DefaultExperiment, SimulatorFacade, fmi_message, register_unit

if "var" not in UNITS:  # reactive power: dimensionally W
    register_unit("var", kg=1, m=2, s=-3)

_DEFAULT = motor.motor_preset("hermetic-60Hz")
_TUNABLE = ("voltage", "frequency")  # the supply may change between communication steps
_SIM_DEFAULTS = {k: p.default for k, p in inspect.signature(motor.InductionMotor).parameters.items()}
SOLVER = (  # name, InductionMotor keyword, start (the library's default), unit, description, bounds (inclusive)
    ("solver.rtol", "rtol", _SIM_DEFAULTS["rtol"], "1", "integrator relative tolerance", 1e-10, 1e-2),
    ("solver.atol", "atol", _SIM_DEFAULTS["atol"], "1",
     "integrator absolute tolerance, relative to each state's natural scale (flux sqrt(2) V / omega_e, "
     "synchronous speed)", 1e-10, 1.0),
    ("solver.max_step", "max_step", _SIM_DEFAULTS["max_step"], "s", "largest internal integrator step", 1e-6, 1.0),
)


class InductionMotor(SimulatorFacade):
    description = ("Induction motor of a hermetic compressor (balanced two-phase equivalent of a 2-pole "
                   "PSC motor): dq flux-linkage model or steady-state torque-speed curve; carries the "
                   "rotor's polar inertia")
    author = "compressor_dynamics team"
    version = "0.1"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-4)
    input_names = ("load_torque",)
    output_names = motor.OUTPUT_NAMES
    call_parameters = _TUNABLE  # the supply is passed to every call; only fixed parameters rebuild
    library_errors = (ValueError, StepFailure)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = self.declare
        defaults = _DEFAULT.to_flat()
        for info in motor.MOTOR_PARAMETER_INFO:
            tunable = info.name in _TUNABLE
            d(info.name, "parameter", defaults[info.name], info.unit,
              info.description + (" (tunable: may change between steps)" if tunable else ""),
              min=info.min, max=info.max, strict=info.strict_min,
              variability="tunable" if tunable else "fixed")
        d("model", "parameter", "dq", None,
          "'dq': two-axis model with electrical transients (flux linkages, synchronous frame); "
          "'steady': equivalent-circuit torque at the current speed (electrical transients neglected)")
        d("start", "parameter", "steady", None,
          "initial state: 'steady' (electrical and mechanical steady state under start_load_torque) or "
          "'standstill' (at rest, de-energised, supply switched on at the start time)")
        d("start_load_torque", "parameter", motor.COMPRESSOR_MEAN_LOAD, "N.m",
          "load torque the 'steady' start is computed for (default: the compressor's mean load at the "
          "paper's conditions, not its instantaneous value)",
          min=motor.START_LOAD_TORQUE_RANGE[0], max=motor.START_LOAD_TORQUE_RANGE[1])
        for name, _, start, unit, desc, lo, hi in SOLVER:
            d(name, "parameter", start, unit, desc, min=lo, max=hi)
        d("load_torque", "input", motor.COMPRESSOR_MEAN_LOAD, "N.m",
          "load torque on the rotor, > 0 opposing rotation (the compressor's shaft.load_torque, "
          f"without the rotor's spin inertia term); |value| <= {motor.LOAD_TORQUE_LIMIT:g}",
          min=-motor.LOAD_TORQUE_LIMIT, max=motor.LOAD_TORQUE_LIMIT)
        for name, unit, desc in zip(motor.OUTPUT_NAMES, motor.OUTPUT_UNITS, motor.OUTPUT_DESCRIPTIONS):
            d(name, "output", 0.0, unit, desc, depends_on=())

    # ------------------------------------------------------------------ SimulatorFacade hooks
    # The library takes the load torque and the supply as arguments: inputs = load_torque.
    def build_simulator(self) -> motor.InductionMotor:
        v = self.values
        params = motor.MotorParams(**{i.name: v[i.name] for i in motor.MOTOR_PARAMETER_INFO})
        if v["start"] not in motor.STARTS:
            raise ValueError(f"start must be one of {', '.join(map(repr, motor.STARTS))}, got {v['start']!r}")
        return motor.InductionMotor(params, model=v["model"], **{kw: v[name] for name, kw, *_ in SOLVER})

    def build_inputs(self, key: tuple) -> float:
        return key[0]

    def _supply(self) -> dict:
        return {"voltage": self.values["voltage"], "frequency": self.values["frequency"]}

    def initial_state(self, load_torque: float) -> motor.MotorState:
        v = self.values  # the start is computed for start_load_torque, not the input
        try:
            return self.sim.initial_state(v["start_load_torque"], t0=self.time, start=v["start"], **self._supply())
        except ValueError as exc:  # (the library's load_torque is this FMU's start_load_torque here)
            raise ValueError(fmi_message(exc, {"load_torque": "start_load_torque"})) from None

    def advance(self, state: motor.MotorState, t_end: float, load_torque: float) -> motor.MotorState:
        return self.sim.advance(state, t_end, load_torque, **self._supply())

    def outputs(self, state: motor.MotorState, load_torque: float, t_in=None):
        return self.sim.outputs(state, load_torque, **self._supply())
