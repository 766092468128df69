"""The compressor system as data: components, their parameter sets, connections, power pairs.

Everything that says how the FMUs of the product are wired together lives here, once:
the co-simulation master (:mod:`harness.cosim`), the SSP export (:mod:`harness.ssp`) and
the monolithic reference (:mod:`harness.monolithic`) all read the same tables.

* :class:`Component` -- one FMU instance: its name, the FMU's model identifier (the
  file ``<build>/<fmu>.fmu``), its parameter (start) values, and which of its inputs
  have a ramp input (``rates``: input -> rate input, the first-order hold the
  CompressorDynamics FMU offers through its ``*_rate`` inputs).
* :class:`Connection` -- ``dst = gain * src``, variables named ``"component.variable"``.
* :class:`PowerPair` -- two (effort, flow) variable pairs that carry the same power on
  the two sides of a coupling (e.g. torque x speed on the shaft); the master reports
  both sides' power and the energy residual between them over every step.

:func:`compressor_system` is the product system (motor + compressor + suspension + gas
model). A system can be rebuilt with components swapped (``with_components``), which is
how the tests run the master with stand-in FMUs.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from typing import Optional

import numpy as np

from compressor_dynamics import parameters

AXES = "xyz"


@functools.lru_cache(maxsize=4096)  # the master splits the same few dozen names at every step
def split(name: str) -> tuple[str, str]:
    """``"motor.speed"`` -> ``("motor", "speed")`` (component names have no dot)."""
    comp, sep, var = name.partition(".")
    if not sep or not var:
        raise ValueError(f"variable {name!r}: expected 'component.variable'")
    return comp, var


@dataclass(frozen=True)
class Component:
    name: str
    fmu: str  # model identifier: <build_dir>/<fmu>.fmu
    parameters: dict = field(default_factory=dict)
    rates: dict = field(default_factory=dict)  # input -> its rate (ramp) input
    description: str = ""
    # inputs the FMU itself ramps over a step with a rate input fed by another connection
    # (GasCycle: cylinder.volume + cylinder.volume_rate * tau): the master sets their value
    # at the step start, not the mean over the step
    start_value_inputs: tuple = ()


@dataclass(frozen=True)
class Connection:
    src: str  # "component.output"
    dst: str  # "component.input"
    gain: float = 1.0

    @property
    def src_component(self) -> str:
        return split(self.src)[0]

    @property
    def dst_component(self) -> str:
        return split(self.dst)[0]


@dataclass(frozen=True)
class PowerPair:
    """The power through one coupling seen from both sides: side power = effort * flow.

    Each variable is an input or an output of some component; ``a`` is the side whose
    power the residual is measured against (residual = P_a - P_b, integrated per step).
    """

    name: str
    a: tuple  # (effort, flow), e.g. ("compressor.shaft.load_torque", "compressor.speed")
    b: tuple  # (effort, flow), e.g. ("motor.load_torque", "motor.speed")
    scale_a: float = 1.0
    scale_b: float = 1.0


@dataclass(frozen=True)
class System:
    name: str
    components: tuple  # of Component, in Gauss-Seidel order
    connections: tuple  # of Connection
    power_pairs: tuple = ()
    description: str = ""

    def component(self, name: str) -> Component:
        for c in self.components:
            if c.name == name:
                return c
        raise KeyError(f"system {self.name!r} has no component {name!r}")

    def with_components(self, **swap) -> "System":
        """The same system with components replaced (``name=Component``) or removed
        (``name=None``: its connections and power pairs go too)."""
        comps = []
        for c in self.components:
            if c.name in swap:
                if swap[c.name] is not None:
                    comps.append(swap[c.name])
            else:
                comps.append(c)
        names = {c.name for c in comps}
        conns = tuple(k for k in self.connections if k.src_component in names and k.dst_component in names)
        pairs = tuple(p for p in self.power_pairs
                      if all(split(v)[0] in names for v in (*p.a, *p.b)))
        return replace(self, components=tuple(comps), connections=conns, power_pairs=pairs)

    def inputs_of(self, name: str) -> list:
        return [k for k in self.connections if k.dst_component == name]

    def validate(self) -> None:
        """Names unique, every input fed once, components known."""
        names = [c.name for c in self.components]
        if len(set(names)) != len(names):
            raise ValueError(f"system {self.name!r}: duplicate component names")
        seen = set()
        for k in self.connections:
            for v in (k.src, k.dst):
                if split(v)[0] not in names:
                    raise ValueError(f"connection {k.src} -> {k.dst}: unknown component {split(v)[0]!r}")
            if k.dst in seen:
                raise ValueError(f"input {k.dst} is fed by more than one connection")
            seen.add(k.dst)


# ---------------------------------------------------------------------- the product system
def _compressor_params(preset: str = parameters.DEFAULT_PRESET, pressure_source: str = "input") -> dict:
    p = parameters.preset(preset)
    values = {("nominal_speed" if k == "speed" else k): (v if isinstance(v, str) else float(v)) for k, v in p.to_flat().items()}
    values.update({"model": "flexible", "drive": "speed", "pressure_source": pressure_source})
    return values


def piston_area(preset: str = parameters.DEFAULT_PRESET) -> float:
    return parameters.preset(preset).cylinder.area


BLOCK_MOTION = ("acceleration", "angular_velocity", "angular_acceleration")  # the Suspension -> compressor inputs
# Those the master ramps (the compressor's block.*_rate inputs, the extrapolation's secant slope).
# The angular-acceleration ramp halves the block amplitude error; a linear-acceleration ramp
# makes the block-acceleration loop unstable (a growing three-step oscillation); an
# angular-velocity ramp gains nothing (measured, docs/cosim.md). So only the angular
# acceleration is ramped; the others are held at the step mean.
RAMPED_BLOCK_MOTION = ("angular_acceleration",)

SUSPENSION_STARTS = ("periodic", "rest")  # the block's start: on its periodic response, or at rest
# the Suspension FMU's start values of its states (not parameters of the block)
SUSPENSION_START_NAMES = tuple(f"{g}.{a}" for g in ("initial_displacement", "initial_rotation", "initial_velocity",
                                                     "initial_angular_velocity") for a in AXES)


def suspension_params(component: Component):
    """The library's ``SuspensionParams`` of a Suspension component: the FMU's defaults (the
    ``hermetic`` preset) with the component's parameter values, under the FMU's names
    (``mass``, ``cg.x``, ``inertia.xy``, ``spring2.position.z``, ``axial_stiffness``,
    ``reference_force.z``, ...; fmu_src/Suspension.py). Its ``initial_*`` start values are
    not block parameters and are left out. Raises ValueError naming an unknown parameter or
    the rule a value breaks."""
    from compressor_dynamics import suspension

    base = suspension.suspension_preset()
    inertia_entries = {k: (i, j) for k, i, j in suspension.INERTIA_ENTRIES}
    fields = {f: getattr(base, f) for f in base.__dataclass_fields__}
    vectors = {"cg": "cg", "reference_force": "reference_force", "reference_moment": "reference_moment"}
    changes = {}
    for name, value in component.parameters.items():
        if name in SUSPENSION_START_NAMES:
            continue
        head, _, tail = name.rpartition(".")
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"suspension parameter {name} = {value!r}: not a number") from None
        if not head and name in fields and np.ndim(fields[name]) == 0:
            changes[name] = value
        elif head in vectors and tail in AXES:
            v = changes.setdefault(head, np.array(fields[head], dtype=float))
            v[AXES.index(tail)] = value
        elif head == "inertia" and tail in inertia_entries:
            m = changes.setdefault("inertia", np.array(fields["inertia"], dtype=float))
            i, j = inertia_entries[tail]
            m[i, j] = m[j, i] = value
        elif (head.startswith("spring") and head.endswith(".position") and tail in AXES
              and head[6:-9].isdigit() and 1 <= int(head[6:-9]) <= base.n_springs):
            sp = changes.setdefault("springs", np.array(fields["springs"], dtype=float))
            sp[int(head[6:-9]) - 1, AXES.index(tail)] = value
        else:
            raise ValueError(f"suspension parameter {name!r}: not a parameter of the Suspension FMU")
    return base.replace(**changes) if changes else base


def suspension_periodic_start(compressor: Component, motor_component: Component, samples: int = 720,
                              suspension: Optional[dict] = None) -> dict:
    """Start values of the Suspension's states on the block's periodic response.

    Harmonic balance (``Suspension.periodic_response``) of the linear 6-DOF block under
    the mechanism's periodic load over one revolution at the motor's start speed ω0 (the
    speed the co-simulation starts at): the pinned model's block wrench
    (``pinned.block_wrench``, rigid bearings, constant speed, the ideal cycle's pressure)
    plus the stator's reaction −T_em about z, T_em = the pinned torque's mean (the motor's
    electromagnetic torque hardly ripples: the rotor inertia takes the mechanism's torque
    ripple; measured ±0.04 against −0.9..4.2 N m). Crank angle at t = 0: the compressor's
    ``initial_crank_angle``. An approximation of the coupled system's periodic motion
    (flexible bearings, speed ripple, valve pressures), so a small start transient is left;
    it removes the large one a start at rest excites in the lightly damped modes (5-17 Hz,
    ζ ≈ 0.005). ``suspension``: the Suspension's parameter values (:func:`suspension_params`;
    default: the FMU's). Returns {"initial_displacement.x": ..., ...} (the FMU's parameter names).
    """
    from compressor_dynamics import gas, motor
    from compressor_dynamics.pinned import block_wrench, solve_pinned
    from compressor_dynamics.suspension import Suspension

    from .fmu import library_params

    params = library_params(compressor.parameters)
    mvals = dict(motor_component.parameters)
    fields = {i.name for i in motor.MOTOR_PARAMETER_INFO}
    changes = {k: float(v) for k, v in mvals.items() if k in fields}
    mot = motor.InductionMotor(motor.motor_preset(**changes), model=mvals.get("model", "dq"))
    w0 = float(mot.initial_state(float(mvals.get("start_load_torque", motor.COMPRESSOR_MEAN_LOAD))).y[-1])
    crank0 = float(compressor.parameters.get("initial_crank_angle", 0.0))
    phi = crank0 + 2 * math.pi * np.arange(samples) / samples
    r = solve_pinned(params, phi, gas.IdealCycle(params).pressure(phi), omega=w0, alpha=0.0)
    F, M = block_wrench(params, r)
    Q = np.hstack([F, M])
    Q[:, 5] -= float(np.mean(r.torque))  # the stator's reaction -T_em, T_em = mean shaft torque
    sus = Suspension(suspension_params(Component("suspension", "Suspension", dict(suspension or {}))))
    st = sus.periodic_state(Q, 2 * math.pi / w0, t0=0.0)
    return dict(zip(SUSPENSION_START_NAMES, (float(x) for x in st.y)))


SUBSYSTEMS = {  # name -> (gas, suspension): the variants `compressor-fmu cosim --system` offers
    "motor+compressor": (False, False),
    "+gas": (True, False),
    "+suspension": (False, True),
    "all": (True, True),
}


def compressor_system(preset: str = parameters.DEFAULT_PRESET, gas: bool = True,
                      suspension: bool = True, gas_model: str = "valves",
                      suspension_start: str = "rest",
                      ramped_block_motion: Optional[tuple] = None,
                      suspension_rates: bool = False, suspension_parameters: Optional[dict] = None) -> System:
    """Motor + compressor (+ suspension, + gas model): the product co-simulation.

    The motor carries the rotor's polar inertia (its J is the compressor's rotor I_zz) and
    drives the compressor by speed; the compressor returns ``shaft.load_torque`` (the shaft
    torque without the rotor's own spin inertia term), so the inertia is counted once.

    Gauss-Seidel order: motor, gas, compressor, suspension. The gas model steps with the
    compressor's extrapolated volume (smooth) and the compressor with the gas pressure
    interpolated through the new point; the suspension steps last with the mechanism's
    block wrench interpolated, so the compressor uses the block motion extrapolated from
    the previous steps -- this is where the algebraic loop block acceleration -> block
    force -> block acceleration is broken (optionally iterated: CosimOptions.iterations).

    Variable names are the FMUs' (checked against the modelDescriptions by the master):
    Suspension inputs ``block.force.*``, ``block.moment.*``, ``motor.reaction_torque``
    (= -electromagnetic torque: the stator's reaction about +z, docs/suspension.md);
    GasCycle inputs ``cylinder.volume``, ``cylinder.volume_rate`` (= -A piston.velocity),
    output ``cylinder.pressure``.

    ``suspension_start``: "rest" (default) starts the block at rest in its static
    equilibrium (the FMU's defaults); "periodic" on its periodic response to the
    mechanism's load (:func:`suspension_periodic_start`, the Suspension's ``initial_*``
    parameters; the monolithic reference reads the same start), so that the lightly damped
    suspension modes carry no start transient. Measured: the co-simulation's block error
    is the same for both starts (docs/cosim.md); the default stays the FMU's own start.

    ``ramped_block_motion``: which of :data:`BLOCK_MOTION` the master ramps into the
    compressor (its ``block.*_rate`` inputs); default :data:`RAMPED_BLOCK_MOTION`.
    ``suspension_rates``: also ramp the Suspension's wrench inputs (its ``block.force_rate.*``,
    ``block.moment_rate.*``, ``motor.reaction_torque_rate``); off by default: unstable
    without the coupling iteration (docs/cosim.md).
    ``suspension_parameters``: parameter values of the Suspension FMU (its names, e.g.
    ``{"mass": 6.0, "axial_damping": 20.0}``; :func:`suspension_params`), default its own.
    """
    if suspension_start not in SUSPENSION_STARTS:
        raise ValueError(f"suspension_start must be one of {', '.join(SUSPENSION_STARTS)}, got {suspension_start!r}")
    ramped = RAMPED_BLOCK_MOTION if ramped_block_motion is None else tuple(ramped_block_motion)
    if set(ramped) - set(BLOCK_MOTION):
        raise ValueError(f"ramped_block_motion: {sorted(set(ramped) - set(BLOCK_MOTION))} not in {BLOCK_MOTION}")
    p = parameters.preset(preset)
    area = p.cylinder.area
    comp = Component("compressor", "CompressorDynamics",
                     _compressor_params(preset, "input" if gas else "cycle"),
                     rates={"speed": "speed_rate", "pressure": "pressure_rate",
                            **({f"block.{q}.{a}": f"block.{q}_rate.{a}" for q in ramped for a in AXES}
                               if suspension else {})},
                     description="mechanism, flexible bearings, speed-driven")
    motor = Component("motor", "InductionMotor", {"model": "dq", "inertia": float(p.rotor.inertia[2][2])},
                      description="induction motor; carries the rotor's polar inertia")
    conns = [
        Connection("motor.speed", "compressor.speed"),
        Connection("compressor.shaft.load_torque", "motor.load_torque"),
    ]
    pairs = [PowerPair("shaft", ("compressor.shaft.load_torque", "compressor.speed"),
                       ("motor.load_torque", "motor.speed"))]
    comps = [motor]
    if gas:
        gas_params = {"model": gas_model, "volume_source": "input", "cylinder.bore": float(p.cylinder.bore)}
        flat = p.to_flat()
        for name in ("cycle.suction_pressure", "cycle.discharge_pressure", "cycle.polytropic_exponent",
                     "cycle.clearance_fraction"):
            if name in flat:
                gas_params[name] = float(flat[name])
        comps.append(Component("gas", "GasCycle", gas_params, start_value_inputs=("cylinder.volume",),
                               description=f"cylinder pressure from volume ({gas_model})"))
        conns += [
            Connection("compressor.cylinder.volume", "gas.cylinder.volume"),
            Connection("compressor.piston.velocity", "gas.cylinder.volume_rate", -area),
            Connection("gas.cylinder.pressure", "compressor.pressure"),
        ]
        # power the gas receives: -p dV/dt; compressor side p * A * v_piston
        pairs.append(PowerPair("gas", ("compressor.pressure", "compressor.piston.velocity"),
                               ("gas.cylinder.pressure", "gas.cylinder.volume_rate"), scale_a=area, scale_b=-1.0))
    comps.append(comp)
    if suspension:
        sus_params = dict(suspension_parameters or {})
        suspension_params(Component("suspension", "Suspension", sus_params))  # a bad value fails here, by name
        start = (suspension_periodic_start(comp, motor, suspension=sus_params) if suspension_start == "periodic"
                 else {})
        sus_rates = ({**{f"block.{q}.{a}": f"block.{q}_rate.{a}" for q in ("force", "moment") for a in AXES},
                      "motor.reaction_torque": "motor.reaction_torque_rate"} if suspension_rates else {})
        comps.append(Component("suspension", "Suspension", {**sus_params, **start}, rates=sus_rates,
                               description=f"6-DOF block on springs (start: {suspension_start})"))
        for a in AXES:
            conns.append(Connection(f"compressor.block.force.{a}", f"suspension.block.force.{a}"))
            conns.append(Connection(f"compressor.block.moment.{a}", f"suspension.block.moment.{a}"))
        for a in AXES:
            for q in BLOCK_MOTION:
                conns.append(Connection(f"suspension.block.{q}.{a}", f"compressor.block.{q}.{a}"))
        conns.append(Connection("motor.torque", "suspension.motor.reaction_torque", -1.0))
        for a in AXES:
            pairs.append(PowerPair(f"block.force.{a}",
                                   (f"compressor.block.force.{a}", f"suspension.block.velocity.{a}"),
                                   (f"suspension.block.force.{a}", f"suspension.block.velocity.{a}")))
            pairs.append(PowerPair(f"block.moment.{a}",
                                   (f"compressor.block.moment.{a}", f"suspension.block.angular_velocity.{a}"),
                                   (f"suspension.block.moment.{a}", f"suspension.block.angular_velocity.{a}")))
        pairs.append(PowerPair("stator", ("motor.torque", "suspension.block.angular_velocity.z"),
                               ("suspension.motor.reaction_torque", "suspension.block.angular_velocity.z"),
                               scale_a=-1.0))
    return System("CompressorSystem", tuple(comps), tuple(conns), tuple(pairs),
                  "hermetic compressor: induction motor, mechanism, suspension, gas")


def subsystem(name: str, preset: str = parameters.DEFAULT_PRESET, gas_model: str = "valves",
              suspension_start: str = "rest", ramped_block_motion: Optional[tuple] = None,
              suspension_rates: bool = False, suspension_parameters: Optional[dict] = None) -> System:
    """One of :data:`SUBSYSTEMS` ("motor+compressor", "+gas", "+suspension", "all")."""
    if name not in SUBSYSTEMS:
        raise ValueError(f"subsystem must be one of {', '.join(SUBSYSTEMS)}, got {name!r}")
    g, s = SUBSYSTEMS[name]
    return compressor_system(preset, gas=g, suspension=s, gas_model=gas_model, suspension_start=suspension_start,
                             ramped_block_motion=ramped_block_motion, suspension_rates=suspension_rates,
                             suspension_parameters=suspension_parameters)


def nominal_period(system: System) -> float:
    """One revolution at the compressor's nominal speed [s]."""
    return 2 * math.pi / float(system.component("compressor").parameters["nominal_speed"])


def describe(system: System) -> str:
    """The connection table (markdown)."""
    lines = ["| from | to | gain |", "|---|---|---|"]
    for k in system.connections:
        lines.append(f"| `{k.src}` | `{k.dst}` | {k.gain:g} |")
    return "\n".join(lines)


def component_fmu(build_dir, component: Component):
    from pathlib import Path

    return Path(build_dir) / f"{component.fmu}.fmu"


def find(system: System, var: str) -> Optional[Connection]:
    for k in system.connections:
        if k.dst == var:
            return k
    return None
