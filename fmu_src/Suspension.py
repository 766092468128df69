"""Suspension FMU: the compressor block as a 6-DOF rigid body on coil springs (FMI 2.0 CS).

A thin facade over ``compressor_dynamics.suspension``: FMI parameters map to
``SuspensionParams`` (same names, vectors split into .x/.y/.z), inputs (the loads and their
``*_rate``, first-order hold) to ``SuspensionInputs``, outputs are ``Suspension.output_names``;
the facade's ``state`` is one ``SuspensionState``. All physics and validation are the library's. See docs/suspension.md.
"""
from __future__ import annotations

import re

import numpy as np

from compressor_dynamics import suspension
from fmu_support import UNITS, DefaultExperiment, SimulatorFacade, register_unit

if "N/s" not in UNITS:  # the rate of a force (block.force_rate.*)
    register_unit("N/s", kg=1, m=1, s=-3)

_DEFAULT = suspension.suspension_preset("hermetic")
_AXES = "xyz"
_N_SPRINGS = 4  # the FMU's interface is fixed at four springs (the library takes any N >= 3)
_INERTIA = suspension.INERTIA_ENTRIES  # (name suffix, row, column)

def _fmi_springs(msg: str) -> str:
    """The library's message with the FMU's names of the springs' attachment points
    (``springs[k].x`` -> ``spring{k+1}.position.x``; the rule of all of them -> each named)."""
    m = re.match(r"springs\[(\d+)\]\.([xyz]) ", msg)
    if m:
        return f"spring{int(m[1]) + 1}.position.{m[2]} " + msg[m.end():]
    if msg.startswith("springs "):
        points = ", ".join(f"spring{k + 1}.position" for k in range(_N_SPRINGS))
        return f"the springs' attachment points ({points}, jointly) " + msg[len("springs "):]
    return msg


INPUTS = (
    *((f"block.force.{a}", "N", f"force the mechanism exerts on the block, {a}, block axes "
       f"(CompressorDynamics output block.force.{a})") for a in _AXES),
    *((f"block.moment.{a}", "N.m", f"moment about the block origin the mechanism exerts on the block, {a} "
       f"(CompressorDynamics output block.moment.{a})") for a in _AXES),
    ("motor.reaction_torque", "N.m", "torque the motor's stator receives about +z (shaft axis) = -(electromagnetic "
     "torque on the rotor); speed-driven CompressorDynamics: -shaft.torque"),
    # First-order hold, as CompressorDynamics' *_rate inputs: over the coming step the load is
    # value + rate * (t - t_step); 0 holds the value. The step stays exact (matrix exponential).
    *((f"block.force_rate.{a}", "N/s", f"rate of block.force.{a} over the coming step (0 = held)") for a in _AXES),
    *((f"block.moment_rate.{a}", "N.m/s", f"rate of block.moment.{a} over the coming step (0 = held)") for a in _AXES),
    ("motor.reaction_torque_rate", "N.m/s", "rate of motor.reaction_torque over the coming step (0 = held)"),
)
INPUT_NAMES = tuple(i[0] for i in INPUTS)
# Start values of the load inputs: the constant wrench of the static equilibrium (the default
# reference_force / reference_moment, the moving parts' weight), so that the FMU run with
# nothing set stays at rest in its static equilibrium (0 would drop the weight: a 1 mm jump).
INPUT_STARTS = {**{f"block.force.{a}": float(_DEFAULT.reference_force[i]) for i, a in enumerate(_AXES)},
                **{f"block.moment.{a}": float(_DEFAULT.reference_moment[i]) for i, a in enumerate(_AXES)}}
LOAD_INPUTS = INPUT_NAMES[:7]  # the values; INPUT_NAMES[7:] are their rates
NAMES = suspension.output_names(_N_SPRINGS)
UNITS = suspension.output_units(_N_SPRINGS)
DESCRIPTIONS = suspension.output_descriptions(_N_SPRINGS)
# Only the accelerations follow the loads within the step (M q'' = Q - C q' - K q); the rates
# act over the coming step only (at the communication point t - t_step = 0): no feedthrough.
FEEDTHROUGH = {n: (LOAD_INPUTS if ".acceleration." in n or ".angular_acceleration." in n else ()) for n in NAMES}


def _parameter_table():
    """(name, start, unit, description, min, max): the ranges are the library's (suspension.PARAMETER_RANGES)."""
    p, R = _DEFAULT, suspension.PARAMETER_RANGES
    rows = [("mass", p.mass, "kg", "block mass (frame + cylinder + stator; not the moving parts)", *R["mass"])]
    rows += [(f"cg.{a}", p.cg[i], "m", f"block centre of mass from the block origin (rotor CG), {a}", *R["cg"])
             for i, a in enumerate(_AXES)]
    rows += [(f"inertia.{n}", p.inertia[i, j], "kg.m2", f"block inertia about its centre of mass, {n} (block axes)",
              *R[f"inertia.{n}"]) for n, i, j in _INERTIA]
    rows += [(f"spring{k + 1}.position.{a}", p.springs[k, i], "m",
              f"attachment point of spring {k + 1} on the block, {a} (from the block origin)", *R["springs"])
             for k in range(_N_SPRINGS) for i, a in enumerate(_AXES)]
    rows += [(name, getattr(p, name), unit, desc, *R[name]) for name, unit, desc in (
        ("axial_stiffness", "N/m", "stiffness of each spring along its axis (z)"),
        ("lateral_stiffness", "N/m", "stiffness of each spring across its axis (x, y)"),
        ("axial_damping", "N.s/m", "viscous damping of each spring along its axis"),
        ("lateral_damping", "N.s/m", "viscous damping of each spring across its axis"),
        ("gravity", "m/s2", "gravity along -z (sets the static deflection and spring preloads only)"),
    )]
    rows += [(f"reference_force.{a}", p.reference_force[i], "N",
              f"constant mechanism force included in the static equilibrium, {a} (default: moving parts' weight)",
              *R["reference_force"]) for i, a in enumerate(_AXES)]
    rows += [(f"reference_moment.{a}", p.reference_moment[i], "N.m",
              f"constant mechanism moment included in the static equilibrium, {a}", *R["reference_moment"])
             for i, a in enumerate(_AXES)]
    return tuple(rows)


PARAMETERS = _parameter_table()
# Start values of the states (default 0: the block at rest in its static equilibrium); a
# master sets them to start the block on its periodic response (harness.system, docs/cosim.md).
INITIAL_STATE = (
    ("initial_displacement", "m", "initial displacement of the block origin from its static equilibrium"),
    ("initial_rotation", "rad", "initial small rotation of the block from its static equilibrium"),
    ("initial_velocity", "m/s", "initial velocity of the block origin"),
    ("initial_angular_velocity", "rad/s", "initial angular velocity of the block"),
)
INITIAL_STATE_NAMES = tuple(f"{g}.{a}" for g, _, _ in INITIAL_STATE for a in _AXES)


class Suspension(SimulatorFacade):
    description = ("Compressor block on coil springs inside the hermetic shell: 6-DOF rigid body, linear, "
                   "small motions about the static equilibrium; block motion and spring forces on the shell")
    author = "compressor_dynamics team"
    version = "0.1"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-4)
    input_names = INPUT_NAMES
    output_names = NAMES
    call_parameters = INITIAL_STATE_NAMES  # used by initial_state only: no rebuild of the simulator

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = self.declare
        for name, start, unit, desc, lo, hi in PARAMETERS:
            d(name, "parameter", float(start), unit, desc, min=lo, max=hi)
        for group, unit, desc in INITIAL_STATE:
            for a in _AXES:
                d(f"{group}.{a}", "parameter", 0.0, unit, f"{desc}, {a} (start value of the state; default 0)")
        for name, unit, desc in INPUTS:
            d(name, "input", INPUT_STARTS.get(name, 0.0), unit, desc)
        for name, unit, desc in zip(NAMES, UNITS, DESCRIPTIONS):
            d(name, "output", 0.0, unit, desc, depends_on=FEEDTHROUGH[name])
        for k in range(6):
            d(f"natural_frequency{k + 1}", "calculatedParameter", 0.0, "Hz",
              f"undamped natural frequency {k + 1} of the suspended block (ascending)")
        for k in range(_N_SPRINGS):
            for a in _AXES:
                d(f"spring{k + 1}.preload.{a}", "calculatedParameter", 0.0, "N",
                  f"static force of spring {k + 1} on the shell, {a} (included in spring{k + 1}.force.{a})")

    # ------------------------------------------------------------------ SimulatorFacade hooks
    def build_simulator(self) -> suspension.Suspension:
        v = self.values

        def vec(prefix):
            return [v[f"{prefix}.{a}"] for a in _AXES]

        inertia = np.zeros((3, 3))
        for n, i, j in _INERTIA:
            inertia[i, j] = inertia[j, i] = v[f"inertia.{n}"]
        try:
            params = suspension.SuspensionParams(
                mass=v["mass"], cg=vec("cg"), inertia=inertia,
                springs=[vec(f"spring{k + 1}.position") for k in range(_N_SPRINGS)],
                axial_stiffness=v["axial_stiffness"], lateral_stiffness=v["lateral_stiffness"],
                axial_damping=v["axial_damping"], lateral_damping=v["lateral_damping"], gravity=v["gravity"],
                reference_force=vec("reference_force"), reference_moment=vec("reference_moment"))
        except ValueError as exc:
            raise ValueError(_fmi_springs(str(exc))) from None
        return suspension.Suspension(params)

    def build_inputs(self, key: tuple) -> suspension.SuspensionInputs:
        return suspension.SuspensionInputs(force=np.array(key[0:3]), moment=np.array(key[3:6]), motor_torque=key[6],
                                           force_rate=np.array(key[7:10]), moment_rate=np.array(key[10:13]),
                                           motor_torque_rate=key[13])

    def initial_state(self, inputs: suspension.SuspensionInputs) -> suspension.SuspensionState:
        self.sim.check_inputs(inputs)  # the initial state does not depend on the inputs
        v = self.values
        start = {g: [v[f"{g}.{a}"] for a in _AXES] for g, _, _ in INITIAL_STATE}
        return self.sim.initial_state(t0=self.time, displacement=start["initial_displacement"],
                                      rotation=start["initial_rotation"], velocity=start["initial_velocity"],
                                      angular_velocity=start["initial_angular_velocity"])

    def initialized(self) -> None:
        for k, f in enumerate(suspension.natural_frequencies(self.sim.params)):
            self.values[f"natural_frequency{k + 1}"] = float(f)
        for k in range(_N_SPRINGS):
            for i, a in enumerate(_AXES):
                self.values[f"spring{k + 1}.preload.{a}"] = float(self.sim.spring_preload[k, i])
