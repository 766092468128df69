"""GasCycle FMU: cylinder pressure from the cylinder volume (FMI 2.0 CS).

A thin facade over ``compressor_dynamics.valves``: the ideal refrigeration cycle as a
function of volume and direction (``model = ideal``) or the cylinder control volume with
reed valves (``model = valves``, default). Inputs ``cylinder.volume`` [m3] and
``cylinder.volume_rate`` [m3/s] (from CompressorDynamics: ``cylinder.volume`` and
-A ``piston.velocity``, A = pi D^2/4), extrapolated linearly over each step; output
``cylinder.pressure`` [Pa] for CompressorDynamics' ``pressure`` input. See docs/gascycle.md.
"""
from __future__ import annotations

import dataclasses

from compressor_dynamics import parameters, valves
from compressor_dynamics.stepping import StepFailure
from fmu_support import DefaultExperiment, Facade, FmuError

_DEFAULT = valves.GasCycleParams()
_CP = _DEFAULT.compressor
_CP_INFO = {i.name: i for i in parameters.PARAMETER_INFO}
_COMPRESSOR = ("cycle.suction_pressure", "cycle.discharge_pressure", "cycle.polytropic_exponent",
               "cycle.clearance_fraction", "cylinder.bore")
_VALVE_FIELDS = (  # field, unit, description, min, strict
    ("port_diameter", "m", "port diameter d (flow area C_d min(pi d x, pi d^2/4))", 0.0, True),
    ("max_lift", "m", "lift at the stop", 0.0, True),
    ("mass", "kg", "equivalent moving mass of the reed", 0.0, True),
    ("stiffness", "N/m", "equivalent reed stiffness", 0.0, True),
    ("damping_ratio", "1", "reed damping ratio", 0.0, False),
    ("preload", "N", "force holding the reed on its seat at zero lift", 0.0, False),
    ("discharge_coefficient", "1", "discharge coefficient of the flow area (0, 1]", 0.0, True),
    ("force_area", "m2", "effective force area: pressure force = force_area x pressure difference", 0.0, True),
    ("contact_stiffness", "N/m", "seat and stop contact stiffness (>= 10 x stiffness)", 0.0, True),
    ("contact_damping_ratio", "1", "seat and stop contact damping ratio", 0.0, False),
)
_GAS = (
    ("suction.temperature", "suction_temperature", "K", "suction plenum temperature"),
    ("discharge.temperature", "discharge_temperature", "K", "discharge plenum temperature (back-flow only)"),
    ("gas.gas_constant", "gas_constant", "J/(kg.K)", "specific gas constant R (R134a 81.49)"),
    ("gas.gamma", "gamma", "1", "ratio of specific heats cp/cv, in (1, 1.7] (R134a 1.12)"),
)
SOLVER = (("solver.rtol", "rtol", 1e-7, "1", "integrator relative tolerance"),
          ("solver.max_step", "max_step", 1e-3, "s", "largest internal integrator step"))
INPUTS = (
    ("cylinder.volume", float(valves.GasCycleModel(_DEFAULT, "ideal").cycle.v_max), "m3",
     "cylinder volume at the start of the step (CompressorDynamics output cylinder.volume)"),
    ("cylinder.volume_rate", 0.0, "m3/s",
     "dV/dt at the start of the step = -(pi D^2/4) x CompressorDynamics output piston.velocity"),
)
INPUT_NAMES = tuple(i[0] for i in INPUTS)


class GasCycle(Facade):
    description = ("Cylinder gas of a reciprocating refrigeration compressor: ideal cycle, or control volume "
                   "with reed suction/discharge valves (R134a ideal gas); pressure from the cylinder volume")
    author = "compressor_dynamics team"
    version = "0.1"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=0.2, step_size=1e-4)
    max_communication_step = 1.0
    time_tolerance = 1e-9
    copy_state_on_step = False  # GasCycleModel.advance returns a new state

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = self.declare
        d("model", "parameter", "valves", None, "'valves' (control volume with reed valves) or 'ideal' (ideal cycle)")
        flat = _CP.to_flat()
        for name in _COMPRESSOR:
            info = _CP_INFO[name]
            d(name, "parameter", float(flat[name]), info.unit, info.description, min=info.min, max=info.max)
        for fmi, field, unit, desc in _GAS:
            d(fmi, "parameter", float(getattr(_DEFAULT, field)), unit, desc, min=0.0, strict=True)
        for valve in ("suction", "discharge"):
            vp = getattr(_DEFAULT, valve)
            for field, unit, desc, lo, strict in _VALVE_FIELDS:
                d(f"{valve}.{field}", "parameter", float(getattr(vp, field)), unit, f"{valve} valve: {desc}",
                  min=lo, strict=strict)
        for name, _, start, unit, desc in SOLVER:
            d(name, "parameter", start, unit, desc, min=0.0, strict=True)
        for name, start, unit, desc in INPUTS:
            d(name, "input", start, unit, desc)
        for name, unit, desc in zip(valves.OUTPUT_NAMES, valves.OUTPUT_UNITS, valves.OUTPUT_DESCRIPTIONS):
            d(name, "output", 0.0, unit, desc, depends_on=INPUT_NAMES if name in valves.FEEDTHROUGH else ())
        self._param_names = tuple(n for n, s in self.specs.items() if s.causality == "parameter")
        self.gas = None
        self._gas_key = None
        self._outputs_key = None

    # ------------------------------------------------------------------ parameters
    def _build_model(self) -> valves.GasCycleModel:
        v = self.values
        try:
            comp = _CP.replace(**{n: v[n] for n in _COMPRESSOR})
            kw = {field: v[fmi] for fmi, field, _, _ in _GAS}
            for valve in ("suction", "discharge"):
                kw[valve] = dataclasses.replace(getattr(_DEFAULT, valve),
                                                **{f: v[f"{valve}.{f}"] for f, *_ in _VALVE_FIELDS})
            params = valves.GasCycleParams(compressor=comp, **kw)
            return valves.GasCycleModel(params, model=v["model"], rtol=v["solver.rtol"], max_step=v["solver.max_step"])
        except ValueError as exc:
            raise FmuError(str(exc)) from None

    def _sync_model(self) -> None:
        key = tuple(self.values[n] for n in self._param_names)
        if key != self._gas_key:
            self.gas = self._build_model()
            self._gas_key = key

    # ------------------------------------------------------------------ inputs / outputs
    def _input_key(self) -> tuple:
        return tuple(self.values[n] for n in INPUT_NAMES)

    @staticmethod
    def _inputs(key: tuple) -> valves.GasCycleInputs:
        return valves.GasCycleInputs(volume=key[0], volume_rate=key[1])

    def _publish(self, out, key: tuple) -> None:
        self.values.update(zip(valves.OUTPUT_NAMES, out.tolist()))
        self._outputs_key = key

    # ------------------------------------------------------------------ Facade hooks
    def initialize(self) -> None:
        self._sync_model()
        key = self._input_key()
        try:
            inputs = self._inputs(key)
            state = self.gas.initial_state(inputs, t0=self.time)
            out = self.gas.outputs(state, inputs)
        except ValueError as exc:
            raise FmuError(str(exc)) from None
        self.state = state
        self._publish(out, key)

    def step(self, t: float, dt: float) -> None:
        if dt > self.max_communication_step:
            raise FmuError(f"communication step size {dt:g} s exceeds the maximum of {self.max_communication_step:g} s")
        if abs(t - self.state.t) > self.time_tolerance * max(1.0, abs(t)):
            raise FmuError(f"currentCommunicationPoint {t!r} s does not match the FMU's time {self.state.t!r} s")
        key = self._input_key()
        inputs = self._inputs(key)
        try:
            state = self.gas.advance(self.state, t + dt, inputs)
            out = self.gas.outputs(state, inputs)
        except (ValueError, StepFailure) as exc:
            raise FmuError(str(exc)) from None
        self.state = state
        self._publish(out, key)

    # ------------------------------------------------------------------ FMI overrides
    def _refresh_outputs(self) -> None:
        """Direct feedthrough: after fmi2SetReal of the volume, the pressure reflects it (no step)."""
        if self._outputs_key is not None and self.state is not None:
            key = self._input_key()
            if key != self._outputs_key:
                try:
                    inputs = self.gas.check_inputs(self._inputs(key))
                    self._publish(self.gas.outputs(self.state, inputs, t_in=self.state.t), key)
                except ValueError:
                    pass  # invalid inputs: keep the outputs; the next fmi2DoStep reports the problem

    def get_real(self, vrs):
        self._refresh_outputs()
        return super().get_real(vrs)

    def _get_fmu_state(self) -> dict:
        self._refresh_outputs()
        return super()._get_fmu_state()

    def _set_fmu_state(self, state: dict) -> None:
        before = self._snapshot()
        super()._set_fmu_state(state)
        try:
            if self.state is not None:
                self._sync_model()
            self._outputs_key = self._input_key() if self.state is not None else None
        except Exception as exc:
            self._restore(before)
            self._fail("fmi2SetFMUstate", exc)
