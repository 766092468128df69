"""Suspension: library physics (natural frequencies, statics, energy, 54 Hz response) and the FMU.

pythonfmu FMUs run inside this process: the facade script and fmu_support are never
imported here; the library is (the FMU ships the same code, built from this tree).
"""
from __future__ import annotations

import math
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from scipy.linalg import eigh
from scipy.spatial.transform import Rotation

REPO = Path(__file__).resolve().parents[1]
for _p in (str(REPO), str(REPO / "fmu_src")):
    if _p not in sys.path:
        sys.path.insert(0, _p)
from compressor_dynamics import suspension as sus  # noqa: E402
from compressor_dynamics.stepping import Radau5  # noqa: E402
from compressor_dynamics_harness.build import REQUIREMENTS  # noqa: E402
from _fmi import Instance as _Instance  # noqa: E402  (tests/_fmi.py: the shared fmpy driver)

P = sus.suspension_preset("hermetic")
F_RUN = 3261 / 60  # running frequency [Hz]


# ---------------------------------------------------------------------- independent models
def _point_masses(p):
    """Six point masses with the block's mass, CG and inertia (principal axes, ± along each)."""
    w, V = np.linalg.eigh(p.inertia)
    m = p.mass
    pts, masses = [], []
    # along principal axis k at ±a_k, mass m/6 each: I_j = Σ_{k≠j} (m/3) a_k²
    s = np.linalg.solve(np.ones((3, 3)) - np.eye(3), w) * 3 / m  # a_k² values
    for k in range(3):
        for sign in (1, -1):
            pts.append(p.cg + sign * math.sqrt(s[k]) * V[:, k])
            masses.append(m / 6)
    return np.array(pts), np.array(masses)


def _independent_matrices(p):
    """M from point masses' kinetic energy, K from finite differences of the spring energy
    with exact (finite) rotations -- no code shared with the library."""
    pts, masses = _point_masses(p)
    M = np.zeros((6, 6))
    for r, mk in zip(pts, masses):
        # velocity of point r: u̇ + θ̇ × r  ->  columns of the 3x6 map
        J = np.hstack([np.eye(3), -np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])])
        M += mk * J.T @ J
    k = np.array([p.lateral_stiffness, p.lateral_stiffness, p.axial_stiffness])

    def energy(q):
        R = Rotation.from_rotvec(q[3:]).as_matrix()
        d = q[:3] + p.springs @ R.T - p.springs
        return 0.5 * np.sum(k * d * d)

    h = 1e-5
    K = np.zeros((6, 6))
    E = np.eye(6) * h
    for i in range(6):
        for j in range(6):
            K[i, j] = (energy(E[i] + E[j]) - energy(E[i] - E[j]) - energy(-E[i] + E[j]) + energy(-E[i] - E[j])) / (4 * h * h)
    return M, K


def test_natural_frequencies_against_an_independent_eigen_analysis():
    M, K = _independent_matrices(P)
    f_ref = np.sqrt(eigh(K, M, eigvals_only=True)) / (2 * math.pi)
    f = sus.natural_frequencies(P)
    np.testing.assert_allclose(f, f_ref, rtol=1e-6)
    # "all six well below the running frequency" (the paper), in the hermetic 5-20 Hz band
    assert f[0] > 4.5 and f[-1] < 20.0 and f[-1] < F_RUN / 3
    print("suspension natural frequencies [Hz]:", np.round(f, 3))


def test_pure_vertical_mode_is_the_one_dof_limit():
    k4 = 4 * P.axial_stiffness
    f_z = math.sqrt(k4 / P.mass) / (2 * math.pi)
    freqs, phi = sus.modes(P)
    i = int(np.argmin(abs(freqs - f_z)))
    assert freqs[i] == pytest.approx(f_z, rel=1e-12)
    shape = phi[:, i] / phi[2, i]
    np.testing.assert_allclose(shape, [0, 0, 1, 0, 0, 0], atol=1e-12)
    # also with the CG right above the origin and the springs symmetric about it
    q = P.replace(cg=[0, 0, 0.02], springs=[(0.05, 0.05, -0.03), (-0.05, 0.05, -0.03), (-0.05, -0.05, -0.03), (0.05, -0.05, -0.03)])
    assert min(abs(sus.natural_frequencies(q) / (math.sqrt(k4 / q.mass) / (2 * math.pi)) - 1)) < 1e-12


def test_static_equilibrium_and_spring_preloads():
    s = sus.Suspension(P)
    weight = (P.mass * P.gravity) - P.reference_force[2]
    pre = s.spring_preload
    # the springs carry the block and the moving parts: Σ force on the shell = -(weight) along z
    np.testing.assert_allclose(pre.sum(axis=0), [0, 0, -weight], atol=1e-9)
    # moment balance about the origin: springs on the block (-pre) + gravity at the CG + reference = 0
    g = np.array([0, 0, -P.mass * P.gravity])
    moment = np.cross(P.springs, -pre).sum(axis=0) + np.cross(P.cg, g) + P.reference_moment
    np.testing.assert_allclose(moment, 0, atol=1e-9)
    # at rest under exactly the reference load nothing moves and nothing accelerates
    inputs = sus.Inputs(force=P.reference_force, moment=P.reference_moment)
    st = s.initial_state()
    for _ in range(10):
        st = s.advance(st, st.t + 1e-3, inputs)
    out = s.outputs(st, inputs)
    np.testing.assert_allclose(out[:18], 0, atol=1e-15)
    np.testing.assert_allclose(out[18:].reshape(4, 3), pre, atol=1e-12)
    # the static deflection is a few mm down (coil springs of a hermetic compressor)
    assert -6e-3 < s.static_deflection[2] < -2e-3


def test_energy_is_conserved_without_damping():
    q = P.replace(axial_damping=0.0, lateral_damping=0.0)
    s = sus.Suspension(q)
    st = s.initial_state(displacement=(1e-4, -2e-4, 3e-4), rotation=(2e-3, -1e-3, 3e-3), velocity=(0.01, 0, -0.02),
                         angular_velocity=(0.1, 0.2, -0.1))
    e0 = s.energy(st)
    inputs = sus.Inputs(force=q.reference_force, moment=q.reference_moment)
    energies = []
    for _ in range(2000):  # 2 s: 10-30 periods of every mode
        st = s.advance(st, st.t + 1e-3, inputs)
        energies.append(s.energy(st))
    assert max(abs(np.array(energies) / e0 - 1)) < 1e-6
    # with damping the energy decays
    s2 = sus.Suspension(P)
    st2 = s2.initial_state(displacement=(1e-4, -2e-4, 3e-4))
    e1 = s2.energy(st2)
    st2 = s2.advance(st2, 0.5, sus.Inputs(force=P.reference_force))
    assert s2.energy(st2) < 0.8 * e1


def test_rhs_for_a_monolithic_assembly_matches_the_exact_step():
    s = sus.Suspension(P)
    inputs = sus.Inputs(force=(3.0, -2.0, -8.0), moment=(0.1, 0.2, 0.05), motor_torque=-0.47,
                        force_rate=(100.0, 0, 0), motor_torque_rate=5.0)
    st = s.initial_state(velocity=(0.001, 0, 0))
    exact = s.advance(st, 0.05, inputs)
    f, jac = s.rhs(inputs, t_in=0.0)
    rk = Radau5(rtol=1e-11, atol=1e-14)
    y = rk.advance(rk.start(0.0, st.y), 0.05, f, jac).y
    np.testing.assert_allclose(y, exact.y, rtol=1e-7, atol=1e-12 * np.abs(exact.y).max())
    # vectorised over a leading axis
    Y = np.stack([st.y, exact.y])
    np.testing.assert_allclose(f(np.array([0.0, 0.05]), Y)[1], f(0.05, exact.y))


def test_harmonic_force_at_54_hz_matches_the_analytic_steady_state():
    s = sus.Suspension(P)
    w = 2 * math.pi * 54.0
    F0 = np.array([30.0, 10.0, 20.0, 0.5, 0.3, 0.0])  # N, N m: a wrench like the mechanism's
    F0[5] += -0.4  # and a reaction torque, through motor_torque below
    X = s.steady_harmonic(-1j * F0, 54.0)  # Q = F0 sin ωt = Re(-i F0 e^{iωt})
    st = s.initial_state(displacement=X.real[:3], rotation=X.real[3:], velocity=(-w * X.imag)[:3],
                         angular_velocity=(-w * X.imag)[3:])
    h = 1e-5
    err, amp = 0.0, np.abs(X)
    for k in range(int(round(2 / 54.0 / h))):  # two periods, first-order hold of the sine
        t = k * h
        val, rate = F0 * math.sin(w * t), F0 * w * math.cos(w * t)
        ref = s.q_ref
        inputs = sus.Inputs(force=val[:3] + ref[:3], moment=val[3:] + ref[3:] - [0, 0, val[5]],
                            motor_torque=val[5], force_rate=rate[:3], moment_rate=rate[3:] - [0, 0, rate[5]],
                            motor_torque_rate=rate[5])
        st = s.advance(st, t + h, inputs)
        q_ref = (X * np.exp(1j * w * (t + h))).real
        err = max(err, np.max(np.abs(st.y[:6] - q_ref) / amp))
    assert err < 1e-4, err
    # the block acceleration amplitude is a few percent of the force over the mass (above resonance)
    assert abs(X[0]) * w * w == pytest.approx(np.linalg.solve(s.M, F0)[0], rel=0.15)


@pytest.mark.parametrize("change,message", [
    ({"mass": 0.0}, "mass must be >= 0.5"),
    ({"axial_stiffness": -1.0}, "axial_stiffness must be >= 100"),
    ({"lateral_damping": -1.0}, "lateral_damping must be >= 0"),
    ({"inertia": np.diag([1e-3, 1e-3, 5e-3])}, "triangle inequality"),
    ({"springs": [(0, 0, 0), (0.1, 0, 0), (0.2, 0, 0)]}, "all six directions"),
    ({"springs": [(0, 0, 0), (0.1, 0, 0)]}, "at least 3 rows"),
    ({"cg": [0, float("nan"), 0]}, "cg must be finite"),
])
def test_bad_parameters_are_named(change, message):
    with pytest.raises(ValueError, match=message):
        P.replace(**change)


def _heavy_block(mass=40.0):
    """The hermetic block scaled up geometrically to ``mass``: lengths (CG, springs) by
    λ = (mass / 5 kg)^(1/3), the inertia by (mass / 5 kg)^(5/3) (mass × length²); springs kept."""
    r = mass / P.mass
    lam = r ** (1 / 3)
    return P.replace(mass=mass, cg=lam * P.cg, inertia=r ** (5 / 3) * P.inertia, springs=lam * P.springs)


def test_a_heavy_block_is_taken_and_its_frequencies_scale_exactly():
    """A 40 kg block (inertia.yy 0.32 kg m², which the old ranges around "hermetic", 3e-3..0.018,
    refused) is a valid block. On the same springs every natural frequency falls by λ^(3/2), λ = 2:
    the mass matrix becomes λ³ S M S and the stiffness S K S, S = diag(1, 1, 1, λ, λ, λ), so
    K w = λ³ ω² M w with w = S v."""
    q = _heavy_block()
    assert q.inertia[1, 1] == pytest.approx(32 * P.inertia[1, 1]) and q.inertia[1, 1] > 0.3
    np.testing.assert_allclose(sus.natural_frequencies(q), sus.natural_frequencies(P) / 2 ** 1.5, rtol=1e-10)
    weight = q.mass * q.gravity - q.reference_force[2]  # the springs press it all on the shell (statics)
    assert sus.Suspension(q).spring_preload[:, 2].sum() == pytest.approx(-weight, rel=1e-12)


def test_bad_inputs_are_named():
    s = sus.Suspension(P)
    st = s.initial_state()
    with pytest.raises(ValueError, match=r"force.y must be finite"):
        s.advance(st, 1e-3, sus.Inputs(force=(0, float("nan"), 0)))
    with pytest.raises(ValueError, match=r"motor_torque must be within"):
        s.advance(st, 1e-3, sus.Inputs(motor_torque=1e5))
    with pytest.raises(ValueError, match="end time"):
        s.advance(st, 0.0, sus.Inputs())


# ---------------------------------------------------------------------- FMU
@pytest.fixture(scope="module")
def fmu(suspension_fmu) -> Path:
    return suspension_fmu  # tests/conftest.py: built once per session


class Instance(_Instance):
    """The shared driver; messages are texts, get() returns an array."""

    text_messages = True
    default_name = "s"

    def __init__(self, fmu: Path, name=None):
        super().__init__(fmu, name)
        self.outs = [v.name for v in self.md.modelVariables if v.causality == "output"]

    def get(self, *names):
        return np.array(super().get(*names))

    def run(self, n, h=1e-4):
        rows = []
        for k in range(n):
            t = self.t
            self.set(**{"block.force.x": 20 * math.sin(340 * t), "block.force.z": -10 + 5 * math.cos(340 * t),
                        "block.moment.y": 0.3 * math.sin(340 * t), "motor.reaction_torque": -0.47})
            self.step(h)
            rows.append(self.get(*self.outs))
        return np.array(rows)


def _library_rows(p, n, start=(), h=1e-4):
    """The library's outputs after each of ``n`` steps of ``h`` under Instance.run's loads, from
    ``start`` (initial_state's displacement, rotation, velocity, angular velocity; default rest)."""
    s = sus.Suspension(p)
    st = s.initial_state(0.0, *start)
    rows = []
    for k in range(n):
        t = k * h
        inputs = sus.Inputs(force=(20 * math.sin(340 * t), 0, -10 + 5 * math.cos(340 * t)),
                            moment=(0, 0.3 * math.sin(340 * t), 0), motor_torque=-0.47)
        st = s.advance(st, t + h, inputs)
        rows.append(s.outputs(st, inputs))
    return np.array(rows)


def test_fmu_validates_with_units_and_descriptions(fmu):
    assert validate_fmu(str(fmu)) == []
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
        assert z.read("resources/requirements.txt").decode() == "".join(f"{r}\n" for r in REQUIREMENTS)
    svs = {sv.get("name"): sv for sv in root.find("ModelVariables")}
    for name, sv in svs.items():
        assert sv.get("description"), name
        assert sv.find("Real") is None or sv.find("Real").get("unit"), name
    outputs = [n for n, sv in svs.items() if sv.get("causality") == "output"]
    assert outputs == list(sus.OUTPUT_NAMES)
    for a in "xyz":  # the names CompressorDynamics' block inputs expect
        for n in ("block.acceleration", "block.angular_velocity", "block.angular_acceleration"):
            assert f"{n}.{a}" in outputs
        assert svs[f"block.acceleration.{a}"].find("Real").get("unit") == "m/s2"
        assert svs[f"block.force.{a}"].get("causality") == "input"
    md = read_model_description(str(fmu), validate_model_structure=True)
    deps = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    assert deps["block.acceleration.x"] == {"block.force.x", "block.force.y", "block.force.z", "block.moment.x",
                                            "block.moment.y", "block.moment.z", "motor.reaction_torque"}
    assert deps["block.displacement.x"] == set() and deps["spring1.force.z"] == set()


def test_fmu_defaults_stay_at_rest_in_the_static_equilibrium(fmu):
    """Nothing set (issue 16): the load inputs start at the wrench the static equilibrium
    includes (reference_force: the moving parts' weight), so the block stays where it starts,
    at rest, and each spring carries its static preload (a 0 start once dropped the weight: a
    1 mm jump)."""
    md = read_model_description(str(fmu))
    starts = {v.name: float(v.start) for v in md.modelVariables if v.causality == "input"}
    assert [starts[f"block.force.{a}"] for a in "xyz"] == P.reference_force.tolist()
    assert [starts[f"block.moment.{a}"] for a in "xyz"] == P.reference_moment.tolist()
    assert P.reference_force[2] < -1.0  # (the weight of the moving parts: a real load)
    inst = Instance(fmu).init()
    rows = []
    for _ in range(2000):  # 0.2 s
        inst.step(1e-4)
        rows.append(inst.get(*inst.outs))
    rows = np.array(rows)
    motion = [i for i, n in enumerate(inst.outs) if n.startswith(("block.displacement.", "block.rotation.",
                                                                  "block.velocity.", "block.angular_velocity.",
                                                                  "block.acceleration.", "block.angular_acceleration."))]
    assert len(motion) == 18 and np.max(np.abs(rows[:, motion])) <= 1e-15
    for k in range(1, 5):
        for a in "xyz":
            force = rows[:, inst.outs.index(f"spring{k}.force.{a}")]
            assert np.allclose(force, inst.get(f"spring{k}.preload.{a}")[0], rtol=1e-12, atol=1e-12)
    inst.close()


def test_fmu_agrees_with_the_library(fmu):
    inst = Instance(fmu).init()
    rows = inst.run(50)
    f = inst.get(*(f"natural_frequency{k}" for k in range(1, 7)))
    np.testing.assert_allclose(f, sus.natural_frequencies(P), rtol=1e-14)
    np.testing.assert_allclose(rows, _library_rows(P, 50), rtol=1e-12, atol=1e-18)  # t summed vs k*h
    # direct feedthrough: the acceleration follows a new force without a step
    a0 = inst.get("block.acceleration.x")[0]
    inst.set(**{"block.force.x": 100.0})
    assert inst.get("block.acceleration.x")[0] != a0
    inst.close()


def test_fmu_state_get_set_is_bit_for_bit(fmu):
    inst = Instance(fmu).init()
    inst.run(5)
    state, t = inst.fmu.getFMUstate(), inst.t
    first = inst.run(6)
    inst.fmu.setFMUstate(state)
    inst.t = t
    second = inst.run(6)
    assert np.array_equal(first, second)
    inst.fmu.freeFMUstate(state)
    inst.close()


def test_fmu_serialized_state_continues_in_a_fresh_instance(fmu):
    a = Instance(fmu, "a").init(mass=4.5, axial_stiffness=6000.0)
    a.run(5)
    blob = a.fmu.serializeFMUstate(a.fmu.getFMUstate())
    expected = a.run(6)
    a.close()
    b = Instance(fmu, "b").init()  # default parameters: everything comes from the blob
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
    b.t = 5e-4
    assert np.array_equal(b.run(6), expected)
    b.close()


@pytest.mark.parametrize("name,bad,message", [
    ("block.force.y", 2e5, "force.y must be within [-100000, 100000]"),
    ("motor.reaction_torque", -2e4, "motor_torque must be within"),
])
def test_fmu_bad_input_discards_the_step_and_keeps_the_state(fmu, name, bad, message):
    ref = Instance(fmu, "ref").init()
    clean = ref.run(6)
    ref.close()
    inst = Instance(fmu).init()
    inst.run(3)
    before = inst.get(*inst.outs)
    inst.set(**{name: bad})
    with pytest.raises(FMICallException):
        inst.fmu.doStep(inst.t, 1e-4)
    assert any(message in m for m in inst.messages), inst.messages
    assert np.array_equal(inst.get(*inst.outs)[:12], before[:12])  # positions, velocities unchanged
    inst.set(**{name: 0.0})  # repair (run() sets the others)
    rest = inst.run(3)
    assert np.array_equal(rest, clean[3:])
    # non-finite values are refused at fmi2SetReal
    with pytest.raises(FMICallException):
        inst.set(**{name: float("nan")})
    inst.close()


def test_fmu_bad_parameter_fails_initialization_with_its_name(fmu):
    inst = Instance(fmu)
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.set(**{"spring1.position.x": 0.0, "spring2.position.x": 0.0, "spring3.position.x": 0.0,
                "spring4.position.x": 0.0, "spring1.position.y": 0.0, "spring2.position.y": 0.0,
                "spring3.position.y": 0.0, "spring4.position.y": 0.0})
    with pytest.raises(FMICallException):
        inst.fmu.exitInitializationMode()
    # (named by the FMU's parameters, not the library's springs array)
    assert any("spring1.position, spring2.position, spring3.position, spring4.position, jointly) must hold the "
               "block in all six directions" in m for m in inst.messages), inst.messages
    inst2 = Instance(fmu, "m")
    inst2.fmu.setupExperiment(startTime=0.0)
    inst2.fmu.enterInitializationMode()
    inst2.set(mass=-1.0)
    with pytest.raises(FMICallException):
        inst2.fmu.exitInitializationMode()
    assert any("mass must be >= 0.5" in m for m in inst2.messages), inst2.messages


# ---------------------------------------------------------------------- first-order hold (ramped inputs)
_RAMP = sus.Inputs(force=(30.0, -20.0, -8.0), moment=(0.4, -0.2, 0.05), motor_torque=-0.47,
                   force_rate=(4e4, -1e4, 2e4), moment_rate=(300.0, 100.0, -50.0), motor_torque_rate=80.0)


@pytest.mark.parametrize("h", [1e-4, 3e-3, 0.04])
def test_ramped_step_is_exact_against_radau5(h):
    """y(h) = Φ y0 + Γ0 g0 + Γ1 g1 (Van Loan: exp of [[A, I, 0], [0, 0, I], [0, 0, 0]] h) vs Radau5
    on the same rhs with the load ramped u0 + u̇ (t - t0), to near round-off."""
    s = sus.Suspension(P)
    st = s.initial_state(t0=0.25, displacement=(1e-5, 0, -2e-5), velocity=(0.001, 0, 0), angular_velocity=(0, 0.01, 0))
    exact = s.advance(st, 0.25 + h, _RAMP)
    held = s.advance(st, 0.25 + h, sus.Inputs(force=_RAMP.force, moment=_RAMP.moment, motor_torque=_RAMP.motor_torque))
    f, jac = s.rhs(_RAMP, t_in=0.25)
    rk = Radau5(rtol=1e-13, atol=1e-18)
    y = rk.advance(rk.start(0.25, st.y), 0.25 + h, f, jac).y
    scale = np.abs(exact.y - st.y).max()
    assert np.abs(y - exact.y).max() < 1e-8 * scale
    assert np.abs(held.y - exact.y).max() > 1e-3 * scale  # the ramp matters
    assert exact.t_in == 0.25  # end-of-step outputs evaluate the ramp at t_end
    # the end-of-step acceleration sees the load at the end of the ramp
    q0, q1 = _RAMP.wrench()
    a = np.linalg.solve(s.M, q0 + q1 * h - s.q_ref - s.C @ exact.y[6:] - s.K @ exact.y[:6])
    np.testing.assert_allclose(s.accelerations(exact, _RAMP), a, rtol=1e-10, atol=1e-12 * np.abs(a).max())


def test_ramped_steps_compose():
    """Two half steps of the same ramp (the second starting at the midpoint value) = one step."""
    s = sus.Suspension(P)
    st = s.initial_state(velocity=(0.001, 0, 0))
    one = s.advance(st, 2e-3, _RAMP)
    mid = sus.Inputs(force=np.add(_RAMP.force, 1e-3 * np.asarray(_RAMP.force_rate)),
                     moment=np.add(_RAMP.moment, 1e-3 * np.asarray(_RAMP.moment_rate)),
                     motor_torque=_RAMP.motor_torque + 1e-3 * _RAMP.motor_torque_rate,
                     force_rate=_RAMP.force_rate, moment_rate=_RAMP.moment_rate, motor_torque_rate=_RAMP.motor_torque_rate)
    two = s.advance(s.advance(st, 1e-3, _RAMP), 2e-3, mid)
    np.testing.assert_allclose(two.y, one.y, rtol=1e-10, atol=1e-12 * np.abs(one.y).max())


_RATES = ([f"block.force_rate.{a}" for a in "xyz"] + [f"block.moment_rate.{a}" for a in "xyz"]
          + ["motor.reaction_torque_rate"])


def _run_with_rates(inst, n, h=1e-4):
    rows = []
    for k in range(n):
        t = inst.t
        inst.set(**{"block.force.x": 20 * math.sin(340 * t), "block.force_rate.x": 6800 * math.cos(340 * t),
                    "block.moment.y": 0.3 * math.sin(340 * t), "block.moment_rate.y": 102 * math.cos(340 * t),
                    "motor.reaction_torque": -0.47, "motor.reaction_torque_rate": 3.0})
        inst.step(h)
        rows.append(inst.get(*inst.outs))
    return np.array(rows)


def test_fmu_rate_inputs_declared_and_match_the_library(fmu):
    md = read_model_description(str(fmu), validate_model_structure=True)
    svs = {v.name: v for v in md.modelVariables}
    for n in _RATES:
        assert svs[n].causality == "input" and float(svs[n].start) == 0.0 and svs[n].description, n
        assert svs[n].unit == ("N/s" if "force" in n else "N.m/s"), n
    deps = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    assert not deps["block.acceleration.x"] & set(_RATES)  # a rate acts over the coming step only
    inst = Instance(fmu).init(**{"block.force.z": 0.0})  # (the load the library run below is given)
    rows = _run_with_rates(inst, 30)
    inst.close()
    s = sus.Suspension(P)
    st = s.initial_state()
    for k in range(30):
        t = k * 1e-4
        inputs = sus.Inputs(force=(20 * math.sin(340 * t), 0, 0), moment=(0, 0.3 * math.sin(340 * t), 0),
                            motor_torque=-0.47, force_rate=(6800 * math.cos(340 * t), 0, 0),
                            moment_rate=(0, 102 * math.cos(340 * t), 0), motor_torque_rate=3.0)
        st = s.advance(st, t + 1e-4, inputs)
        np.testing.assert_allclose(rows[k], s.outputs(st, inputs), rtol=1e-12, atol=1e-18)
    # rate 0 is the held input, bit for bit
    a, b = Instance(fmu, "a").init(), Instance(fmu, "b").init()
    held = a.run(5)
    b.set(**{n: 0.0 for n in _RATES})
    assert np.array_equal(b.run(5), held)
    a.close(), b.close()


def test_fmu_state_and_serialization_with_rates_are_bit_for_bit(fmu):
    inst = Instance(fmu).init()
    _run_with_rates(inst, 5)
    state, t = inst.fmu.getFMUstate(), inst.t
    blob = inst.fmu.serializeFMUstate(state)
    first = _run_with_rates(inst, 6)
    inst.fmu.setFMUstate(state)
    inst.t = t
    assert np.array_equal(_run_with_rates(inst, 6), first)
    inst.fmu.freeFMUstate(state)
    inst.close()
    b = Instance(fmu, "b").init()
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
    b.t = t
    assert np.array_equal(_run_with_rates(b, 6), first)
    b.close()


# ---------------------------------------------------------------------- periodic start
def _pinned_wrench(samples=720):
    """The kurka2012 mechanism's block load over one revolution (pinned, ideal cycle), with
    the stator's mean reaction: a realistic, non-smooth periodic load."""
    from compressor_dynamics import gas, parameters
    from compressor_dynamics.pinned import block_wrench, solve_pinned

    p = parameters.preset("kurka2012")
    phi = 2 * math.pi * np.arange(samples) / samples
    r = solve_pinned(p, phi, gas.IdealCycle(p).pressure(phi))
    F, M = block_wrench(p, r)
    Q = np.hstack([F, M])
    Q[:, 5] -= r.torque.mean()
    return Q, 2 * math.pi / p.speed


def test_periodic_start_returns_after_one_revolution_against_scipy():
    """Started from periodic_state, an independent integration (scipy DOP853 of M q'' + C q' +
    K q = Q(t) - Q_ref, Q the truncated Fourier series of the samples) ends the revolution
    where it started; a start at rest does not (the free vibration it excites)."""
    from scipy.integrate import solve_ivp

    Q, T = _pinned_wrench()
    nh = 30
    s = sus.Suspension(P)
    st = s.periodic_state(Q, T, harmonics=nh)
    c = np.fft.rfft(Q, axis=0) / len(Q)
    w = 2 * math.pi / T
    ks = np.arange(1, nh + 1)
    Minv = np.linalg.inv(s.M)

    def load(t):
        return c[0].real + 2 * (c[1:nh + 1] * np.exp(1j * ks * w * t)[:, None]).real.sum(0) - s.q_ref

    def f(t, y):
        return np.concatenate([y[6:], Minv @ (load(t) - s.C @ y[6:] - s.K @ y[:6])])

    scale = np.abs(s.periodic_response(Q, T, harmonics=nh)).max(0)
    for y0, periodic in ((st.y, True), (np.zeros(12), False)):
        sol = solve_ivp(f, (0.0, T), y0, method="DOP853", rtol=1e-11, atol=1e-14 * scale.max())
        assert sol.success
        err = np.abs(sol.y[:, -1] - y0) / scale
        if periodic:
            assert err.max() < 1e-7, err
        else:
            assert err.max() > 0.1, err
    # the samples in between lie on the same orbit (the exact stepper, load held between them)
    resp = s.periodic_response(Q, T, harmonics=nh)
    sol = solve_ivp(f, (0.0, T), st.y, method="DOP853", rtol=1e-11, atol=1e-14 * scale.max(),
                    t_eval=np.arange(len(Q)) / len(Q) * T)
    np.testing.assert_allclose(sol.y.T, resp, atol=1e-7 * scale.max(), rtol=0)
    q = resp[:, :6]  # q' is the derivative of q (periodic central differences)
    np.testing.assert_allclose(resp[:, 6:], (np.roll(q, -1, 0) - np.roll(q, 1, 0)) / (2 * T / len(Q)),
                               atol=2e-3 * scale[6:].max())


def test_periodic_response_of_one_harmonic_is_steady_harmonic():
    s = sus.Suspension(P)
    n, T = 64, 1 / F_RUN
    t = np.arange(n) / n * T
    amp = np.array([20.0, -5.0, 3.0, 0.1, 0.4, -0.2])
    Q = s.q_ref + np.outer(np.cos(2 * math.pi * F_RUN * t), amp)
    y = s.periodic_response(Q, T)
    z = s.steady_harmonic(amp, F_RUN)
    np.testing.assert_allclose(y[:, :6], (z[None, :] * np.exp(2j * math.pi * F_RUN * t)[:, None]).real, rtol=0,
                               atol=1e-12 * np.abs(z).max())
    with pytest.raises(ValueError, match="loads"):
        s.periodic_response(np.zeros((5, 3)), T)
    with pytest.raises(ValueError, match="harmonics"):
        s.periodic_response(Q, T, harmonics=40)
    with pytest.raises(ValueError, match="period"):
        s.periodic_response(Q, 0.0)


def test_fmu_initial_state_parameters(fmu):
    """initial_displacement/rotation/velocity/angular_velocity.* are the state's start
    values: the outputs at the start are them, and stepping continues the library's state."""
    start = dict(zip(("displacement", "rotation", "velocity", "angular_velocity"),
                     ([1e-5, -2e-5, 3e-6], [1e-4, 2e-4, -3e-4], [1e-3, 2e-3, -1e-3], [0.01, -0.02, 0.03])))
    values = {f"initial_{g}.{a}": v[i] for g, v in start.items() for i, a in enumerate("xyz")}
    inst = Instance(fmu).init(**values)
    got = inst.get(*(f"block.{g}.{a}" for g in start for a in "xyz"))
    np.testing.assert_array_equal(got, np.concatenate(list(start.values())))
    rows = inst.run(20)
    np.testing.assert_allclose(rows[-1], _library_rows(P, 20, start.values())[-1], rtol=1e-12, atol=1e-18)
    inst.close()


def test_fmu_takes_a_heavy_block_and_steps(fmu):
    """The 40 kg block within the FMU's declared ranges: initialised, its natural frequencies
    the library's, and its steps the library's."""
    q = _heavy_block()
    values = {"mass": q.mass, **{f"cg.{a}": q.cg[i] for i, a in enumerate("xyz")},
              **{f"inertia.{n}": q.inertia[i, j] for n, i, j in sus.INERTIA_ENTRIES},
              **{f"spring{k + 1}.position.{a}": q.springs[k, i] for k in range(4) for i, a in enumerate("xyz")}}
    declared = {v.name: v for v in read_model_description(str(fmu)).modelVariables}
    for name, v in values.items():
        assert float(declared[name].min) <= v <= float(declared[name].max), name
    inst = Instance(fmu).init(**values)
    rows = inst.run(20)
    f = inst.get(*(f"natural_frequency{k}" for k in range(1, 7)))
    np.testing.assert_allclose(f, sus.natural_frequencies(q), rtol=1e-14)
    np.testing.assert_allclose(rows, _library_rows(q, 20), rtol=1e-12, atol=1e-18)
    inst.close()
