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


def _half_limits(eps, beta):
    """Sommerfeld's angles (g1, g2) of the loaded half circle's ends psi = beta -/+ pi/2."""
    k = math.sqrt((1.0 + eps) / (1.0 - eps))
    return _gamma(beta - 0.5 * math.pi, k), _gamma(beta + 0.5 * math.pi, k)


_half_limits = _jit(_half_limits)


def _integrals_between(eps, g1, g2):
    """(A, B, C) of :func:`_half_sommerfeld_integrals` between Sommerfeld's angles g1 and g2."""
    s2 = 1.0 - eps * eps
    s = math.sqrt(s2)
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


_integrals_between = _jit(_integrals_between)


def _half_sommerfeld_integrals(eps, beta):
    """(A, B, C) = integrals of (cos^2, sin cos, sin^2)(psi) / (1 - eps cos psi)^3 over the
    positive-pressure half circle psi in (beta - pi/2, beta + pi/2) (bearings.md eq. 2.6).

    Sommerfeld's substitution 1 - eps cos psi = (1 - eps^2)/(1 + eps cos gamma) turns each
    integrand into a trigonometric polynomial in gamma: the antiderivatives are elementary
    and well conditioned for every eps in [0, 1).
    """
    g1, g2 = _half_limits(eps, beta)
    return _integrals_between(eps, g1, g2)


_half_sommerfeld_integrals = _jit(_half_sommerfeld_integrals)


def _peak_slope_cs(cg, sg, wr, a, eps):
    """(d, d') at the angle g of cosine cg and sine sg, d(g) = f'(g) / (1 + eps cos g),
    f = (wr (cos g + eps) + a sin g)(1 + eps cos g)^2."""
    u = wr * (cg + eps) + a * sg
    du = -wr * sg + a * cg
    q = 1.0 + eps * cg
    d = du * q - 2.0 * eps * sg * u
    dd = -(u - wr * eps) * q - 3.0 * eps * sg * du - 2.0 * eps * cg * u
    return d, dd


_peak_slope_cs = _jit(_peak_slope_cs)


def _peak_slope(g, wr, a, eps):
    return _peak_slope_cs(math.cos(g), math.sin(g), wr, a, eps)


_peak_slope = _jit(_peak_slope)


def _peak_refine(g, lo, hi, wr, a, eps):
    """The stationary point of f in (lo, hi), given d(lo) > 0 > d(hi): Newton's method kept
    inside the shrinking bracket (bisection where a step would leave it)."""
    for _ in range(60):
        d, dd = _peak_slope(g, wr, a, eps)
        if d == 0.0:
            return g
        if d > 0.0:
            lo = g
        else:
            hi = g
        gn = g - d / dd if dd != 0.0 else 0.5 * (lo + hi)
        if not (lo < gn < hi):
            gn = 0.5 * (lo + hi)
        if abs(gn - g) < 1e-12 * (1.0 + abs(g)) or hi - lo < 1e-13:
            return gn
        g = gn
    return g


_peak_refine = _jit(_peak_refine)


def _peak_between(eps, wr, wt, g1, g2):
    """max over psi of (wr cos psi + wt sin psi)/(1 - eps cos psi)^3, >= 0 (bearings.md eq. 2.8).

    In Sommerfeld's angle the function is f(g) = (wr (cos g + eps) + wt s sin g)(1 + eps cos g)^2 / s^6
    (s = sqrt(1 - eps^2)), a smooth trigonometric polynomial, positive on (g1, g2) and zero at
    both ends. It can have two maxima there (squeeze towards the thick side: the pressure
    peaks either side of it), so a 12-point scan brackets every local maximum of the samples,
    Newton's method on f' refines each, and the largest is kept.
    """
    s2 = 1.0 - eps * eps
    s = math.sqrt(s2)
    a = wt * s
    n = 12
    dg = (g2 - g1) / n
    cd = math.cos(dg)
    sd = math.sin(dg)
    # the samples' cosines and sines by the rotation recurrence (no trigonometric calls)
    cp = math.cos(g1)
    sp = math.sin(g1)
    fprev = 0.0  # f(g1) = 0
    cc = cp * cd - sp * sd
    sc = sp * cd + cp * sd
    qc = 1.0 + eps * cc
    fcur = (wr * (cc + eps) + a * sc) * qc * qc
    best = 0.0
    for i in range(1, n):
        cn = cc * cd - sc * sd
        sn = sc * cd + cc * sd
        qn = 1.0 + eps * cn
        fnext = (wr * (cn + eps) + a * sn) * qn * qn if i + 1 < n else 0.0  # f(g2) = 0
        if fcur >= fprev and fcur >= fnext and fcur > 0.0:
            gi = g1 + dg * i
            dlo = _peak_slope_cs(cp, sp, wr, a, eps)[0]
            dmid = _peak_slope_cs(cc, sc, wr, a, eps)[0]
            dhi = _peak_slope_cs(cn, sn, wr, a, eps)[0]
            f = fcur
            gr = gi
            if dlo > 0.0 and dhi < 0.0:
                gr = _peak_refine(gi, gi - dg, gi + dg, wr, a, eps)
            elif dlo > 0.0 and dmid <= 0.0:
                gr = _peak_refine(gi - 0.5 * dg, gi - dg, gi, wr, a, eps)
            elif dmid > 0.0 and dhi < 0.0:
                gr = _peak_refine(gi + 0.5 * dg, gi, gi + dg, wr, a, eps)
            if gr != gi:
                cr = math.cos(gr)
                qr = 1.0 + eps * cr
                fr = (wr * (cr + eps) + a * math.sin(gr)) * qr * qr
                if fr > f:
                    f = fr
            if f > best:
                best = f
        cp, sp, fprev = cc, sc, fcur
        cc, sc, fcur = cn, sn, fnext
    return best / (s2 * s2 * s2)


_peak_between = _jit(_peak_between)


def _short_peak(eps, wr, wt):
    """max over psi of (wr cos psi + wt sin psi)/(1 - eps cos psi)^3 (see :func:`_peak_between`)."""
    if wr == 0.0 and wt == 0.0:
        return 0.0
    g1, g2 = _half_limits(eps, math.atan2(wt, wr))
    return _peak_between(eps, wr, wt, g1, g2)


_short_peak = _jit(_short_peak)


def _couette_torque(eps, omega_j, omega_s, R, L, c, mu):
    """Couette shear torque on the journal, whole circumference full of oil (bearings.md eq. 5.2)."""
    return mu * R * R * R * L * (omega_s - omega_j) * 2.0 * math.pi / (c * math.sqrt(1.0 - eps * eps))


_couette_torque = _jit(_couette_torque)


def _squeeze(ex, ey, vx, vy, omega_j, omega_s, c):
    """(eps_raw, eps, cos phi, sin phi, w_r, w_t): the displacement in polar form
    (:func:`_polar`) and the squeeze velocity w = v - omega_bar z x e seen in the frame rotating
    at omega_bar = (omega_j + omega_s)/2, along (w_r) and across (w_t) the displacement
    (bearings.md §2)."""
    eps_raw, eps, cp, sp = _polar(ex, ey, c)
    wb = 0.5 * (omega_j + omega_s)
    wx = vx + wb * ey
    wy = vy - wb * ex
    return eps_raw, eps, cp, sp, wx * cp + wy * sp, -wx * sp + wy * cp


_squeeze = _jit(_squeeze)


def _contract(fr, ft, cp, sp, eps_raw, eps, omega_j, omega_s, R, L, c, mu, p_max):
    """The laws' common result (fx, fy, tj, ts, h_min, p_max) from the film force's polar
    components: Couette torque plus the pressure part -(e/2) F_t, h_min = c (1 - eps_raw)
    (bearings.md §5)."""
    tc = _couette_torque(eps, omega_j, omega_s, R, L, c, mu)
    tp = -0.5 * (eps * c) * ft
    return fr * cp - ft * sp, fr * sp + ft * cp, tc + tp, -tc + tp, c * (1.0 - eps_raw), p_max


_contract = _jit(_contract)


def film_short(ex, ey, vx, vy, omega_j, omega_s, R, L, c, mu):
    """Short (Ocvirk) bearing with dynamic Gumbel cavitation (bearings.md §2, §5).

    p = (6 mu / h^3)(L^2/4 - z^2)(w . n) kept where w . n > 0; the force, the pressure part of
    the friction torques -(e/2) F_t and the peak pressure are closed forms.
    Returns (fx, fy, tj, ts, h_min, p_max).
    """
    eps_raw, eps, cp, sp, wr, wt = _squeeze(ex, ey, vx, vy, omega_j, omega_s, c)
    scale = mu * R * L * L * L / (c * c * c)
    fr = 0.0
    ft = 0.0
    p_max = 0.0
    if wr != 0.0 or wt != 0.0:
        g1, g2 = _half_limits(eps, math.atan2(wt, wr))
        ia, ib, ic = _integrals_between(eps, g1, g2)
        fr = -scale * (wr * ia + wt * ib)
        ft = -scale * (wr * ib + wt * ic)
        p_max = 1.5 * mu * L * L / (c * c * c) * _peak_between(eps, wr, wt, g1, g2)
    return _contract(fr, ft, cp, sp, eps_raw, eps, omega_j, omega_s, R, L, c, mu, p_max)


film_short = _jit(film_short)


def short_dissipation(ex, ey, vx, vy, omega_j, omega_s, R, L, c, mu):
    """The short film's dissipation [W] from its parts: Couette mu R^3 L (dw)^2 int dtheta/h plus
    squeeze mu R L^3/c^3 int_+ (w . n)^2 / (1 - eps cos psi)^3 (bearings.md eq. 5.5): the film
    power of :func:`film_short` must equal it."""
    eps_raw, eps, cp, sp, wr, wt = _squeeze(ex, ey, vx, vy, omega_j, omega_s, c)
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


# -- impedance tables: the lookup (layout and builder in reynolds.py) --------------------------

TABLE_HEADER = 8


def _cubic(p0, p1, p2, p3, t):
    """Catmull-Rom interpolation between p1 (t = 0) and p2 (t = 1)."""
    return p1 + 0.5 * t * (p2 - p0 + t * (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3 + t * (3.0 * (p1 - p2) + p3 - p0)))


_cubic = _jit(_cubic)


def _node(table, ne, nb, k, m, q):
    """Value q at node (k, m), extended beyond the grid: beta by the reflection symmetry
    (F_t odd, F_r and p_max even about beta = 0 and beta = pi), eps linearly."""
    sign = 1.0
    if m < 0:
        m = -m
        if q == 1:
            sign = -1.0
    elif m > nb - 1:
        m = 2 * (nb - 1) - m
        if q == 1:
            sign = -1.0
    base = TABLE_HEADER + m * 3 + q
    if k < 0:
        return sign * (2.0 * table[base] - table[base + nb * 3])
    if k > ne - 1:
        return sign * (2.0 * table[base + (ne - 1) * nb * 3] - table[base + (ne - 2) * nb * 3])
    return sign * table[base + k * nb * 3]


_node = _jit(_node)


def _lookup_at(table, e, beta):
    """The three ratios at e <= eps_max and beta in [0, pi] (bicubic Catmull-Rom)."""
    ne = int(table[2])
    nb = int(table[3])
    emax = table[4]
    kap = table[5]
    u = math.log1p(kap * e / (1.0 - e)) / math.log1p(kap * emax / (1.0 - emax))
    x = u * (ne - 1)
    k = int(x)
    if k > ne - 2:
        k = ne - 2
    tx = x - k
    y = beta / math.pi * (nb - 1)
    m = int(y)
    if m > nb - 2:
        m = nb - 2
    ty = y - m
    r0 = 0.0
    r1 = 0.0
    r2 = 0.0
    for q in range(3):
        col0 = _cubic(_node(table, ne, nb, k - 1, m - 1, q), _node(table, ne, nb, k, m - 1, q), _node(table, ne, nb, k + 1, m - 1, q), _node(table, ne, nb, k + 2, m - 1, q), tx)
        col1 = _cubic(_node(table, ne, nb, k - 1, m, q), _node(table, ne, nb, k, m, q), _node(table, ne, nb, k + 1, m, q), _node(table, ne, nb, k + 2, m, q), tx)
        col2 = _cubic(_node(table, ne, nb, k - 1, m + 1, q), _node(table, ne, nb, k, m + 1, q), _node(table, ne, nb, k + 1, m + 1, q), _node(table, ne, nb, k + 2, m + 1, q), tx)
        col3 = _cubic(_node(table, ne, nb, k - 1, m + 2, q), _node(table, ne, nb, k, m + 2, q), _node(table, ne, nb, k + 1, m + 2, q), _node(table, ne, nb, k + 2, m + 2, q), tx)
        v = _cubic(col0, col1, col2, col3, ty)
        if q == 0:
            r0 = v
        elif q == 1:
            r1 = v
        else:
            r2 = v
    return r0, r1, r2


_lookup_at = _jit(_lookup_at)


def _power_between(a, b, ld):
    """Exponent p of a / b = ((1 - eps_a)/(1 - eps_b))^p, log of that ratio ld < 0; in [0, 2]."""
    if a <= 0.0 or b <= 0.0:
        return 0.0
    p = math.log(a / b) / ld
    if p < 0.0:
        return 0.0
    if p > 2.0:
        return 2.0
    return p


_power_between = _jit(_power_between)


def table_lookup(table, eps, beta):
    """(F_r, F_t, p_max) ratios at (eps, beta in [-pi, pi]) (bicubic Catmull-Rom inside).

    Beyond the table's eps_max (contact: h_min < 0.002 c for the default table) the ratios
    follow the power of (1 - eps) that the last two eps nodes show (bearings.md §4).
    """
    sgn = 1.0
    if beta < 0.0:
        beta = -beta
        sgn = -1.0
    emax = table[4]
    if eps <= emax:
        r0, r1, r2 = _lookup_at(table, eps, beta)
        return r0, r1 * sgn, r2
    a0, a1, a2 = _lookup_at(table, emax, beta)
    ne = int(table[2])
    kap = table[5]
    x = math.expm1(math.log1p(kap * emax / (1.0 - emax)) * (ne - 2) / (ne - 1))
    eprev = x / (x + kap)
    b0, b1, b2 = _lookup_at(table, eprev, beta)
    ld = math.log((1.0 - emax) / (1.0 - eprev))
    lr = math.log((1.0 - eps) / (1.0 - emax)) if eps < 1.0 else math.log(1e-6 / (1.0 - emax))
    ff = math.exp(_power_between(math.hypot(a0, a1), math.hypot(b0, b1), ld) * lr)
    fp = math.exp(_power_between(a2, b2, ld) * lr)
    return a0 * ff, a1 * ff * sgn, a2 * fp


table_lookup = _jit(table_lookup)


def film_finite(ex, ey, vx, vy, omega_j, omega_s, R, L, c, mu, table):
    """Finite-length bearing with Reynolds (Swift-Stieber) cavitation by the impedance method
    (bearings.md §3-4): the short film's closed form at the same (eps, w) times the tabulated
    ratios (finite / short) of ``table`` (reynolds.impedance_table(L/D)), interpolated bicubically.
    Friction as for the short film: Couette over the whole circumference plus -(e/2) F_t.
    Returns (fx, fy, tj, ts, h_min, p_max).
    """
    if abs(table[1] - 0.5 * L / R) > 1e-8:
        raise ValueError("film_finite: the impedance table is not that of this bearing's L/D")
    eps_raw, eps, cp, sp, wr, wt = _squeeze(ex, ey, vx, vy, omega_j, omega_s, c)
    fr = 0.0
    ft = 0.0
    p_max = 0.0
    if wr != 0.0 or wt != 0.0:
        beta = math.atan2(wt, wr)
        g1, g2 = _half_limits(eps, beta)
        ia, ib, ic = _integrals_between(eps, g1, g2)
        scale = mu * R * L * L * L / (c * c * c)
        fs = scale * math.hypot(wr * ia + wt * ib, wr * ib + wt * ic)
        gr, gt, gp = table_lookup(table, eps, beta)
        fr = fs * gr
        ft = fs * gt
        p_max = 1.5 * mu * L * L / (c * c * c) * _peak_between(eps, wr, wt, g1, g2) * gp
        if p_max < 0.0:
            p_max = 0.0
    return _contract(fr, ft, cp, sp, eps_raw, eps, omega_j, omega_s, R, L, c, mu, p_max)


film_finite = _jit(film_finite)
