"""The short (Ocvirk) bearing law with dynamic Gumbel cavitation (compressor_dynamics.film).

References: the short-bearing closed forms (Ocvirk 1952; Hamrock, Schmid & Jacobson,
Fundamentals of Fluid Film Lubrication, ch. 12: W = mu U L^3 eps sqrt(pi^2 (1-eps^2) + 16 eps^2)
/ (4 c^2 (1-eps^2)^2), tan(phi) = pi sqrt(1-eps^2)/(4 eps)); the full-film squeeze integral
int_0^2pi cos^2/(1 - eps cos)^3 = pi (1 + 2 eps^2)/(1 - eps^2)^(5/2); everything else against
an independent quadrature (scipy.integrate.quad) of the pressure field itself.
"""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from compressor_dynamics import film

LAWS = [film.film_short, film.film_short.py_func]
R, L, C, MU = 9e-3, 9e-3, 12e-6, 2.85e-3
OMEGA = 3261 * 2 * math.pi / 60


def quad_short(ex, ey, vx, vy, omega_j, omega_s, R, L, c, mu):
    """Force, pressure torque and squeeze dissipation of the half-Sommerfeld short film by
    quadrature over theta of p(theta, z) = 6 mu/h^3 (L^2/4 - z^2) max(w . n, 0) (z integrated exactly)."""
    wb = 0.5 * (omega_j + omega_s)
    wx, wy = vx + wb * ey, vy - wb * ex

    def h(t):
        return c - ex * math.cos(t) - ey * math.sin(t)

    def q(t):  # int p dz / (L^3 / 6)... = mu/h^3 max(w.n, 0) L^3
        return mu * L**3 * max(wx * math.cos(t) + wy * math.sin(t), 0.0) / h(t) ** 3

    # the integrand is smooth on the positive half circle: integrate over it, break at the thinnest film
    beta = math.atan2(wy, wx)
    lo, hi = beta - math.pi / 2, beta + math.pi / 2
    phi = math.atan2(ey, ex)
    brk = [p for p in (phi - 2 * math.pi, phi, phi + 2 * math.pi) if lo < p < hi] or None
    opts = dict(limit=200, epsabs=0.0, epsrel=1e-12)
    fx = -R * quad(lambda t: q(t) * math.cos(t), lo, hi, points=brk, **opts)[0]
    fy = -R * quad(lambda t: q(t) * math.sin(t), lo, hi, points=brk, **opts)[0]
    # pressure torque R int int (p/2) dh/dtheta dtheta dz (the Poiseuille shear, integrated by parts)
    tp = R * quad(lambda t: 0.5 * q(t) * (ex * math.sin(t) - ey * math.cos(t)), lo, hi, points=brk, **opts)[0]
    diss = R * quad(lambda t: q(t) * (wx * math.cos(t) + wy * math.sin(t)), lo, hi, points=brk, **opts)[0]
    return fx, fy, tp, diss


def random_states(n, seed, eps_max=0.97):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        eps = rng.uniform(0.0, eps_max)
        a = rng.uniform(-math.pi, math.pi)
        ex, ey = eps * C * math.cos(a), eps * C * math.sin(a)
        vx, vy = rng.normal(0.0, 1.0, 2) * C * OMEGA
        oj, os_ = rng.normal(0.0, 1.0, 2) * OMEGA
        yield ex, ey, vx, vy, oj, os_


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("eps", [0.05, 0.2, 0.5, 0.8, 0.95, 0.99])
def test_steady_load_attitude_and_sommerfeld_closed_forms(law, eps):
    # journal displaced along a = 40 deg, rotating at OMEGA, sleeve at rest, no squeeze
    a = math.radians(40.0)
    fx, fy, tj, ts, hmin, pmax = law(eps * C * math.cos(a), eps * C * math.sin(a), 0.0, 0.0, OMEGA, 0.0, R, L, C, MU)
    W, phi, S = film.short_steady(eps, OMEGA, R, L, C, MU)
    assert math.hypot(fx, fy) == pytest.approx(W, rel=1e-10)
    # the load -F lags the line of centres by phi (the centre moves ahead, in the direction of rotation)
    load_dir = math.atan2(-fy, -fx)
    assert (a - load_dir) == pytest.approx(phi, abs=1e-10)
    assert math.tan(phi) == pytest.approx(math.pi * math.sqrt(1 - eps**2) / (4 * eps), rel=1e-10)
    # Sommerfeld number of the short bearing: S (L/D)^2 = (1-eps^2)^2 / (pi eps sqrt(pi^2 (1-eps^2) + 16 eps^2))
    ld = L / (2 * R)
    assert S * ld**2 == pytest.approx((1 - eps**2) ** 2 / (math.pi * eps * math.sqrt(math.pi**2 * (1 - eps**2) + 16 * eps**2)), rel=1e-10)
    assert hmin == pytest.approx(C * (1 - eps), rel=1e-12)
    # Raimondi & Boyd's friction variable (R/c) f = 2 pi^2 S / sqrt(1-eps^2) + eps sin(phi) / 2
    f_var = (R / C) * (-tj) / (W * R)
    assert f_var == pytest.approx(2 * math.pi**2 * S / math.sqrt(1 - eps**2) + 0.5 * eps * math.sin(phi), rel=1e-10)


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("eps", [0.0, 0.3, 0.7, 0.95])
def test_pure_squeeze(law, eps):
    # radial approach at speed u, no rotation: only the approaching half carries pressure
    u = 1e-3
    fx, fy, tj, ts, _, pmax = law(eps * C, 0.0, u, 0.0, 0.0, 0.0, R, L, C, MU)
    half = quad(lambda p: math.cos(p) ** 2 / (1 - eps * math.cos(p)) ** 3, -math.pi / 2, math.pi / 2, epsabs=0, epsrel=1e-12)[0]
    assert fx == pytest.approx(-MU * R * L**3 * u / C**3 * half, rel=1e-10)
    assert abs(fy) < 1e-12 * abs(fx)
    assert tj == 0.0 and ts == 0.0  # no Couette shear, and the pressure field has no tangential force
    # peak on the line of centres: 6 mu/h_min^3 L^2/4 u
    assert pmax == pytest.approx(1.5 * MU * L**2 * u / (C * (1 - eps)) ** 3, rel=1e-9)
    # the two halves (approach + recession) make up the full-film closed form
    gx = law(eps * C, 0.0, -u, 0.0, 0.0, 0.0, R, L, C, MU)[0]
    full = math.pi * (1 + 2 * eps**2) / (1 - eps**2) ** 2.5
    assert fx - gx == pytest.approx(-MU * R * L**3 * u / C**3 * full, rel=1e-10)


@pytest.mark.parametrize("law", LAWS)
def test_against_quadrature_of_the_pressure_field(law):
    for ex, ey, vx, vy, oj, os_ in random_states(40, 1):
        fx, fy, tj, ts, hmin, pmax = law(ex, ey, vx, vy, oj, os_, R, L, C, MU)
        qx, qy, tp, diss = quad_short(ex, ey, vx, vy, oj, os_, R, L, C, MU)
        scale = math.hypot(qx, qy)
        assert abs(fx - qx) < 1e-8 * scale and abs(fy - qy) < 1e-8 * scale
        eps = math.hypot(ex, ey) / C
        couette = MU * R**3 * L * (os_ - oj) * 2 * math.pi / (C * math.sqrt(1 - eps**2))
        assert tj == pytest.approx(couette + tp, rel=1e-8, abs=1e-12 * abs(couette))
        assert ts == pytest.approx(-couette + tp, rel=1e-8, abs=1e-12 * abs(couette))
        # film power = Couette dissipation + squeeze dissipation, exactly
        power = -(fx * vx + fy * vy) - tj * oj - ts * os_
        p_couette = MU * R**3 * L * (oj - os_) ** 2 * 2 * math.pi / (C * math.sqrt(1 - eps**2))
        assert power == pytest.approx(p_couette + diss, rel=1e-8)
        assert power >= 0.0
        assert power == pytest.approx(film.short_dissipation(ex, ey, vx, vy, oj, os_, R, L, C, MU), rel=1e-10)


@pytest.mark.parametrize("law", LAWS)
def test_angular_momentum_of_the_massless_film(law):
    # torques on journal (about its centre) + sleeve (about its centre) + the journal force's moment about the sleeve centre = 0
    for ex, ey, vx, vy, oj, os_ in random_states(20, 2):
        fx, fy, tj, ts, _, _ = law(ex, ey, vx, vy, oj, os_, R, L, C, MU)
        assert abs(tj + ts + (ex * fy - ey * fx)) < 1e-10 * (abs(tj) + abs(ts))


@pytest.mark.parametrize("law", LAWS)
def test_peak_pressure_against_a_dense_scan(law):
    # random states, and squeeze towards the thick side at high eps, where the pressure has
    # two maxima either side of the thickest film
    rng = np.random.default_rng(3)
    states = list(random_states(20, 3, eps_max=0.99))
    for _ in range(20):
        eps = rng.uniform(0.8, 0.995)
        beta = math.pi + rng.uniform(-0.3, 0.3)
        states.append((eps * C, 0.0, 1e-3 * math.cos(beta), 1e-3 * math.sin(beta), 0.0, 0.0))
    t = np.linspace(-math.pi, math.pi, 200001)
    for ex, ey, vx, vy, oj, os_ in states:
        pmax = law(ex, ey, vx, vy, oj, os_, R, L, C, MU)[5]
        wb = 0.5 * (oj + os_)
        wx, wy = vx + wb * ey, vy - wb * ex
        h = C - ex * np.cos(t) - ey * np.sin(t)
        p = 6 * MU / h**3 * (L**2 / 4) * np.maximum(wx * np.cos(t) + wy * np.sin(t), 0.0)  # mid-plane
        assert pmax >= p.max() * (1 - 1e-9), (ex, ey, vx, vy, pmax / p.max() - 1)
        assert pmax <= p.max() * (1 + 1e-6)


@pytest.mark.parametrize("law", LAWS)
def test_frame_invariance(law):
    for ex, ey, vx, vy, oj, os_ in random_states(20, 4):
        ref = law(ex, ey, vx, vy, oj, os_, R, L, C, MU)
        # a common rotation Omega of journal and sleeve and of the observer: only w and omega_j - omega_s change nothing
        om = 0.37 * OMEGA
        got = law(ex, ey, vx - om * ey, vy + om * ex, oj + om, os_ + om, R, L, C, MU)
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12 * max(abs(ref[0]), abs(ref[1])))
        # rotating the whole picture by an angle rotates the force, the scalars stay
        a = 1.1
        ca, sa = math.cos(a), math.sin(a)
        rot = law(ca * ex - sa * ey, sa * ex + ca * ey, ca * vx - sa * vy, sa * vx + ca * vy, oj, os_, R, L, C, MU)
        fscale = math.hypot(ref[0], ref[1])
        assert rot[0] == pytest.approx(ca * ref[0] - sa * ref[1], abs=1e-9 * fscale)
        assert rot[1] == pytest.approx(sa * ref[0] + ca * ref[1], abs=1e-9 * fscale)
        np.testing.assert_allclose(rot[2:], ref[2:], rtol=1e-9, atol=1e-15)


def test_velocity_derivative_by_finite_differences():
    # F is linear in |w| for a fixed direction and, since the pressure vanishes at the film's
    # ends, dF/dw = -mu R L^3/c^3 int_+ n n^T / (1 - eps cos psi)^3: checked by central differences
    law = film.film_short
    ex, ey = 0.6 * C, -0.2 * C
    wb = OMEGA / 2
    for v in [(0.002, 0.001), (-0.001, 0.0005), (0.0, -0.003)]:
        base = np.array(law(ex, ey, v[0], v[1], OMEGA, 0.0, R, L, C, MU)[:2])
        w = np.array([v[0] + wb * ey, v[1] - wb * ex])
        v2 = 2 * w - np.array([wb * ey, -wb * ex])
        twice = np.array(law(ex, ey, v2[0], v2[1], OMEGA, 0.0, R, L, C, MU)[:2])
        np.testing.assert_allclose(twice, 2 * base, rtol=1e-12)
        eps, phi = math.hypot(ex, ey) / C, math.atan2(ey, ex)
        cp, sp = math.cos(phi), math.sin(phi)
        rot = np.array([[cp, -sp], [sp, cp]])
        wr, wt = rot.T @ w
        a, b, c_ = film._half_sommerfeld_integrals(eps, math.atan2(wt, wr))
        jac = -MU * R * L**3 / C**3 * rot @ np.array([[a, b], [b, c_]]) @ rot.T
        step = 1e-7
        fd = np.empty((2, 2))
        for j in range(2):
            dv = np.zeros(2)
            dv[j] = step
            fp = np.array(law(ex, ey, v[0] + dv[0], v[1] + dv[1], OMEGA, 0.0, R, L, C, MU)[:2])
            fm = np.array(law(ex, ey, v[0] - dv[0], v[1] - dv[1], OMEGA, 0.0, R, L, C, MU)[:2])
            fd[:, j] = (fp - fm) / (2 * step)
        np.testing.assert_allclose(fd, jac, rtol=1e-6, atol=1e-6 * np.abs(jac).max())


@pytest.mark.parametrize("law", LAWS)
def test_contact_and_degenerate_inputs_stay_finite(law):
    for ex, ey in [(C, 0.0), (1.5 * C, 0.3 * C), (0.0, 0.0)]:
        for v in [(0.0, 0.0), (0.01, -0.02)]:
            for om in [(0.0, 0.0), (OMEGA, 0.0), (OMEGA, -OMEGA)]:
                out = law(ex, ey, v[0], v[1], om[0], om[1], R, L, C, MU)
                assert all(math.isfinite(x) for x in out), (ex, ey, v, om, out)
    assert law(1.5 * C, 0.0, 0.0, 0.0, OMEGA, 0.0, R, L, C, MU)[4] == pytest.approx(-0.5 * C)
    # equal and opposite rotations: omega_bar = 0, pure Couette shear, no pressure
    fx, fy, tj, ts, _, pmax = law(0.5 * C, 0.0, 0.0, 0.0, OMEGA, -OMEGA, R, L, C, MU)
    assert fx == 0.0 and fy == 0.0 and pmax == 0.0 and tj == -ts < 0.0
