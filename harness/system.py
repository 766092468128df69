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

import math
from dataclasses import dataclass, field, replace
from typing import Optional

from compressor_dynamics import parameters

AXES = "xyz"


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
    values = {("nominal_speed" if k == "speed" else k): float(v) for k, v in p.to_flat().items()}
    values.update({"model": "flexible", "drive": "speed", "pressure_source": pressure_source})
    return values


def piston_area(preset: str = parameters.DEFAULT_PRESET) -> float:
    return parameters.preset(preset).cylinder.area


SUBSYSTEMS = {  # name -> (gas, suspension): the variants `compressor-fmu cosim --system` offers
    "motor+compressor": (False, False),
    "+gas": (True, False),
    "+suspension": (False, True),
    "all": (True, True),
}


def compressor_system(preset: str = parameters.DEFAULT_PRESET, gas: bool = True,
                      suspension: bool = True, gas_model: str = "valves") -> System:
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
    """
    p = parameters.preset(preset)
    area = p.cylinder.area
    comp = Component("compressor", "CompressorDynamics",
                     _compressor_params(preset, "input" if gas else "cycle"),
                     rates={"speed": "speed_rate", "pressure": "pressure_rate"},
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
        gas_params = {"model": gas_model, "cylinder.bore": float(p.cylinder.bore)}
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
        comps.append(Component("suspension", "Suspension", {}, description="6-DOF block on springs"))
        for a in AXES:
            conns.append(Connection(f"compressor.block.force.{a}", f"suspension.block.force.{a}"))
            conns.append(Connection(f"compressor.block.moment.{a}", f"suspension.block.moment.{a}"))
        for a in AXES:
            for q in ("acceleration", "angular_velocity", "angular_acceleration"):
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


def subsystem(name: str, preset: str = parameters.DEFAULT_PRESET, gas_model: str = "valves") -> System:
    """One of :data:`SUBSYSTEMS` ("motor+compressor", "+gas", "+suspension", "all")."""
    if name not in SUBSYSTEMS:
        raise ValueError(f"subsystem must be one of {', '.join(SUBSYSTEMS)}, got {name!r}")
    g, s = SUBSYSTEMS[name]
    return compressor_system(preset, gas=g, suspension=s, gas_model=gas_model)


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
