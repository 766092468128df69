"""The periodic solver: the flexible model at constant speed on a crank-angle grid (derivation §6).

At a constant speed Ω with a pressure that is a function of the crank angle (the ideal cycle
or a table), the forced response is periodic in φ, and the bearing deflections are µm around
the rigid motion. The solver uses both facts:

1. **Grid.** About N Radau IIA steps per revolution, anchored to the crank angle, with a
   grid point on every kink of p(φ) and refined steps after it (:func:`_grid`), so every
   table below is computed once per revolution and reused on every revolution.
2. **Tabulated Newton matrices.** Jacobians of the right-hand side at the *rigid* state
   at the grid angles, interpolated to the stages, give per grid step the Newton matrix
   of the coupled stage equations M_k = I - h (A ⊗ I) diag(J_k1, J_k2, J_k3) (a Jacobian
   per stage, not one frozen per step: Newton contracts by ~1e-2 per iteration).
3. **The periodic orbit** of the *nonlinear* collocation equations (all N steps closed by
   y_N = y_0) by Newton with those matrices: four iterations from the rigid motion.
   Exact to the collocation error of the grid; no linearisation.
4. **The deviation** e = y - ȳ from the orbit (a start transient) is integrated by the same
   Newton on the collocation equations, from the linear predictor (S_k - 1) e; its first
   correction measures the linearisation's error. When that stays below one tolerance
   unit for three grid steps, e is propagated linearly, e_{k+1} = R_k e_k with R_k the
   last stage block of M_k⁻¹ (1 ⊗ I): one 20 x 20 matrix-vector product per grid step.
5. **Between grid points** (communication points anywhere) the state is the collocation
   polynomials of the orbit and of the deviation (stage order 3).
6. **With the pressure input** (its values are not known ahead, so no orbit of its own):
   fixed-size Radau IIA steps with tabulated Newton matrices (:class:`StepTable`, §6.6), and
   the response linearised around the ideal cycle's orbit (:class:`InputResponse`, §6.7),
   checked against those exact steps.

Only the speed-driven flexible model with a fixed housing, a constant speed and a compiled
pressure source of the crank angle qualifies; the solver falls back to the adaptive Radau
(from the current state) whenever an input leaves that case, and rebuilds the orbit when the
speed changes to another constant.

This module holds the solver's data structures (the orbit, the step tables, the input
response, the stepper state); the solvers that step with them are
:class:`~compressor_dynamics.solvers.grid.GridSolver` (a pressure source) and
:class:`~compressor_dynamics.solvers.pressure_input.PressureInputSolver` (the pressure input).
"""

from __future__ import annotations

import copy
import math
import os
import threading

import numpy as np

from . import kernels
from .flexible import FREE, I_PHI, NQ
from .kinematics import slider_crank
from .solvers.base import SolverCounters
from .stepping import _A, _C

A_RADAU, C_RADAU = _A, _C  # Radau IIA's collocation matrix and nodes (stepping.py's)
FIDX = np.concatenate([FREE, NQ + FREE])  # the free states (all but φ and φ')
NF = FIDX.size
# Lagrange basis on the nodes (0, c1, c2, c3) as polynomial coefficients: L_j(τ) = Σ_p LAG[j, p] τ^p
_NODES = np.concatenate([[0.0], C_RADAU])
LAG = np.linalg.inv(np.vander(_NODES, 4, increasing=True)).T


TWO_PI = 2 * math.pi


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


# Threads for the tables' batch kernels (_rows; 1: called directly, no threads). Each row of a
# batch is computed alone (its numbers do not depend on the split: tests/test_periodic.py);
# numba's parallel=True is not used: its default threading layer aborts when it is entered
# from several host threads at once, as a co-simulation master may do.
_THREADS = min(2, _cores())
_MIN_ROWS = 16  # smaller batches are called directly


def _private(md):
    """A copy of the model data ``md`` for another thread: every array copied (the kernels write
    its constants, the block motion's scratch rows and the workspace ``ws``)."""
    return type(md)(*(x.copy() if isinstance(x, np.ndarray) else tuple(a.copy() for a in x) if isinstance(x, tuple) else x
                      for x in md))


def _rows(kernel, args, rows, md=None):
    """``kernel(*args)`` over its rows in contiguous chunks, one per thread (_THREADS), joined
    before returning: the arguments at the positions ``rows`` are indexed by row (sliced), the
    one at ``md`` (the model data) is private to each thread (:func:`_private`; the calling
    thread takes the last chunk with ``md`` itself, so that it is left as by one call)."""
    n = args[rows[0]].shape[0]
    nt = min(_THREADS, n // _MIN_ROWS)
    if nt <= 1:
        kernel(*args)
        return
    edges = [n * i // nt for i in range(nt + 1)]

    def chunk(i, private):
        a = list(args)
        for r in rows:
            a[r] = args[r][edges[i]:edges[i + 1]]
        if private and md is not None:
            a[md] = _private(args[md])
        return a

    errors = []

    def run(a):
        try:
            kernel(*a)
        except BaseException as exc:  # pragma: no cover - re-raised below
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(chunk(i, True),), daemon=True) for i in range(nt - 1)]
    for t in threads:
        t.start()
    try:
        kernel(*chunk(nt - 1, False))
    finally:
        for t in threads:
            t.join()
    if errors:
        raise errors[0]


class OrbitDidNotConverge(RuntimeError):
    pass


def _grid(n: int, breakpoints, first: float = 1 / 16, growth: float = 2.0) -> np.ndarray:
    """About n + 1 grid angles over one revolution with every breakpoint on a grid point.

    The pressure sources' kinks (valve events, dead centres) are breakpoints: a collocation
    step across a kink loses its order, a step that ends on it does not. A kink also sets the
    faster bearing modes ringing, which a full-size step cannot follow inside itself, so the
    steps after a breakpoint start at ``first`` of the uniform size 2π/n and grow by
    ``growth`` per step (derivation §6.2)."""
    b = np.unique(np.mod(np.asarray(breakpoints, dtype=float), TWO_PI))
    if b.size == 0:
        return np.linspace(0.0, TWO_PI, n + 1)
    edges = np.concatenate([b, [b[0] + TWO_PI]])
    keep = np.diff(edges) > 1e-6
    edges = np.concatenate([edges[:-1][keep], [edges[-1]]])
    u = TWO_PI / n
    parts = []
    for a, c in zip(edges[:-1], edges[1:]):
        sizes, s = [], first * u
        while sum(sizes) < (c - a) * (1 - 1e-9):
            sizes.append(min(u, s, (c - a) - sum(sizes)))
            s *= growth
        sizes = np.array(sizes)
        if sizes.size > 1 and sizes[-1] < 0.5 * min(u, sizes[-2]):  # no sliver at the end
            sizes[-2] += sizes[-1]
            sizes = sizes[:-1]
        parts.append(a + np.concatenate([[0.0], np.cumsum(sizes)[:-1]]))
    return np.concatenate(parts + [[edges[-1]]])


def _subdivide(phi, m) -> np.ndarray:
    """The grid ``phi`` with step k split into ``m[k]`` equal steps."""
    parts = [phi[k] + (phi[k + 1] - phi[k]) * np.arange(m[k]) / m[k] for k in range(phi.size - 1)]
    return np.concatenate(parts + [phi[-1:]])


def _refines(phi, base) -> bool:
    """Whether ``phi`` is a grid over the revolution of ``base`` with each of its points."""
    phi = np.asarray(phi, dtype=float)
    return (phi.ndim == 1 and phi.size >= base.size and bool(np.all(np.diff(phi) > 0))
            and phi[0] == base[0] and phi[-1] == base[-1] and bool(np.all(np.isin(base, phi))))


def _rigid(params, phi, omega):
    """Full states y = (q, q') of the rigid mechanism at crank angles ``phi`` (K,) -> (K, 22)."""
    phi = np.asarray(phi, dtype=float)
    k = slider_crank(params, phi, omega, 0.0)
    y = np.zeros(phi.shape + (2 * NQ,))
    y[:, I_PHI] = phi
    y[:, NQ + I_PHI] = omega
    y[:, 5], y[:, NQ + 5] = k.beta, k.beta_d
    y[:, 6], y[:, NQ + 6] = k.x, k.x_d
    y[:, 7], y[:, 8] = params.cylinder.offset, params.cylinder.height
    return y


def _stage_jacobians(params, md, omega, atol, phi, stage_phi, states=None):
    """Free-state Jacobians at the rigid states of the grid angles ``phi`` (one revolution,
    phi[-1] = phi[0] + 2π) -- or at ``states`` (phi.size, 22), the orbit's with a film law --,
    and their linear interpolation in φ to ``stage_phi`` (N, 3):
    (Jg (N+1, NF, NF), k, w), J_kj = (1 - w_kj) Jg[k_kj] + w_kj Jg[k_kj + 1] (:func:`_lerp`).

    One Jacobian per grid point instead of per stage: Newton's contraction stays ~1e-2, at a
    third of the cost (the deflections are µm: with the linear law J at the rigid state is what
    Newton needs; a film's stiffness depends on where the journal runs, so there the orbit's)."""
    Jg = np.empty((phi.size, NF, NF))
    Y = _rigid(params, phi, omega) if states is None else np.ascontiguousarray(states, dtype=float)
    _rows(kernels.rigid_jacobians, (Y, phi / omega, md, np.asarray(atol, dtype=float),
                                      FIDX.astype(np.int64), Jg), (0, 1, 5), md=2)
    return (Jg, *_stage_weights(phi, stage_phi))


def _stage_weights(phi, stage_phi):
    """(k, w): each stage angle's grid interval and its place in it, for the linear interpolation
    of the grid's Jacobians (:func:`_lerp`)."""
    n = phi.size - 1
    x = np.mod(stage_phi - phi[0], TWO_PI) + phi[0]
    k = np.clip(np.searchsorted(phi, x, side="right") - 1, 0, n - 1)
    return k, (x - phi[k]) / (phi[k + 1] - phi[k])


def _lerp(Jg, k, w):
    """(1 - w) Jg[k] + w Jg[k + 1] for w (..., 1, 1): the interpolation kernels.newton_inverses
    does in place (this is its reference; the same roundings), in the gathered copies."""
    J = Jg[k]
    J *= 1 - w
    J1 = Jg[k + 1]
    J1 *= w
    J += J1
    return J


def _newton_inverse(jac, h):
    """M_k⁻¹ for M_k = I - h_k (A ⊗ I) diag(J_k1, J_k2, J_k3), all k, (N, 3NF, 3NF), with the
    stage Jacobians ``jac`` = (Jg, k, w) interpolated from the grid's (:func:`_stage_jacobians`)
    as they are used: compiled (kernels.newton_inverses, faster than the formula, with no
    (N, 3, NF, NF) array of them); :func:`_newton_inverse_reference` is the formula."""
    Jg, k, w = jac
    Minv = np.empty((k.shape[0], 3 * NF, 3 * NF))
    _rows(kernels.newton_inverses, (np.ascontiguousarray(Jg), np.ascontiguousarray(k, dtype=np.int64),
                                      np.ascontiguousarray(w, dtype=float), np.ascontiguousarray(h, dtype=float),
                                      A_RADAU, Minv), (1, 2, 3, 5))
    return Minv


def _newton_inverse_reference(J, h):
    """M_k⁻¹ for M_k = I - h_k (A ⊗ I) diag(J_k1, J_k2, J_k3), all k at once, (N, 3NF, 3NF).

    With y = (q, q') each J = [[0, I], [Aq, Av]]; in the (X, V) = (q-, q'-parts of all
    stages) ordering M = [[I, -hP], [-hP Dq, I - hP Dv]] with P = A ⊗ I, D = diag over the
    stages, whose inverse needs only the 3m x 3m Schur complement Σ = I - hP Dv - h²P Dq P
    (m = NF/2): M⁻¹ = [[I + h²P Σ⁻¹ P Dq, hP Σ⁻¹], [h Σ⁻¹ P Dq, Σ⁻¹]] (block inverse with the
    Schur complement of the identity block), 8x fewer flops than inverting 3NF x 3NF."""
    N = J.shape[0]
    m = NF // 2
    Aq = J[:, :, m:, :m]  # (N, 3, m, m): stage j's block
    Av = J[:, :, m:, m:]
    hh = h[:, None, None, None, None]
    a = A_RADAU
    # the 3 x 3 block structure of P = A ⊗ I makes P Dv, P Dq P and P X block combinations
    # (no full products): blocks (k, i, ·, j, ·)
    eye = np.einsum("ij,ab->iajb", np.eye(3), np.eye(m))
    sig = eye - hh * np.einsum("ij,kjab->kiajb", a, Av) - hh * hh * np.einsum("il,lj,klab->kiajb", a, a, Aq)
    Si = np.linalg.inv(sig.reshape(N, 3 * m, 3 * m))
    PDq = np.einsum("ij,kjab->kiajb", a, Aq).reshape(N, 3 * m, 3 * m)
    VX = (hh * (Si @ PDq).reshape(N, 3, m, 3, m))
    Si5 = Si.reshape(N, 3, m, 3, m)
    XV = hh * np.einsum("il,klajb->kiajb", a, Si5)
    XX = eye + hh * np.einsum("il,klajb->kiajb", a, VX)
    # back to the stage-major ordering [stage i][q (m), q' (m)]
    Minv = np.empty((N, 3, 2, m, 3, 2, m))
    Minv[:, :, 0, :, :, 0, :] = XX
    Minv[:, :, 0, :, :, 1, :] = XV
    Minv[:, :, 1, :, :, 0, :] = VX
    Minv[:, :, 1, :, :, 1, :] = Si5
    Minv = Minv.reshape(N, 3 * NF, 3 * NF)
    return Minv


class PeriodicOrbit:
    """Tables and orbit for one (model data, speed, grid).

    ``md`` is the compiled model data of the speed-driven model with the pressure source;
    ``atol`` the per-state absolute tolerances (Jacobian step sizes, convergence scale).

    ``guess``: for nonlinear bearing laws (a film), a callable giving states near the orbit at
    increasing crank angles over one revolution (K,) -> (K, 22) (the Simulator's: the adaptive
    Radau's revolution after a quarter revolution from the start; the stage states matter: from
    the grid states interpolated linearly to the stages the orbit's Newton diverges). The tables
    are then built at the orbit, not the rigid state (derivation §6.8): the orbit's Newton with
    matrices from the Jacobians at the guess's grid and stage states (:meth:`_tabulate_stages`;
    rebuilt at the iterate after six iterations, at most ``max_tables`` times), then the run's
    tables from the Jacobians at the orbit's grid points (those a stored orbit is given) and
    its Newton once more: the orbit must not move (first correction below 10 atol units).

    ``refine``: with ``guess``, split the grid steps whose collocation polynomials' defect
    (:meth:`_defects`, atol units) exceeds ``refine`` into up to 4 (the defect falls as the 4th
    power of the step) and solve the orbit again on that grid from this one (derivation §6.8);
    where that Newton fails the base grid's orbit is kept and ``refine_failure`` says why.

    ``start``: (Y, Z) of an orbit found before (the Simulator's disk cache of film orbits): the
    tables at Y, the orbit's Newton from it, which must converge in a few iterations with its
    first correction below 10 atol units (else OrbitDidNotConverge: the caller computes it anew);
    (Y, Z, J) with the Jacobians at its grid points, (Y, Z, J, phi) with its (refined) grid.
    """

    refine_failure = None  # (why the grid was not refined, where its Newton failed)

    def __init__(self, params, md, omega: float, atol, n_grid: int = 72, breakpoints=(), tol: float = 1.0, max_iter: int = 15,
                 guess=None, max_tables: int = 5, start=None, refine=None):
        if not (omega > 0 and math.isfinite(omega)):
            raise ValueError(f"the periodic solver needs a positive constant speed, got {omega!r} rad/s")
        if n_grid < 8:
            raise ValueError(f"n_grid must be >= 8, got {n_grid}")
        self.omega = float(omega)
        self.md = md
        atol = np.asarray(atol, dtype=float)
        self._scale = atol[FIDX]
        base = _grid(int(n_grid), breakpoints)  # (N+1,) grid angles over one revolution
        if start is not None:
            Y0, Z0, *tables = (np.array(a, dtype=float) for a in start)
            # (a film orbit's grid is stored with it: the base grid refined where it needed)
            self._set_grid(tables[1] if len(tables) > 1 and _refines(tables[1], base) else base)
            N = self.n
            if Y0.shape != (N + 1, 2 * NQ) or Z0.shape != (N, 3, NF):
                raise OrbitDidNotConverge("the stored orbit has another grid")
            if tables and tables[0].shape == (N + 1, NF, NF) and np.all(np.isfinite(tables[0])):
                # (the grid's Jacobians stored with it: the Newton matrices without the Jacobians' cost)
                self._set_tables((np.ascontiguousarray(tables[0]), *_stage_weights(self.phi, self.phi_stage)))
            else:
                self._tabulate(params, atol, Y0)
            self.iterations, first = self._solve_orbit(params, tol, 4, Y0, np.ascontiguousarray(Z0), first=True)
            if not first < 10 * tol:
                raise OrbitDidNotConverge(f"the stored orbit is {first:.3g} atol units off")
            self.tables = 1
        elif guess is None:
            self._set_grid(base)
            self._tabulate(params, atol, None)
            self.iterations = self._solve_orbit(params, tol, max_iter)
            self.tables = 1
        else:
            self._set_grid(base)
            self.iterations = self.tables = 0
            self._from_guess(params, atol, guess, tol, max_iter, max_tables)
            if refine is not None:
                m = np.minimum(np.ceil((self._defects() / refine) ** 0.25), 4).astype(np.int64)
                if m.max() > 1:  # the steps whose collocation polynomials are too coarse: split
                    coarse = copy.copy(self)  # (its arrays are replaced below, not changed)
                    self._set_grid(_subdivide(self.phi, m))
                    try:
                        self._from_guess(params, atol, coarse.states, tol, max_iter, max_tables)
                    except OrbitDidNotConverge as exc:
                        # (far from the paper's point, e.g. a slow shaft with the journals at their
                        # walls: the coarse polynomials too far off for the refined grid's Newton)
                        # the orbit of the base grid, less accurate between its grid points
                        counts = self.iterations, self.tables
                        self.__dict__.update(coarse.__dict__)
                        self.iterations, self.tables = counts
                        self.refine_failure = f"{int((m > 1).sum())} steps to split: {exc}"
            # the run's tables (those a stored orbit is given): from the Jacobians at the orbit's
            # grid points; the orbit must stay where they were made
            self.tables += 1
            self._tabulate(params, atol, self.Y)
            it, first = self._solve_orbit(params, tol, 4, self.Y.copy(), self.Z.copy(), first=True)
            self.iterations += it
            if not first < 10 * tol:
                raise OrbitDidNotConverge(f"the periodic orbit moved by {first:.3g} atol units when its tables were "
                                          f"built at it (a film law far from its orbit)")
        rigid = _rigid(params, self.phi[:self.n], omega)[:, FIDX]
        self.deflection_scale = np.max(np.abs(self.Y[:self.n, FIDX] - rigid) / self._scale)

    # ---------------------------------------------------------------------------------
    def _set_grid(self, phi):
        """The grid angles ``phi`` (N+1,) over one revolution, their steps and stage angles."""
        self.phi = np.ascontiguousarray(phi, dtype=float)
        self.n = N = self.phi.size - 1
        self.dphi = np.diff(self.phi)
        self.h = self.dphi / self.omega
        self.phi_stage = self.phi[:N, None] + self.dphi[:, None] * C_RADAU[None, :]  # (N, 3) stage angles

    def _from_guess(self, params, atol, guess, tol, max_iter, max_tables):
        """The orbit's Newton from ``guess`` (its states at the grid and stage angles) with matrices
        from the Jacobians at the iterate's stage states (derivation §6.8), rebuilt at the iterate
        after six iterations, at most ``max_tables`` times; adds to ``iterations`` and ``tables``."""
        N = self.n
        # the guess at the grid and stage angles, in crank-angle order
        ang = np.concatenate([self.phi, self.phi_stage.ravel()])
        order = np.argsort(ang, kind="stable")
        got = np.empty((ang.size, 2 * NQ))
        got[order] = guess(ang[order])
        Yg, stages = got[:N + 1], got[N + 1:].reshape(N, 3, 2 * NQ)
        # periodic from the start: the Newton's closure keeps y_N - y_0 as it finds it (the
        # rigid start has it 0), so the guess's own mismatch after its revolution must go
        Yg[N, FIDX] = Yg[0, FIDX]
        Z0 = np.ascontiguousarray(stages[:, :, FIDX] - Yg[:N, None, FIDX])
        for t in range(1, max_tables + 1):
            # matrices from the Jacobians at the iterate's stages: a film's Jacobian changes
            # within a step, the grid's interpolated to the stages contract at ~0.7 per
            # iteration near the wall (measured), these at ~0.05; six iterations with each
            # but the last (a far guess: then rebuilt at the iterate)
            self.tables += 1
            self._tabulate_stages(params, atol, Yg, Z0)
            last = t == max_tables
            it = self._solve_orbit(params, tol, max_iter if last else 6, Yg.copy(), Z0.copy(), partial=not last)
            self.iterations += abs(it)
            if it > 0:
                return
            Yg, Z0 = self.Y.copy(), self.Z.copy()

    def _defects(self) -> np.ndarray:
        """Per grid step, the largest defect h |u'(τ) - f(u(τ))| of its collocation polynomial u
        at τ = 0.07, 0.4, 0.82 (between its nodes 0, c1, c2, 1, where it is 0), in atol units:
        the accuracy of the orbit between its grid points (derivation §6.8; the outputs there)."""
        tau = np.array([0.07, 0.4, 0.82])
        L = np.stack([tau ** p for p in range(4)], axis=1) @ LAG.T  # (3, 4): values
        dL = np.stack([p * tau ** max(p - 1, 0) for p in range(4)], axis=1) @ LAG.T  # derivatives in τ
        N = self.n
        Y = np.repeat(self.Y[:N, None, :], tau.size, axis=1)  # (N, 3, 22): u(τ_i) of every step
        Y[:, :, FIDX] += np.einsum("ij,kjf->kif", L[:, 1:], self.Z)
        Y[:, :, I_PHI] = self.phi[:N, None] + tau[None, :] * self.dphi[:, None]
        Y = Y.reshape(-1, 2 * NQ)
        F = np.empty_like(Y)
        for r in range(Y.shape[0]):
            kernels.flex_rhs(Y[r, I_PHI] / self.omega, Y[r], self.md, F[r])
        dU = np.einsum("ij,kjf->kif", dL[:, 1:], self.Z)  # h u'(τ_i)
        d = np.abs(dU - self.h[:, None, None] * F[:, FIDX].reshape(N, tau.size, NF)) / self._scale
        return d.max(axis=(1, 2))

    # ---------------------------------------------------------------------------------
    def _stage_residual(self, Yg, Z):
        """G_k = Z_k - h (A ⊗ I) F(y_k + Z_k) for all k; F's free components. (N, 3NF)."""
        G = np.empty((self.n, 3 * NF))
        tab = (self.phi, Yg, Z, self.S, self.Minv, self.h, self.phi_stage, FIDX.astype(np.int64), A_RADAU, LAG, self.omega)
        kernels.grid_residuals(Yg, Z, tab, self.md, G)
        return G

    def _tabulate(self, params, atol, states):
        """Newton matrices M_k⁻¹, S_k and R_k from the Jacobians at ``states`` (None: the rigid ones)."""
        self._set_tables(_stage_jacobians(params, self.md, self.omega, atol, self.phi, self.phi_stage, states))

    def _tabulate_stages(self, params, atol, Yg, Z):
        """Newton matrices from the Jacobians at the grid states ``Yg`` and at the first two stage
        states y_k + Z_k1, y_k + Z_k2 of every step (the third stage ends the step: c_3 = 1, the
        next grid state's). Rows of the Jacobians: the N + 1 grid points, then the steps' two
        stages; each stage takes its own exactly (weights 0 and 1 of :func:`_lerp`)."""
        N = self.n
        st = Yg[:N, None, :].repeat(2, axis=1)
        st[:, :, FIDX] += Z[:, :2]
        st[:, :, I_PHI] = self.phi_stage[:, :2]
        Ys = np.ascontiguousarray(np.concatenate([Yg, st.reshape(2 * N, -1)]))
        T = np.concatenate([self.phi, self.phi_stage[:, :2].ravel()]) / self.omega
        J = np.empty((Ys.shape[0], NF, NF))
        _rows(kernels.rigid_jacobians, (Ys, T, self.md, np.asarray(atol, dtype=float), FIDX.astype(np.int64), J),
              (0, 1, 5), md=2)
        first = N + 1 + 2 * np.arange(N)  # each step's first stage row
        k = np.stack([first, first, np.arange(N)], axis=1)  # stage 2: row first + 1 at weight 1
        w = np.zeros((N, 3))
        w[:, 1:] = 1.0
        self._set_tables((J, k, w))
        self.jacobians = J[:N + 1]

    def _set_tables(self, jac):
        """From the grid's Jacobians ``jac`` = (Jg, k, w) (:func:`_stage_jacobians`): the Newton
        matrices' inverses M_k⁻¹ (N, 3NF, 3NF) and the S_k and R_k they give; ``jacobians`` keeps
        Jg (the disk cache stores it with the orbit)."""
        N = self.n
        self.jacobians = jac[0]
        self.Minv = _newton_inverse(jac, self.h)
        S = self.Minv @ np.tile(np.eye(NF), (3, 1))  # (N, 3NF, NF): stage values of e per e_k
        self.S = np.ascontiguousarray(S.reshape(N, 3, NF, NF))
        self.R = np.ascontiguousarray(self.S[:, 2])
        self.__dict__.pop("_table", None)

    def _solve_orbit(self, params, tol, max_iter, Yg=None, Z=None, first=False, partial=False):
        """The orbit's Newton from the grid states ``Yg`` and stage values ``Z`` (default: the rigid
        motion); its iterations (and with ``first`` the size of its first correction). ``partial``:
        where it has not converged in ``max_iter`` iterations (but not diverged), keep the iterate
        (Y, Z) and return -its iterations instead of raising."""
        N = self.n
        if Yg is None:
            Yg = _rigid(params, self.phi, self.omega)  # grid states, Yg[N] = Yg[0] shifted by 2π
            stages = _rigid(params, self.phi_stage.ravel(), self.omega).reshape(N, 3, 2 * NQ)
            Z = stages[:, :, FIDX] - Yg[:N, None, FIDX]
        first_corr = None
        R = self.R
        # monodromy of the deviation: e_N = Φ e_0
        Phi = np.eye(NF)
        for k in range(N):
            Phi = R[k] @ Phi
        inv_periodic = np.linalg.inv(np.eye(NF) - Phi)  # closes the sweep: Δy_0 = (I - Φ)⁻¹ g
        Z = np.ascontiguousarray(Z)
        fidx = FIDX.astype(np.int64)
        for it in range(1, max_iter + 1):
            # Δy_{k+1} = R_k Δy_k + d_k, d_k = -[M⁻¹G]_end + (y_k + Z_end - y_{k+1}), closed
            # periodically; ΔZ_k = -M⁻¹G + (S_k - 1⊗I) Δy_k (in place, compiled)
            err = kernels.orbit_newton_update(self._stage_residual(Yg, Z), self.Minv, self.S, inv_periodic, Yg, Z,
                                                fidx, self._scale)
            if first_corr is None:
                first_corr = err
            if err < tol:
                break
            if not err < 1e30:  # diverging (or NaN): no point in going on
                raise OrbitDidNotConverge(f"the periodic orbit's Newton iteration diverged (correction {err:.3g} "
                                          f"atol units at iteration {it})")
        else:
            if not partial:
                raise OrbitDidNotConverge(f"the periodic orbit did not converge in {max_iter} Newton iterations (last correction {err:.3g} atol units)")
            it = -max_iter
        # consistency: y_{k+1} = y_k + Z_k,end exactly for the stored orbit
        Yg[1:, FIDX] = Yg[:N, FIDX] + Z[:, 2]
        self.Y = Yg  # (N+1, 22)
        self.Z = Z  # (N, 3, NF)
        return (it, first_corr) if first else it

    # ---------------------------------------------------------------------------------
    def grid_index(self, phi: float) -> tuple[int, float]:
        """(K, τ): φ lies in grid step K (absolute: revolution · N + step) at fraction τ in [0, 1)."""
        x = phi - self.phi[0]
        rev = math.floor(x / TWO_PI)
        x -= rev * TWO_PI
        k = int(np.searchsorted(self.phi, self.phi[0] + x, side="right")) - 1
        k = min(max(k, 0), self.n - 1)
        tau = (self.phi[0] + x - self.phi[k]) / self.dphi[k]
        if tau > 1.0 - 1e-12:  # on the next grid point (rounding)
            k, tau = k + 1, 0.0
        return rev * self.n + k, min(max(tau, 0.0), 1.0)

    def grid_angle(self, K: int) -> float:
        """Crank angle of absolute grid point K."""
        rev, k = divmod(K, self.n)
        return self.phi[k] + rev * TWO_PI

    @property
    def table(self) -> tuple:
        """The arrays the compiled grid stepper takes (kernels.periodic_advance)."""
        tab = self.__dict__.get("_table")
        if tab is None:
            tab = (self.phi, self.Y, self.Z, self.S, self.Minv, self.h, self.phi_stage, FIDX.astype(np.int64),
                   A_RADAU, np.ascontiguousarray(LAG), self.omega)
            self._table = tab
        return tab

    def states(self, phis) -> np.ndarray:
        """The orbit's full states at crank angles ``phis`` (K,) -> (K, 22) (collocation
        polynomials; :meth:`orbit_state` at each, vectorised)."""
        phis = np.ravel(np.asarray(phis, dtype=float))
        x = np.mod(phis - self.phi[0], TWO_PI) + self.phi[0]
        k = np.clip(np.searchsorted(self.phi, x, side="right") - 1, 0, self.n - 1)
        tau = np.clip((x - self.phi[k]) / self.dphi[k], 0.0, 1.0)
        L = np.stack([tau ** p for p in range(4)], axis=1) @ LAG.T  # (K, 4)
        y = self.Y[k].copy()
        y[:, FIDX] += np.einsum("ki,kij->kj", L[:, 1:], self.Z[k])
        y[:, I_PHI] = phis
        y[:, NQ + I_PHI] = self.omega
        return y

    def orbit_state(self, phi: float) -> np.ndarray:
        """The orbit's full state at crank angle ``phi`` (collocation polynomial)."""
        K, tau = self.grid_index(phi)
        kk = K % self.n
        L = LAG @ tau ** np.arange(4)
        y = self.Y[kk].copy()
        y[FIDX] += L[1:] @ self.Z[kk]
        y[I_PHI] = phi
        y[NQ + I_PHI] = self.omega
        return y


class PeriodicStepperState:
    """The periodic solver's whole memory; ``copy()`` is exact. (With the pressure input:
    ``yg`` the state at t, ``Z`` the last step's stage values, ``hsub`` its size.)

    Either on the grid (``radau`` None): the grid point K, the deviation e there, the stage
    values of step K (Newton phase), the phase; or off it (``radau``: the adaptive Radau's
    state, used from a start or a speed change up to the next grid point, and for every
    case the grid does not cover). ``t_ref``/``phi_ref``: φ(t) = φ_ref + Ω (t - t_ref).
    """

    def __init__(self, t: float, y, omega: float, radau=None):
        self._t = float(t)
        self.yg = np.array(y, dtype=float)  # the state at t while on the grid
        self.omega = float(omega)
        # the speed it started at: with the pressure input its tables are built at its first
        # held step, other speeds' once they have held a while (solvers.pressure_input.PressureInputSolver.advance)
        self.omega_start = self.omega
        self.radau = radau
        self.ist = np.zeros(kernels.IST_N, dtype=np.int64)  # slots kernels.IST_*
        self.e = np.zeros(NF)
        self.Z = np.zeros((3, NF))
        self.t_ref = self._t
        self.phi_ref = float(self.yg[I_PHI])
        self.hsub = 0.0
        self.theta = np.zeros(1)  # grid and table Newton: the last measured contraction
        # the pressure input's linear response (InputResponse): kernels.LN_* and the
        # largest deviation checked [tolerance units]; e is then the deviation from its orbit
        self.lin = np.zeros(kernels.LN_N, dtype=np.int64)
        self.lok = np.zeros(1)

    @property
    def t(self) -> float:
        return self.radau.t if self.radau is not None else self._t

    @property
    def y(self) -> np.ndarray:
        return self.radau.y if self.radau is not None else self.yg

    @property
    def counters(self):
        """Grid steps, Newton steps and their rhs calls (+ the adaptive Radau's counters)."""
        return SolverCounters(
            solver="periodic", grid_steps=int(self.ist[kernels.IST_GRID_STEPS]), newton_steps=int(self.ist[kernels.IST_NEWTON_STEPS]), rhs_calls=int(self.ist[kernels.IST_RHS_CALLS]),
            linear=bool(self.ist[kernels.IST_LINEAR]), radau=None if self.radau is None else self.radau.counters,
            input_linear_steps=int(self.lin[kernels.LN_STEPS]), input_checks=int(self.lin[kernels.LN_CHECKS]),
            input_failed_checks=int(self.lin[kernels.LN_FAILS]))

    def copy(self) -> "PeriodicStepperState":
        new = PeriodicStepperState.__new__(PeriodicStepperState)
        new.__dict__.update(self.__dict__)
        for k in ("yg", "ist", "e", "Z", "theta", "lin", "lok"):
            new.__dict__[k] = self.__dict__[k].copy()
        new.radau = None if self.radau is None else self.radau.copy()
        return new

    def copy_for_linear_step(self) -> "PeriodicStepperState":
        """A copy for kernels.linear_input_advance, which writes only yg, e, lin and lok:
        those are copied, the others (ist, Z, theta) shared. Every other path that writes
        the state's arrays works on a full :meth:`copy` first
        (solvers.pressure_input.PressureInputSolver.advance), so a shared array is never
        written through either state."""
        new = PeriodicStepperState.__new__(PeriodicStepperState)
        d = new.__dict__
        d.update(self.__dict__)
        for k in ("yg", "e", "lin", "lok"):
            d[k] = self.__dict__[k].copy()
        return new

    def __deepcopy__(self, memo):
        return self.copy()

    def forget_history(self) -> None:
        if self.radau is not None:
            self.radau.forget_history()


def _newton_tab(Minv, dphi, omega):
    """The exact table steps' argument (kernels.table_advance_out): the Newton matrices of
    the start angles 2π j / N (spacing dphi) at the speed omega."""
    return (Minv, dphi, omega, FIDX.astype(np.int64), A_RADAU, np.ascontiguousarray(LAG))


class StepTable:
    """Newton matrices for Radau IIA steps of one size ``h`` starting anywhere on the crank
    circle at a constant speed: the periodic solver's form for the pressure *input*, whose
    values are not known ahead, so no orbit (derivation §6.6).

    Start angles 2π j / N, N so that their spacing is at most the step's angle: a step uses
    the matrix of the nearest start (at most half a step away; Newton contracts by ~1e-2).
    Jacobians at the rigid state at those angles, interpolated to the stages, with the gas
    pressure at the shell pressure (the table must not depend on when it was built).
    """

    def __init__(self, params, md, omega: float, atol, h: float, orbit=None):
        self.omega, self.h = float(omega), float(h)
        step = self.omega * self.h
        self.n = N = max(72, int(math.ceil(TWO_PI / step)))
        self.dphi = TWO_PI / N
        phi = self.dphi * np.arange(N + 1)
        # a film law: the Jacobians at a reference orbit's states (``orbit``, the ideal cycle's),
        # where its journals run, instead of the rigid state (derivation §6.8)
        states = None if orbit is None else orbit.states(phi)
        if states is not None:
            states[:, I_PHI] = phi  # (orbit.states wraps nothing: the angles as asked)
        jac = _stage_jacobians(params, md, omega, atol, phi, phi[:N, None] + step * C_RADAU[None, :], states)
        self.Minv = _newton_inverse(jac, np.full(N, self.h))
        self._scale = np.asarray(atol, dtype=float)[FIDX]
        self.table = _newton_tab(self.Minv, self.dphi, self.omega)


# The kink corrections' nodes: a step's start in steps from the kink, -1 (the step ends on it)
# to 1 (it starts a step after it); finer where the kink crosses the stages (-c_2, -c_1), where
# the defect has kinks of its own (linear interpolation: 3.9 tolerance units off at most,
# measured against 4000 nodes; 16 with half as many)
_KINK_BREAKS = (-1.0, -float(C_RADAU[1]), -float(C_RADAU[0]), 0.0, 1.0)
_KINK_NODES = np.concatenate([np.linspace(a, b, max(2, int(round(64 * (b - a)))), endpoint=False)
                              for a, b in zip(_KINK_BREAKS[:-1], _KINK_BREAKS[1:])] + [[1.0]])


class InputResponse:
    """The response to the pressure input linearised around the periodic orbit of a
    reference cycle, for Radau IIA steps of one size ``h`` at a constant speed (derivation §6.7).

    The deviation e = y - ȳ from the orbit ȳ of the reference pressure p̄(φ) obeys, to first
    order, e' = J(t) e + b(t) δp with δp = p - p̄ the input's deviation. One Radau IIA step of
    that linear equation from e_k gives the stage values S e_k + T δp_s (δp at the three
    stages) with S = M⁻¹ (1 ⊗ I), T = M⁻¹ h (A ⊗ I) diag(b_i), M = I - h (A ⊗ I) diag(J_i), the
    Jacobians and b = ∂f/∂p at the orbit's stage states with its own pressure. S and T are
    tabulated at N start angles and interpolated linearly (spacing at most one step: at half
    a step the outputs move by 3e-8 of the force scale, at two steps by 1.3e-5); the
    outputs likewise: the orbit's own at the grid's collocation nodes (its dense output's
    polynomial), C = ∂g/∂y and D = ∂g/∂p (on the table's angles, from the Jacobians' model
    evaluations; interpolated at the step's end). A step then costs two small
    matrix-vector products, no evaluation of the model; the exact model checks it
    (kernels.linear_input_check) at regular intervals and whenever the deviation grows. A
    step that starts within a step of a kink of the reference cycle (``breakpoints``) also
    subtracts the orbit's own one-step defect there (:meth:`_kink_defects`).
    Its M⁻¹ are the Newton matrices of the exact steps at this speed and step size
    (``table``, as :class:`StepTable`'s, at the same start angles; from the orbit's
    Jacobians instead of the rigid state's).
    """

    def __init__(self, orbit: PeriodicOrbit, ref_spec, md_in, atol, h: float, vol, clear, n_out: int, i_angle: int,
                 check_every: int = 32, breakpoints=()):
        omega = orbit.omega
        self.omega, self.h = omega, float(h)
        step = omega * self.h
        self.n = N = max(72, int(math.ceil(TWO_PI / step)))  # (StepTable's angles)
        self.dphi = TWO_PI / N
        phi = self.dphi * np.arange(N)
        kind, consts, _, _ = ref_spec
        if kind != kernels.SRC_CYCLE:
            raise ValueError("the input response needs the ideal cycle as its reference")
        self.cons = np.asarray(consts, dtype=float)
        fidx = FIDX.astype(np.int64)
        atol = np.asarray(atol, dtype=float)
        # the orbit's stage states of the steps from each start angle; b there, J on the
        # table's angles interpolated to them (as _stage_jacobians, a third of the Jacobians),
        # by forward differences: the hybrid Jacobian's small terms (fine for Newton) would put
        # 8e-4 into S, 5e-6 with these (tests/test_periodic.py)
        stage_phi = (phi[:, None] + step * C_RADAU[None, :]).ravel()
        Ys = orbit.states(stage_phi)
        grid = self.dphi * np.arange(N + 1)
        dp = 1e4  # f and g are linear in p: the difference is exact up to rounding
        # the tables are written straight into the packed array the kernels take (views of it;
        # a concatenation after the build would copy the whole table once more)
        Ng = orbit.n
        self._scale = atol[FIDX]
        kinks = np.unique(np.mod(np.asarray(breakpoints, dtype=float), TWO_PI))
        self._layout(N, Ng, n_out, orbit, check_every, i_angle, kinks.size)
        # J and, from the same evaluations, the outputs' C = ∂g/∂y and D = ∂g/∂p on the table's
        # angles (the outputs are near-linear in the µm deflections; the kernel interpolates C
        # and D at a step's end angle); the grid's end (2π) for J's interpolation only
        Jg = np.empty((N + 1, NF, NF))
        Yg, Pg = orbit.states(grid), self._pbar(grid)
        _rows(kernels.fd_jacobians_outputs, (Yg[:N], Pg[:N], md_in, vol, clear, atol[fidx], fidx, dp, Jg[:N], self.C,
                                              self.D), (0, 1, 8, 9, 10), md=2)
        kernels.fd_jacobians_outputs(Yg[N:], Pg[N:], md_in, vol, clear, atol[fidx], fidx, dp, Jg[N:],
                                       np.empty((1, n_out, NF)), np.empty((1, n_out)))
        x = np.mod(stage_phi, TWO_PI)
        kk = np.minimum((x / self.dphi).astype(np.int64), N - 1)
        w = (x - grid[kk]) / self.dphi
        self.Minv = Minv = _newton_inverse((Jg, kk.reshape(N, 3), w.reshape(N, 3)), np.full(N, self.h))
        self.table = _newton_tab(Minv, self.dphi, self.omega)
        pbar = self._pbar(stage_phi)
        F1, F0 = np.empty((3 * N, 2 * NQ)), np.empty((3 * N, 2 * NQ))
        _rows(kernels.rhs_at, (Ys, pbar + dp, md_in, F1), (0, 1, 3), md=2)
        _rows(kernels.rhs_at, (Ys, pbar, md_in, F0), (0, 1, 3), md=2)
        b = ((F1 - F0)[:, fidx] / dp).reshape(N, 3, NF)
        # S = M⁻¹ (1 ⊗ I): the sum of M⁻¹'s three column blocks (the product, without its flops)
        # (as the blocks' sum in order, (M0 + M1) + M2, without numpy's strided reduction)
        M4 = Minv.reshape(N, 3 * NF, 3, NF)
        S = self.S.reshape(N, 3 * NF, NF)
        np.add(M4[:, :, 0], M4[:, :, 1], out=S)
        S += M4[:, :, 2]
        hb = np.zeros((N, 3 * NF, 3))  # h (A ⊗ I) diag(b_i): column i the stage-i pressure
        for r in range(3):
            for i in range(3):
                hb[:, r * NF:(r + 1) * NF, i] = self.h * A_RADAU[r, i] * b[:, i]
        np.matmul(Minv, hb, out=self.T.reshape(N, 3 * NF, 3))
        # the orbit's outputs at its collocation nodes (grid point, three stages)
        nodes = orbit.Y[:Ng, None, :].repeat(4, axis=1).copy()
        nodes[:, 1:, FIDX] += orbit.Z
        node_phi = orbit.phi[:Ng, None] + orbit.dphi[:, None] * _NODES[None, :]
        nodes[:, :, I_PHI] = node_phi
        _rows(kernels.outputs_at, (np.ascontiguousarray(nodes.reshape(-1, 2 * NQ)), self._pbar(node_phi.ravel()), md_in,
                                     vol, clear, self.ON.reshape(Ng * 4, n_out)), (0, 1, 5), md=2)
        self._kink_defects(orbit, kinks, md_in, step)
        self.orbit = orbit
        self.n_out = n_out

    def _kink_defects(self, orbit, kinks, md, step):
        """The orbit's one-step defects d(φ) = ȳ(φ + Ωh) - RadauStep(ȳ(φ), p̄) for starts φ within
        a step of each kink of the reference cycle (nodes KU in steps from it, finer between the
        stages' crossings of the kink, where d has kinks of its own), and the table angles'
        flags of those windows; the linear step subtracts d there (kernels.input_response._li_kink).

        Why: the linear step is the exact table step plus d (to the linearisation: both take
        the input's stages, the linear one takes ȳ's end from the orbit instead of a Radau step
        of it). Away from the kinks d is the Radau step's small truncation of a smooth orbit (at
        most 9 tolerance units here), which the linear step is spared; a step across a kink of
        p̄ has it in the deviation's forcing δp = p - p̄ (the input's first-order hold has none
        inside the step), which the step's three stages do not resolve (nor the ringing of the
        bearings' fast modes it starts): d up to 537 units at the discharge start's kink, up to
        3.6e-3 of the force scale in the outputs. Subtracted, the step is the exact step's there
        (to 1.8e-5 of the force scale; tests/test_periodic.py)."""
        from .kernels.input_response import orbit_defects

        nk, m = kinks.size, _KINK_NODES.size
        self.KPHI[:] = kinks
        self.KU[:] = _KINK_NODES
        self.KD[:] = 0.0
        self.KF[:] = 0.0
        if nk == 0:
            return
        phis = kinks[:, None] + step * _KINK_NODES[None, :]

        def defects(phi):  # d at the starts phi (K,) -> (K, NF), NaN where Newton did not converge
            # Newton from the orbit's own stage values: the defect is what it leaves (contraction
            # ~2e-3: two iterations, the second's correction of ~1 unit below the tolerance)
            d, ok = np.empty((phi.size, NF)), np.zeros(phi.size, dtype=np.int64)
            _rows(orbit_defects, (phi, self.data, self.meta, md, self.Minv, self.dphi, self.h, 2.0, 10, d, ok),
                  (0, 9, 10), md=3)
            d[ok == 0] = np.nan
            return d

        # every 16th node first: a kink whose defects there stay below a tolerance unit (the
        # smooth steps' own are up to 9) gets no correction (the bottom dead centre's: 0.03)
        pilot = np.zeros(m, dtype=bool)
        pilot[::16] = True
        pilot[-1] = True
        D = np.full((nk, m, NF), np.nan)
        D[:, pilot] = defects(phis[:, pilot].ravel()).reshape(nk, -1, NF)
        big = np.max(np.abs(np.nan_to_num(D[:, pilot], nan=np.inf)) / self._scale, axis=(1, 2)) >= 1.0  # (NaN: big)
        if big.any():
            D[np.ix_(big, ~pilot)] = defects(phis[np.ix_(big, ~pilot)].ravel()).reshape(big.sum(), -1, NF)
        good = big & np.isfinite(D).all(axis=(1, 2))
        self.KD[good] = D[good]  # (a kink whose steps did not converge: none seen; left uncorrected)
        # a table angle's interval [j Δφ, (j + 1) Δφ) flagged if a start in it may lie in a window
        centre = self.dphi * (np.arange(self.n) + 0.5)
        x = np.mod(centre[:, None] - kinks[None, good] + math.pi, TWO_PI) - math.pi
        self.KF[:] = np.any(np.abs(x) <= step * max(-_KINK_NODES[0], _KINK_NODES[-1]) + 0.5 * self.dphi * (1 + 1e-9),
                            axis=1)

    def _pbar(self, phi):
        """The reference cycle's pressure at the angles ``phi`` (flattened): one compiled call."""
        phi = np.ascontiguousarray(np.ravel(phi), dtype=float)
        nowhere = np.zeros(1)
        out = np.empty(phi.size)
        kernels.source_pressures(phi, kernels.SRC_CYCLE, self.cons, nowhere, nowhere, out)
        return out

    def _layout(self, N, Ng, n_out, orbit, check_every, i_angle, nk):
        """The packed array ``data`` the kernels take (one flat float array and the int array
        ``meta`` of its counts and offsets, kernels.LI_*, so that a step unboxes few arrays):
        S, T, C, D, ON as views of it (written by the build), then the orbit's grid, states and
        stage values, the Lagrange basis, the reference cycle's constants, the tolerance scale,
        (Δφ, h, Ω), then the kink corrections' views KF, KPHI, KU, KD (:meth:`_kink_defects`;
        their counts and offsets after the free-state indices in ``meta``, LK_*)."""
        from .kernels.input_response import LK_SLOTS

        m = _KINK_NODES.size
        shapes = [(N, 3, NF, NF), (N, 3, NF, 3), (N, n_out, NF), (N, n_out), (Ng, 4, n_out)]
        small = [orbit.phi, orbit.Y, orbit.Z, LAG, self.cons, self._scale, np.array([self.dphi, self.h, self.omega])]
        kink_shapes = [(N,), (nk,), (nk, m), (nk, m, NF)]
        sizes = [math.prod(sh) for sh in shapes] + [a.size for a in small] + [math.prod(sh) for sh in kink_shapes]
        offsets = np.cumsum([0] + sizes)
        self.data = np.empty(offsets[-1])
        for name, sh, o in zip(("S", "T", "C", "D", "ON"), shapes, offsets):
            setattr(self, name, self.data[o:o + math.prod(sh)].reshape(sh))
        for a, o in zip(small, offsets[len(shapes):]):
            self.data[o:o + a.size] = np.ravel(a)
        kink_offsets = offsets[len(shapes) + len(small):-1]
        for name, sh, o in zip(("KF", "KPHI", "KU", "KD"), kink_shapes, kink_offsets):
            setattr(self, name, self.data[o:o + math.prod(sh)].reshape(sh))
        meta = [N, Ng, n_out, NF, 2 * NQ, i_angle, check_every, *offsets[:len(shapes) + len(small)]]
        self.meta = np.array(meta + list(FIDX) + [nk, m, *kink_offsets], dtype=np.int64)
        assert self.meta.size == kernels.LI_FIDX + NF + LK_SLOTS
