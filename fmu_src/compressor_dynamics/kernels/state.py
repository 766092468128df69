"""The compiled steppers' states: flat arrays, and the names of their slots.

The kernels and the library's solvers (simulation.py, periodic.py) index these arrays by
the constants below, never by number.
"""

from __future__ import annotations

import numpy as np

from ..stepping import RADAU_MIN_MEAN_STEP, Counters

# The compiled Radau (radau.radau_advance, CompiledStepperState): scalars ``sc``: time, next
# step, the step the LU factors are for, the last step and its error, the last step's start,
# the cap Newton's failures put on the step; flags ``fl``: f, the Jacobian, the Jacobian at
# the current state, the LU factors, the collocation polynomial Q are valid; counters ``cnt``.
SC_T, SC_H, SC_LU_H, SC_H_OLD, SC_ERR_OLD, SC_T_OLD, SC_H_NEWTON = range(7)
SC_N = 7
FL_F, FL_JAC, FL_JAC_CURRENT, FL_LU, FL_Q = range(5)
FL_N = 5
CN_NFEV, CN_NJEV, CN_NLU, CN_NSTEP, CN_NREJECT = range(5)
CN_N = 5

# The periodic grid stepper (periodic_grid.periodic_advance, table_steps.table_advance;
# periodic.PeriodicStepperState.ist): the absolute grid index K of the last grid point, the
# phase (0 Newton, 1 linear deviation), the stage values Z are valid for step K (the table
# steps: the predictor from the last step is valid), calm steps in a row (the predictor's
# error below the switch tolerance; -1: the grid's fresh mode, the last step needed Newton
# matrices built at it), grid (or table) steps taken, Newton steps, right-hand side calls.
IST_K, IST_LINEAR, IST_Z_VALID, IST_CALM, IST_GRID_STEPS, IST_NEWTON_STEPS, IST_RHS_CALLS = range(7)
IST_N = 7

# The pressure input's linear response (input_response; periodic.PeriodicStepperState.lin):
# mode (1 linear), steps since the last check, exact steps left before the next try, the
# length of that wait, linear steps, checks, failed checks, the last check's error (milli
# tolerance units), the steps of the current size taken in a row at the current speed
# (Simulator._advance_table: the step table after a third of a revolution of them, the
# response after one)
LN_MODE, LN_SINCE, LN_BACKOFF, LN_WAIT, LN_STEPS, LN_CHECKS, LN_FAILS, LN_LASTERR, LN_HELD = range(9)
LN_N = 9


def radau_failure(code: int, t: float) -> str:
    """The StepFailure message of a non-zero radau_advance return code."""
    if code == 2:
        return (f"the integrator's step budget ran out at t = {t:.9g} s (a mean step below "
                f"{RADAU_MIN_MEAN_STEP:g} s: the parameters make the model too stiff to integrate)")
    return f"step size fell below the minimum at t = {t:.9g} s"


class CompiledStepperState:
    """The compiled Radau's whole memory, as flat arrays; ``copy()`` is exact.

    Same content as :class:`~compressor_dynamics.stepping.StepperState` (time, y, next step,
    f, Jacobian, LU pairs, step-control history, last collocation polynomial, counters).
    """

    def __init__(self, t, y, h, full_lu: bool = False):
        n = y.size
        self.sc = np.full(SC_N, np.nan)  # scalars, SC_*
        self.sc[SC_T], self.sc[SC_H] = t, h
        self.fl = np.zeros(FL_N, dtype=np.int64)  # flags, FL_*
        self.cnt = np.zeros(CN_N, dtype=np.int64)  # counters, CN_*
        self.y = np.array(y, dtype=float)
        self.f = np.zeros(n)
        self.jac = np.zeros((n, n))
        # y = (q, q'): the Newton matrices are factorised as m x m Schur complements;
        # full_lu: any state vector, n x n factors (the gas cycle's valve model)
        m = n if full_lu else n // 2
        self.lu_r = np.zeros((m, m))
        self.piv_r = np.zeros(m, dtype=np.int64)
        self.lu_c = np.zeros((m, m), dtype=np.complex128)
        self.piv_c = np.zeros(m, dtype=np.int64)
        self.y_old = np.zeros(n)
        self.Q = np.zeros((n, 3))

    @property
    def t(self) -> float:
        return float(self.sc[SC_T])

    @property
    def counters(self):
        c = self.cnt
        return Counters(int(c[CN_NFEV]), int(c[CN_NJEV]), int(c[CN_NLU]), int(c[CN_NSTEP]), int(c[CN_NREJECT]))

    def copy(self) -> "CompiledStepperState":
        new = CompiledStepperState.__new__(CompiledStepperState)
        for k, v in self.__dict__.items():
            new.__dict__[k] = v.copy()
        return new

    def __deepcopy__(self, memo):
        return self.copy()

    def forget_history(self) -> None:
        """As StepperState.forget_history: inputs changed, f must be re-evaluated."""
        self.fl[FL_F] = 0
        self.fl[FL_JAC_CURRENT] = 0
