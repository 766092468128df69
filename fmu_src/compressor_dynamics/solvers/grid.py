"""The periodic solver with a pressure source of the crank angle (derivation §6): the flexible
model at a constant speed on a crank-angle grid, with the periodic orbit and tabulated Newton
matrices (:mod:`compressor_dynamics.periodic`).

A state is on the grid (its deviation from the orbit at a grid point, integrated by Newton on
the collocation equations, or linearly once it is small) or off it, on the adaptive Radau: from
a start up to the next grid point, over the steps the grid does not cover (a speed ramp, block
motion, a speed without an orbit, solver auto: a new speed not yet held), and over a grid step
whose Newton failed. :meth:`GridSolver.advance_held` is the steady step in place (the FMU's
lane when its inputs do not change), :meth:`GridSolver.trajectory_on_grid` many output times
in one kernel call.
"""

from __future__ import annotations

import math
import operator

import numpy as np

from .. import kernels
from ..flexible import I_PHI, NQ
from ..periodic import FIDX, PeriodicStepperState
from ..stepping import StepFailure
from .orbits import PeriodicSolver
from .state import _ZEROS18, Inputs, SimState


class GridSolver(PeriodicSolver):
    """The periodic solver of the Simulator ``sim`` with its pressure source (see the module)."""

    def start(self, t0: float, y, omega: float) -> SimState:
        """Off the grid: the adaptive Radau from ``y`` to the first grid point."""
        radau = kernels.CompiledStepperState(t0, y, self.integrator.first_step)
        return SimState(PeriodicStepperState(t0, y, omega, radau), t_in=float(t0))

    def start_on_orbit(self, t0: float, crank_angle: float, omega: float) -> SimState:
        """On the periodic orbit at ``omega`` at ``crank_angle`` (raises ValueError where it has
        no orbit, :meth:`orbit`)."""
        orb = self.orbit(omega)
        K, tau = orb.grid_index(crank_angle)
        st = PeriodicStepperState(t0, orb.orbit_state(crank_angle), omega)
        st.ist[kernels.IST_K] = K
        st.ist[kernels.IST_LINEAR] = 1  # on the orbit: the deviation is zero, linear from the start
        st.t_ref, st.phi_ref = float(t0), float(crank_angle)
        return SimState(st, t_in=float(t0))

    def advance(self, state: SimState, t_end: float, inputs) -> SimState:
        st = state.stepper
        if st.radau is None and st.omega == inputs.speed and inputs.speed_rate == 0.0 and inputs.fixed_housing:
            # on the grid, nothing changed: the whole step and its outputs in one kernel call
            new = state.copy()
            out = self._grid_step_out(new.stepper, t_end)
            if out is not None:  # (else the general path below)
                new.t_in, new.held, new.out, new.outputs_for = state.t, inputs.key(), out, inputs
                return new
        new = state.copy_for_step(inputs)
        st = new.stepper
        self._advance_periodic(st, t_end, inputs)
        if not np.all(np.isfinite(st.y)):
            raise StepFailure(f"the solution became non-finite at t = {st.t:.9g} s")
        return new

    def trajectory_on_grid(self, state: SimState, times, i: int, inputs, out):
        """:meth:`~compressor_dynamics.simulation.Simulator.trajectory`'s run on the grid: from
        ``state`` through ``times[i:]`` (the inputs held, nothing changed) in one kernel call,
        the outputs into ``out[i:]``: (the state at the last time taken, how many were taken);
        0 where the state is not on the grid at the input speed or Newton failed at once."""
        st = state.stepper
        if not (st.radau is None and st.omega == inputs.speed and inputs.speed_rate == 0.0 and inputs.fixed_housing):
            return state, 0
        new = state.copy()
        st = new.stepper
        orb = self.orbit(st.omega)
        phis = st.phi_ref + st.omega * (times[i:] - st.t_ref)
        args = (orb.table, orb.md, orb._scale, self._newton_tol, self._newton_maxiter, self._switch_tol,
                self._vol, self._clear)
        done = kernels.periodic_trajectory(phis, st.ist, st.e, st.Z, st.theta, st.yg, *args, out[i:])
        if 0 < done < phis.size:  # failed at point done: the copy went past the last good point
            new = state.copy()
            st = new.stepper
            kernels.periodic_trajectory(phis[:done], st.ist, st.e, st.Z, st.theta, st.yg, *args, out[i:i + done])
        if done:
            st._t = float(times[i + done - 1])
            new.t_in = float(times[i + done - 2]) if done > 1 else state.t
            new.out, new.outputs_for, new.held = out[i + done - 1].copy(), inputs, inputs.key()
            return new, done
        return state, 0

    def _advance_periodic(self, st, t_end, inputs: Inputs):
        """The periodic solver's step (see :mod:`.periodic`): on the grid where the inputs
        allow it, the adaptive Radau off it (to the next grid point, or over the whole step
        when a speed ramp or block motion leaves the grid's case)."""
        speed = float(inputs.speed)
        on_grid_case = inputs.speed_rate == 0.0 and inputs.fixed_housing
        if self.auto:  # a speed that changes at every step must not compute an orbit per step
            on_grid_case = self._speed_held(st, speed, t_end) and on_grid_case
        orb = self._orbit_or_none(speed) if on_grid_case else None
        on_grid_case = orb is not None  # (no orbit at this speed: the adaptive Radau throughout)
        if st.radau is None and (speed != st.omega or not on_grid_case):
            y = st.yg.copy()  # leave the grid from the current state
            y[NQ + I_PHI] = speed
            st.radau = kernels.CompiledStepperState(st.t, y, self.integrator.first_step)
        st.omega = speed
        if st.radau is not None and st.radau.y[NQ + I_PHI] != speed:
            st.radau.y[NQ + I_PHI] = speed
            st.radau.forget_history()
        if not on_grid_case:
            self._advance_compiled(st.radau, t_end, inputs, st.t)
            return
        while True:
            if st.radau is not None:
                # adaptive Radau up to the next grid point, where the grid takes over
                phi = float(st.radau.y[I_PHI])
                K, tau = orb.grid_index(phi)
                if tau > 1e-12:
                    K += 1
                t_grid = st.radau.t + (orb.grid_angle(K) - phi) / speed
                if t_grid > t_end * (1 + 1e-15):
                    self._advance_compiled(st.radau, t_end, inputs, st.radau.t)
                    return
                if t_grid - st.radau.t > 1e-12 * max(1.0, abs(t_grid)):  # (else: on the grid point already)
                    self._advance_compiled(st.radau, t_grid, inputs, st.radau.t)
                k = K % orb.n
                st.e[:] = st.radau.y[FIDX] - orb.Y[k, FIDX]
                st.ist[[kernels.IST_K, kernels.IST_LINEAR, kernels.IST_Z_VALID, kernels.IST_CALM]] = (K, 0, 0, 0)
                st.t_ref, st.phi_ref = st.radau.t, orb.grid_angle(K)
                st._t = st.radau.t
                st.yg = st.radau.y.copy()
                st.radau = None
            phi_end = st.phi_ref + speed * (t_end - st.t_ref)
            code = kernels.periodic_advance(phi_end, st.ist, st.e, st.Z, st.theta, st.yg, orb.table, orb.md, orb._scale,
                                              self._newton_tol, self._newton_maxiter, self._switch_tol)
            if code == 0:
                st._t = t_end
                return
            # Newton failed on grid step K (a transient too far from the orbit): Radau over it
            K = int(st.ist[kernels.IST_K])
            self._fallback("Newton failed on grid step %d at %.6g rad/s (a transient too far from the orbit): "
                           "the adaptive Radau over that step", K, speed)
            y = orb.Y[K % orb.n].copy()
            y[FIDX] += st.e
            y[I_PHI] = orb.grid_angle(K)
            y[NQ + I_PHI] = speed
            t_k = st.t_ref + (y[I_PHI] - st.phi_ref) / speed
            st.radau = kernels.CompiledStepperState(t_k, y, self.integrator.first_step)
            t_next = t_k + orb.h[K % orb.n]
            self._advance_compiled(st.radau, min(t_next, t_end), inputs, t_k)
            if t_next >= t_end:
                return

    def _speed_held(self, st, speed: float, t_end: float) -> bool:
        """solver auto, the grid: whether ``speed`` will have held for a third of a revolution at
        ``t_end`` (or is the start speed), as the pressure input's tables wait (PressureInputSolver.advance).
        The time it started is kept in the state (``t_speed``: a restored state decides alike)."""
        if speed != st.omega or "t_speed" not in st.__dict__:
            st.t_speed = st.t if speed != st.omega else -math.inf
        return speed == st.omega_start or (t_end - st.t_speed) * speed >= 2 * math.pi / 3

    def advance_held(self, state: SimState, t_end: float):
        """In place: ``state`` advanced to ``t_end`` with the inputs of the step that led to it
        -- the steady step of a run whose inputs do not change (the periodic solver on its grid
        at the speed of that step, a fixed housing, an internal pressure source) in one kernel
        call, without an :class:`Inputs` or a copy of the state -- and its outputs returned (the
        numbers :meth:`advance` + :meth:`outputs` give). None, ``state`` untouched, wherever
        :meth:`advance` must take the step (another solver or source, off the grid, a speed
        ramp, block motion, Newton failing, a non-finite output)."""
        st = state.stepper
        held = state.held
        if not (st.radau is None and held is not None and held[0] == st.omega and held[3] == 0.0 and held[6:] == _ZEROS18 and st._t < t_end < math.inf):
            return None
        t0 = st._t
        arrays = (st.ist, st.e, st.Z, st.theta, st.yg)
        saved = [a.copy() for a in arrays]  # (the kernel writes them as it goes)
        out = self._grid_step_out(st, t_end)
        if out is None:
            for a, b in zip(arrays, saved):
                a[...] = b
            return None
        state.t_in, state.out = t0, out  # (held and outputs_for: the same inputs)
        return out

    def _grid_step_out(self, st, t_end: float):
        """The periodic solver's grid steps of the stepper state ``st`` (on the grid, at its
        speed, the inputs held) to ``t_end`` and the outputs there, in one kernel call: the
        outputs, or None where Newton failed or an output is not finite (``st``'s arrays then
        partly written)."""
        orb = self.orbit(st.omega)
        out = np.empty(self.n_outputs)
        held = (st.ist, st.e, st.Z, st.theta, st.yg, orb.table, orb.md, orb._scale, self._newton_tol,
                self._newton_maxiter, self._switch_tol, self._vol, self._clear)
        bound = self.__dict__.get("_bound_advance_out")  # (the kernel's entry point for these objects)
        if bound is None or not all(map(operator.is_, bound[0], held)):
            bound = self._bound_advance_out = (held, kernels.entry_point(kernels.periodic_advance_out, (0.0, *held, out)))
        if bound[1](st.phi_ref + st.omega * (t_end - st.t_ref), *held, out) != 0:
            return None
        st._t = t_end
        return out
