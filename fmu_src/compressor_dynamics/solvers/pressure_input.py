"""The periodic solver with the pressure input (derivation §6.6, §6.7): the input's values are
not known ahead, so there is no orbit of its own. A communication step is cut into equal
Radau IIA steps with Newton matrices tabulated over the crank circle
(:class:`~compressor_dynamics.periodic.StepTable`), or -- ``input_response="linear"`` -- taken
by the response linearised around the ideal cycle's orbit
(:class:`~compressor_dynamics.periodic.InputResponse`), checked against those exact steps.
Steps with a speed ramp or block motion, a speed not yet held, and steps whose Newton failed
go to the adaptive Radau. :meth:`PressureInputSolver.advance_pressure` is the steady step in
place (the FMU's lane when only the pressure changes).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from .. import kernels
from ..flexible import FIXED, I_PHI, NQ
from ..gas import MAX_PRESSURE
from ..periodic import PeriodicStepperState
from ..stepping import StepFailure
from .orbits import PeriodicSolver
from .state import _ZEROS18, Inputs, SimState

# the Simulator's logger: its solvers' messages are the Simulator's
_log = logging.getLogger(__name__.rsplit(".", 2)[0] + ".simulation")


class PressureInputSolver(PeriodicSolver):
    """The periodic solver of the Simulator ``sim`` with the pressure input (see the module);
    ``input_response``: "linear" or "exact" (the table steps on every step)."""

    def __init__(self, sim, n_grid: int, out_index: dict, input_response: str = "linear"):
        super().__init__(sim, n_grid, out_index)
        self.input_response = input_response
        self._tables = {}
        self._responses = {}  # (speed, h) -> periodic.InputResponse, or None (no orbit)
        self._lane_memo = {}  # span -> (speed, h, m, substep, response): _linear_into
        self._substeps_memo = {}  # (span, speed) -> (m, h): _substeps

    def start(self, t0: float, y, omega: float) -> SimState:
        """Fixed-size table steps from the start (see :meth:`advance`)."""
        return SimState(PeriodicStepperState(t0, y, omega), t_in=float(t0))

    def advance(self, state: SimState, t_end: float, inputs: Inputs) -> SimState:
        """The periodic solver with the pressure input (derivation §6.6): the step cut into
        equal Radau IIA steps of at most 1/(2 n_grid) revolution, Newton with the tabulated matrix of
        the nearest start angle (periodic.StepTable, one per speed and step size); the
        adaptive Radau for steps with a speed ramp or block motion, and where Newton fails.
        With ``input_response="linear"`` the linear response takes the steps it can (§6.7)."""
        st0 = state.stepper
        if (st0.lin[kernels.LN_MODE] == 1 and inputs.speed == st0.omega and inputs.speed_rate == 0.0
                and inputs.frame is FIXED and inputs.frame_rate is FIXED):
            # in the linear mode with nothing changed but the pressure: the step in one kernel call,
            # on a copy of the arrays it writes (periodic.PeriodicStepperState.copy_for_linear_step)
            st = st0.copy_for_linear_step()
            out = self._linear_into(st, t_end, float(inputs.pressure), float(inputs.pressure_rate))
            if out is not None:
                return SimState(st, inputs.key(), st0._t, inputs, out)
            # (a failed check, a new step size: the path below, from the untouched state)
        new = state.copy()
        new.out = new.outputs_for = None
        new.t_in, new.held = state.t, inputs.key()
        st = new.stepper
        speed = float(inputs.speed)
        md = self._model_data(inputs, state.t)
        lin = st.lin
        held_case = inputs.speed_rate == 0.0 and inputs.fixed_housing and speed > 0.0  # (standstill: Radau)
        table_case = False
        if held_case:
            m, hkey = self._substeps(t_end - st.t, speed)
            if speed != st.omega or hkey != st.hsub:
                lin[kernels.LN_HELD] = 0  # a new speed or step size: its steps counted afresh
            lin[kernels.LN_HELD] += m
            # a speed that changes at every step (a motor's, held over each step) must not build
            # a table per step (each costs many steps): the adaptive Radau until it has held for a third of
            # a revolution (counted in the state: a restored state makes the same choice) --
            # but for the speed the state started at, the one a run most likely holds
            table_case = lin[kernels.LN_HELD] * hkey * speed >= 2 * math.pi / 3 or speed == st.omega_start
        if table_case:
            if st.radau is not None:  # back from the adaptive Radau
                st.yg, st._t, st.radau = st.radau.y.copy(), st.radau.t, None
                st.ist[kernels.IST_Z_VALID] = 0
            if st.omega != speed or st.yg[NQ + I_PHI] != speed:
                st.yg[NQ + I_PHI] = st.omega = speed
                st.ist[kernels.IST_Z_VALID] = 0
                lin[kernels.LN_MODE] = 0  # (the deviation was from another speed's orbit)
            span = t_end - st.t
            if hkey != st.hsub:
                st.ist[kernels.IST_Z_VALID] = 0  # the predictor extrapolates the last step of the same size
                lin[kernels.LN_MODE] = 0
            st.hsub = hkey
            tab = self._newton_table(speed, hkey, int(lin[kernels.LN_HELD]), st.omega_start)
            out = np.empty(self.n_outputs)
            if self.input_response == "linear" and self._advance_linear(st, speed, hkey, m, span / m, inputs, out):
                st._t = t_end
                new.out, new.outputs_for = out, inputs
                return new
            done = kernels.table_advance_out(st.t, m, span / m, st.yg, st.Z, st.ist, st.theta, tab.table, md,
                                               tab._scale, self._table_newton_tol, self._newton_maxiter,
                                               self._vol, self._clear, out)
            if done == m:
                st._t = t_end
                new.out, new.outputs_for = out, inputs  # (outputs() returns them: no second call)
                return new
            if done < 0:
                raise StepFailure(f"the solution became non-finite at t = {t_end:.9g} s")
            # Newton failed on sub-step `done`: the adaptive Radau from there
            self._fallback("Newton failed on a table step at t = %.9g s (%.6g rad/s): the adaptive Radau to the "
                           "end of the communication step", st.t + done * span / m, speed)
            st.radau = kernels.CompiledStepperState(st.t + done * span / m, st.yg.copy(), self.integrator.first_step)
            self._advance_compiled(st.radau, t_end, inputs, state.t)
        else:
            lin[kernels.LN_MODE] = 0
            if held_case:
                st.hsub = hkey  # (waiting for the speed to hold)
            else:
                lin[kernels.LN_HELD] = 0
            if st.radau is None:
                st.radau = kernels.CompiledStepperState(st.t, st.yg.copy(), self.integrator.first_step)
            if st.radau.y[NQ + I_PHI] != speed:
                st.radau.y[NQ + I_PHI] = speed
            st.radau.forget_history()
            self._advance_compiled(st.radau, t_end, inputs, state.t)
            st.omega = speed
        if not np.all(np.isfinite(st.y)):
            raise StepFailure(f"the solution became non-finite at t = {st.t:.9g} s")
        return new

    def advance_pressure(self, state: SimState, t_end: float, pressure: float, pressure_rate: float):
        """In place: ``state`` advanced to ``t_end`` with the inputs of the step that led to it
        but the pressure and its rate -- the steady step of the pressure input (the periodic
        solver's linear mode, at the speed of that step, a fixed housing) in one kernel call,
        without an :class:`Inputs` or a copy of the state -- and its outputs returned (the numbers
        :meth:`advance` + :meth:`outputs` give). None, ``state`` untouched, wherever
        :meth:`advance` must take the step: another mode or solver, a failed check of the
        linear response (a due one is taken here), a new step size, a pressure out of bounds
        (advance reports it). The outputs are finite: the orbit's and the tables' are
        (:meth:`_input_response`), the deviation is checked finite and bounded, the pressure
        bounded. (A later :meth:`outputs` of the state evaluates the model there, equal to them
        to the linearisation's error.)"""
        if not (0.0 < pressure < MAX_PRESSURE and -1e12 <= pressure_rate <= 1e12):  # (NaN fails the bounds)
            return None
        # (out of the linear mode, entered only at a held speed with a fixed housing, _linear_kernels declines)
        st = state.stepper
        t0 = st._t
        out = self._linear_into(st, t_end, pressure, pressure_rate)
        if out is None:
            return None
        held = state.held  # (a fixed housing: the frame's components are zeros)
        state.held = (held[0], held[1], pressure, held[3], held[4], pressure_rate) + _ZEROS18
        state.t_in, state.out, state.outputs_for = t0, out, None
        return out

    def _linear_into(self, st, t_end: float, pressure: float, pressure_rate: float):
        """The linear mode's step of the stepper state ``st`` (in that mode: the speed of its last
        step held, a fixed housing), in place, and its outputs, with the check of the linear
        response where one is due; None, ``st`` untouched, if the check fails (the general path
        repeats it and takes the exact steps) or the step size is new (:meth:`_linear_kernels`)."""
        if st.radau is not None:
            return None
        span = t_end - st._t
        # (m, substep, response) of this span at this speed and substep (the 15 or so spans of a
        # master's steps; dropped with the responses)
        lane = self._lane_memo.get(span)
        if lane is None or lane[0] != st.omega or lane[1] != st.hsub:
            if not 0.0 < span < math.inf:  # (advance reports it)
                return None
            m, hkey = self._substeps(span, st.omega)
            resp = self._responses.get((st.omega, hkey)) if hkey == st.hsub else None
            if resp is None:
                return None
            if len(self._lane_memo) >= 256:
                self._lane_memo.clear()
            lane = self._lane_memo[span] = (st.omega, st.hsub, m, span / m, resp)
        _, _, m, hs, resp = lane
        out = np.empty(resp.n_out)
        if not self._linear_kernels(st, m, hs, pressure, pressure_rate, resp, out, count_failure=False):
            return None
        st._t = t_end
        return out

    def _linear_kernels(self, st, m, hs, pressure, pressure_rate, resp, out, count_failure: bool) -> bool:
        """m linear steps of size hs of ``st`` (in place, outputs into ``out``) with the check of
        the linear response where one is due (the response's own Newton matrices): True if taken.
        False if the check failed: its counters recorded (``count_failure``: the general path,
        which then waits) or put back (the lane: ``st`` untouched; the general path repeats the
        check). kernels.linear_input_advance writes nothing before it decides to take the
        step, the check only the counters."""
        if kernels.linear_input_advance(m, hs, pressure, pressure_rate, resp.data, resp.meta,
                                          st.lin, st.lok, st.e, st.yg, out, False) == 0:
            return True
        if not count_failure and st.lin[kernels.LN_MODE] != 1:
            return False  # (the lane: out of the linear mode the general path waits or checks)
        counters = None if count_failure else st.lin.copy()
        if kernels.linear_input_check(m, hs, pressure, pressure_rate, resp.data, resp.meta, st.lin, st.lok,
                                        st.e, st.yg, out, self._check_md, resp.Minv, resp.dphi, self._linear_tol) != 0:
            if counters is not None:
                st.lin[:] = counters
            return False
        st.lin[kernels.LN_WAIT] = 0
        return True

    def _substeps(self, span: float, speed: float):
        """(m, h): a step of ``span`` is cut into m equal steps of at most 1/(2 n_grid)
        revolution; h their size rounded to 9 digits (the tables' key: equal communication
        steps give one key despite rounding)."""
        # memoised: a master's steps t_k = k h differ from each other in their last bits (15
        # different spans at 1e-4 s), and the rounding costs more than the rest of a linear step
        memo = self._substeps_memo
        got = memo.get((span, speed))
        if got is None:
            if len(memo) >= 256:
                memo.clear()
            m = max(1, math.ceil(span * speed * 2 * self.n_grid / (2 * math.pi) - 1e-9))
            got = memo[(span, speed)] = (m, float(f"{span / m:.9g}"))
        return got

    def _advance_linear(self, st, speed, h, m, hs, inputs, out) -> bool:
        """The pressure input's linear response around the reference cycle's orbit
        (periodic.InputResponse, derivation §6.7) over m steps of size hs, with the outputs into
        ``out``: True if it took them. False: the exact table steps must -- no response yet
        (built after a revolution at this speed and step size), or its check failed (then
        exact steps for a wait that doubles with each failure in a row, 16 to 4096 steps)."""
        lin = st.lin
        LN = kernels
        if lin[LN.LN_MODE] == 0 and lin[LN.LN_BACKOFF] > 0:
            lin[LN.LN_BACKOFF] -= 1
            return False
        resp = self._input_response(speed, h, int(lin[LN.LN_HELD]), st.omega_start)
        if resp is None:
            return False
        if not self._linear_kernels(st, m, hs, float(inputs.pressure), float(inputs.pressure_rate), resp, out,
                                    count_failure=True):
            lin[LN.LN_WAIT] = min(2 * lin[LN.LN_WAIT], 4096) if lin[LN.LN_WAIT] else 16
            lin[LN.LN_BACKOFF] = lin[LN.LN_WAIT]
            return False
        st.ist[kernels.IST_Z_VALID] = 0  # (the exact steps' predictor is not kept up in the linear mode)
        return True

    def _input_response(self, speed: float, h: float, held_steps: int, start_speed: float | None = None):
        # used once the speed and the step size have held for a revolution (counted in the
        # state, and asked before the cache, so that a restored or deserialized state makes the
        # same choice): a speed that changes at every step must not build one per step. The
        # speed the state started at (``start_speed``) gets it at once.
        if held_steps * h * speed < 2 * math.pi and speed != start_speed:
            return None
        key = (speed, h)
        if key in self._responses:
            return self._responses[key]
        from ..gas import IdealCycle
        from ..periodic import InputResponse

        ref = IdealCycle(self.params)
        orb = self._orbit_or_none(speed, ref)
        resp = None
        if orb is not None:
            # the pressure input's model data, scratch for the tables' build and for the checks
            # (both set its pressure before every evaluation; the speed is in the states)
            md = self.__dict__.get("_check_md")
            if md is None:
                md = self._check_md = self._build_model_data(
                    Inputs(speed=speed, pressure=float(self.params.shell_pressure)), None)
            resp = InputResponse(orb, ref.compiled_spec(), md, self.integrator.atol, h, self._vol, self._clear,
                                 self.n_outputs, self._i_angle, breakpoints=ref.breakpoints())
            if not np.all(np.isfinite(resp.data)):  # (never seen; advance_pressure's outputs are finite by it)
                resp = None
        if len(self._responses) >= 4:
            self._responses.pop(next(iter(self._responses)))
            self._lane_memo.clear()  # (it may hold the one dropped)
        self._responses[key] = resp
        return resp

    def _newton_table(self, speed: float, h: float, held_steps: int, start_speed: float):
        """The exact steps' Newton matrices: the linear response's where it is built (its M⁻¹,
        from the orbit's Jacobians), else a :class:`~.periodic.StepTable` (a fifth of the cost,
        built sooner: after a third of a revolution at the speed instead of one)."""
        if self.input_response == "linear":
            resp = self._input_response(speed, h, held_steps, start_speed)
            if resp is not None:
                return resp
        return self._step_table(speed, h)

    def _step_table(self, speed: float, h: float):
        tab = self._tables.get((speed, h))
        if tab is None:
            from ..periodic import StepTable

            # (a model data of its own: the cached one belongs to the step being taken)
            md = self._build_model_data(Inputs(speed=speed, pressure=float(self.params.shell_pressure)))
            orbit = None
            if self.flex._film:  # a film's Jacobians where its journals run: the ideal cycle's orbit
                from ..gas import IdealCycle

                orbit = self._orbit_or_none(speed, IdealCycle(self.params))
                if orbit is None:
                    _log.warning("periodic solver: the pressure input's step table at %.6g rad/s is built at the "
                                 "rigid state (no reference orbit); its Newton may fail more often (then Radau)", speed)
            tab = StepTable(self.params, md, speed, self.integrator.atol, h, orbit=orbit)
            if len(self._tables) >= 4:
                self._tables.pop(next(iter(self._tables)))
            self._tables[(speed, h)] = tab
        return tab
