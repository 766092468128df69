"""Simulation: the pinned and flexible models behind one stepping interface.

A :class:`Simulator` is stateless: it holds the parameters, the model, the drive mode, the
pressure source and the integrator settings. All that changes in time lives in one
:class:`SimState` (time, positions, velocities, solver memory), which ``copy()`` clones
exactly -- the FMU's get/set state and step rejection are a copy. Inputs are held
constant over each :meth:`Simulator.advance` call (a communication step).

The Simulator owns the model (its numpy right-hand sides and outputs, the compiled kernels'
model data), the inputs and their checks, the initial state and the choice of solver; the
solvers (:mod:`.solvers`: the adaptive Radau, the periodic grid, the pressure input's table
steps and linear response) take the steps behind one contract (:mod:`.solvers.base`,
docs/architecture.md).

Outputs are one flat float array in the order of :data:`OUTPUT_NAMES` (SI units,
:data:`OUTPUT_UNITS`), the names the FMU exposes.
"""

from __future__ import annotations

import logging
import math
from collections import deque

import numpy as np

from . import kernels, kinematics
from .flexible import FIXED, FREE, I_PHI, I_XP, NQ, FlexibleModel
from .gas import MAX_PRESSURE, ConstantPressure, PressureSource
from .outputs import OUT, OUTPUT_DESCRIPTIONS, OUTPUT_NAMES, OUTPUT_UNITS  # noqa: F401  (this module's names too)
from .parameters import BEARINGS, JOURNALS, CompressorParams
from .pinned import block_wrench as pinned_block_wrench
from .pinned import solve_pinned
from .solvers.base import SolverCounters
from .solvers.grid import GridSolver
from .solvers.pressure_input import PressureInputSolver
from .solvers.radau import RadauSolver
from .solvers.state import Inputs, SimState
from .stepping import Radau5

_log = logging.getLogger(__name__)

MODELS = ("pinned", "flexible")
DRIVES = ("speed", "torque")
SOLVERS = ("auto", "radau", "periodic")


MAX_CRANK_ANGLE = 1e4
"""Largest |start crank angle| [rad] accepted (~1600 revolutions: the grid's angle arithmetic
keeps its resolution; 1e300 overflowed in it)."""


def _check_finite(name, v, lo=-math.inf, hi=math.inf):
    if v is None:
        raise ValueError(f"{name} input is required")
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    if not lo <= v <= hi:
        raise ValueError(f"{name} must be within [{lo:g}, {hi:g}], got {v:g}")
    return v


class Simulator:
    """Pinned or flexible model, speed- or torque-driven, with a pressure source.

    Parameters
    ----------
    params : the compressor; model : "pinned" | "flexible"; drive : "speed" | "torque";
    pressure : a :class:`~compressor_dynamics.gas.PressureSource` evaluated at the
        integrator's own crank angle, or None to take ``Inputs.pressure`` held over a step;
    rtol, atol : integrator tolerances (atol scales with each state's magnitude, see
        :meth:`_atol`); max_step : [s];
    torque : in the torque-driven mode, a callable τ(φ) [N m] evaluated at the integrator's
        own crank angle (e.g. the pinned model's torque, as the paper drives it), or None
        to take ``Inputs.torque`` held over a step.
    laws : the bearing laws by name (bearings.BearingLaw), default those the parameters name
        (``bearing.<journal>.law``: linear, short, finite; derivation §4.9). The compiled kernels
        take the laws of bearings.LAW_CODES; any other law runs on the numpy path.
    backend : "numpy" (the reference), "numba" (compiled kernels of the same equations,
        much faster: docs/performance.md) or "auto" (numba where it is installed and the case is supported:
        flexible model, the linear/short/finite bearing laws, a pressure source with a
        compiled form or the input, the torque from the input; else numpy, logged with why).
    solver : "auto" (the periodic solver where it applies -- the flexible model, speed-driven,
        compiled backend -- and on its grid only at a speed held for a third of a revolution,
        the adaptive Radau elsewhere; each switch logged, see :meth:`_advance_auto`),
        "radau" (adaptive Radau IIA, every case: :mod:`.solvers.radau`) or "periodic" (the
        flexible model, speed-driven, compiled backend): with a pressure source of the crank
        angle a crank-angle grid with the periodic orbit and tabulated Newton matrices
        (:mod:`.solvers.grid`); with the pressure input fixed-size steps with tabulated Newton
        matrices, or their response linearised (``input_response``; :mod:`.solvers.pressure_input`).
        Steps that leave that case -- speed ramps, block motion -- are taken by the adaptive
        Radau, and a new constant speed gets its own tables. The speed-driven pinned model
        is solved in closed form under either setting.
    n_grid : the periodic solver's grid steps per revolution (before the refinement at the
        pressure source's kinks and, with a film law, where its orbit's collocation polynomials
        need it: derivation §6.8).
    input_response : the periodic solver with the pressure input: "linear" (the response
        linearised around the orbit of the ideal cycle, derivation §6.7: at the start speed
        from the first step, at another once it has held for a revolution; checked against
        the exact model every 32 steps (128 after one well inside the tolerance) and where the
        deviation grows, exact steps where a check fails) or "exact" (the fixed-size Radau
        steps on every step).
    """

    def __init__(
        self,
        params: CompressorParams,
        model: str = "flexible",
        drive: str = "speed",
        pressure: PressureSource | None = None,
        rtol: float = 1e-6,
        atol: float = 1e-4,
        max_step: float = 1e-3,
        laws: dict | None = None,
        torque=None,
        backend: str = "auto",
        solver: str = "radau",
        n_grid: int = 48,
        input_response: str = "linear",
    ):
        if model not in MODELS:
            raise ValueError(f"model must be one of {MODELS}, got {model!r}")
        if drive not in DRIVES:
            raise ValueError(f"drive must be one of {DRIVES}, got {drive!r}")
        if not (0 < rtol < 1):
            raise ValueError(f"rtol must be within (0, 1), got {rtol}")
        if not atol > 0:
            raise ValueError(f"atol must be > 0, got {atol}")
        self.params = params
        self.model = model
        self.drive = drive
        self.source = pressure
        self.torque_source = torque
        self._checked = None  # the last Inputs object validated
        self._md = (None, None)  # (Inputs, model data) last built for the compiled kernels
        self.flex = FlexibleModel(params, laws)
        self.rtol, self.atol = rtol, atol
        self.integrator = Radau5(rtol=rtol, atol=self._atol(atol), max_step=max_step, first_step=1e-5)
        self.backend = self._choose_backend(backend, laws)
        if self.backend == "numba":
            self._packed = kernels.pack(params, self.flex.laws)
            self._ws = kernels.workspace()
            self._spec = self.source.compiled_spec() if self.source is not None else None
            self._nowhere = np.zeros(2)
            _, _, x_tdc, x_bdc = kinematics.dead_centres(params)
            self._vol = np.array([x_tdc, params.cycle.clearance_fraction * params.cylinder.area * (x_tdc - x_bdc)])
            self._clear = np.array([params.bearings[b].clearance for b in BEARINGS])
        _, _, self._x_tdc, _ = kinematics.dead_centres(params)
        self.solver = self._choose_solver(solver, n_grid)
        if input_response not in ("linear", "exact"):
            raise ValueError(f"input_response must be 'linear' or 'exact', got {input_response!r}")
        self.input_response = input_response
        # the solvers (solvers/): the adaptive Radau always (the periodic solver's lane off its
        # grid), the periodic solver of the pressure source or of the pressure input where chosen
        self.radau_solver = RadauSolver(self)
        self.periodic_solver = None
        if self.solver == "periodic":
            self.periodic_solver = (GridSolver(self, self.n_grid, OUT) if self.source is not None
                                    else PressureInputSolver(self, self.n_grid, OUT, input_response))
        self._solver = self.periodic_solver or self.radau_solver
        # whether advance_pressure / advance_held can take a step at all: the periodic solver with
        # the pressure input / with an internal pressure source (then the solver's own, bound: no
        # call in between on the FMU's per-step lanes)
        self.steps_pressure_in_place = self.source is None and self.solver == "periodic"
        self.steps_held_in_place = self.source is not None and self.solver == "periodic"
        if self.steps_pressure_in_place:
            self.advance_pressure = self.periodic_solver.advance_pressure
        if self.steps_held_in_place:
            self.advance_held = self.periodic_solver.advance_held
            self._trajectory_on_grid = self.periodic_solver.trajectory_on_grid
        if self.auto:  # (an instance attribute: trajectory() and the facades call it too)
            self.advance = self._advance_auto

    def _note(self, msg: str) -> None:
        """A solver message: Python logging (INFO) and ``notes`` (an FMU facade logs them)."""
        _log.info(msg)
        self.notes.append(msg)

    def _choose_solver(self, solver, n_grid):
        if solver not in SOLVERS:
            raise ValueError(f"solver must be 'auto', 'radau' or 'periodic', got {solver!r}")
        self.notes = deque(maxlen=64)  # the solver's messages, oldest dropped
        self.auto = False
        if solver == "auto":
            why = [w for w, ok in (("the flexible model", self.model == "flexible"),
                                   ("the speed drive", self.drive == "speed"),
                                   ("the compiled backend (numba)", self.backend == "numba")) if not ok]
            if why and not (self.model == "pinned" and self.drive == "speed"):  # (that one: closed form)
                self._note("solver auto: the adaptive Radau throughout (the periodic solver needs "
                           + ", ".join(why) + ")")
            solver = "radau" if why else "periodic"
            self.auto = not why
            self._auto_case = "periodic"  # the case last noted (a start on the grid's case)
        if solver == "periodic" and self.model == "pinned" and self.drive == "speed":
            return "radau"  # the speed-driven pinned model is solved in closed form: nothing to choose
        if solver == "periodic":
            why = []
            if self.model != "flexible":
                why.append("the flexible model")
            if self.drive != "speed":
                why.append("the speed drive")
            if self.backend != "numba":
                why.append("the compiled backend (numba)")
            if why:
                raise ValueError("solver 'periodic' needs " + ", ".join(why))
            if not (isinstance(n_grid, (int, np.integer)) and 8 <= n_grid <= 4096):
                raise ValueError(f"n_grid must be an integer within [8, 4096], got {n_grid!r}")
            self.n_grid = int(n_grid)
        return solver

    n_outputs = len(OUTPUT_NAMES)
    _trajectory_on_grid = None  # the grid solver's trajectory in one kernel call (GridSolver.trajectory_on_grid)

    def orbit(self, speed: float):
        """The periodic orbit at a constant ``speed`` [rad/s] (computed once, cached; the
        periodic solver's, :class:`~compressor_dynamics.periodic.PeriodicOrbit`).

        Raises ValueError without the periodic solver, and where the orbit's Newton iteration
        does not converge (far outside the paper's regime, e.g. bearings 100x softer); the
        solver then integrates that speed with the adaptive Radau instead."""
        if self.periodic_solver is None:
            raise ValueError("orbit needs the periodic solver (solver 'periodic' or 'auto')")
        return self.periodic_solver.orbit(speed)

    def _choose_backend(self, backend, laws):
        if backend not in ("auto", "numpy", "numba"):
            raise ValueError(f"backend must be 'auto', 'numpy' or 'numba', got {backend!r}")
        why = []  # what the compiled kernels do not cover
        if self.model != "flexible":
            why.append("the pinned model")
        if self.torque_source is not None:
            why.append("a torque callable (not the torque input)")
        if self.source is not None and self.source.compiled_spec() is None:
            why.append(f"the pressure source {type(self.source).__name__} (no compiled form)")
        if laws is not None and self.model == "flexible":
            try:  # the laws the kernels know (bearings.LAW_CODES) pack, any other does not
                kernels.pack(self.params, self.flex.laws)
            except ValueError as exc:
                why.append(str(exc))
        if backend == "numba":
            if not kernels.available():
                raise ValueError("backend 'numba' needs the numba package (pip install numba)")
            if why:
                raise ValueError("backend 'numba' supports the flexible model, the torque input, a compiled pressure "
                                 "source and the bearing laws linear/short/finite; not " + "; ".join(why))
            return "numba"
        if backend == "auto" and not why and kernels.available():
            return "numba"
        if backend == "auto" and self.model == "flexible":
            _log.info("backend 'auto' takes numpy: %s", "; ".join(why) if why else "numba is not installed")
        return "numpy"

    def _atol(self, atol: float):
        """Absolute tolerances per state, ``atol`` times a natural scale of each component.

        Bearing displacements are µm and their rates mm/s; angles are mrad-scale tilts or
        full turns. Scaling keeps one dimensionless ``atol`` meaningful for all of them.
        """
        if self.model == "pinned":
            return atol * np.array([1e-3, 1e-1])
        c = min(b.clearance for b in self.params.bearings.values())
        L = self.params.rod.length
        q_scale = np.full(NQ, c)
        q_scale[[2, 3, 9, 10]] = c / L  # tilts
        q_scale[[I_PHI, 5]] = c / L  # crank and rod angles: µm at the crank pin
        q_scale[I_XP] = c
        v_scale = q_scale * self.params.speed
        return atol * np.concatenate([q_scale, v_scale])

    # ------------------------------------------------------------------------------------
    def _torque(self, phi, inputs: Inputs, t=0.0, t_in=0.0):
        if self.torque_source is not None:
            return self.torque_source(phi)
        if inputs.torque_rate == 0.0:
            return inputs.torque
        return inputs.torque + inputs.torque_rate * (np.asarray(t) - t_in)

    def _pressure(self, phi, inputs: Inputs, t=0.0, t_in=0.0):
        if self.source is not None:
            return self.source.pressure(phi)
        if inputs.pressure_rate == 0.0:
            return inputs.pressure
        # a ramp extrapolated past a pressure drop must not go below vacuum
        return np.maximum(inputs.pressure + inputs.pressure_rate * (np.asarray(t) - t_in), 1.0)

    def check_inputs(self, inputs: Inputs) -> Inputs:
        """Validate inputs; raise ValueError naming the bad one."""
        if inputs is self._checked:  # immutable, validated already
            return inputs
        self._check_inputs(inputs)
        self._checked = inputs
        return inputs

    def _check_inputs(self, inputs: Inputs) -> None:
        if (self.drive == "speed" and self.source is None and inputs.frame is FIXED and inputs.frame_rate is FIXED
                and isinstance(inputs.speed, float) and isinstance(inputs.pressure, float)
                and 0.0 <= inputs.speed <= 2e3 and 0.0 < inputs.pressure < MAX_PRESSURE
                and -1e6 <= inputs.speed_rate <= 1e6 and -1e7 <= inputs.torque_rate <= 1e7
                and -1e12 <= inputs.pressure_rate <= 1e12):
            return  # the pressure input's usual case, every value within its bounds (NaN fails them)
        if self.drive == "speed":
            _check_finite("speed", inputs.speed, 0.0, 2e3)
        elif self.torque_source is None:
            _check_finite("torque", inputs.torque, -1e3, 1e3)
        if self.source is None:
            ConstantPressure(inputs.pressure)  # validates
        for name, v, lim in (("speed_rate", inputs.speed_rate, 1e6), ("torque_rate", inputs.torque_rate, 1e7), ("pressure_rate", inputs.pressure_rate, 1e12)):
            _check_finite(name, v, -lim, lim)
        fr, rr = inputs.frame, inputs.frame_rate
        if not fr.is_fixed:
            for name, vec, lim in (("block acceleration", fr.acceleration, 1e4), ("block angular velocity", fr.omega, 1e3), ("block angular acceleration", fr.alpha, 1e6)):
                for a, v in zip("xyz", vec):
                    _check_finite(f"{name} {a}", v, -lim, lim)
        if not rr.is_fixed:
            for name, vec, lim in (("block acceleration rate", rr.acceleration, 1e8), ("block angular velocity rate", rr.omega, 1e6), ("block angular acceleration rate", rr.alpha, 1e10)):
                for a, v in zip("xyz", vec):
                    _check_finite(f"{name} {a}", v, -lim, lim)
        if self.model == "pinned" and not inputs.fixed_housing:
            raise ValueError("block motion inputs need the flexible model (the pinned model assumes a fixed housing)")

    def initial_state(self, inputs: Inputs, t0: float = 0.0, crank_angle: float = 0.0, start: str = "quasi-static") -> SimState:
        """A consistent start: the rigid mechanism at ``crank_angle`` turning at the input
        speed (torque mode: the nominal speed), with the bearings deflected quasi-statically
        under the loads (``start="quasi-static"``) or not at all (``"rigid"``); with the
        periodic solver also on the periodic orbit at the input speed (``"periodic"``)."""
        self.check_inputs(inputs)
        omega = inputs.speed if (self.drive == "speed" and inputs.speed is not None) else self.params.speed
        _check_finite("crank_angle", crank_angle, -MAX_CRANK_ANGLE, MAX_CRANK_ANGLE)
        starts = ("quasi-static", "rigid", "periodic") if self.solver == "periodic" else ("quasi-static", "rigid")
        if start not in starts:
            raise ValueError(f"start must be one of {starts}, got {start!r}")
        if self.model == "pinned":
            y = np.array([crank_angle, omega])
        elif start == "periodic" and self.source is None:
            raise ValueError("start 'periodic' needs an internal pressure source (the orbit is computed from it); "
                             "with the pressure input start 'quasi-static' or 'rigid'")
        elif start == "periodic":
            return self.periodic_solver.start_on_orbit(t0, crank_angle, omega)
        else:
            q, v, _ = self.flex.rigid_state(crank_angle, omega)
            if start == "quasi-static":
                q, v = self._quasi_static(crank_angle, omega, inputs, self._near_orbit(crank_angle, omega))
            y = np.concatenate([q, v])
        return self._solver.start(t0, y, omega)

    def _near_orbit(self, phi, omega):
        """With a film law and the periodic solver on an internal pressure source: the periodic
        orbit's coordinates at φ (the orbit computed now, not at the first step), where the
        quasi-static Newton starts (22 residuals instead of 78 from the centred journals, the
        same solution to 5e-16: measured at the paper's point); else None."""
        if not (self.flex._film and self.solver == "periodic" and not self.auto and self.source is not None):
            return None
        orb = self.periodic_solver._orbit_or_none(omega)
        return None if orb is None else orb.orbit_state(phi)[:NQ]

    def _quasi_static(self, phi, omega, inputs, start=None):
        """Bearing deflections that carry the rigid-mechanism loads at φ (derivation §5.1);
        with a film law the damped Newton starts from the coordinates ``start`` (free ones), if
        given, instead of the rigid mechanism's.

        Solve for the free coordinates such that the speed-driven accelerations equal the
        rigid ones (Newton; the bearing forces are linear, so it converges in a few steps),
        with the rigid velocities: the bearing forces then equal the pinned reactions.
        Adding the deflection's rate Ω ∂δq/∂φ would add damping forces as large as the
        elastic ones (C ḋ ~ K d at this speed) that the over-damped modes shed within
        2e-5 s -- an initial spike of +40 % in the primary load, measured -- so it is not.
        """
        q, v, a = self.flex.rigid_state(phi, omega)
        p = self._pressure(phi, inputs)
        residual = self._qs_residual(q, v, a, p)
        if not self.flex._film:
            for _ in range(6):
                r, Jr = residual(q)
                dq = np.linalg.solve(Jr, -r)
                q[FREE] += dq
                if np.max(np.abs(dq)) < 1e-15:
                    break
            return q, v
        # A film law (§4.9, 5.1): its force grows without bound as ε -> 1, so a full Newton step
        # from the centred journal overshoots past the wall; halve it until the residual drops
        # (the trials need only the residual: the Jacobian is differenced where one is taken)
        if start is not None:
            q[FREE] = np.asarray(start, dtype=float)[FREE]
        r, Jr = residual(q)
        norm = np.linalg.norm(r)
        for _ in range(60):
            dq = np.linalg.solve(Jr, -r)
            lam = 1.0
            while lam > 1e-4:
                trial = q.copy()
                trial[FREE] += lam * dq
                r_t = residual(trial, jacobian=False)
                if np.linalg.norm(r_t) < norm:
                    break
                lam *= 0.5
            else:
                break  # no descent left: as close as the law's resolution allows
            q, r, norm = trial, r_t, np.linalg.norm(r_t)
            if np.max(np.abs(lam * dq)) < 1e-14:
                break
            Jr = residual(q)[1]
        return q, v

    def _qs_residual(self, q, v, a, p):
        """The quasi-static residual at the rigid velocities ``v``, accelerations ``a`` and
        pressure ``p``: a function of the coordinates ``q`` (only its free ones vary) giving
        the residual and its Jacobian by differences, one batched evaluation per call."""
        n = FREE.size + 1
        step = 1e-9
        shift = step * np.eye(FREE.size)
        if self.backend == "numba":  # the same residual with the compiled right-hand side
            md = self._model_data(Inputs(speed=float(v[I_PHI]), pressure=float(p)), 0.0)
            md = md._replace(drive_speed=True, drive=np.zeros(4))  # speed-driven with φ'' = 0 in either drive, as below
            Y = np.empty((n, 2 * NQ))
            Y[:, NQ:] = v
            F = np.empty_like(Y)

            def res(qq, rows):
                Y[:, :NQ] = qq
                Y[1:, FREE] += shift
                kernels.rhs_batch(0.0, Y[:rows], md, F[:rows])  # (flex_rhs at each: the same numbers, one call)
                return F[:rows, NQ + FREE] - a[FREE]
        else:
            V = np.tile(v, (n, 1))

            def res(qq, rows):
                qq = np.tile(qq, (rows, 1))
                qq[1:, FREE] += shift[:rows - 1]
                ev = self.flex.evaluate(qq, V[:rows], p)
                qdd, _ = self.flex.accelerations_speed(ev, a[I_PHI])
                return (qdd - a)[:, FREE]

        def residual(qq, jacobian=True):
            """The residual at ``qq`` and (``jacobian``) its Jacobian, else the residual alone."""
            if not jacobian:
                return res(qq, 1)[0]
            R = res(qq, n)
            return R[0], ((R[1:] - R[0]) / step).T

        return residual

    # ------------------------------------------------------------------------------------
    def rhs(self, inputs: Inputs, t_in: float = 0.0):
        """The right-hand side f(t, y) and its Jacobian with ``inputs`` held from ``t_in``."""
        if self.model == "pinned":
            return self._rhs_pinned(inputs, t_in)
        flex = self.flex
        speed_mode = self.drive == "speed"

        def f(t, y):
            Y = np.atleast_2d(y)
            q, v = Y[:, :NQ], Y[:, NQ:]
            ev = flex.evaluate(q, v, self._pressure(q[:, I_PHI], inputs, t, t_in), inputs.frame_at(t, t_in))
            if speed_mode:
                qdd, _ = flex.accelerations_speed(ev, inputs.speed_rate)
            else:
                qdd = flex.accelerations_torque(ev, self._torque(q[:, I_PHI], inputs, t, t_in))
            out = np.concatenate([v, qdd], axis=1)
            return out if np.ndim(y) == 2 else out[0]

        def jac(t, y):
            return _fd_jacobian(f, t, y, self.integrator.atol)

        return f, jac

    def _rhs_pinned(self, inputs: Inputs, t_in: float):
        p = self.params
        speed_mode = self.drive == "speed"

        def f(t, y):
            Y = np.atleast_2d(y)
            phi, om = Y[:, 0], Y[:, 1]
            acc = np.full_like(om, inputs.speed_rate)
            if not speed_mode:
                pr = self._pressure(phi, inputs, t, t_in)
                r0 = solve_pinned(p, phi, pr, om, 0.0).torque
                r1 = solve_pinned(p, phi, pr, om, 1.0).torque
                # τ_required = τ0 + J_eff α  ->  α = (τ - τ0) / J_eff (derivation eq. 3.10)
                acc = (self._torque(phi, inputs, t, t_in) - r0) / (r1 - r0)
            out = np.stack([om, acc], axis=1)
            return out if np.ndim(y) == 2 else out[0]

        def jac(t, y):
            return _fd_jacobian(f, t, y, self.integrator.atol)

        return f, jac

    def advance(self, state: SimState, t_end: float, inputs: Inputs) -> SimState:
        """A new state at ``t_end`` (inputs held); ``state`` is left untouched.

        Raises ValueError for bad inputs or a non-increasing end time and
        :class:`~compressor_dynamics.stepping.StepFailure` when the integrator fails.
        """
        self.check_inputs(inputs)
        t_end = float(t_end)
        if not (math.isfinite(t_end) and t_end > state.t):
            raise ValueError(f"end time must be finite and after the current time {state.t:.9g} s, got {t_end!r}")
        return self._solver.advance(state, t_end, inputs)

    def trajectory(self, state: SimState, times, inputs: Inputs):
        """Advance through increasing ``times`` with the inputs held: (final state, outputs
        (K, len(OUTPUT_NAMES)) at each time). Same numbers as :meth:`advance` and
        :meth:`outputs` per time; the periodic solver on its grid does it in one call."""
        times = np.asarray(times, dtype=float).ravel()
        if times.size == 0:
            return state, np.empty((0, len(OUTPUT_NAMES)))
        if not (np.all(np.isfinite(times)) and times[0] > state.t and np.all(np.diff(times) > 0)):
            raise ValueError(f"times must be finite, increasing and after the current time {state.t:.9g} s")
        out = np.empty((times.size, len(OUTPUT_NAMES)))
        self.check_inputs(inputs)
        on_grid = self._trajectory_on_grid
        i = 0
        while i < times.size:
            if on_grid is not None:  # the grid solver: on the grid, in one kernel call
                state, done = on_grid(state, times, i, inputs, out)
                if done:
                    i += done
                    continue
            # the general path: one step (off the grid, or where Newton failed)
            state = self.advance(state, times[i], inputs)
            out[i] = self.outputs(state, inputs)
            i += 1
        return state, out

    def _advance_auto(self, state: SimState, t_end: float, inputs: Inputs) -> SimState:
        """solver auto: :meth:`advance`, then a note where the step's case changed (the periodic
        solver, or the adaptive Radau and why) -- not for a transient's Radau steps."""
        new = Simulator.advance(self, state, t_end, inputs)
        st = new.stepper
        speed = float(inputs.speed)
        case, why = "periodic", ""
        if st.radau is not None:
            if inputs.speed_rate != 0.0:
                case = why = "a speed ramp, speed_rate != 0"
            elif not inputs.fixed_housing:
                case = why = "block motion"
            elif self.source is not None and isinstance(self.periodic_solver._orbits.get(speed), tuple):
                case, why = "no orbit", f"no periodic orbit at {speed:g} rad/s"
            elif speed != st.omega_start and (
                    (t_end - st.__dict__.get("t_speed", -math.inf)) * speed < 2 * math.pi / 3 if self.source is not None
                    else st.lin[kernels.LN_HELD] * st.hsub * speed < 2 * math.pi / 3):
                case, why = "new speed", f"the speed {speed:g} rad/s, new, not yet held for a third of a revolution"
        if case != self._auto_case:  # (a speed changing at every step: one note)
            self._auto_case = case
            self._note(f"t = {state.t:.9g} s: solver auto: " + (
                f"the periodic solver (speed {speed:g} rad/s held)" if case == "periodic"
                else f"the adaptive Radau ({why})"))
        return new

    def advance_pressure(self, state: SimState, t_end: float, pressure: float, pressure_rate: float):
        """The pressure input's steady step in place, or None (``state`` untouched) where
        :meth:`advance` must take it: here always. With the periodic solver and the pressure
        input this is :meth:`.solvers.pressure_input.PressureInputSolver.advance_pressure`
        (its contract there)."""
        return None

    def advance_held(self, state: SimState, t_end: float):
        """The steady step of unchanged inputs in place, or None (``state`` untouched) where
        :meth:`advance` must take it: here always. With the periodic solver and a pressure source
        this is :meth:`.solvers.grid.GridSolver.advance_held` (its contract there)."""
        return None

    def counters(self, state: SimState) -> SolverCounters:
        """The work done to reach ``state`` (``state.stepper.counters``): one type whichever
        solver, :class:`~.solvers.base.SolverCounters`."""
        return self._solver.counters(state)

    def _model_data(self, inputs: Inputs, t_in: float):
        """The tuple the compiled kernels take: drive, inputs, pressure source, parameters, workspace.

        Built once per Inputs object (immutable), or updated in place when only the pressure
        input changed; the ramps' origin t_in is set at every call. (Use it at once: the next
        call may change it.)"""
        last, md = self._md
        if (last is not inputs and self._spec is None and last is not None and last.frame is inputs.frame
                and last.frame_rate is inputs.frame_rate and last.speed_rate == inputs.speed_rate
                and last.torque == inputs.torque and last.torque_rate == inputs.torque_rate):
            # only the pressure input changed (every step when it is fed)
            md.consts[0], md.consts[1] = float(inputs.pressure), float(inputs.pressure_rate)
            self._md = (inputs, md)
        elif last is not inputs:
            md = self._build_model_data(inputs)
            self._md = (inputs, md)
        md.drive[3] = t_in
        md.frame[6, 0] = t_in
        if self._spec is None:
            md.consts[2] = t_in
        return md

    def _build_model_data(self, inputs: Inputs, spec=False):
        """A new model-data tuple for ``inputs`` (ramps from t_in = 0), with the simulator's
        pressure source or the compiled ``spec`` of another (None: the pressure input)."""
        spec = self._spec if spec is False else spec
        if spec is not None:
            kind, consts, xa, xp = spec
        else:
            consts = np.array([float(inputs.pressure), float(inputs.pressure_rate), 0.0])
            kind, xa, xp = 0, self._nowhere, self._nowhere
        drive = np.array([float(inputs.torque), float(inputs.torque_rate), float(inputs.speed_rate), 0.0])
        # frame rows: 0-2 the block motion (acceleration, omega, alpha), 3-5 their rates,
        # 6 (t_in, ramped?, 0), 7-9 the kernels' scratch for the motion at t (kernels.frame_now)
        frame = np.zeros((10, 3))
        frame[0:3] = inputs.frame.matrix
        frame[3:6] = inputs.frame_rate.matrix
        frame[6, 1] = 0.0 if inputs.frame_rate.is_fixed else 1.0
        return kernels.ModelData.build(self.drive == "speed", drive, frame, (kind, consts, xa, xp), self._packed, self._ws)

    # ------------------------------------------------------------------------------------
    def outputs(self, state: SimState, inputs: Inputs, t_in: float | None = None) -> np.ndarray:
        """All outputs at ``state`` (order :data:`OUTPUT_NAMES`).

        Input ramps are evaluated as from the start of the step that led to ``state``, or
        from ``t_in`` when given (``t_in=state.t``: the inputs were just set)."""
        if state.out is not None and t_in is None and state.outputs_for is inputs:
            return state.out.copy()
        return self._solver.outputs(state, inputs, state.t_in if t_in is None else t_in)

    def outputs_batch(self, Y: np.ndarray, inputs: Inputs, t=0.0, t_in: float = 0.0) -> np.ndarray:
        """Outputs (K, len(OUTPUT_NAMES)) at K states ``Y`` (K, n) at times ``t`` (scalar or
        (K,); only needed with input ramps), inputs held from ``t_in``."""
        Y = np.atleast_2d(Y)
        K = Y.shape[0]
        out = np.zeros((K, len(OUTPUT_NAMES)))
        p = self.params
        flex = self.flex
        if self.model == "pinned":
            phi, om = Y[:, 0], Y[:, 1]
            pr = np.broadcast_to(np.asarray(self._pressure(phi, inputs, t, t_in), dtype=float), (K,))
            alpha = np.full(K, float(inputs.speed_rate))
            if self.drive == "torque":
                r0 = solve_pinned(p, phi, pr, om, 0.0).torque
                r1 = solve_pinned(p, phi, pr, om, 1.0).torque
                alpha = (self._torque(phi, inputs, t, t_in) - r0) / (r1 - r0)
            r = solve_pinned(p, phi, pr, om, alpha)
            for b in BEARINGS:
                i = OUT[f"bearing.{b}.force.x"]
                out[:, i : i + 3] = getattr(r, b)
            out[:, OUT["pin.force.x"] : OUT["pin.force.x"] + 3] = r.pin
            tau = r.torque
            F, Mo = pinned_block_wrench(p, r)
            out[:, OUT["shaft.torque"]] = tau
            out[:, OUT["shaft.load_torque"]] = tau - p.rotor.inertia[2, 2] * alpha  # spin about e_z
            out[:, OUT["crank.angle"]] = phi
            out[:, OUT["crank.speed"]] = om
            out[:, OUT["piston.position"]] = r.piston_position
            out[:, OUT["piston.velocity"]] = r.piston_velocity
            out[:, OUT["cylinder.volume"]] = kinematics.cylinder_volume(p, r.piston_position)
            out[:, OUT["cylinder.pressure"]] = pr
            out[:, OUT["block.force.x"] : OUT["block.force.x"] + 3] = F
            out[:, OUT["block.moment.x"] : OUT["block.moment.x"] + 3] = Mo
            for b in JOURNALS:  # (pinned: the journal at the bearing centre)
                out[:, OUT[f"bearing.{b}.min_film"]] = p.bearings[b].clearance
            return out
        else:
            q, v = Y[:, :NQ], Y[:, NQ:]
            phi, om = q[:, I_PHI], v[:, I_PHI]
            pr = np.broadcast_to(np.asarray(self._pressure(phi, inputs, t, t_in), dtype=float), (K,))
            ev = flex.evaluate(q, v, pr, inputs.frame_at(t, t_in))
            if self.drive == "speed":
                a, tau = flex.accelerations_speed(ev, inputs.speed_rate)
            else:
                tau = np.broadcast_to(np.asarray(self._torque(phi, inputs, t, t_in), dtype=float), (K,))
                a = flex.accelerations_torque(ev, tau)
            diss = np.zeros(K)
            for b in BEARINGS:
                i = OUT[f"bearing.{b}.force.x"]
                F_b, d = ev.force[b], ev.d[b]
                out[:, i : i + 3] = F_b
                orb = d[:, :2] if b in JOURNALS else d[:, 1:]
                out[:, i + 3 : i + 5] = orb
                out[:, i + 5] = np.hypot(orb[:, 0], orb[:, 1]) / p.bearings[b].clearance
                diss -= np.einsum("ki,ki->k", F_b, ev.d_rate[b])
            out[:, OUT["bearing.dissipation"]] = diss
            for b in JOURNALS:
                o = OUT[f"bearing.{b}.min_film"]
                res = ev.film.get(b)
                if res is None:  # the linear law
                    out[:, o] = p.bearings[b].clearance - np.hypot(ev.d[b][:, 0], ev.d[b][:, 1])
                    continue
                wj, ws = ev.spin[b]
                out[:, o], out[:, o + 1], out[:, o + 3] = res.h_min, res.tj, res.p_max
                out[:, o + 2] = -(res.tj * wj + res.ts * ws)
            out[:, OUT["pin.force.x"] : OUT["pin.force.x"] + 3] = flex.pin_force(ev, a)
        F, Mo = flex.block_wrench(ev, a, tau)
        out[:, OUT["shaft.torque"]] = tau
        c_spin = ev.bodies["rotor"].Jw[:, :, I_PHI]
        i_spin = np.einsum("ki,kij,kj->k", c_spin, ev.bodies["rotor"].inertia, c_spin)
        out[:, OUT["shaft.load_torque"]] = tau - i_spin * a[:, I_PHI]
        out[:, OUT["crank.angle"]] = phi
        out[:, OUT["crank.speed"]] = om
        out[:, OUT["piston.position"]] = q[:, I_XP]
        out[:, OUT["piston.velocity"]] = v[:, I_XP]
        out[:, OUT["cylinder.volume"]] = kinematics.cylinder_volume(p, q[:, I_XP])
        out[:, OUT["cylinder.pressure"]] = pr
        out[:, OUT["block.force.x"] : OUT["block.force.x"] + 3] = F
        out[:, OUT["block.moment.x"] : OUT["block.moment.x"] + 3] = Mo
        return out

    # ------------------------------------------------------------------------------------
    # For a caller that integrates the mechanism inside a larger system (harness/monolithic.py)
    def compiled_model(self, inputs: Inputs, t_in: float = 0.0) -> tuple:
        """(model data, dead-volume data, clearances): the arguments the compiled kernels take,
        ``kernels.flex_rhs(t, y, md, dy)`` and ``kernels.flex_outputs(t, y, md, vol, clear,
        out)``, for ``inputs`` held from ``t_in`` (numba backend). The model data is this
        simulator's own buffer: its next call may change it."""
        if self.backend != "numba":
            raise ValueError("compiled_model needs the numba backend")
        return self._model_data(inputs, t_in), self._vol, self._clear

    def state_atol(self, atol: float) -> np.ndarray:
        """The absolute tolerance of each state for a dimensionless ``atol`` (the scaling the
        integrator uses: :meth:`_atol`)."""
        return self._atol(atol)


def _fd_jacobian(f, t, y, atol):
    """Forward-difference Jacobian in one vectorised call, steps scaled to each component."""
    n = y.size
    scale = np.maximum(np.abs(y) * 1e-8, np.broadcast_to(atol, y.shape) * 1e-2 + 1e-14)
    Y = np.tile(y, (n + 1, 1))
    Y[1:][np.arange(n), np.arange(n)] += scale
    step = Y[1:][np.arange(n), np.arange(n)] - y
    F = f(t, Y)
    return ((F[1:] - F[0]) / step[:, None]).T
