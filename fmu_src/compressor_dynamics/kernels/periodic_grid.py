"""The periodic solver's grid (periodic.py, derivation §6), compiled: stepping on the orbit's grid,
the Newton matrices' inverses (6.2) and the orbit's Newton sweep (6.3).

``tab`` is the grid's tuple (periodic.PeriodicOrbit.table): phi, Y, Zbar, S, Minv, h,
phi_stage, fidx, a_radau, lag, omega.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .jacobian import hybrid_jacobian
from .layout import I_PHI, NQ
from .mechanism import flex_rhs
from .mechanism_outputs import flex_outputs
from .state import IST_CALM, IST_GRID_STEPS, IST_K, IST_LINEAR, IST_NEWTON_STEPS, IST_RHS_CALLS, IST_Z_VALID


@njit(cache=True)
def _grid_stage_residual_at(k, yk, e, Z, tab, md, F, G, ys, fs):
    """G = Z - h_k (A ⊗ I) F(y_k + e + Z) at grid step k (free components; yk full state)."""
    phi, Y, Zbar, S, Minv, h, phi_stage, fidx, a_radau, lag, omega = tab
    nf = fidx.shape[0]
    for i in range(3):
        for j in range(ys.shape[0]):
            ys[j] = yk[j]
        for j in range(nf):
            ys[fidx[j]] += e[j] + Z[i, j]
        ph = phi_stage[k, i]
        ys[I_PHI] = ph
        ys[NQ + I_PHI] = omega
        flex_rhs(ph / omega, ys, md, fs)
        for j in range(nf):
            F[i, j] = fs[fidx[j]]
    for i in range(3):
        for j in range(nf):
            G[i * nf + j] = Z[i, j] - h[k] * (a_radau[i, 0] * F[0, j] + a_radau[i, 1] * F[1, j] + a_radau[i, 2] * F[2, j])


@njit(cache=True)
def _newton_update(Minv, G, Z, scale):
    """Z += -Minv G in place (Z: 3 stages x nf, G stage-major); returns the largest
    correction in tolerance units (inf if one is not finite)."""
    nf = Z.shape[1]
    corr = 0.0
    for r in range(G.shape[0]):
        acc = 0.0
        for q in range(G.shape[0]):
            acc -= Minv[r, q] * G[q]
        i = r // nf
        j = r - i * nf
        Z[i, j] += acc
        x = abs(acc) / scale[j]
        if not x <= corr:
            corr = x if x == x else np.inf
    return corr


@njit(cache=True)
def _predictor(k, e, Z, tab):
    """Z = Z̄_k + (S_k - 1) e: grid step k's stage values from the orbit's, linearised."""
    Zbar, S, fidx = tab[2], tab[3], tab[7]
    nf = fidx.shape[0]
    for i in range(3):
        for j in range(nf):
            acc = Zbar[k, i, j] - e[j]
            for m in range(nf):
                acc += S[k, i, j, m] * e[m]
            Z[i, j] = acc


@njit(cache=True)
def _grid_newton(k, e, Z, theta, tab, md, Mk, scale, tol, max_iter, give_up):
    """Solve grid step k's stage equations for Z in place, from Z, with the Newton matrix
    inverse Mk. Returns (iterations, converged, size of the first correction in atol units:
    the start's error). Not converged: after ``max_iter`` iterations, at a correction that is
    not finite, or from the second iteration on as soon as the contraction exceeds ``give_up``."""
    phi, Y, Zbar, S, Minv, h, phi_stage, fidx, a_radau, lag, omega = tab
    nf = fidx.shape[0]
    F = np.empty((3, nf))
    G = np.empty(3 * nf)
    ys = np.empty(2 * NQ)
    fs = np.empty(2 * NQ)
    first = 0.0
    prev = 0.0
    for it in range(max_iter):
        _grid_stage_residual_at(k, Y[k], e, Z, tab, md, F, G, ys, fs)
        corr = _newton_update(Mk, G, Z, scale)
        if not math.isfinite(corr):
            return it + 1, False, first
        # converged when the correction, or from the second iteration on the error it
        # leaves, θ/(1 - θ) c_k with θ = c_k / c_(k-1) (Hairer & Wanner IV.8), is below tol
        if it == 0:
            th = theta[0] if theta[0] > 0.0 else 1.0  # the contraction of an earlier step
            first = corr
        else:
            th = corr / prev if prev > 0.0 else 0.0
            theta[0] = th
        if corr < tol or (th < 0.5 and th / (1.0 - th) * corr < tol):
            return it + 1, True, first
        if it > 0 and th > give_up:
            return it + 1, False, first
        prev = corr
    return max_iter, False, first


FRESH_NEWTON_MATRICES = 4
"""Newton matrices :func:`_fresh_newton` builds at most for one grid step."""
FRESH_REBUILD = 0.2
"""The contraction above which :func:`_fresh_newton` builds its matrix anew."""
FRESH_GIVE_UP = 0.5
"""In the fresh mode: the contraction at which the tabulated matrices are given up for a step."""
FRESH_JACOBIAN_RHS = 24
"""Right-hand-side evaluations of one such matrix (three Jacobians: f, the model's matrices and
six differenced angle columns each), for the counters."""


@njit(cache=True)
def _fresh_newton(k, e, Z, tab, md, scale, tol, max_iter):
    """Grid step k's stage equations solved where Newton with the tabulated M_k⁻¹ failed (a
    deviation from the orbit large enough that the Jacobians there are not the orbit's: a
    film's stiffness grows steeply with the eccentricity), by Newton's method itself: the
    stage equations' Jacobian I - h_k (A ⊗ I) diag(J_1, J_2, J_3) is exact with each J_i at
    stage i's state (the stages' right-hand sides are separate). Built from the predictor,
    and anew at the current stage values whenever Newton contracts by less than
    FRESH_REBUILD, at most FRESH_NEWTON_MATRICES times (derivation §6.9). Returns
    (right-hand-side evaluations, converged)."""
    phi, Y, Zbar, S, Minv, h, phi_stage, fidx, a_radau, lag, omega = tab
    nf = fidx.shape[0]
    n = Y.shape[1]
    _predictor(k, e, Z, tab)
    ys = np.empty((3, n))
    T = np.empty(3)
    atol = np.full(n, 1.0)  # (the differenced columns' step sizes; only the free ones are kept)
    for j in range(nf):
        atol[fidx[j]] = scale[j]
    Jg = np.zeros((4, nf, nf))  # (Jg[3]: the interpolation's right end, weight 0)
    kk = np.zeros((1, 3), dtype=np.int64)
    for i in range(3):
        kk[0, i] = i
    w = np.zeros((1, 3))
    hk = np.empty(1)
    hk[0] = h[k]
    Mk = np.empty((1, 3 * nf, 3 * nf))
    th = np.zeros(1)
    rhs = 0
    for _ in range(FRESH_NEWTON_MATRICES):
        for i in range(3):
            for j in range(n):
                ys[i, j] = Y[k, j]
            for j in range(nf):
                ys[i, fidx[j]] += e[j] + Z[i, j]
            ys[i, I_PHI] = phi_stage[k, i]
            ys[i, NQ + I_PHI] = omega
            T[i] = phi_stage[k, i] / omega
        rigid_jacobians(ys, T, md, atol, fidx, Jg)
        rhs += FRESH_JACOBIAN_RHS
        if not np.all(np.isfinite(Jg[:3])):  # (stage values where the model has no Jacobian)
            return rhs, False
        newton_inverses(Jg, kk, w, hk, a_radau, Mk)
        th[0] = 0.0
        n_it, ok, _ = _grid_newton(k, e, Z, th, tab, md, Mk[0], scale, tol, max_iter, FRESH_REBUILD)
        rhs += 3 * n_it
        if ok:
            return rhs, True
        if not (th[0] < 1.0 and np.all(np.isfinite(Z))):
            return rhs, False  # diverging: no better stage values for another matrix
    return rhs, False


@njit(cache=True)
def periodic_advance(phi_end, ist, e, Z, theta, y, tab, md, scale, newton_tol, max_iter, switch_tol):
    """Advance the grid state to crank angle ``phi_end`` and write the dense state there into y.

    ist: the grid stepper's state, slots IST_* (:mod:`.state`; K = ist[IST_K], the absolute
    grid index of the last grid point). e: deviation from the orbit at grid point K (free
    components); Z: stage values of step K (Newton phase). Returns 0, or 1 if Newton failed (state left at the last grid point)."""
    phi, Y, Zbar, S, Minv, h, phi_stage, fidx, a_radau, lag, omega = tab
    N = h.shape[0]
    nf = fidx.shape[0]
    two_pi = 2.0 * math.pi
    tmp = np.empty(nf)
    while True:
        K = ist[IST_K]
        rev = K // N
        k = K - rev * N
        phi_k1 = phi[k + 1] + rev * two_pi
        need_step = phi_k1 <= phi_end + 1e-12 * max(1.0, abs(phi_end))
        if ist[IST_LINEAR] == 0 and (need_step or phi_end > phi[k] + rev * two_pi) and ist[IST_Z_VALID] == 0:
            # Newton with the tabulated matrices; where they fail (in the fresh mode, IST_CALM
            # = -1, as soon as they contract poorly), with matrices built at the step
            fresh_mode = ist[IST_CALM] < 0
            _predictor(k, e, Z, tab)
            n_it, ok, first = _grid_newton(k, e, Z, theta, tab, md, Minv[k], scale, newton_tol, max_iter,
                                           FRESH_GIVE_UP if fresh_mode else np.inf)
            ist[IST_NEWTON_STEPS] += 1
            ist[IST_RHS_CALLS] += 3 * n_it
            if not ok:
                rhs, ok = _fresh_newton(k, e, Z, tab, md, scale, newton_tol, max_iter)
                ist[IST_RHS_CALLS] += rhs
                theta[0] = 0.0  # (not the tabulated matrices' contraction: the next step's first iteration must converge alone)
                if not ok:
                    return 1
                ist[IST_CALM] = -1  # the fresh mode: the next step gives the tabulated matrices up sooner
            elif fresh_mode:
                ist[IST_CALM] = 0
            ist[IST_Z_VALID] = 1
            if ist[IST_CALM] >= 0:
                if first < switch_tol:
                    ist[IST_CALM] += 1
                else:
                    ist[IST_CALM] = 0
        if not need_step:
            break
        if ist[IST_LINEAR] == 0:
            for j in range(nf):
                e[j] += Z[2, j] - Zbar[k, 2, j]
            if ist[IST_CALM] >= 3:  # three calm steps in a row: the deviation is linear from here on
                ist[IST_LINEAR] = 1
        else:
            for j in range(nf):
                acc = 0.0
                for m in range(nf):
                    acc += S[k, 2, j, m] * e[m]
                # a decayed deviation is zero: left alone it would sink into subnormal
                # numbers after ~9 s (e^-80 t), which are ~100x slower to multiply
                tmp[j] = acc if abs(acc) > 1e-12 * scale[j] else 0.0
            for j in range(nf):
                e[j] = tmp[j]
        ist[IST_K] = K + 1
        ist[IST_Z_VALID] = 0
        ist[IST_GRID_STEPS] += 1
    # dense output inside step k at τ
    tau = (phi_end - (phi[k] + rev * two_pi)) / (phi[k + 1] - phi[k])
    if tau < 0.0:
        tau = 0.0
    L = np.zeros(4)
    for j in range(4):
        L[j] = lag[j, 0] + tau * (lag[j, 1] + tau * (lag[j, 2] + tau * lag[j, 3]))
    for j in range(y.shape[0]):
        y[j] = Y[k, j]
    for j in range(nf):
        acc = e[j]
        if ist[IST_LINEAR] == 0 and ist[IST_Z_VALID] == 1:
            for i in range(3):
                acc += L[i + 1] * Z[i, j]
        else:
            for i in range(3):
                s = Zbar[k, i, j] - e[j]
                for m in range(nf):
                    s += S[k, i, j, m] * e[m]
                acc += L[i + 1] * s
        y[fidx[j]] += acc
    y[I_PHI] = phi_end
    y[NQ + I_PHI] = omega
    return 0


@njit(cache=True, nogil=True)
def newton_inverses(Jg, kk, w, h, a, Minv):
    """periodic._newton_inverse compiled: Minv[k] = (I - h_k (A ⊗ I) diag(J_k1, J_k2, J_k3))⁻¹
    through the Schur complement Σ = I - h P Dv - h² P Dq P of the velocity blocks
    (see there; the numpy version is the reference), the stage Jacobians interpolated from
    the grid's: J_kj = (1 - w_kj) Jg[kk_kj] + w_kj Jg[kk_kj + 1] (periodic._lerp's roundings).
    Jg (K, nf, nf), kk and w (N, 3), Minv (N, 3nf, 3nf)."""
    N = kk.shape[0]
    nf = Jg.shape[1]
    m = nf // 2
    sig = np.empty((3 * m, 3 * m))
    pdq = np.empty((3 * m, 3 * m))
    J = np.empty((1, 3, nf, nf))  # the stage Jacobians of the current k (k -> 0 below)
    for k in range(N):
        for j in range(3):
            g, wj = kk[k, j], w[k, j]
            for r in range(m, nf):  # (the acceleration rows: the others are [0, I])
                for c in range(nf):
                    J[0, j, r, c] = Jg[g, r, c] * (1 - wj) + Jg[g + 1, r, c] * wj
        hk = h[k]
        for i in range(3):
            for j in range(3):
                for r in range(m):
                    for c in range(m):
                        v = -hk * a[i, j] * J[0, j, m + r, m + c]
                        for l in range(3):  # (P Dq P)_ij = Σ_l a_il a_lj Aq_l
                            v -= hk * hk * a[i, l] * a[l, j] * J[0, l, m + r, c]
                        if i == j and r == c:
                            v += 1.0
                        sig[i * m + r, j * m + c] = v
                        pdq[i * m + r, j * m + c] = a[i, j] * J[0, j, m + r, c]
        si = np.linalg.inv(sig)
        vx = hk * (si @ pdq)
        # stage-major blocks: row (i, q/q', a), column (j, q/q', b)
        for i in range(3):
            for j in range(3):
                for r in range(m):
                    for c in range(m):
                        xv = 0.0
                        xx = 0.0
                        for l in range(3):
                            xv += a[i, l] * si[l * m + r, j * m + c]
                            xx += a[i, l] * vx[l * m + r, j * m + c]
                        xx *= hk
                        if i == j and r == c:
                            xx += 1.0
                        Minv[k, i * nf + r, j * nf + c] = xx
                        Minv[k, i * nf + r, j * nf + m + c] = hk * xv
                        Minv[k, i * nf + m + r, j * nf + c] = vx[i * m + r, j * m + c]
                        Minv[k, i * nf + m + r, j * nf + m + c] = si[i * m + r, j * m + c]


@njit(cache=True)
def orbit_newton_update(G, Minv, S, inv_periodic, Yg, Z, fidx, scale):
    """One Newton update of the periodic orbit from the stage residuals G (N, 3nf), in place
    (periodic.PeriodicOrbit._solve_orbit): ΔZ_k = -M_k⁻¹G_k + (S_k - 1 ⊗ I) Δy_k with the grid
    corrections Δy_(k+1) = R_k Δy_k + d_k closed periodically by (I - Φ)⁻¹. Returns the
    largest correction in tolerance units."""
    N = G.shape[0]
    nf = fidx.shape[0]
    MG = np.empty((N, 3 * nf))
    for k in range(N):
        for r in range(3 * nf):
            acc = 0.0
            for q in range(3 * nf):
                acc += Minv[k, r, q] * G[k, q]
            MG[k, r] = acc
    # d_k = -[M⁻¹G]_end + (y_k + Z_k,end - y_(k+1))
    d = np.empty((N, nf))
    for k in range(N):
        for j in range(nf):
            d[k, j] = -MG[k, 2 * nf + j] + (Yg[k, fidx[j]] + Z[k, 2, j] - Yg[k + 1, fidx[j]])
    g = np.zeros(nf)
    tmp = np.empty(nf)
    for k in range(N):
        for j in range(nf):
            acc = d[k, j]
            for q in range(nf):
                acc += S[k, 2, j, q] * g[q]
            tmp[j] = acc
        g[:] = tmp
    dy = np.empty((N + 1, nf))
    for j in range(nf):
        acc = 0.0
        for q in range(nf):
            acc += inv_periodic[j, q] * g[q]
        dy[0, j] = acc
    for k in range(N):
        for j in range(nf):
            acc = d[k, j]
            for q in range(nf):
                acc += S[k, 2, j, q] * dy[k, q]
            dy[k + 1, j] = acc
    err = 0.0
    for k in range(N + 1):
        for j in range(nf):
            Yg[k, fidx[j]] += dy[k, j]
            x = abs(dy[k, j]) / scale[j]
            if not x <= err:
                err = x if x == x else np.inf
    for k in range(N):
        for i in range(3):
            for j in range(nf):
                acc = -MG[k, i * nf + j] - dy[k, j]
                for q in range(nf):
                    acc += S[k, i, j, q] * dy[k, q]
                Z[k, i, j] += acc
                x = abs(acc) / scale[j]
                if not x <= err:
                    err = x if x == x else np.inf
    return err


@njit(cache=True, nogil=True)
def rigid_jacobians(Ys, T, md, atol, fidx, J):
    """Free-state Jacobian blocks J[i] at the states Ys[i] (times T[i]): the periodic solver's tables."""
    n = Ys.shape[1]
    f = np.empty(n)
    Jf = np.empty((n, n))
    nf = fidx.shape[0]
    for p in range(Ys.shape[0]):
        flex_rhs(T[p], Ys[p], md, f)
        hybrid_jacobian(T[p], Ys[p], f, md, atol, Jf)
        for a in range(nf):
            for b in range(nf):
                J[p, a, b] = Jf[fidx[a], fidx[b]]


@njit(cache=True)
def grid_residuals(Yg, Z, tab, md, G):
    """G[k] = Z_k - h_k (A ⊗ I) F(y_k + Z_k) for every grid step k (the orbit's Newton)."""
    N = Z.shape[0]
    nf = Z.shape[2]
    F = np.empty((3, nf))
    g = np.empty(3 * nf)
    ys = np.empty(Yg.shape[1])
    fs = np.empty(Yg.shape[1])
    zero = np.zeros(nf)
    for k in range(N):
        _grid_stage_residual_at(k, Yg[k], zero, Z[k], tab, md, F, g, ys, fs)
        for r in range(3 * nf):
            G[k, r] = g[r]


@njit(cache=True)
def periodic_advance_out(phi_end, ist, e, Z, theta, y, tab, md, scale, newton_tol, max_iter, switch_tol, vol, clear, out):
    """periodic_advance, then the outputs at the new state into ``out`` (one call per step).
    Returns periodic_advance's code, or 2 if an output is not finite."""
    code = periodic_advance(phi_end, ist, e, Z, theta, y, tab, md, scale, newton_tol, max_iter, switch_tol)
    if code == 0:
        flex_outputs(phi_end / tab[10], y, md, vol, clear, out)  # (tab[10]: the speed)
        for i in range(out.shape[0]):
            if not math.isfinite(out[i]):
                return 2
    return code


@njit(cache=True)
def periodic_trajectory(phis, ist, e, Z, theta, y, tab, md, scale, newton_tol, max_iter, switch_tol, vol, clear, out):
    """periodic_advance_out to each crank angle of ``phis`` in turn; out (K, n_outputs).
    Returns the number of points done (< K: Newton failed there)."""
    for i in range(phis.shape[0]):
        if periodic_advance_out(phis[i], ist, e, Z, theta, y, tab, md, scale, newton_tol, max_iter, switch_tol, vol, clear, out[i]) != 0:
            return i  # (the state may be partly advanced: callers work on a copy)
    return phis.shape[0]
