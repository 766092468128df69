"""Compiled (numba) kernels of the flexible model, the gas cycle's valve model and their solvers.

The same equations as the numpy path (:mod:`..flexible`, :mod:`..valves`; the reference,
and the tests check that both give the same numbers), written point by point so that numba
compiles them into tight loops, and the steppers on them. One module per concept:

- :mod:`.layout`: the coordinates', packed parameters', outputs' and packed tables' indices;
  :mod:`.state`: the steppers' state arrays and their slots; :mod:`.model_data`: the model
  data the kernels take (:class:`ModelData`, :func:`pack`, :func:`workspace`);
- :mod:`.rigid`, :mod:`.mechanism`, :mod:`.jacobian`, :mod:`.mechanism_outputs`: the
  mechanism's equations, its Jacobian and outputs; :mod:`.films`: the journal-bearing laws;
  :mod:`.sources`: the pressure sources; :mod:`.gas_valves`: the valve model;
- :mod:`.linalg`: LU; :mod:`.radau`: the adaptive Radau IIA; :mod:`.periodic_grid`,
  :mod:`.table_steps`, :mod:`.input_response`: the periodic solver's grid, its steps with
  the pressure input and the input's linear response; :mod:`.batch`: kernels over K states;
- :mod:`.cache`: the content-keyed on-disk cache and the first-compile notice.

numba is optional: without it the layouts, the model data and the stepper state import,
:func:`available` is False and the numpy path runs.
"""

from __future__ import annotations

try:  # numba is optional: without it the numpy path is used
    import numba
except ImportError as _exc:  # exercised where numba is missing (tests/test_packaging.py)
    import warnings

    numba = None
    if __name__.partition(".")[0] == "compressor_dynamics":  # (an FMU's renamed copy, compressor_dynamics_<hash>,
        # says it through the FMI logger instead: fmu_support's check of the optional requirements)
        warnings.warn(f"{__name__.partition('.')[0]}: numba cannot be imported ({_exc}): the compiled kernels are "
                      f"off and the numpy path runs (about 50x slower; solver 'periodic' needs numba). "
                      f"pip install numba", RuntimeWarning, stacklevel=2)

from .cache import COMPILE_NOTICE, SOURCE_FILES, cache_dir  # noqa: F401
from .layout import (GM_TIN, GM_V0, GM_VD, LI_FIDX, N_OUTPUTS, NQ, SRC_CONSTANT, SRC_CYCLE, SRC_TABLE)  # noqa: F401
from .model_data import ModelData, Packed, gas_model_data, pack, workspace  # noqa: F401
from .state import (CN_NFEV, CN_NJEV, CN_NLU, CN_NREJECT, CN_NSTEP, FL_F, FL_JAC, FL_JAC_CURRENT, FL_LU, FL_Q,  # noqa: F401
                    IST_CALM, IST_GRID_STEPS, IST_K, IST_LINEAR, IST_N, IST_NEWTON_STEPS, IST_RHS_CALLS,
                    IST_Z_VALID, LN_BACKOFF, LN_CHECKS, LN_FAILS, LN_HELD, LN_LASTERR, LN_MODE, LN_N, LN_SINCE,
                    LN_STEPS, LN_WAIT, SC_ERR_OLD, SC_H, SC_H_NEWTON, SC_H_OLD, SC_LU_H, SC_T, SC_T_OLD,
                    CompiledStepperState, radau_failure)


def available() -> bool:
    """Whether numba imports (the compiled kernels below exist)."""
    return numba is not None


def entry_point(kernel, args):
    """``kernel``'s compiled entry point for the types of ``args`` (loaded or compiled where
    needed), or ``kernel`` itself where numba has no such interface. Calling it skips the
    dispatcher's typing of every argument at every call (the model data's named tuple alone
    costs more than a steady grid step's own work: docs/performance.md item 22); the caller
    must pass arguments of exactly those types: keep the objects, compare them by identity."""
    try:
        return kernel.compile(tuple(kernel.typeof_pyval(a) for a in args))
    except AttributeError:  # pragma: no cover - numba changed its dispatcher
        return kernel


CACHE_PATH = None
if numba is not None:
    from . import cache as _cache

    # before any kernel module: a dispatcher picks its cache locator when it is created
    CACHE_PATH = _cache.install_content_cache_locator()
    try:
        _cache.announce_first_compile(CACHE_PATH)
    except (ImportError, AttributeError):  # pragma: no cover - numba changed its event API
        pass
    from .batch import fd_jacobians_outputs, outputs_at, rhs_at, rhs_batch  # noqa: F401
    from .gas_valves import gas_jacobian, gas_rhs_ramp, gas_valves_derivatives  # noqa: F401
    from .input_response import linear_input_advance, linear_input_check  # noqa: F401
    from .jacobian import hybrid_jacobian  # noqa: F401
    from .mechanism import evaluate, evaluate_at, flex_rhs, frame_now  # noqa: F401
    from .mechanism_outputs import flex_outputs, flex_outputs_rhs  # noqa: F401
    from .periodic_grid import (grid_residuals, newton_inverses, orbit_newton_update,  # noqa: F401
                                periodic_advance, periodic_advance_out, periodic_trajectory, rigid_jacobians)
    from .radau import radau_advance  # noqa: F401
    from .sources import source_pressure, source_pressures  # noqa: F401
    from .table_steps import table_advance, table_advance_out  # noqa: F401
