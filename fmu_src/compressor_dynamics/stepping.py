"""Time stepping: an L-stable implicit Runge-Kutta integrator whose whole memory is one object.

The flexible model is stiff (fastest eigenvalue ~5e6 1/s, physics at 54 Hz): explicit
methods are stability-limited to ~27 000 steps per revolution, an implicit one is
accuracy-limited at a few hundred. This is the 3-stage Radau IIA method (order 5,
L-stable) with simplified Newton iterations, an embedded error estimate and step-size
control, following Hairer & Wanner, *Solving ODEs II* §IV.8 (RADAU5) and the layout of
``scipy.integrate._ivp.radau`` -- but written so that

* all solver memory (time, solution, step size, Jacobian, LU factors, the last collocation
  polynomial used to start Newton) lives in a :class:`StepperState` that copies exactly;
* :meth:`Radau5.advance` integrates to any end time, landing on it exactly (the FMU's
  communication points), with the right-hand side's inputs held over the call.

Contract: ``fun(t, y) -> dy/dt``, vectorised: ``t`` scalar or (K,), ``y`` (n,) or (K, n),
result shaped like ``y``; ``jac(t, y) -> ∂f/∂y`` (dense n x n).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from .solvers.base import SolverCounters

# LAPACK's LU directly: for these 10-20 unknowns scipy.linalg.lu_factor / lu_solve spend most
# of their time in their Python wrappers (docs/performance.md); getrf / getrs give
# the same factors and solutions, bit for bit. A singular matrix gives inf/nan solutions, as lu_factor's does
# after its warning, and the Newton iteration then fails on them. scipy is imported at the first
# factorisation, not with this module: the compiled kernels never need it, and its import is
# a large part of a fresh FMU instance's start (docs/performance.md).
_LAPACK: dict = {}


def _lapack(name: str, kind: type):
    """LAPACK's routine ``name`` (getrf, getrs) for real (float) or complex matrices."""
    f = _LAPACK.get((name, kind))
    if f is None:
        from scipy.linalg import lapack

        f = _LAPACK[(name, kind)] = lapack.get_lapack_funcs(name, (np.empty((1, 1), dtype=kind),))
    return f


def lu_factor(a, check_finite=False):
    """(LU, pivots) of a square real or complex matrix, as scipy.linalg.lu_factor."""
    lu, piv, _ = _lapack("getrf", complex if np.iscomplexobj(a) else float)(a)
    return lu, piv


def lu_solve(lu_piv, b, check_finite=False):
    """x with A x = b from lu_factor's (LU, pivots), as scipy.linalg.lu_solve."""
    lu, piv = lu_piv
    x, _ = _lapack("getrs", complex if np.iscomplexobj(lu) else float)(lu, piv, b)
    return x

_S6 = 6**0.5
_C = np.array([(4 - _S6) / 10, (4 + _S6) / 10, 1.0])
# the collocation matrix itself (the periodic solver's stage equations, derivation §6.1)
_A = np.array([
    [(88 - 7 * _S6) / 360, (296 - 169 * _S6) / 1800, (-2 + 3 * _S6) / 225],
    [(296 + 169 * _S6) / 1800, (88 + 7 * _S6) / 360, (-2 - 3 * _S6) / 225],
    [(16 - _S6) / 36, (16 + _S6) / 36, 1 / 9],
])
_E = np.array([-13 - 7 * _S6, -13 + 7 * _S6, -1.0]) / 3
_MU_REAL = 3 + 3 ** (2 / 3) - 3 ** (1 / 3)
_MU_COMPLEX = 3 + 0.5 * (3 ** (1 / 3) - 3 ** (2 / 3)) - 0.5j * (3 ** (5 / 6) + 3 ** (7 / 6))
_T = np.array(
    [
        [0.09443876248897524, -0.14125529502095421, 0.03002919410514742],
        [0.25021312296533332, 0.20412935229379994, -0.38294211275726192],
        [1.0, 1.0, 0.0],
    ]
)
_TI = np.array(
    [
        [4.17871859155190428, 0.32768282076106237, 0.52337644549944951],
        [-4.17871859155190428, -0.32768282076106237, 0.47662355450055044],
        [0.50287263494578682, -2.57192694985560522, 0.59603920482822492],
    ]
)
_TI_REAL = _TI[0]
_TI_COMPLEX = _TI[1] + 1j * _TI[2]
# Collocation polynomial coefficients (dense output).
_P = np.array(
    [
        [13 / 3 + 7 * _S6 / 3, -23 / 3 - 22 * _S6 / 3, 10 / 3 + 5 * _S6],
        [13 / 3 - 7 * _S6 / 3, -23 / 3 + 22 * _S6 / 3, 10 / 3 - 5 * _S6],
        [1 / 3, -8 / 3, 10 / 3],
    ]
)
_NEWTON_MAXITER = 6
_NEWTON_CAP_GROWTH = 1.1
_MIN_FACTOR = 0.2
_MAX_FACTOR = 10.0


# An advance gives up (StepFailure) after RADAU_SPARE_STEPS + interval / RADAU_MIN_MEAN_STEP
# accepted steps: a mean step below 0.1 us is outside every model here, and without a bound a
# stiff parameter set (e.g. a very light valve reed) makes one step run for hours.
RADAU_MIN_MEAN_STEP, RADAU_SPARE_STEPS = 1e-7, 100_000


class StepFailure(RuntimeError):
    """The integrator could not advance (step size underflow, non-finite right-hand side)."""


Counters = SolverCounters  # (the integrator's work counters: the solvers' one type, solvers/base.py)


@dataclass
class StepperState:
    """Everything the integrator remembers. ``copy()`` gives an exact, independent copy."""

    t: float
    y: np.ndarray
    h: float  # the next step size to try
    f: np.ndarray | None = None  # f(t, y)
    jac: np.ndarray | None = None
    jac_current: bool = False  # jac was evaluated at (t, y)
    lu_h: float | None = None  # step size the LU factors belong to
    lu_real: tuple | None = None
    lu_complex: tuple | None = None
    h_old: float | None = None
    h_newton: float | None = None  # largest step Newton has been seen to manage (grows slowly)
    err_old: float | None = None
    # The last step's collocation polynomial y(t_old + x h) = y_old + Q [x, x², x³], to start Newton.
    t_old: float | None = None
    y_old: np.ndarray | None = None
    Q: np.ndarray | None = None
    counters: Counters = field(default_factory=Counters)

    def copy(self) -> "StepperState":
        new = copy.copy(self)
        for k, v in self.__dict__.items():
            if isinstance(v, np.ndarray):
                new.__dict__[k] = v.copy()
            elif isinstance(v, tuple):  # LU factors (lu, piv)
                new.__dict__[k] = tuple(x.copy() for x in v)
        new.counters = copy.copy(self.counters)
        return new

    def __deepcopy__(self, memo):  # (an FMU's state snapshot: copy() is exact, and much cheaper)
        return self.copy()

    def forget_history(self) -> None:
        """Drop what depends on the right-hand side's inputs (call when they change).

        f(t, y) must be re-evaluated; the Jacobian, the step-size history and the last
        collocation polynomial stay: they only steer the Newton iterations and the step
        size, and the inputs of consecutive communication steps are close."""
        self.f = None
        self.jac_current = False


class SteppedState:
    """Base of the models' simulation states: they hold a ``stepper`` (the integrator's
    memory) and read time and solution through it."""

    @property
    def t(self) -> float:
        return self.stepper.t

    @property
    def y(self) -> np.ndarray:
        return self.stepper.y


def _rms(x):
    return float(np.sqrt(np.mean(x * x)))


class Radau5:
    """Radau IIA (order 5) with error control: ``rtol``, ``atol`` (scalar or per component).

    ``max_step`` bounds the step [s]; ``first_step`` is the initial try [s]; ``jac_rate``
    the Newton contraction rate above which the Jacobian is recomputed.
    """

    def __init__(self, rtol=1e-6, atol=1e-9, max_step=np.inf, first_step=1e-5, jac_rate=1e-3):
        if not (rtol > 0 and np.all(np.asarray(atol) > 0)):
            raise ValueError("rtol and atol must be > 0")
        if not max_step > 0:
            raise ValueError(f"max_step must be > 0, got {max_step}")
        if not first_step > 0:
            raise ValueError(f"first_step must be > 0, got {first_step}")
        self.rtol = float(rtol)
        self.atol = np.asarray(atol, dtype=float)
        self.max_step = float(max_step)
        self.first_step = float(first_step)
        # Recompute the Jacobian after a step whose Newton iterations contracted slower
        # than this (Hairer's THET; 1e-3 as RADAU5 and scipy).
        self.jac_rate = float(jac_rate)
        self.newton_tol = max(10 * np.finfo(float).eps / self.rtol, min(0.03, self.rtol**0.5))

    def start(self, t: float, y) -> StepperState:
        return StepperState(t=float(t), y=np.array(y, dtype=float), h=min(self.first_step, self.max_step))

    # ------------------------------------------------------------------------------------
    def advance(self, st: StepperState, t_end: float, fun, jac) -> StepperState:
        """Integrate ``st`` in place up to exactly ``t_end`` (> st.t); returns ``st``.

        On failure raises :class:`StepFailure` and leaves ``st`` partly advanced: callers
        that must not lose state work on a copy.
        """
        n = st.y.shape[0]
        if st.f is None:
            st.f = fun(st.t, st.y)
            st.counters.nfev += 1
        if st.jac is None:
            st.jac = jac(st.t, st.y)
            st.counters.njev += 1
            st.jac_current = True
        eye = np.eye(n)
        budget = RADAU_SPARE_STEPS + (t_end - st.t) / RADAU_MIN_MEAN_STEP
        taken = 0
        while st.t < t_end:
            if taken >= budget:
                raise StepFailure(f"the integrator's step budget ran out at t = {st.t:.9g} s (a mean step below "
                                  f"{RADAU_MIN_MEAN_STEP:g} s: the parameters make the model too stiff to integrate)")
            self._step(st, t_end, fun, jac, eye)
            taken += 1
        return st

    def _step(self, st, t_end, fun, jac, eye):
        t, y, f = st.t, st.y, st.f
        min_step = 10 * abs(np.nextafter(t, np.inf) - t)
        h = min(st.h, self.max_step)
        if st.h > self.max_step:
            st.h_old = st.err_old = None
        rejected = False
        while True:
            if h < min_step:
                raise StepFailure(f"step size {h:.3g} s fell below the minimum at t = {t:.9g} s")
            t_new = t + h
            if t_new >= t_end or t_end - t_new < min_step:
                t_new = t_end
            h = t_new - t
            if st.Q is not None and st.t_old is not None:
                x = (t + h * _C - st.t_old) / (t - st.t_old)
                Z0 = (st.y_old[:, None] + st.Q @ np.vstack([x, x * x, x * x * x])).T - y
            else:
                Z0 = np.zeros((3, y.shape[0]))
            scale = self.atol + np.abs(y) * self.rtol
            converged = False
            while not converged:
                if st.lu_h != h or st.lu_real is None:
                    st.lu_real = lu_factor(_MU_REAL / h * eye - st.jac, check_finite=False)
                    st.lu_complex = lu_factor(_MU_COMPLEX / h * eye - st.jac, check_finite=False)
                    st.lu_h = h
                    st.counters.nlu += 1
                converged, n_iter, Z, rate = self._newton(fun, t, y, h, Z0, scale, st)
                if not converged:
                    if st.jac_current:
                        break
                    st.jac = jac(t, y)
                    st.counters.njev += 1
                    st.jac_current = True
                    st.lu_h = None
            if not converged:
                h *= 0.5
                st.h_newton = h
                st.lu_h = None
                continue
            y_new = y + Z[-1]
            ZE = Z.T @ _E / h
            error = lu_solve(st.lu_real, f + ZE, check_finite=False)
            scale = self.atol + np.maximum(np.abs(y), np.abs(y_new)) * self.rtol
            err = _rms(error / scale)
            safety = 0.9 * (2 * _NEWTON_MAXITER + 1) / (2 * _NEWTON_MAXITER + n_iter)
            if rejected and err > 1:
                error = lu_solve(st.lu_real, fun(t, y + error) + ZE, check_finite=False)
                st.counters.nfev += 1
                err = _rms(error / scale)
            if not np.isfinite(err):
                err = np.inf
            if err > 1:
                factor = self._predict(h, st.h_old, err, st.err_old)
                h *= max(_MIN_FACTOR, safety * factor)
                st.lu_h = None
                rejected = True
                st.counters.nreject += 1
                continue
            break

        recompute_jac = n_iter > 2 and rate is not None and rate > self.jac_rate
        factor = min(_MAX_FACTOR, safety * self._predict(h, st.h_old, err, st.err_old))
        if not recompute_jac and factor < 1.2:
            factor = 1.0
        f_new = fun(t_new, y_new)
        st.counters.nfev += 1
        if recompute_jac:
            st.jac = jac(t_new, y_new)
            st.counters.njev += 1
            st.jac_current = True
        else:
            st.jac_current = False
        # Only a step that reached the natural end proposes the next size: a step cut
        # short at t_end keeps the previous proposal (else every communication point
        # would shrink the step).
        truncated = t_new == t_end and h < st.h * 0.999 and not rejected
        st.h_old = h
        st.err_old = err
        st.h = st.h if truncated else h * factor
        if st.h_newton is not None:
            # The error estimate may allow steps the simplified Newton cannot converge on
            # (the crank turns the Jacobian within the step); probe upwards slowly instead
            # of failing every other step.
            st.h_newton *= _NEWTON_CAP_GROWTH
            st.h = min(st.h, st.h_newton)
        st.t_old, st.y_old, st.Q = t, y, Z.T @ _P
        st.t, st.y, st.f = t_new, y_new, f_new
        st.counters.nstep += 1

    def _newton(self, fun, t, y, h, Z0, scale, st):
        m_real = _MU_REAL / h
        m_complex = _MU_COMPLEX / h
        W = _TI @ Z0
        Z = Z0
        ch = h * _C
        dW = np.empty_like(W)
        dW_norm_old = None
        rate = None
        for k in range(_NEWTON_MAXITER):
            F = fun(t + ch, y + Z)  # the three stages in one vectorised call
            st.counters.nfev += 3
            if not np.all(np.isfinite(F)):
                return False, k + 1, Z, rate
            f_real = F.T @ _TI_REAL - m_real * W[0]
            f_complex = F.T @ _TI_COMPLEX - m_complex * (W[1] + 1j * W[2])
            dW[0] = lu_solve(st.lu_real, f_real, check_finite=False)
            dWc = lu_solve(st.lu_complex, f_complex, check_finite=False)
            dW[1], dW[2] = dWc.real, dWc.imag
            dW_norm = _rms(dW / scale)
            if dW_norm_old is not None:
                rate = dW_norm / dW_norm_old
            if rate is not None and (rate >= 1 or rate ** (_NEWTON_MAXITER - k) / (1 - rate) * dW_norm > self.newton_tol):
                return False, k + 1, Z, rate
            W = W + dW
            Z = _T @ W
            if dW_norm == 0 or (rate is not None and rate / (1 - rate) * dW_norm < self.newton_tol):
                return True, k + 1, Z, rate
            dW_norm_old = dW_norm
        return False, _NEWTON_MAXITER, Z, rate

    @staticmethod
    def _predict(h, h_old, err, err_old):
        if err_old is None or h_old is None or err == 0:
            mult = 1.0
        else:
            mult = h / h_old * (err_old / err) ** 0.25
        if err == 0:
            return _MAX_FACTOR
        return min(1.0, mult) * err**-0.25
