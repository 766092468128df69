"""Per-point hydrodynamic journal-bearing laws (docs/bearings.md).

Two laws share one contract (numba-compilable plain functions of floats and float64 arrays):

    film_short(ex, ey, vx, vy, omega_j, omega_s, R, L, c, mu)          -> (fx, fy, tj, ts, h_min, p_max)
    film_finite(ex, ey, vx, vy, omega_j, omega_s, R, L, c, mu, table)  -> (fx, fy, tj, ts, h_min, p_max)

(ex, ey) [m] is the journal centre relative to the sleeve centre in the bearing's own
non-rotating x-y frame (z the bearing axis), (vx, vy) [m/s] its rate, omega_j and omega_s
[rad/s] the journal's and the sleeve's angular velocities about +z, R = D/2, L, c [m], mu
[Pa s]. They return the film force on the journal (fx, fy) [N], the friction torques about +z
on the journal (tj, about its centre) and on the sleeve (ts, about its centre) [N m], the
minimum film thickness h_min = c (1 - eps) [m] and the peak film pressure p_max [Pa]. The film
power -(fx vx + fy vy) - tj omega_j - ts omega_s is the film's dissipation, >= 0 (bearings.md §5).

Only the squeeze velocity w = v - omega_bar z x e seen in the frame rotating at
omega_bar = (omega_j + omega_s)/2 produces pressure (bearings.md §2); the Couette shear of the
relative rotation omega_j - omega_s gives the rest of the friction.

Contact (eps >= 1): the film is evaluated at eps = EPS_CLAMP (finite forces, huge but
finite), while h_min = c (1 - eps) is returned unclamped (<= 0 signals contact: the caller
warns). With numba installed the two laws are numba dispatchers (callable from Python and
from compiled kernels); ``film_short.py_func`` is the plain Python function either way.
"""

from __future__ import annotations

import math

try:  # numba is optional: without it the plain functions are used
    from numba import njit
except ImportError:  # pragma: no cover - exercised where numba is missing
    njit = None

EPS_CLAMP = 1.0 - 1e-6  # eccentricity ratio at which the film is evaluated in contact


def _jit(fn):
    if njit is None:  # pragma: no cover
        fn.py_func = fn
        return fn
    return njit(cache=True, nogil=True)(fn)


def _polar(ex, ey, c):
    """(eps_raw, eps_film, cos phi, sin phi) of the displacement; phi = 0 at the centre."""
    e = math.hypot(ex, ey)
    eps_raw = e / c
    if e > 0.0:
        cp = ex / e
        sp = ey / e
    else:
        cp = 1.0
        sp = 0.0
    eps = eps_raw if eps_raw < EPS_CLAMP else EPS_CLAMP
    return eps_raw, eps, cp, sp


_polar = _jit(_polar)


def _gamma(psi, k):
    """Sommerfeld's angle gamma(psi): tan(gamma/2) = k tan(psi/2), continuous on (-2 pi, 2 pi)."""
    return 2.0 * math.atan2(k * math.sin(0.5 * psi), math.cos(0.5 * psi))


_gamma = _jit(_gamma)


def _half_sommerfeld_integrals(eps, beta):
    """(A, B, C) = integrals of (cos^2, sin cos, sin^2)(psi) / (1 - eps cos psi)^3 over the
    positive-pressure half circle psi in (beta - pi/2, beta + pi/2) (bearings.md eq. 2.6).

    Sommerfeld's substitution 1 - eps cos psi = (1 - eps^2)/(1 + eps cos gamma) turns each
    integrand into a trigonometric polynomial in gamma: the antiderivatives are elementary
    and well conditioned for every eps in [0, 1).
    """
    s2 = 1.0 - eps * eps
    s = math.sqrt(s2)
    k = math.sqrt((1.0 + eps) / (1.0 - eps))
    g1 = _gamma(beta - 0.5 * math.pi, k)
    g2 = _gamma(beta + 0.5 * math.pi, k)
    sg1, cg1 = math.sin(g1), math.cos(g1)
    sg2, cg2 = math.sin(g2), math.cos(g2)
    s2g1 = 2.0 * sg1 * cg1
    s2g2 = 2.0 * sg2 * cg2
    dg = g2 - g1
    # int (cos g + eps)^2 = g/2 + sin 2g / 4 + 2 eps sin g + eps^2 g
    ia = 0.5 * dg + 0.25 * (s2g2 - s2g1) + 2.0 * eps * (sg2 - sg1) + eps * eps * dg
    # int sin g (cos g + eps) = sin^2 g / 2 - eps cos g
    ib = 0.5 * (sg2 * sg2 - sg1 * sg1) - eps * (cg2 - cg1)
    # int sin^2 g = g/2 - sin 2g / 4
    ic = 0.5 * dg - 0.25 * (s2g2 - s2g1)
    return ia / (s2 * s2 * s), ib / (s2 * s2), ic / (s2 * s)


_half_sommerfeld_integrals = _jit(_half_sommerfeld_integrals)


def _short_peak(eps, wr, wt):
    """max over psi of (wr cos psi + wt sin psi)/(1 - eps cos psi)^3, >= 0 (bearings.md eq. 2.8).

    In Sommerfeld's angle the function is f(g) = (wr (cos g + eps) + wt s sin g)(1 + eps cos g)^2 / s^6
    (s = sqrt(1 - eps^2)), positive on (g1, g2) and zero at both ends: a coarse scan brackets
    the maximum, bisection on the sign of f' refines it.
    """
    if wr == 0.0 and wt == 0.0:
        return 0.0
    s2 = 1.0 - eps * eps
    s = math.sqrt(s2)
    k = math.sqrt((1.0 + eps) / (1.0 - eps))
    beta = math.atan2(wt, wr)
    g1 = _gamma(beta - 0.5 * math.pi, k)
    g2 = _gamma(beta + 0.5 * math.pi, k)
    n = 16
    best = -1.0
    ib = 0
    for i in range(1, n):
        g = g1 + (g2 - g1) * i / n
        cg = math.cos(g)
        f = (wr * (cg + eps) + wt * s * math.sin(g)) * (1.0 + eps * cg) ** 2
        if f > best:
            best = f
            ib = i
    lo = g1 + (g2 - g1) * (ib - 1) / n
    hi = g1 + (g2 - g1) * (ib + 1) / n
    for _ in range(22):  # f is flat at its peak: a bracket of 1e-6 rad gives f to ~1e-12
        g = 0.5 * (lo + hi)
        cg = math.cos(g)
        sg = math.sin(g)
        # f'(g) / (1 + eps cos g)
        d = (-wr * sg + wt * s * cg) * (1.0 + eps * cg) - 2.0 * eps * sg * (wr * (cg + eps) + wt * s * sg)
        if d > 0.0:
            lo = g
        else:
            hi = g
    g = 0.5 * (lo + hi)
    cg = math.cos(g)
    f = (wr * (cg + eps) + wt * s * math.sin(g)) * (1.0 + eps * cg) ** 2
    if best > f:
        f = best
    if f < 0.0:
        f = 0.0
    return f / (s2 * s2 * s2)


_short_peak = _jit(_short_peak)


def _couette_torque(eps, omega_j, omega_s, R, L, c, mu):
    """Couette shear torque on the journal, whole circumference full of oil (bearings.md eq. 5.2)."""
    return mu * R * R * R * L * (omega_s - omega_j) * 2.0 * math.pi / (c * math.sqrt(1.0 - eps * eps))


_couette_torque = _jit(_couette_torque)


def film_short(ex, ey, vx, vy, omega_j, omega_s, R, L, c, mu):
    """Short (Ocvirk) bearing with dynamic Gumbel cavitation (bearings.md §2, §5).

    p = (6 mu / h^3)(L^2/4 - z^2)(w . n) kept where w . n > 0; the force, the pressure part of
    the friction torques -(e/2) F_t and the peak pressure are closed forms.
    Returns (fx, fy, tj, ts, h_min, p_max).
    """
    eps_raw, eps, cp, sp = _polar(ex, ey, c)
    e = eps * c
    wb = 0.5 * (omega_j + omega_s)
    # squeeze velocity in the frame rotating at omega_bar: w = v - omega_bar z x e
    wx = vx + wb * ey
    wy = vy - wb * ex
    wr = wx * cp + wy * sp
    wt = -wx * sp + wy * cp
    scale = mu * R * L * L * L / (c * c * c)
    if wr == 0.0 and wt == 0.0:
        fr = 0.0
        ft = 0.0
    else:
        ia, ib, ic = _half_sommerfeld_integrals(eps, math.atan2(wt, wr))
        fr = -scale * (wr * ia + wt * ib)
        ft = -scale * (wr * ib + wt * ic)
    fx = fr * cp - ft * sp
    fy = fr * sp + ft * cp
    tc = _couette_torque(eps, omega_j, omega_s, R, L, c, mu)
    tp = -0.5 * e * ft
    tj = tc + tp
    ts = -tc + tp
    p_max = 1.5 * mu * L * L / (c * c * c) * _short_peak(eps, wr, wt)
    return fx, fy, tj, ts, c * (1.0 - eps_raw), p_max


film_short = _jit(film_short)


def short_dissipation(ex, ey, vx, vy, omega_j, omega_s, R, L, c, mu):
    """The short film's dissipation [W] from its parts: Couette mu R^3 L (dw)^2 int dtheta/h plus
    squeeze mu R L^3/c^3 int_+ (w . n)^2 / (1 - eps cos psi)^3 (bearings.md eq. 5.5): the film
    power of :func:`film_short` must equal it."""
    eps_raw, eps, cp, sp = _polar(ex, ey, c)
    wb = 0.5 * (omega_j + omega_s)
    wx = vx + wb * ey
    wy = vy - wb * ex
    wr = wx * cp + wy * sp
    wt = -wx * sp + wy * cp
    dw = omega_j - omega_s
    pc = mu * R**3 * L * dw * dw * 2.0 * math.pi / (c * math.sqrt(1.0 - eps * eps))
    if wr == 0.0 and wt == 0.0:
        return pc
    ia, ib, ic = _half_sommerfeld_integrals(eps, math.atan2(wt, wr))
    return pc + mu * R * L**3 / c**3 * (wr * wr * ia + 2.0 * wr * wt * ib + wt * wt * ic)


def short_steady(eps, omega, R, L, c, mu):
    """Closed forms of the steadily loaded short bearing, sleeve at rest (bearings.md eq. 2.9).

    Returns (load W [N], attitude angle [rad], Sommerfeld number S = mu N L D / W (R/c)^2).
    """
    U = R * omega
    W = mu * U * L**3 / (4.0 * c * c) * eps / (1.0 - eps * eps) ** 2 * math.sqrt(math.pi**2 * (1.0 - eps * eps) + 16.0 * eps * eps)
    phi = math.atan2(math.pi * math.sqrt(1.0 - eps * eps), 4.0 * eps)
    S = mu * (omega / (2.0 * math.pi)) * L * 2.0 * R / W * (R / c) ** 2
    return W, phi, S


from .reynolds import table_lookup as _table_lookup  # noqa: E402  (reynolds imports film lazily)


def film_finite(ex, ey, vx, vy, omega_j, omega_s, R, L, c, mu, table):
    """Finite-length bearing with Reynolds (Swift-Stieber) cavitation by the impedance method
    (bearings.md §3-4): the short film's closed form at the same (eps, w) times the tabulated
    ratios (finite / short) of ``table`` (reynolds.impedance_table(L/D)), interpolated bicubically.
    Friction as for the short film: Couette over the whole circumference plus -(e/2) F_t.
    Returns (fx, fy, tj, ts, h_min, p_max).
    """
    eps_raw, eps, cp, sp = _polar(ex, ey, c)
    e = eps * c
    wb = 0.5 * (omega_j + omega_s)
    wx = vx + wb * ey
    wy = vy - wb * ex
    wr = wx * cp + wy * sp
    wt = -wx * sp + wy * cp
    fr = 0.0
    ft = 0.0
    p_max = 0.0
    if wr != 0.0 or wt != 0.0:
        beta = math.atan2(wt, wr)
        ia, ib, ic = _half_sommerfeld_integrals(eps, beta)
        scale = mu * R * L * L * L / (c * c * c)
        fs = scale * math.hypot(wr * ia + wt * ib, wr * ib + wt * ic)
        gr, gt, gp = _table_lookup(table, eps, beta)
        fr = fs * gr
        ft = fs * gt
        p_max = 1.5 * mu * L * L / (c * c * c) * _short_peak(eps, wr, wt) * gp
        if p_max < 0.0:
            p_max = 0.0
    fx = fr * cp - ft * sp
    fy = fr * sp + ft * cp
    tc = _couette_torque(eps, omega_j, omega_s, R, L, c, mu)
    tp = -0.5 * e * ft
    return fx, fy, tc + tp, -tc + tp, c * (1.0 - eps_raw), p_max


film_finite = _jit(film_finite)
