"""What the two periodic solvers share (derivation §6): the periodic orbits at a constant speed
(computed by :class:`~compressor_dynamics.periodic.PeriodicOrbit`, cached per speed, and for a
film law stored on disk and checked when taken again), the start of the adaptive Radau a
film's orbit is guessed from, the Newton settings of the grid and table steps, and the log of
the steps that go to the adaptive Radau.

The solvers: :class:`~.grid.GridSolver` (a pressure source of the crank angle: the orbit is
the solution) and :class:`~.pressure_input.PressureInputSolver` (the pressure input: the orbit
of the ideal cycle is the reference its response is linearised around).
"""

from __future__ import annotations

import logging
import math
import os

import numpy as np

from .. import kernels
from ..flexible import I_PHI, NQ
from ..stepping import StepFailure
from .base import Solver
from .state import Inputs

# the Simulator's logger: its solvers' messages are the Simulator's
_log = logging.getLogger(__name__.rsplit(".", 2)[0] + ".simulation")


class PeriodicSolver(Solver):
    """The periodic solvers' common part, for the Simulator ``sim`` (the flexible model,
    speed-driven, compiled backend): ``n_grid`` grid steps per revolution; ``out_index`` the
    outputs' indices by name (``simulation.OUT``)."""

    name = "periodic"

    def __init__(self, sim, n_grid: int, out_index: dict):
        super().__init__(sim)
        self.params, self.flex, self.source, self.integrator = sim.params, sim.flex, sim.source, sim.integrator
        self.n_grid = int(n_grid)
        self.n_outputs = len(out_index)
        self._i_angle = out_index["crank.angle"]
        self.auto = sim.auto  # solver auto: a new speed waits before it gets an orbit or tables
        self._orbits = {}
        self._vol, self._clear = sim._vol, sim._clear
        # the model's and the adaptive Radau's, bound (the per-step paths call them directly)
        self._model_data, self._build_model_data = sim._model_data, sim._build_model_data
        self._quasi_static = sim._quasi_static
        self._advance_compiled = sim.radau_solver.advance_compiled

    def outputs(self, state, inputs, t_in: float) -> np.ndarray:
        out = np.empty(self.n_outputs)
        kernels.flex_outputs(state.t, state.y, self._model_data(inputs, t_in), self._vol, self._clear, out)
        return out

    def orbit(self, speed: float):
        """The periodic orbit at a constant ``speed`` [rad/s] (computed once, cached).

        Raises ValueError if its Newton iteration does not converge (far outside the
        paper's regime, e.g. bearings 100x softer); the solver then integrates that speed
        with the adaptive Radau instead."""
        orb = self._orbit_or_none(speed)
        if orb is None:
            raise ValueError(f"no periodic orbit at {speed:g} rad/s: {self._orbits[speed][1]}; the periodic "
                             f"solver integrates this speed with the adaptive Radau (start 'quasi-static' or 'rigid')")
        return orb

    def _orbit_or_none(self, speed: float, source=None):
        """The orbit at ``speed`` of the pressure source (or of ``source``: the pressure input's
        reference cycle), None if its Newton did not converge (remembered: not tried again)."""
        key = speed if source is None else (speed, "reference")
        orb = self._orbits.get(key)
        if orb is None and not speed > 0.0:  # standstill: no orbit, the adaptive Radau takes the steps
            orb = self._orbits[key] = (None, f"the periodic solver needs a positive constant speed, got {speed!r} rad/s")
        if orb is None:
            from ..periodic import OrbitDidNotConverge, PeriodicOrbit

            src = self.source if source is None else source
            if source is None:
                md = self._model_data(Inputs(speed=speed), 0.0)
            else:  # (a model data of its own: the cached one belongs to the step being taken)
                md = self._build_model_data(Inputs(speed=speed), source.compiled_spec())
            # a film law: the orbit stored on disk by an earlier run of the same model (checked by
            # its Newton), else a guess from the adaptive Radau, a cheap one first (its revolution
            # after a quarter at rtol 1e-4), then one from three revolutions at the integrator's
            # tolerance where the orbit's Newton does not converge from it
            guesses = ([self._orbit_guess(md, speed, src), self._orbit_guess(md, speed, src, 3, self.integrator.rtol)]
                       if self.flex._film else [None])
            stored = None
            if self.flex._film:
                cache_key = self._orbit_key(md, speed, src)
                stored = _load_orbit(cache_key)
            if stored is not None:
                try:
                    orb = PeriodicOrbit(self.params, md, speed, self.integrator.atol, self.n_grid, src.breakpoints(),
                                        start=stored)
                    guesses = []
                except OrbitDidNotConverge as exc:
                    _log.info("periodic solver: the stored orbit at %.6g rad/s is not taken (%s)", speed, exc)
            for i, guess in enumerate(guesses):
                try:
                    orb = PeriodicOrbit(self.params, md, speed, self.integrator.atol, self.n_grid, src.breakpoints(),
                                        guess=guess, refine=self._refine_defect if guess is not None and source is None
                                        else None)
                    if guess is not None:
                        if orb.refine_failure:
                            _log.info("periodic solver: the film orbit at %.6g rad/s keeps its base grid (%s): its "
                                      "outputs between grid points are less accurate", speed, orb.refine_failure)
                        _save_orbit(cache_key, orb)
                    break
                except OrbitDidNotConverge as exc:
                    orb = (None, str(exc))
                    if i + 1 < len(guesses):
                        _log.info("periodic solver: the orbit at %.6g rad/s from the first guess failed (%s); a "
                                  "second from three revolutions of the adaptive Radau", speed, exc)
            if isinstance(orb, tuple):
                exc = orb[1]
                _log.warning("periodic solver: no orbit at %.6g rad/s (%s); this speed is integrated with the "
                             "adaptive Radau", speed, exc)
            if len(self._orbits) >= 8:
                self._orbits.pop(next(iter(self._orbits)))
            self._orbits[key] = orb
        return orb if not isinstance(orb, tuple) else None

    def _orbit_key(self, md, speed: float, source) -> str:
        """The disk cache's key of a film law's orbit: the kernels' and solver's sources, the
        model data's parameter arrays (every parameter, the laws, their tables, the pressure
        source's constants), the speed, the tolerances, the grid and its refinement's threshold."""
        import hashlib

        h = hashlib.sha256(_SOURCES_DIGEST.encode())
        arrays = [np.asarray(md.kind), md.consts, md.xa, md.xp, md.inert, md.pts, md.Kb, md.Cb, md.scal, md.lawc, md.filmp, *md.tabs]
        for a in arrays:
            h.update(np.ascontiguousarray(a).tobytes())
        h.update(np.array([speed, self.n_grid, self._refine_defect or 0.0, *np.ravel(source.breakpoints())],
                          dtype=float).tobytes())
        h.update(np.asarray(self.integrator.atol, dtype=float).tobytes())
        return h.hexdigest()[:32]


    _fallbacks = 0  # the periodic solver's steps taken by the adaptive Radau where Newton failed


    def _fallback(self, msg, *args):
        """Log a periodic-solver step that went to the adaptive Radau, with its reason: the first
        ten at INFO, then every thousandth (a transient may take many)."""
        self._fallbacks += 1
        n = self._fallbacks
        if n <= 10 or n % 1000 == 0:
            _log.info("periodic solver (%d so far): " + msg, n, *args)

    def _orbit_guess(self, md, speed: float, source, settle: float = 0.25, rtol: float = 1e-4):
        """The orbit's first guess for a film law (periodic.PeriodicOrbit's ``guess``): the
        adaptive Radau (at ``rtol``, atol scaled with it) from the quasi-static start for
        ``settle`` revolutions, then through the angles asked on the next revolution (each taken
        where the crank passes it after that). A film's orbit is far from the rigid motion the
        linear law's Newton starts from (ε ≈ 0.8) and from the quasi-static states (the squeeze
        terms: the orbit's Newton diverges from either); the quasi-static start sets the journals
        ringing (4e4 atol units off the orbit 2° after the start, 5e3 at 24°, 650 after a quarter
        revolution: measured at the paper's point), so the angles are taken after a quarter
        revolution; the orbit's Newton converges from there in 4 iterations (derivation §6.8)."""
        it = self.integrator
        tol = (rtol, it.atol * (rtol / it.rtol))
        s = settle * 2 * math.pi

        def guess(phis):
            phis = np.asarray(phis, dtype=float)
            phi0 = float(phis[0])
            p0 = float(source.pressure(np.array([phi0]))[0])
            q, v = self._quasi_static(phi0, speed, Inputs(speed=speed, pressure=p0))
            st = kernels.CompiledStepperState(0.0, np.concatenate([q, v]), it.first_step)
            # each angle's time after the settling: in [s, s + 2π) past the start (the last grid
            # angle, phi0 + 2π, at s: the orbit's first, made periodic by the caller)
            times = (np.mod(phis - phi0 - s, 2 * math.pi) + s) / speed
            out = np.empty((len(phis), 2 * NQ))
            for i in np.argsort(times, kind="stable"):
                if times[i] > st.t:
                    self._radau_md(st, times[i], md, tol)
                out[i] = st.y
                out[i, I_PHI] = phis[i]
            return out

        return guess

    def _radau_md(self, st, t_end, md, tol=None):
        """The compiled adaptive Radau of ``st`` to ``t_end`` with the model data ``md`` (at the
        integrator's tolerances, or ``tol`` = (rtol, atol))."""
        it = self.integrator
        rtol, atol = (it.rtol, it.atol) if tol is None else tol
        if kernels.radau_advance(t_end, st.sc, st.fl, st.cnt, st.y, st.f, st.jac, st.lu_r, st.piv_r, st.lu_c,
                                   st.piv_c, st.y_old, st.Q, md, rtol, atol, it.max_step, it.newton_tol,
                                   it.jac_rate) != 0:
            raise StepFailure(f"step size fell below the minimum at t = {st.t:.9g} s")


    # a film orbit's grid steps are split where their collocation polynomials' defect exceeds
    # this (atol units; periodic.PeriodicOrbit's ``refine``): calibrated at the paper's point,
    # where the outputs' force error between grid points is ~2.7e-8 of the primary force scale
    # per unit (derivation §6.8); 3e4 keeps it below ~8e-4. The orbits of the pressure input's
    # reference cycle are not refined (its table steps are not the grid's).
    _refine_defect = 3e4
    _newton_maxiter = 8  # grid and table Newton: iterations before the step goes to Radau
    _newton_tol = 1e-2  # grid Newton: converged when the correction is below 1e-2 atol units
    # table steps: converged when the error left, θ/(1-θ) x the last correction, is below 0.03
    # atol units (Hairer & Wanner's Newton tolerance; θ ~ 2e-3 measured): 4.8 right-hand sides
    # per step instead of 9.4, within 2.2e-7 of the force scale of a Newton converged to 1e-6
    # units (tests/test_periodic.py)
    _table_newton_tol = 0.03
    _switch_tol = 1.0  # the linear deviation takes over when the predictor's error is < 1 atol unit
    # the pressure input's linear response: the largest error its check accepts [atol units];
    # calibrated against the adaptive Radau fed inputs off the reference cycle (derivation §6.7)
    _linear_tol = 3.0


def _sources_digest() -> str:
    """A hash of the sources an orbit depends on (the kernels', the periodic solver's and the
    simulator's), taken at import: the folder the package was imported from may be gone later
    (fmpy removes an FMU's extraction; the next instance reuses the imported module)."""
    from ..kernels.cache import content_key

    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # (the package's)
    solvers = [f"solvers/{n}" for n in sorted(os.listdir(os.path.join(here, "solvers"))) if n.endswith(".py")]
    return content_key(here, "orbits", files=(*kernels.SOURCE_FILES, "periodic.py", "simulation.py", *solvers))


_SOURCES_DIGEST = _sources_digest()


ORBIT_CACHE_BYTES = 256e6
"""The film orbits' disk cache holds at most this much (the least recently used are removed)."""


def _orbit_path(key: str) -> str:
    return os.path.join(kernels.cache_dir(), "orbits", f"orbit-{key}.npz")


def _load_orbit(key: str):
    """(Y, Z, J, phi) of a film orbit stored under ``key`` (its grid states, stage values, the
    Jacobians at its grid points its Newton matrices are built from, and its grid), or None
    (none, or unreadable)."""
    path = _orbit_path(key)
    try:
        with np.load(path) as f:
            got = f["Y"], f["Z"], f["J"], f["phi"]
    except (OSError, KeyError, ValueError, EOFError):
        return None
    try:
        os.utime(path)  # (used: the cache's pruning removes the least recently used first)
    except OSError:
        pass
    return got


def _save_orbit(key: str, orbit) -> None:
    """Store a film orbit's (Y, Z, J, phi) atomically (a failure to write only costs the next run the
    orbit's computation: logged, never raised)."""
    from .._files import atomic_write, prune

    path = _orbit_path(key)
    try:
        atomic_write(path, lambda fh: np.savez(fh, Y=orbit.Y, Z=orbit.Z, J=orbit.jacobians, phi=orbit.phi))
    except OSError as exc:
        _log.info("periodic solver: the orbit is not stored (%s)", exc)
        return
    # a sweep stores an orbit per parameter set (0.24 MB each): the least recently used go
    prune(os.path.dirname(path), "orbit-", max_bytes=ORBIT_CACHE_BYTES)
