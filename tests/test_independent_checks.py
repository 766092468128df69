"""Physics checks of kinematics / pinned / flexible / simulation against independent computations.

The oracle (tests/_oracle.py) rebuilds rotation matrices, body positions and bearing
displacements from the documented conventions and differentiates them numerically; the
closed forms below (slider-crank, lever rule, gyroscopic moment, mirror mapping) are
derived in the comments. Nothing is checked by re-calling the code path under test.
"""

from __future__ import annotations

import numpy as np
import pytest

import _oracle as O
from compressor_dynamics.flexible import FlexibleModel
from compressor_dynamics.gas import IdealCycle
from compressor_dynamics.kinematics import slider_crank
from compressor_dynamics.parameters import preset
from compressor_dynamics.pinned import solve_pinned
from compressor_dynamics.simulation import Inputs, Simulator

P = preset("kurka2012")
OMEGA = P.speed
PHI_GRID = np.linspace(0.0, 2 * np.pi, 73)[:-1] + 0.013  # avoids the dead centres exactly


# ==========================================================================================
# 1. Slider-crank kinematics


def test_inline_slider_crank_exact_and_series():
    """Δy = 0: x_pin = e cos φ + L sqrt(1 - λ² sin² φ).

    Differentiating twice in φ (r = sqrt(1 - λ² s²)):
        x'  = -e s - e λ s c / r
        x'' = -e c - e λ (cos 2φ + λ² s⁴) / r³
    so ẍ = Ω² x'' + α x'. The classic series -eΩ²(c + λ cos 2φ) drops
    e λ [(cos2φ + λ²s⁴) r⁻³ - cos 2φ] = e λ³ (1.5 s² - 2 s⁴) + O(λ⁵): the leading
    coefficient is at most 0.5 in magnitude, so |error| <= 0.5 eΩ²λ³ (1 + O(λ²)).
    """
    p = P.replace(**{"cylinder.offset": 0.0})
    e, L = p.rotor.eccentric[0], p.rod.pin[0] - p.rod.big_end[0]
    lam = e / L
    phi = np.linspace(0, 2 * np.pi, 721)
    s, c = np.sin(phi), np.cos(phi)
    r = np.sqrt(1 - lam**2 * s**2)
    x1 = -e * s - e * lam * s * c / r
    x2 = -e * c - e * lam * (np.cos(2 * phi) + lam**2 * s**4) / r**3
    alpha = 2.0e3
    k = slider_crank(p, phi, OMEGA, alpha)
    scale = e * OMEGA**2
    np.testing.assert_allclose(k.x, e * c + L * r - p.piston.pin[0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(k.x_d, OMEGA * x1, rtol=0, atol=1e-13 * e * OMEGA)
    np.testing.assert_allclose(k.x_dd, OMEGA**2 * x2 + alpha * x1, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(np.sin(k.beta), -lam * s, rtol=0, atol=1e-15)

    k0 = slider_crank(p, phi, OMEGA, 0.0)
    err = np.abs(k0.x_dd + scale * (c + lam * np.cos(2 * phi)))
    # honest bound: leading term 0.5 λ³ plus the O(λ⁵) remainder (λ = 0.273 -> ~+20 %)
    assert err.max() <= 0.5 * lam**3 * (1 + 3 * lam**2) * scale
    # and the bound is not vacuous: the error really is of order λ³ (not λ⁴ or smaller)
    assert err.max() >= 0.4 * lam**3 * scale
    # leading-order error term reproduces the error to O(λ⁵)
    lead = e * lam**3 * (1.5 * s**2 - 2 * s**4) * OMEGA**2
    assert np.max(np.abs(-(k0.x_dd + scale * (c + lam * np.cos(2 * phi))) - lead)) <= 3 * lam**5 * scale


@pytest.mark.parametrize("offset", [0.0018, -0.004, 0.009])
def test_offset_slider_crank_against_finite_differences(offset):
    p = P.replace(**{"cylinder.offset": offset})
    geo = O.Geometry(p)
    phi = np.linspace(0, 2 * np.pi, 37)
    omega, alpha = OMEGA, -1.5e3
    k = slider_crank(p, phi, omega, alpha)
    h = 1e-3
    beta0, x0 = geo.rigid_closed_form(phi)
    b1 = O.d1(lambda t: geo.rigid_closed_form(phi + t)[0], h)
    b2 = O.d2(lambda t: geo.rigid_closed_form(phi + t)[0], h)
    x1 = O.d1(lambda t: geo.rigid_closed_form(phi + t)[1], h)
    x2 = O.d2(lambda t: geo.rigid_closed_form(phi + t)[1], h)
    e = geo.e
    np.testing.assert_allclose(k.beta, beta0, rtol=0, atol=1e-14)
    np.testing.assert_allclose(k.x, x0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(k.beta_d, omega * b1, rtol=0, atol=1e-9 * omega)
    np.testing.assert_allclose(k.x_d, omega * x1, rtol=0, atol=1e-9 * e * omega)
    np.testing.assert_allclose(k.beta_dd, omega**2 * b2 + alpha * b1, rtol=0, atol=1e-8 * omega**2)
    np.testing.assert_allclose(k.x_dd, omega**2 * x2 + alpha * x1, rtol=0, atol=1e-8 * e * omega**2)


# ==========================================================================================
# 2. Lever relations of the rotor (pinned model)


def _lever_case(ixz):
    p = P.replace(**{"gravity": 0.0, "rotor.inertia.xz": ixz})
    phi = PHI_GRID
    pr = IdealCycle(p).pressure(phi)
    return p, solve_pinned(p, phi, pr, OMEGA, 0.0)


def test_lever_rule_without_product_of_inertia():
    """g = 0, I_xz = 0, Ω constant: rotor moments about its CG, x and y:
    Σ z_i e_z × F_i = 0 with F1 + F2 + F3 = 0 (F3z = 0) gives
    F1 = -(z3 - z2)/(z1 - z2) F3,  F2 = -(z1 - z3)/(z1 - z2) F3  (= +0.632 F3)."""
    p, r = _lever_case(0.0)
    z1, z2, z3 = p.rotor.primary[2], p.rotor.secondary[2], p.rotor.eccentric[2]
    k1, k2 = -(z3 - z2) / (z1 - z2), -(z1 - z3) / (z1 - z2)
    assert k1 == pytest.approx(-1.632, abs=1e-3) and k2 == pytest.approx(0.632, abs=1e-3)
    F3 = r.eccentric
    tol = 1e-12 * np.abs(F3).max()
    np.testing.assert_allclose(r.primary[:, :2], k1 * F3[:, :2], rtol=0, atol=tol)
    np.testing.assert_allclose(r.secondary[:, :2], k2 * F3[:, :2], rtol=0, atol=tol)
    assert np.abs(F3[:, 2]).max() <= tol  # the eccentric bearing has no axial stiffness


def test_gyroscopic_moment_of_the_product_of_inertia():
    """With I_xz ≠ 0 the rotor needs Ω² e_z × (I_w e_z) = Ω² I_xz (-sin φ, cos φ, 0)
    (I_w e_z = R_z(φ) (I_xz, 0, I_zz)). Only the journals change: (z1 - z2) e_z × ΔF1 = G,
    ΔF2 = -ΔF1  ->  ΔF1 = Ω² I_xz/(z1 - z2) (cos φ, sin φ)."""
    ixz = P.rotor.inertia[0, 2]
    assert ixz == -1e-5
    p0, r0 = _lever_case(0.0)
    p1, r1 = _lever_case(ixz)
    z1, z2 = p1.rotor.primary[2], p1.rotor.secondary[2]
    dF1 = OMEGA**2 * ixz / (z1 - z2) * np.stack([np.cos(PHI_GRID), np.sin(PHI_GRID)], axis=1)
    tol = 1e-12 * np.abs(r0.primary).max()
    np.testing.assert_allclose(r1.primary[:, :2] - r0.primary[:, :2], dF1, rtol=0, atol=tol)
    np.testing.assert_allclose(r1.secondary[:, :2] - r0.secondary[:, :2], -dF1, rtol=0, atol=tol)
    np.testing.assert_allclose(r1.eccentric, r0.eccentric, rtol=0, atol=tol)
    np.testing.assert_allclose(r1.torque, r0.torque, rtol=0, atol=1e-12 * np.abs(r0.torque).max())
    assert np.abs(dF1).max() > 25.0  # ~29 N: not a negligible term


# ==========================================================================================
# 3. Flexible model kinematics against finite differences of the oracle's positions

RNG = np.random.default_rng(20120130)
Q_PERT = np.array([3e-5, 3e-5, 2e-3, 2e-3, 0.0, 5e-3, 3e-5, 3e-5, 3e-5, 5e-3, 5e-3])
V_PERT = np.array([0.05, 0.05, 2.0, 2.0, 0.0, 20.0, 0.05, 0.05, 0.05, 2.0, 2.0])
A_PERT = np.array([50.0, 50.0, 1e4, 1e4, 2e3, 5e4, 1e3, 50.0, 50.0, 1e4, 1e4])


def _random_state(fm, phi, rng, scale=1.0):
    q0, v0, a0 = fm.rigid_state(phi, OMEGA)
    q = q0 + scale * Q_PERT * rng.standard_normal(11)
    v = v0 + scale * V_PERT * rng.standard_normal(11)
    a = a0 + A_PERT * rng.standard_normal(11)
    return q, v, a


@pytest.mark.parametrize("phi", [0.4, 2.1, 4.0, 5.5])
def test_flexible_kinematics_finite_differences(phi):
    fm = FlexibleModel(P)
    geo = O.Geometry(P)
    rng = np.random.default_rng(int(phi * 1000))
    q, v, a = _random_state(fm, phi, rng)
    ev = fm.evaluate(q, v, 3e5)
    h = 2e-6  # s: Ω h ≈ 7e-4 rad
    kin, pts, dd = O.motion_derivatives(geo, q, v, a, h, 1e-5)
    # bearing displacements and their rates
    for name in dd:
        np.testing.assert_allclose(ev.d[name][0], dd[name]["d"], rtol=0, atol=1e-17, err_msg=name)
        np.testing.assert_allclose(ev.d_rate[name][0], dd[name]["rate"], rtol=0, atol=1e-9 * np.abs(dd[name]["rate"]).max() + 1e-14, err_msg=name)
    for name, b in ev.bodies.items():
        k = kin[name]
        np.testing.assert_allclose(b.cg.r[0], k["r"], rtol=0, atol=1e-16, err_msg=name)
        np.testing.assert_allclose(b.cg.J[0] @ v, k["v"], rtol=0, atol=1e-9 * np.abs(k["v"]).max(), err_msg=name)
        np.testing.assert_allclose(b.cg.J[0] @ a + b.cg.a[0], k["acc"], rtol=0, atol=1e-7 * np.abs(k["acc"]).max(), err_msg=name)
        # angular velocity: skew(ω) = Ȧ Aᵀ with the oracle's A (check skewness as well)
        W = k["Rd"] @ k["R"].T
        assert np.abs(W + W.T).max() <= 1e-8 * np.abs(W).max()
        np.testing.assert_allclose(b.Jw[0] @ v, k["w"], rtol=0, atol=1e-9 * np.abs(k["w"]).max(), err_msg=name)
        np.testing.assert_allclose(b.omega[0], k["w"], rtol=0, atol=1e-9 * np.abs(k["w"]).max(), err_msg=name)
        np.testing.assert_allclose(b.Jw[0] @ a + b.aw[0], k["alpha"], rtol=0, atol=1e-7 * np.abs(k["alpha"]).max(), err_msg=name)
        # world inertia = A I_b Aᵀ
        np.testing.assert_allclose(b.inertia[0], k["R"] @ geo.Ib[name] @ k["R"].T, rtol=0, atol=1e-18)
    # the drive-torque direction: virtual power of τ about the spin axis A_r e_z
    Ar = kin["rotor"]["R"]
    for j in range(11):
        dq = np.zeros(11)
        dq[j] = 1.0
        dw = O.vee(O.d1(lambda e_: geo.bodies(q + e_ * dq)["rotor"][1], 1e-4) @ Ar.T)
        assert ev.s[0, j] == pytest.approx(dw @ Ar[:, 2], abs=1e-10)


# ==========================================================================================
# 4. The integrator's Jacobian against central differences of f


@pytest.mark.parametrize("drive", ["speed", "torque"])
def test_simulator_jacobian(drive):
    sim = Simulator(P, "flexible", drive, pressure=IdealCycle(P))
    inp = Inputs(speed=OMEGA, torque=0.6)
    st = sim.initial_state(inp, crank_angle=2.0)
    y = st.y.copy()
    f, jac = sim.rhs(inp)
    Jlib = jac(0.0, y)
    # central differences; steps per component scale (deflections µm, tilts ~1e-4 rad)
    sq = np.array([1e-9, 1e-9, 1e-8, 1e-8, 1e-7, 1e-8, 1e-9, 1e-9, 1e-9, 1e-8, 1e-8])
    steps = np.concatenate([sq, sq * OMEGA])
    n = y.size
    Jfd = np.empty((n, n))
    for j in range(n):
        yp, ym = y.copy(), y.copy()
        yp[j] += steps[j]
        ym[j] -= steps[j]
        Jfd[:, j] = (f(0.0, yp) - f(0.0, ym)) / (2 * steps[j])
    rel = np.linalg.norm(Jlib - Jfd) / np.linalg.norm(Jfd)
    assert rel < 1e-6, rel
    # column by column, each relative to its own size (the stiff columns do not hide the others)
    col = np.linalg.norm(Jlib - Jfd, axis=0) / np.maximum(np.linalg.norm(Jfd, axis=0), 1e-300)
    assert col.max() < 2e-4, (col.max(), col.argmax())
    # the structure: d(q)/dt = v exactly
    np.testing.assert_allclose(Jfd[:11, 11:], np.eye(11), atol=1e-12)


# ==========================================================================================
# 5. Mirror symmetry y -> -y
#
# The reflection S = diag(1, -1, 1) maps the mechanism with offset Δy onto the one with
# -Δy (all body points lie in their bodies' x-z planes, and S I S = I for every inertia
# here, I_xz included). Forces are vectors (F -> S F), moments and angular velocities
# axial vectors (M -> -S M). Rotations: S Rx(a) S = Rx(-a), S Ry(b) S = Ry(b),
# S Rz(φ) S = Rz(-φ); so q -> diag(1,-1,-1,1,-1,-1,1,-1,1,1,-1) q, and a motion at +Ω
# becomes one at -Ω: mirrored at crank angle -φ the shaft turns the other way.
# Gravity (along z) and the gas force (along x) are mirror-invariant: no need to zero g
# or I_xz. The bearings are invariant only if S K S = K, S C S = C: K_xy = K_yx = 0.
# Hence exactly: F(-φ; -Δy, -Ω, -α) = S F(φ; Δy, Ω, α),  τ -> -τ,  with the same gas
# pressure history (p at -φ of the mirror = p at φ of the original).
# The pinned model is in addition time-reversible (no velocity-odd forces: inertia is
# quadratic in the rates), so at α = 0 the same holds with +Ω on both sides. The ideal
# cycle is NOT time reversible: at (φ; -Δy) turning +Ω the piston moves the opposite way
# to (-φ; Δy), so the cycle picks the other branch and p(φ; -Δy) ≠ p(-φ; Δy).


def _mirror(p):
    return p.replace(**{"cylinder.offset": -p.cylinder.offset})


def test_ideal_cycle_under_the_mirror():
    pm = _mirror(P)
    cyc, cycm = IdealCycle(P), IdealCycle(pm)
    phi = PHI_GRID
    np.testing.assert_allclose(cycm.volume(phi), cyc.volume(-phi), rtol=1e-13)
    # the brief's guess p(φ; -Δy) = p(-φ; Δy) fails: compression and expansion swap
    mis = np.abs(cycm.pressure(phi) - cyc.pressure(-phi))
    assert mis.max() > 0.5 * (P.cycle.discharge_pressure - P.cycle.suction_pressure)
    # what does hold: p(φ; -Δy) = p(ψ; Δy), ψ the other crank angle of the same volume
    # (pin at (x_p, Δy), crank pin on the circle of radius e at distance L).
    geo = O.Geometry(P)
    _, x = geo.rigid_closed_form(-phi)
    xp, yp = x + geo.r4p[0], geo.dy + geo.r4p[1]
    R = np.hypot(xp, yp)
    psi0 = np.arctan2(yp, xp)
    gam = np.arccos((R**2 + geo.e**2 - geo.L**2) / (2 * geo.e * R))
    cand = np.stack([psi0 + gam, psi0 - gam])
    # the candidate that is not -φ (mod 2π)
    d = np.abs(np.angle(np.exp(1j * (cand + phi))))
    other = np.where(d[0] > d[1], cand[0], cand[1])
    np.testing.assert_allclose(cycm.pressure(phi), cyc.pressure(other), rtol=1e-9)


def _mirror_pinned(r):
    S = np.array([1.0, -1.0, 1.0])
    return {n: getattr(r, n) * S for n in ("primary", "secondary", "eccentric", "piston_skirt", "piston_top", "pin")} | {
        "pin_moment": -r.pin_moment * S,
        "torque": -r.torque,
    }


@pytest.mark.parametrize("omega_m, alpha", [(-OMEGA, 0.0), (-OMEGA, 3e3), (+OMEGA, 0.0)])
def test_pinned_mirror_symmetry(omega_m, alpha):
    pm = _mirror(P)
    phi = PHI_GRID
    pr = IdealCycle(P).pressure(phi)
    r = solve_pinned(P, phi, pr, OMEGA, alpha)
    alpha_m = -alpha if omega_m < 0 else alpha  # mirror: α -> -α; the +Ω case (time reversal too) has α = 0
    rm = solve_pinned(pm, -phi, pr, omega_m, alpha_m)
    exp = _mirror_pinned(r)
    for n, val in exp.items():
        got = getattr(rm, n)
        scale = np.abs(val).max()
        np.testing.assert_allclose(got, val, rtol=0, atol=1e-11 * scale, err_msg=n)


def test_pinned_mirror_with_each_ideal_cycle_breaks():
    """With each mechanism's own ideal cycle at +Ω the lateral loads do not mirror (the
    mirror compressor, run forwards, compresses on the other stroke)."""
    pm = _mirror(P)
    phi = PHI_GRID
    r = solve_pinned(P, phi, IdealCycle(P).pressure(phi), OMEGA)
    rm = solve_pinned(pm, -phi, IdealCycle(pm).pressure(-phi), OMEGA)
    assert np.abs(rm.eccentric[:, 1] + r.eccentric[:, 1]).max() > 50.0


def _diagonal_bearings(p):
    flat = {}
    for b in ("primary", "secondary", "eccentric", "piston_skirt", "piston_top"):
        for kind in ("stiffness", "damping"):
            flat[f"bearing.{b}.{kind}.xy"] = 0.0
            flat[f"bearing.{b}.{kind}.yx"] = 0.0
    return p.replace(**flat)


@pytest.mark.parametrize("diag", [True, False])
def test_flexible_mirror_symmetry(diag):
    p = _diagonal_bearings(P) if diag else P
    pm = _mirror(p)
    fm, fmm = FlexibleModel(p), FlexibleModel(pm)
    rng = np.random.default_rng(7)
    Sq = O.Q_MIRROR
    S = np.array([1.0, -1.0, 1.0])
    for phi in (0.3, 1.7, 3.9):
        q, v, _ = _random_state(fm, phi, rng)
        ev = fm.evaluate(q, v, 8e5)
        evm = fmm.evaluate(Sq * q, Sq * v, 8e5)
        ok = True
        for n in ev.force:
            ok &= np.allclose(evm.d[n][0], S * ev.d[n][0], rtol=0, atol=1e-18)
            ok &= np.allclose(evm.force[n][0], S * ev.force[n][0], rtol=0, atol=1e-9 * np.abs(ev.force[n]).max() + 1e-12)
        qdd, tau = fm.accelerations_speed(ev, 2e3)
        qddm, taum = fmm.accelerations_speed(evm, -2e3)
        ok &= np.allclose(qddm[0], Sq * qdd[0], rtol=1e-9, atol=1e-9 * np.abs(qdd).max())
        ok &= np.isclose(taum[0], -tau[0], rtol=1e-9, atol=0)
        ok &= np.allclose(evm.M[0], np.outer(Sq, Sq) * ev.M[0], rtol=0, atol=1e-12 * np.abs(ev.M).max())
        ok &= np.allclose(evm.s[0], -Sq * ev.s[0], rtol=0, atol=1e-14)
        if diag:
            assert ok, phi
        elif not ok:
            return
    # cross-coupled K, C (the preset) are not mirror-invariant: the check must see it
    assert diag, "the mirror map held with cross-coupled bearings: the test has no teeth"


# ==========================================================================================
# 6. Virtual power of the flexible model's accelerations, assembled independently


def _applied(geo, q, v, pressure, tau, pts, dd, kin):
    """External forces per point and torque on the rotor (oracle's own)."""
    F = {n: -geo.K[n] @ dd[n]["d"] - geo.C[n] @ dd[n]["rate"] for n in dd}
    gas = -(pressure - geo.p.shell_pressure) * geo.area
    loads = [  # (point key or body CG, force)
        ("P1", F["primary"]),
        ("P2", F["secondary"]),
        ("P3r", F["eccentric"]),
        ("P3c", -F["eccentric"]),
        ("P5", F["piston_skirt"]),
        ("P6", F["piston_top"]),
    ]
    cg_forces = {
        "rotor": geo.m["rotor"] * geo.g,
        "rod": geo.m["rod"] * geo.g,
        "piston": geo.m["piston"] * geo.g + np.array([gas, 0.0, 0.0]),
    }
    torques = {"rotor": tau * kin["rotor"]["R"][:, 2], "rod": np.zeros(3), "piston": np.zeros(3)}
    return F, loads, cg_forces, torques


@pytest.mark.parametrize("phi", [0.2, 1.3, 2.9, 4.4, 5.9])
def test_virtual_power_of_independent_newton_euler(phi):
    fm = FlexibleModel(P)
    geo = O.Geometry(P)
    rng = np.random.default_rng(100 + int(10 * phi))
    q, v, _ = _random_state(fm, phi, rng, scale=0.1)
    pressure = float(IdealCycle(P).pressure(phi))
    tau = 1.7
    ev = fm.evaluate(q, v, pressure)
    qdd = fm.accelerations_torque(ev, tau)[0]
    kin, pts, dd = O.motion_derivatives(geo, q, v, qdd, 2e-6)
    F, loads, cg_forces, torques = _applied(geo, q, v, pressure, tau, pts, dd, kin)
    # the bearing forces themselves are those of the library (own d, ḋ, K, C)
    for n in F:
        np.testing.assert_allclose(ev.force[n][0], F[n], rtol=0, atol=1e-7 * np.abs(F[n]).max() + 1e-9)
    residual, magnitude = np.zeros(11), np.zeros(11)
    rng2 = np.random.default_rng(3)
    basis = list(np.eye(11)) + [rng2.standard_normal(11) for _ in range(3)]
    for j, dq in enumerate(basis):
        dv, dw, dp = O.virtual_velocities(geo, q, dq, 1e-5)
        terms = []
        for name in ("rotor", "rod", "piston"):
            k = kin[name]
            Iw = k["R"] @ geo.Ib[name] @ k["R"].T
            inert_f = -geo.m[name] * k["acc"]
            inert_m = -(Iw @ k["alpha"] + np.cross(k["w"], Iw @ k["w"]))
            terms += [cg_forces[name] @ dv[name], inert_f @ dv[name], torques[name] @ dw[name], inert_m @ dw[name]]
        terms += [f @ dp[key] for key, f in loads]
        terms = np.array(terms)
        vp, mag = terms.sum(), np.abs(terms).sum()
        if j < 11:
            residual[j], magnitude[j] = vp, mag
        else:
            assert abs(vp) <= 1e-7 * mag, (j, vp, mag)
    assert np.all(magnitude > 0)
    assert np.max(np.abs(residual) / magnitude) < 1e-7, np.abs(residual) / magnitude


@pytest.mark.parametrize("phi", [0.7, 3.3])
def test_constraint_reactions_do_no_virtual_work(phi):
    """For any δq the rod's and the piston's pin points move together and their relative
    rotation is about the pin axis A_p e_z: the pin reaction (force + out-of-plane moment)
    does no virtual work. And the pin force the library reports closes the piston's own
    translation equations (no other constraint acts on the piston in translation), and the
    rotor's x, y translation (the axial bearing acts along z only)."""
    fm = FlexibleModel(P)
    geo = O.Geometry(P)
    rng = np.random.default_rng(55)
    q, v, _ = _random_state(fm, phi, rng, scale=0.1)
    pressure = float(IdealCycle(P).pressure(phi))
    for j in range(11):
        dq = np.zeros(11)
        dq[j] = 1.0
        dv, dw, dp = O.virtual_velocities(geo, q, dq, 1e-5)
        np.testing.assert_allclose(dp["P4c"], dp["P4p"], rtol=0, atol=1e-10)
        rel = dw["rod"] - dw["piston"]
        axis = geo.bodies(q)["piston"][1][:, 2]
        np.testing.assert_allclose(np.cross(rel, axis), 0.0, atol=1e-10)
    ev = fm.evaluate(q, v, pressure)
    qdd = fm.accelerations_torque(ev, 0.9)
    F4 = fm.pin_force(ev, qdd)[0]
    kin, pts, dd = O.motion_derivatives(geo, q, v, qdd[0], 2e-6)
    F, loads, cg_forces, _ = _applied(geo, q, v, pressure, 0.9, pts, dd, kin)
    lhs = geo.m["piston"] * kin["piston"]["acc"]
    rhs = -F4 + F["piston_skirt"] + F["piston_top"] + cg_forces["piston"]
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-9 * max(np.abs(lhs).max(), np.abs(F4).max()))
    lhs = geo.m["rotor"] * kin["rotor"]["acc"]
    rhs = F["primary"] + F["secondary"] + F["eccentric"] + cg_forces["rotor"]
    np.testing.assert_allclose(lhs[:2], rhs[:2], rtol=0, atol=1e-9 * max(np.abs(lhs).max(), np.abs(F["primary"]).max()))


# ==========================================================================================
# 7. Rigid limit: the flexible equations projected on the rigid motion give the pinned torque


@pytest.mark.parametrize("alpha", [0.0, 4e3])
def test_rigid_limit_projection_equals_pinned_torque(alpha):
    fm = FlexibleModel(P)
    geo = O.Geometry(P)
    phis = np.array([0.05, 0.9, 1.6, 2.5, 3.2, 4.1, 5.0, 6.0])
    pr = IdealCycle(P).pressure(phis)
    pin = solve_pinned(P, phis, pr, OMEGA, alpha)
    taus = []
    for k, ph in enumerate(phis):
        t1, t2 = geo.rigid_tangent(ph)
        q = geo.rigid_q(ph)
        v = OMEGA * t1
        a = OMEGA**2 * t2 + alpha * t1
        ev = fm.evaluate(q, v, pr[k])
        for n in ev.d:  # the rigid motion does not load the bearings
            assert np.abs(ev.d[n]).max() < 1e-17 and np.abs(ev.d_rate[n]).max() < 1e-9
        taus.append(t1 @ (ev.M[0] @ a - ev.h[0]))
        assert t1 @ ev.s[0] == pytest.approx(1.0, abs=1e-14)
    taus = np.array(taus)
    np.testing.assert_allclose(taus, pin.torque, rtol=0, atol=1e-9 * np.abs(pin.torque).max())
