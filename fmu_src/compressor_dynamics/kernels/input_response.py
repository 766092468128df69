"""The pressure input's linear response around a periodic orbit, compiled (periodic.InputResponse,
derivation §6.7), and the check of the linearisation with the exact model.

The response's tables are one flat float array ``data`` and one int array ``meta`` of its
counts and offsets (LI_*, :mod:`.layout`), so that a step unboxes few arrays; its stepper
state ``lin`` has the slots LN_* (:mod:`.state`). After ``meta``'s free-state indices
(LI_FIDX + nf) come the counts and offsets of the reference cycle's kink corrections (LK_*,
relative to there; derivation §6.7).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..stepping import _A, _C
from .layout import (I_PHI, LI_EVERY, LI_FIDX, LI_N, LI_NF, LI_NG, LI_NO, LI_NSTATE, LI_OC, LI_OCONS, LI_OD,
                     LI_OLAG, LI_OON, LI_OPHI, LI_OS, LI_OSC, LI_OSCALE, LI_OT, LI_OY, LI_OZ, LI_IANG, NQ, SRC_CYCLE)
from .mechanism import flex_rhs
from .periodic_grid import _newton_update
from .sources import _bisect, source_pressure
from .state import LN_CHECKS, LN_FAILS, LN_LASTERR, LN_MODE, LN_SINCE, LN_STEPS

# fast-math flags of the linear response's sums: reassociation (the reductions vectorise) and
# fused multiply-adds; not 'nnan'/'ninf', so the kernels' finiteness tests keep their meaning
_SUMS = {"reassoc", "contract"}
LI_FLOOR = 100.0  # tolerance units: deviations below it are checked at the regular interval only
# a check that measures at most LI_WIDE_BELOW of the tolerance puts the next regular one
# LI_WIDEN intervals on: the neglected terms are second order, and the kernel calls a check as
# soon as |e| exceeds twice the largest checked (four times the error measured: half the tolerance)
LI_WIDEN, LI_WIDE_BELOW = 4, 0.125
# the kink corrections' slots in ``meta``, after the free-state indices (meta[LI_FIDX + nf + LK_*]):
# the number of kinks, of nodes per kink, and the offsets in ``data`` of the table angles' flags
# (N), the kinks' angles (nk), their nodes (nk, m) in steps from the kink, and the defects (nk, m, nf)
LK_NK, LK_M, LK_OFLAG, LK_OPHI, LK_OU, LK_OD = range(6)
LK_SLOTS = 6


# The tables are read through 1-D slices of their rows (a reshaped view per table costs more
# than the step's arithmetic; flat indices kept numba's negative-index wrap-around in the
# inner loops, a slice's loop index does not need it); the sums are allowed to reassociate
# (_SUMS: the matrix-vector products then vectorise; NaN and infinity keep their meaning,
# so the finiteness tests below stand).
@njit(cache=True, fastmath=_SUMS)
def _li_dense(phi_abs, data, meta, fidx, omega, y, L):
    """The orbit's full state at crank angle phi_abs into y (its collocation polynomial) and
    the Lagrange weights L (4) there; returns the grid step."""
    Ng, n, nf = meta[LI_NG], meta[LI_NSTATE], meta[LI_NF]
    PHI = data[meta[LI_OPHI]:meta[LI_OPHI] + Ng + 1]
    LAG = data[meta[LI_OLAG]:meta[LI_OLAG] + 16]
    two_pi = 2.0 * math.pi
    x = phi_abs - PHI[0]
    x = PHI[0] + x - math.floor(x / two_pi) * two_pi
    lo = _bisect(PHI, x, 0, Ng)
    tau = (x - PHI[lo]) / (PHI[lo + 1] - PHI[lo])
    for j in range(4):
        L[j] = LAG[4 * j] + tau * (LAG[4 * j + 1] + tau * (LAG[4 * j + 2] + tau * LAG[4 * j + 3]))
    oy, oz = meta[LI_OY] + lo * n, meta[LI_OZ] + lo * 3 * nf
    Y, Z = data[oy:oy + n], data[oz:oz + 3 * nf]  # (the grid step's rows)
    for j in range(n):
        y[j] = Y[j]
    for m in range(nf):
        y[fidx[m]] += L[1] * Z[m] + L[2] * Z[nf + m] + L[3] * Z[2 * nf + m]
    y[I_PHI] = phi_abs
    y[NQ + I_PHI] = omega
    return lo


@njit(cache=True)
def _li_index(phi, dphi, N):
    x = phi / dphi
    f = math.floor(x)
    j = int(f) % N
    if j < 0:
        j += N
    return j, (j + 1) % N, x - f


@njit(cache=True)
def _li_dp(phi, t_off, hs, p0, rate, CONS, omega, dps):
    """The input's deviation from the reference cycle at the three stages of a step that
    starts t_off after the input's time (first-order hold, never below 1 Pa)."""
    nowhere = CONS[:1]
    for i in range(3):
        c = _C[i]
        p = p0 + rate * (t_off + c * hs)
        if p < 1.0:
            p = 1.0
        dps[i] = p - source_pressure(phi + c * hs * omega, 0.0, SRC_CYCLE, CONS, nowhere, nowhere)


@njit(cache=True)
def _li_weights(w, e, dps, ew, dw):
    """The interpolation weights folded into the vectors: ew = ((1-w) e, w e), dw likewise."""
    for b in range(e.shape[0]):
        ew[0, b] = (1.0 - w) * e[b]
        ew[1, b] = w * e[b]
    for q in range(3):
        dw[0, q] = (1.0 - w) * dps[q]
        dw[1, q] = w * dps[q]


@njit(cache=True, fastmath=_SUMS)
def _li_stage(data, meta, j, j1, i, a, ew, dw):
    """Component a of stage i's deviation in the linear step: (S e + T δp)_ia with S and T
    interpolated between start angles j and j1 (the weights folded into ew, dw:
    :func:`_li_weights`)."""
    nf = meta[LI_NF]
    s0 = meta[LI_OS] + ((j * 3 + i) * nf + a) * nf
    s1 = meta[LI_OS] + ((j1 * 3 + i) * nf + a) * nf
    S0, S1 = data[s0:s0 + nf], data[s1:s1 + nf]  # (rows as slices: their index is known >= 0)
    acc = 0.0
    for b in range(nf):
        acc += S0[b] * ew[0, b] + S1[b] * ew[1, b]
    t0 = meta[LI_OT] + ((j * 3 + i) * nf + a) * 3
    t1 = meta[LI_OT] + ((j1 * 3 + i) * nf + a) * 3
    for q in range(3):
        acc += data[t0 + q] * dw[0, q] + data[t1 + q] * dw[1, q]
    return acc


@njit(cache=True, fastmath=_SUMS)
def _li_outputs(data, meta, k, L, j, j1, ew, dw, out):
    """The outputs at the end of the step: the orbit's (its nodes' values of grid step k,
    Lagrange weights L) + C e + D δp (C, D interpolated between the table's angles j and j1;
    the weights folded into ew, dw)."""
    NO, nf = meta[LI_NO], meta[LI_NF]
    on = meta[LI_OON] + k * 4 * NO
    c0, c1 = meta[LI_OC] + j * NO * nf, meta[LI_OC] + j1 * NO * nf
    d0, d1 = meta[LI_OD] + j * NO, meta[LI_OD] + j1 * NO
    ON, C0, C1 = data[on:on + 4 * NO], data[c0:c0 + NO * nf], data[c1:c1 + NO * nf]
    D0, D1 = data[d0:d0 + NO], data[d1:d1 + NO]
    for o in range(NO):
        acc = L[0] * ON[o] + L[1] * ON[NO + o] + L[2] * ON[2 * NO + o] + L[3] * ON[3 * NO + o]
        for b in range(nf):
            acc += C0[o * nf + b] * ew[0, b] + C1[o * nf + b] * ew[1, b]
        out[o] = acc + (D0[o] * dw[0, 2] + D1[o] * dw[1, 2])


@njit(cache=True, fastmath=_SUMS)
def _li_kink(ph, step, data, meta, en):
    """Subtract from the deviation en after a linear step that starts at the crank angle ph
    the orbit's own defect there if the step starts within a window of the reference cycle's
    kinks (the defect d = ȳ(φ + Ωh) - RadauStep(ȳ(φ), p̄) tabulated against the start's
    distance from the kink in steps (``step`` = Ωh), linear between the nodes): the linear
    step is the exact table step + d (derivation §6.7), and across a kink of p̄ the kink
    inside the deviation's forcing makes d hundreds of tolerance units."""
    nf = meta[LI_NF]
    kt = LI_FIDX + nf
    nk, m, ophi, ou, od = meta[kt + LK_NK], meta[kt + LK_M], meta[kt + LK_OPHI], meta[kt + LK_OU], meta[kt + LK_OD]
    two_pi = 2.0 * math.pi
    for b in range(nk):
        x = ph - data[ophi + b]
        x -= two_pi * math.floor(x / two_pi + 0.5)  # (-π, π]
        u = x / step
        U = data[ou + b * m:ou + (b + 1) * m]
        if not (U[0] <= u <= U[m - 1]):
            continue
        i = _bisect(U, u, 0, m - 1)
        w = (u - U[i]) / (U[i + 1] - U[i])
        d0 = od + (b * m + i) * nf
        D0, D1 = data[d0:d0 + nf], data[d0 + nf:d0 + 2 * nf]
        for a in range(nf):
            en[a] -= (1.0 - w) * D0[a] + w * D1[a]


@njit(cache=True)
def _li_scalars(data, meta):
    """(Δφ of the table's angles, its step size, the speed)."""
    o = meta[LI_OSC]
    return data[o], data[o + 1], data[o + 2]


@njit(cache=True)
def linear_input_advance(n_sub, hs, p0, rate, data, meta, lin, lok, e, y, out, force):
    """n_sub steps of size hs of the deviation e from the orbit (free states), linear:
    e_(k+1) = R e_k + Q δp (R, Q the last stage rows of the tabulated S, T, interpolated in the
    start angle), minus the orbit's defect where the step starts near a kink of the reference
    cycle (:func:`_li_kink`); then y = orbit + e and the outputs, linearised (orbit's outputs + C e + D δp,
    C and D interpolated at the end angle). The step starts at y's crank angle.
    Returns 3 (nothing changed) when a check of the linearisation is due: not in the linear
    mode, check_every steps since the last (LI_WIDEN times as many after one well inside the
    tolerance), or |e| above twice the largest checked (unless ``force``); else 0."""
    if not force and (lin[LN_MODE] == 0 or lin[LN_SINCE] + n_sub > meta[LI_EVERY]):
        return 3
    dphi, h_tab, omega = _li_scalars(data, meta)
    N, nf = meta[LI_N], meta[LI_NF]
    CONS = data[meta[LI_OCONS]:meta[LI_OCONS] + 12]
    SCALE = data[meta[LI_OSCALE]:meta[LI_OSCALE] + nf]
    fidx = meta[LI_FIDX:LI_FIDX + nf]
    phi0 = y[I_PHI]
    ec = e.copy()
    en = np.empty(nf)
    dps = np.empty(3)
    ew = np.empty((2, nf))
    dw = np.empty((2, 3))
    kt = LI_FIDX + nf
    FLAG = data[meta[kt + LK_OFLAG]:meta[kt + LK_OFLAG] + N]
    for s in range(n_sub):
        ph = phi0 + s * hs * omega
        _li_dp(ph, s * hs, hs, p0, rate, CONS, omega, dps)
        j, j1, w = _li_index(ph, dphi, N)
        _li_weights(w, ec, dps, ew, dw)
        for a in range(nf):
            en[a] = _li_stage(data, meta, j, j1, 2, a, ew, dw)
        if FLAG[j] != 0.0:  # (a start near a kink of the reference cycle)
            _li_kink(ph, omega * h_tab, data, meta, en)
        for a in range(nf):
            # a decayed deviation is zero (subnormal numbers are ~100x slower)
            ec[a] = en[a] if abs(en[a]) > 1e-12 * SCALE[a] else 0.0
    if not force:
        emax = 0.0
        for a in range(nf):
            x = abs(ec[a]) / SCALE[a]
            if not x <= emax:
                emax = x if x == x else np.inf
        if not emax <= 2.0 * lok[0]:
            return 3
    phi1 = phi0 + n_sub * hs * omega
    L = np.empty(4)
    k = _li_dense(phi1, data, meta, fidx, omega, y, L)
    for a in range(nf):
        e[a] = ec[a]
        y[fidx[a]] += ec[a]
    j, j1, w = _li_index(phi1, dphi, N)  # C and D are tabulated at the table's angles
    _li_weights(w, ec, dps, ew, dw)
    _li_outputs(data, meta, k, L, j, j1, ew, dw, out)
    out[meta[LI_IANG]] = phi1
    lin[LN_SINCE] += n_sub
    lin[LN_STEPS] += n_sub
    return 0


@njit(cache=True, fastmath=_SUMS)
def linear_input_check(n_sub, hs, p0, rate, data, meta, lin, lok, e, y, out, md, Minv, dphi_n, tol):
    """Check the linearisation on the first of the coming steps, then take them linearly.

    The stage values of the linear step (orbit + deviation) put into the exact collocation
    equations with the input, minus the orbit's own residual with the reference pressure
    (which the orbit's grid leaves), is the linearisation's residual; the Newton matrix of
    the nearest start angle (Minv, periodic.StepTable) turns it into the correction a Newton
    iteration would make: its largest entry in tolerance units is the error measured. Out
    of the linear mode the deviation is taken from y first. The step starts at y's crank
    angle. Returns 0 (checked, stepped), 1 (the error is above tol: nothing changed; the
    caller takes exact steps), 2 (not finite)."""
    dphi, h_tab, omega = _li_scalars(data, meta)
    N, nf = meta[LI_N], meta[LI_NF]
    CONS = data[meta[LI_OCONS]:meta[LI_OCONS] + 12]
    SCALE = data[meta[LI_OSCALE]:meta[LI_OSCALE] + nf]
    n = y.shape[0]
    fidx = meta[LI_FIDX:LI_FIDX + nf]
    phi0 = y[I_PHI]
    a_r, c = _A, _C
    L = np.empty(4)
    yb0 = np.empty(n)
    _li_dense(phi0, data, meta, fidx, omega, yb0, L)
    e0 = np.empty(nf)
    for a in range(nf):
        e0[a] = e[a] if lin[LN_MODE] == 1 else y[fidx[a]] - yb0[fidx[a]]
    dps = np.empty(3)
    _li_dp(phi0, 0.0, hs, p0, rate, CONS, omega, dps)
    j, j1, w = _li_index(phi0, dphi, N)
    ew = np.empty((2, nf))
    dw = np.empty((2, 3))
    _li_weights(w, e0, dps, ew, dw)
    consts = md.consts
    ys = np.empty(n)
    yb = np.empty(n)
    fs = np.empty(n)
    F1 = np.empty((3, nf))
    F0 = np.empty((3, nf))
    Zl = np.empty((3, nf))
    Zb = np.empty((3, nf))
    for i in range(3):
        ph = phi0 + c[i] * hs * omega
        _li_dense(ph, data, meta, fidx, omega, yb, L)
        for k in range(n):
            ys[k] = yb[k]
        for a in range(nf):
            acc = _li_stage(data, meta, j, j1, i, a, ew, dw)
            ys[fidx[a]] += acc
            Zb[i, a] = yb[fidx[a]] - yb0[fidx[a]]
            Zl[i, a] = Zb[i, a] + acc - e0[a]
        pbar = source_pressure(ph, 0.0, SRC_CYCLE, CONS, CONS[:1], CONS[:1])
        consts[0], consts[1] = pbar + dps[i], 0.0
        flex_rhs(ph / omega, ys, md, fs)
        for a in range(nf):
            F1[i, a] = fs[fidx[a]]
        consts[0] = pbar
        flex_rhs(ph / omega, yb, md, fs)
        for a in range(nf):
            F0[i, a] = fs[fidx[a]]
    lin[LN_CHECKS] += 1
    G = np.empty(3 * nf)
    for i in range(3):
        for a in range(nf):
            G[i * nf + a] = Zl[i, a] - Zb[i, a] - hs * (a_r[i, 0] * (F1[0, a] - F0[0, a]) + a_r[i, 1] * (F1[1, a] - F0[1, a])
                                                       + a_r[i, 2] * (F1[2, a] - F0[2, a]))
    jn = int(math.floor(phi0 / dphi_n + 0.5)) % Minv.shape[0]
    if jn < 0:
        jn += Minv.shape[0]
    err = 0.0
    for r in range(3 * nf):
        acc = 0.0
        for q in range(3 * nf):
            acc += Minv[jn, r, q] * G[q]
        x = abs(acc) / SCALE[r % nf]
        if not x <= err:
            err = x if x == x else np.inf
    lin[LN_LASTERR] = int(min(err, 1e15) * 1000.0)  # (milli tolerance units, for the record)
    if not err < 1e30:
        lin[LN_FAILS] += 1
        lin[LN_MODE] = 0
        return 2
    if not err <= tol:
        lin[LN_FAILS] += 1
        lin[LN_MODE] = 0
        return 1
    emax = 0.0
    for a in range(nf):
        emax = max(emax, abs(e0[a]) / SCALE[a])
    lok[0] = max(emax, LI_FLOOR) if lin[LN_MODE] == 0 else max(lok[0], emax)
    for a in range(nf):
        e[a] = e0[a]
    lin[LN_MODE] = 1
    # (well inside the tolerance: the next regular check LI_WIDEN intervals on)
    lin[LN_SINCE] = -(LI_WIDEN - 1) * meta[LI_EVERY] if err <= tol * LI_WIDE_BELOW else 0
    return linear_input_advance(n_sub, hs, p0, rate, data, meta, lin, lok, e, y, out, True)


@njit(cache=True, nogil=True)
def orbit_defects(phis, data, meta, md, Minv, dphi_n, hs, tol, max_iter, D, ok):
    """The orbit's one-step defects D[k] = ȳ(φ_k + Ωh) - RadauStep(ȳ(φ_k), p̄) (free states) for
    the starts phis (K,): Radau IIA steps of size hs with the reference cycle's pressure at the
    stages (md: the pressure input's model data, its constants overwritten before every
    evaluation, as in the check), Newton from the orbit's own stage values (its collocation
    polynomial, as the whole state) with the Newton matrix of the nearest start angle (Minv,
    spacing dphi_n) until a correction is below tol tolerance units; ok[k] = 1 if it converged
    within max_iter iterations (else 0, D[k] as left). The kink corrections' build
    (periodic.InputResponse._kink_defects)."""
    n, nf = meta[LI_NSTATE], meta[LI_NF]
    fidx = meta[LI_FIDX:LI_FIDX + nf]
    CONS = data[meta[LI_OCONS]:meta[LI_OCONS] + 12]
    SCALE = data[meta[LI_OSCALE]:meta[LI_OSCALE] + nf]
    omega = _li_scalars(data, meta)[2]
    consts = md.consts
    y0 = np.empty(n)
    yb = np.empty(n)
    ys = np.empty(n)
    fs = np.empty(n)
    L = np.empty(4)
    Z = np.empty((3, nf))
    F = np.empty((3, nf))
    G = np.empty(3 * nf)
    c, a_r = _C, _A
    N = Minv.shape[0]
    for k in range(phis.shape[0]):
        phi0 = phis[k]
        _li_dense(phi0, data, meta, fidx, omega, y0, L)
        for i in range(3):
            _li_dense(phi0 + c[i] * hs * omega, data, meta, fidx, omega, yb, L)
            for a in range(nf):
                Z[i, a] = yb[fidx[a]] - y0[fidx[a]]
        jn = int(math.floor(phi0 / dphi_n + 0.5)) % N
        if jn < 0:
            jn += N
        ok[k] = 0
        for it in range(max_iter):
            for i in range(3):
                for q in range(n):
                    ys[q] = y0[q]
                for a in range(nf):
                    ys[fidx[a]] += Z[i, a]
                ph = phi0 + c[i] * hs * omega
                ys[I_PHI] = ph
                consts[0] = source_pressure(ph, 0.0, SRC_CYCLE, CONS, CONS[:1], CONS[:1])
                consts[1] = 0.0
                flex_rhs(ph / omega, ys, md, fs)
                for a in range(nf):
                    F[i, a] = fs[fidx[a]]
            for i in range(3):
                for a in range(nf):
                    G[i * nf + a] = Z[i, a] - hs * (a_r[i, 0] * F[0, a] + a_r[i, 1] * F[1, a] + a_r[i, 2] * F[2, a])
            corr = _newton_update(Minv[jn], G, Z, SCALE)
            if not corr < 1e30:
                break
            if corr < tol:
                ok[k] = 1
                break
        _li_dense(phi0 + hs * omega, data, meta, fidx, omega, yb, L)
        for a in range(nf):
            D[k, a] = yb[fidx[a]] - (y0[fidx[a]] + Z[2, a])
