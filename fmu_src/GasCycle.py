"""GasCycle FMU: cylinder pressure from the cylinder volume (FMI 2.0 CS).

A thin facade over ``compressor_dynamics.valves``: the ideal refrigeration cycle as a
function of volume and direction (``model = ideal``) or the cylinder control volume with
reed valves (``model = valves``, default). The volume comes from the inputs
``cylinder.volume`` [m3] and ``cylinder.volume_rate`` [m3/s] (``volume_source = input``;
from CompressorDynamics: ``cylinder.volume`` and -A ``piston.velocity``, A = pi D^2/4),
extrapolated linearly over each step, or, by default (``volume_source = crank``), from the
kurka2012 slider-crank turning at ``crank.speed`` (the stand-alone run: the gas on a moving
piston, sampled at each step's start as a master would). Output ``cylinder.pressure`` [Pa]
for CompressorDynamics' ``pressure`` input. See docs/gascycle.md.
"""
from __future__ import annotations

import dataclasses

import math

from compressor_dynamics import kinematics, parameters, valves
from compressor_dynamics.stepping import StepFailure
from fmu_support import DefaultExperiment, SimulatorFacade

_DEFAULT = valves.GasCycleParams()
_CP = _DEFAULT.compressor
_CP_INFO = {i.name: i for i in parameters.PARAMETER_INFO}
_COMPRESSOR = ("cycle.suction_pressure", "cycle.discharge_pressure", "cycle.polytropic_exponent",
               "cycle.clearance_fraction", "cylinder.bore")
_VALVE_FIELDS = valves.VALVE_PARAMETER_INFO  # field, unit, description, min, max (the library's ranges)
_GAS_NAMES = {"suction_temperature": "suction.temperature", "discharge_temperature": "discharge.temperature",
              "gas_constant": "gas.gas_constant", "gamma": "gas.gamma"}
_GAS = tuple((_GAS_NAMES[f], f, unit, desc, lo, hi) for f, unit, desc, lo, hi in valves.GAS_PARAMETER_INFO)
SOLVER = (  # FMI name, field, start, unit, description, min, max
    ("solver.rtol", "rtol", 1e-7, "1", "integrator relative tolerance", 1e-12, 1e-2),
    ("solver.max_step", "max_step", 1e-3, "s", "largest internal integrator step", 1e-6, 1.0))
# (name, start, unit, description, (min, max)): inside the library's input limits
# (GasCycleModel.check_inputs: the volume above 1 % of the clearance volume -- a bound that moves
# with the parameters, so the library checks it and names the volume -- and below 1 m3; |rate| < 10
# m3/s): at most 10 litres, and 0.05 m3/s, 25 x the kurka2012 cylinder's largest rate (11 cm3,
# 2e-3 m3/s), which its gas takes over a step from V_max.
INPUTS = (
    ("cylinder.volume", float(valves.GasCycleModel(_DEFAULT, "ideal").cycle.v_max), "m3",
     "cylinder volume at the start of the step (CompressorDynamics output cylinder.volume)", (None, 1e-2)),
    ("cylinder.volume_rate", 0.0, "m3/s",
     "dV/dt at the start of the step = -(pi D^2/4) x CompressorDynamics output piston.velocity", (-0.05, 0.05)),
)
INPUT_NAMES = tuple(i[0] for i in INPUTS)
VOLUME_SOURCES = ("crank", "input")


class GasCycle(SimulatorFacade):
    description = ("Cylinder gas of a reciprocating refrigeration compressor: ideal cycle, or control volume "
                   "with reed suction/discharge valves (R134a ideal gas); pressure from the cylinder volume")
    author = "compressor_dynamics team"
    version = "0.1"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=0.2, step_size=1e-4)
    input_names = INPUT_NAMES
    output_names = valves.OUTPUT_NAMES
    library_errors = (ValueError, StepFailure)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = self.declare
        d("model", "parameter", "valves", None, "'valves' (control volume with reed valves) or 'ideal' (ideal cycle)")
        flat = _CP.to_flat()
        for name in _COMPRESSOR:
            info = _CP_INFO[name]
            d(name, "parameter", float(flat[name]), info.unit, info.description, min=info.min, max=info.max)
        for fmi, field, unit, desc, lo, hi in _GAS:
            d(fmi, "parameter", float(getattr(_DEFAULT, field)), unit, desc, min=lo, max=hi)
        for valve in ("suction", "discharge"):
            vp = getattr(_DEFAULT, valve)
            for field, unit, desc, lo, hi in _VALVE_FIELDS:
                d(f"{valve}.{field}", "parameter", float(getattr(vp, field)), unit, f"{valve} valve: {desc}",
                  min=lo, max=hi)
        d("volume_source", "parameter", "crank", None,
          "cylinder volume from: 'crank' (default: the kurka2012 slider-crank with this cylinder.bore turning at "
          "crank.speed from initial_crank_angle; the volume inputs are ignored) or 'input' (the cylinder.volume "
          "and cylinder.volume_rate inputs: set it to 'input' when coupling to CompressorDynamics)")
        d("crank.speed", "parameter", float(_CP.speed), "rad/s",
          "volume_source = crank: constant crank speed (default 3261 rpm, the paper's)",
          min=_CP_INFO["speed"].min, max=_CP_INFO["speed"].max)
        d("initial_crank_angle", "parameter", 0.0, "rad",
          "volume_source = crank: crank angle at the start time (0 = top dead centre)",
          min=-1000.0, max=1000.0)
        for name, _, start, unit, desc, lo, hi in SOLVER:
            d(name, "parameter", start, unit, desc, min=lo, max=hi)
        for name, start, unit, desc, (lo, hi) in INPUTS:
            d(name, "input", start, unit, desc, min=lo, max=hi)
        for name, unit, desc in zip(valves.OUTPUT_NAMES, valves.OUTPUT_UNITS, valves.OUTPUT_DESCRIPTIONS):
            d(name, "output", 0.0, unit, desc, depends_on=INPUT_NAMES if name in valves.FEEDTHROUGH else ())

    # ------------------------------------------------------------------ SimulatorFacade hooks
    def build_simulator(self) -> valves.GasCycleModel:
        v = self.values
        comp = _CP.replace(**{n: v[n] for n in _COMPRESSOR})
        kw = {field: v[fmi] for fmi, field, *_ in _GAS}
        for valve in ("suction", "discharge"):
            kw[valve] = dataclasses.replace(getattr(_DEFAULT, valve),
                                            **{f: v[f"{valve}.{f}"] for f, *_ in _VALVE_FIELDS})
        params = valves.GasCycleParams(compressor=comp, **kw)
        return valves.GasCycleModel(params, model=v["model"], rtol=v["solver.rtol"], max_step=v["solver.max_step"])

    def build_inputs(self, key: tuple) -> valves.GasCycleInputs:
        return valves.GasCycleInputs(volume=key[0], volume_rate=key[1])

    # volume_source = crank: the inputs of the slider-crank at the time a step starts (or the
    # outputs refer to), in place of the input values
    def _volume(self, inputs: valves.GasCycleInputs, t: float) -> valves.GasCycleInputs:
        v = self.values
        source = v["volume_source"]
        if source == "input":
            return inputs
        if source != "crank":
            raise ValueError(f"volume_source must be one of {', '.join(map(repr, VOLUME_SOURCES))}, got {source!r}")
        omega, phi0 = v["crank.speed"], v["initial_crank_angle"]
        if not (math.isfinite(omega) and omega > 0 and math.isfinite(phi0)):
            raise ValueError(f"crank.speed must be finite and > 0 and initial_crank_angle finite, got "
                             f"{omega!r} and {phi0!r}")
        comp = self.sim.params.compressor
        kin = kinematics.slider_crank(comp, phi0 + omega * (t - self._t0), omega=omega)
        return valves.GasCycleInputs(float(kinematics.cylinder_volume(comp, kin.x)),
                                     -comp.cylinder.area * float(kin.x_d))

    def initial_state(self, inputs: valves.GasCycleInputs) -> valves.GasCycleState:
        self._t0 = self.time
        return self.sim.initial_state(self._volume(inputs, self.time), t0=self.time)

    def advance(self, state, t_end: float, inputs: valves.GasCycleInputs):
        return self.sim.advance(state, t_end, self._volume(inputs, state.t))

    def outputs(self, state, inputs: valves.GasCycleInputs, t_in=None):
        t_in = state.t_in if t_in is None else t_in
        return self.sim.outputs(state, self._volume(inputs, t_in), t_in=t_in)
