"""Suspension FMU: the compressor block as a 6-DOF rigid body on coil springs (FMI 2.0 CS).

A thin facade over ``compressor_dynamics.suspension``: FMI parameters map to
``SuspensionParams`` (same names, vectors split into .x/.y/.z), inputs to
``SuspensionInputs``, outputs are ``Suspension.output_names``; the facade's ``state`` is one
``SuspensionState``. All physics and validation are the library's. See docs/suspension.md.
"""
from __future__ import annotations

import numpy as np

from compressor_dynamics import suspension
from fmu_support import DefaultExperiment, Facade, FmuError

_DEFAULT = suspension.suspension_preset("hermetic")
_AXES = "xyz"
_N_SPRINGS = 4  # the FMU's interface is fixed at four springs (the library takes any N >= 3)
_INERTIA = (("xx", 0, 0), ("yy", 1, 1), ("zz", 2, 2), ("xy", 0, 1), ("xz", 0, 2), ("yz", 1, 2))

INPUTS = (
    *((f"block.force.{a}", "N", f"force the mechanism exerts on the block, {a}, block axes "
       f"(CompressorDynamics output block.force.{a})") for a in _AXES),
    *((f"block.moment.{a}", "N.m", f"moment about the block origin the mechanism exerts on the block, {a} "
       f"(CompressorDynamics output block.moment.{a})") for a in _AXES),
    ("motor.reaction_torque", "N.m", "torque the motor's stator receives about +z (shaft axis) = -(electromagnetic "
     "torque on the rotor); speed-driven CompressorDynamics: -shaft.torque"),
)
INPUT_NAMES = tuple(i[0] for i in INPUTS)
NAMES = suspension.output_names(_N_SPRINGS)
UNITS = suspension.output_units(_N_SPRINGS)
DESCRIPTIONS = suspension.output_descriptions(_N_SPRINGS)
# Only the accelerations follow the loads within the step (M q'' = Q - C q' - K q).
FEEDTHROUGH = {n: (INPUT_NAMES if ".acceleration." in n or ".angular_acceleration." in n else ()) for n in NAMES}


def _parameter_table():
    p = _DEFAULT
    rows = [("mass", p.mass, "kg", "block mass (frame + cylinder + stator; not the moving parts)", 0.0, True)]
    rows += [(f"cg.{a}", p.cg[i], "m", f"block centre of mass from the block origin (rotor CG), {a}", None, False)
             for i, a in enumerate(_AXES)]
    rows += [(f"inertia.{n}", p.inertia[i, j], "kg.m2", f"block inertia about its centre of mass, {n} (block axes)",
              0.0 if i == j else None, i == j) for n, i, j in _INERTIA]
    rows += [(f"spring{k + 1}.position.{a}", p.springs[k, i], "m",
              f"attachment point of spring {k + 1} on the block, {a} (from the block origin)", None, False)
             for k in range(_N_SPRINGS) for i, a in enumerate(_AXES)]
    rows += [
        ("axial_stiffness", p.axial_stiffness, "N/m", "stiffness of each spring along its axis (z)", 0.0, True),
        ("lateral_stiffness", p.lateral_stiffness, "N/m", "stiffness of each spring across its axis (x, y)", 0.0, True),
        ("axial_damping", p.axial_damping, "N.s/m", "viscous damping of each spring along its axis", 0.0, False),
        ("lateral_damping", p.lateral_damping, "N.s/m", "viscous damping of each spring across its axis", 0.0, False),
        ("gravity", p.gravity, "m/s2", "gravity along -z (sets the static deflection and spring preloads only)", None, False),
    ]
    rows += [(f"reference_force.{a}", p.reference_force[i], "N",
              f"constant mechanism force included in the static equilibrium, {a} (default: moving parts' weight)",
              None, False) for i, a in enumerate(_AXES)]
    rows += [(f"reference_moment.{a}", p.reference_moment[i], "N.m",
              f"constant mechanism moment included in the static equilibrium, {a}", None, False)
             for i, a in enumerate(_AXES)]
    return tuple(rows)


PARAMETERS = _parameter_table()


class Suspension(Facade):
    description = ("Compressor block on coil springs inside the hermetic shell: 6-DOF rigid body, linear, "
                   "small motions about the static equilibrium; block motion and spring forces on the shell")
    author = "compressor_dynamics team"
    version = "0.1"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-4)
    max_communication_step = 1.0  # s
    time_tolerance = 1e-9  # s, relative to max(1, |t|)
    copy_state_on_step = False  # Suspension.advance returns a new state; step() only rebinds

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = self.declare
        for name, start, unit, desc, lo, strict in PARAMETERS:
            d(name, "parameter", float(start), unit, desc, min=lo, strict=strict)
        for name, unit, desc in INPUTS:
            d(name, "input", 0.0, unit, desc)
        for name, unit, desc in zip(NAMES, UNITS, DESCRIPTIONS):
            d(name, "output", 0.0, unit, desc, depends_on=FEEDTHROUGH[name])
        for k in range(6):
            d(f"natural_frequency{k + 1}", "calculatedParameter", 0.0, "Hz",
              f"undamped natural frequency {k + 1} of the suspended block (ascending)")
        for k in range(_N_SPRINGS):
            for a in _AXES:
                d(f"spring{k + 1}.preload.{a}", "calculatedParameter", 0.0, "N",
                  f"static force of spring {k + 1} on the shell, {a} (included in spring{k + 1}.force.{a})")
        self._param_names = tuple(r[0] for r in PARAMETERS)
        self.model = None
        self._model_key = None
        self._outputs_key = None

    # ------------------------------------------------------------------ parameters
    def _build_model(self) -> suspension.Suspension:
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
            raise FmuError(str(exc)) from None
        return suspension.Suspension(params)

    def _sync_model(self) -> None:
        key = tuple(self.values[n] for n in self._param_names)
        if key != self._model_key:
            self.model = self._build_model()
            self._model_key = key

    # ------------------------------------------------------------------ inputs / outputs
    def _input_key(self) -> tuple:
        return tuple(self.values[n] for n in INPUT_NAMES)

    @staticmethod
    def _inputs(key: tuple) -> suspension.SuspensionInputs:
        return suspension.SuspensionInputs(force=np.array(key[0:3]), moment=np.array(key[3:6]), motor_torque=key[6])

    def _publish(self, out: np.ndarray, key: tuple) -> None:
        self.values.update(zip(NAMES, out.tolist()))
        self._outputs_key = key

    # ------------------------------------------------------------------ Facade hooks
    def initialize(self) -> None:
        self._sync_model()
        key = self._input_key()
        try:
            inputs = self.model.check_inputs(self._inputs(key))
            state = self.model.initial_state(t0=self.time)
            out = self.model.outputs(state, inputs)
        except ValueError as exc:
            raise FmuError(str(exc)) from None
        self.state = state
        for k, f in enumerate(suspension.natural_frequencies(self.model.params)):
            self.values[f"natural_frequency{k + 1}"] = float(f)
        for k in range(_N_SPRINGS):
            for i, a in enumerate(_AXES):
                self.values[f"spring{k + 1}.preload.{a}"] = float(self.model.spring_preload[k, i])
        self._publish(out, key)

    def step(self, t: float, dt: float) -> None:
        if dt > self.max_communication_step:
            raise FmuError(f"communication step size {dt:g} s exceeds the maximum of {self.max_communication_step:g} s")
        if abs(t - self.state.t) > self.time_tolerance * max(1.0, abs(t)):
            raise FmuError(f"currentCommunicationPoint {t!r} s does not match the FMU's time {self.state.t!r} s")
        key = self._input_key()
        inputs = self._inputs(key)
        try:
            state = self.model.advance(self.state, t + dt, inputs)
            out = self.model.outputs(state, inputs)
        except ValueError as exc:
            raise FmuError(str(exc)) from None
        self.state = state
        self._publish(out, key)

    # ------------------------------------------------------------------ FMI overrides
    def _refresh_outputs(self) -> None:
        """Direct feedthrough: after fmi2SetReal of an input the accelerations reflect it."""
        if self._outputs_key is not None and self.state is not None:
            key = self._input_key()
            if key != self._outputs_key:
                try:
                    inputs = self.model.check_inputs(self._inputs(key))
                    self._publish(self.model.outputs(self.state, inputs, t_in=self.state.t), key)
                except ValueError:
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
            if self.state is not None:  # a deserialized state may carry other parameters
                self._sync_model()
            self._outputs_key = self._input_key() if self.state is not None else None
        except Exception as exc:
            self._restore(before)
            self._fail("fmi2SetFMUstate", exc)
