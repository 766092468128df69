"""The steady steps without the general path's bookkeeping: the pressure input's
(``Simulator.advance_pressure``) and an internal source's with the inputs held
(``Simulator.advance_held``), both in place, no Inputs, no state copy, and the facades' lane
(``SimulatorFacade._lane_step``: no rollback snapshot, no inputs object; checked in a
subprocess, tests/_lane_facade_checks.py). They must give the numbers of the general path bit
for bit, take the steady steps, and leave everything untouched where they decline a step
(docs/performance.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compressor_dynamics import gas, kernels, parameters
from compressor_dynamics.simulation import Inputs, Simulator

pytestmark = pytest.mark.skipif(not kernels.available(), reason="the periodic solver needs numba")

P = parameters.preset()
W = P.speed
CYCLE = gas.IdealCycle(P)
H = 1e-4


def _feed(phi):
    """The ideal cycle through the input: the pressure at phi and the chord to the next step."""
    p0, p1 = float(CYCLE.pressure(phi)), float(CYCLE.pressure(phi + W * H))
    return p0, (p1 - p0) / H


def _in_linear_mode(sim, n=260):
    st = sim.initial_state(Inputs(speed=W, pressure=CYCLE.pressure(0.0)))
    for k in range(n):
        p, r = _feed(st.y[4])
        st = sim.advance(st, (k + 1) * H, Inputs(speed=W, pressure=p, pressure_rate=r))
    assert st.stepper.lin[kernels.LN_MODE] == 1
    return st


def _arrays(state):
    s = state.stepper
    return [s.yg.copy(), s.e.copy(), s.lin.copy(), s.lok.copy(), s.ist.copy(), s.Z.copy(), s.theta.copy(),
            np.array([s.t, state.t_in])]


def _same(a, b):
    return all(np.array_equal(x, y) for x, y in zip(a, b))


def test_advance_pressure_is_advance_bit_for_bit_and_takes_the_steady_steps():
    sim = Simulator(P, "flexible", "speed", None, solver="periodic")
    a = _in_linear_mode(sim)
    b = a.copy()
    checks0 = a.stepper.counters["input_checks"]
    taken = 0
    for k in range(700):  # across several checks (the lane takes them too)
        p, r = _feed(a.y[4])
        t_end = a.t + H
        inp = Inputs(speed=W, pressure=p, pressure_rate=r)
        out = sim.advance_pressure(a, t_end, p, r)
        if out is None:  # (a failed check: the general path)
            a = sim.advance(a, t_end, inp)
            out = sim.outputs(a, inp)
        else:
            taken += 1
        b = sim.advance(b, t_end, inp)
        assert np.array_equal(out, sim.outputs(b, inp)) and np.array_equal(a.y, b.y) and a.t == b.t
        assert a.held == b.held and a.t_in == b.t_in and _same(_arrays(a), _arrays(b))
    assert a.stepper.counters["input_checks"] >= checks0 + 5  # the checks happened
    assert taken == 700  # (none failed)


def test_advance_pressure_declines_and_leaves_the_state_untouched():
    sim = Simulator(P, "flexible", "speed", None, solver="periodic")
    st = _in_linear_mode(sim)
    p, r = _feed(st.y[4])
    t_end = st.t + H
    before = _arrays(st)
    for bad in [(0.0, r), (-1.0, r), (math.nan, r), (2e9, r), (p, math.inf), (p, math.nan), (p, 2e12)]:
        assert sim.advance_pressure(st, t_end, *bad) is None
    for t_bad in (st.t, st.t - H, math.nan, math.inf):
        assert sim.advance_pressure(st, t_bad, p, r) is None
    assert sim.advance_pressure(st, st.t + 2.7 * H, p, r) is None  # a new step size: its own tables first
    # a check due and failing (a tolerance nothing meets): declined, nothing written -- the
    # kernel decides before it writes, the failed check's counters are put back
    st.stepper.lin[kernels.LN_SINCE] = 10 ** 6
    before = _arrays(st)
    sim.periodic_solver._linear_tol = -1.0
    assert sim.advance_pressure(st, t_end, p, r) is None
    assert _same(_arrays(st), before)
    # ... and where it passes, the check and the step are taken in place, as advance takes them
    del sim.periodic_solver._linear_tol  # (the class's again)
    other = st.copy()
    out = sim.advance_pressure(st, t_end, p, r)
    ref = sim.advance(other, t_end, Inputs(speed=W, pressure=p, pressure_rate=r))
    assert st.stepper.counters["input_checks"] == before[2][kernels.LN_CHECKS] + 1
    assert np.array_equal(out, ref.out) and _same(_arrays(st), _arrays(ref))
    # out of the linear mode (a fresh start), another solver, a pressure source
    fresh = sim.initial_state(Inputs(speed=W, pressure=p))
    assert sim.advance_pressure(fresh, H, p, r) is None
    radau = Simulator(P, "flexible", "speed", None)
    assert radau.advance_pressure(radau.initial_state(Inputs(speed=W, pressure=p)), H, p, r) is None
    cyc = Simulator(P, "flexible", "speed", CYCLE, solver="periodic")
    assert cyc.advance_pressure(cyc.initial_state(Inputs(speed=W)), H, p, r) is None


def test_advance_held_is_advance_bit_for_bit_and_declines_untouched():
    """An internal source (the ideal cycle), the periodic solver, the inputs held: in place,
    the numbers advance + outputs give, over the start transient's Newton steps and the linear
    grid steps; None and the state untouched off the grid (a new speed), with block motion,
    for a non-advancing time, and where the kernel fails (a Newton iteration cap of 0)."""
    sim = Simulator(P, "flexible", "speed", CYCLE, solver="periodic")
    inp = Inputs(speed=W)
    a = sim.advance(sim.initial_state(inp), H, inp)
    b = a.copy()
    taken = 0
    for k in range(400):
        t_end = a.t + H
        out = sim.advance_held(a, t_end)
        if out is None:  # (off the grid: the start's adaptive Radau up to the next grid point)
            a = sim.advance(a, t_end, inp)
            out = sim.outputs(a, inp)
        else:
            taken += 1
        b = sim.advance(b, t_end, inp)
        assert np.array_equal(out, sim.outputs(b, inp)) and np.array_equal(a.y, b.y)
        assert a.t == b.t and a.t_in == b.t_in and a.held == b.held and _same(_arrays(a), _arrays(b))
    assert taken >= 395, taken
    # two states stepped in turn: the kernel's bound entry point follows the state it is given
    twin = a.copy()
    for t_end in (a.t + H, a.t + 2 * H):
        assert np.array_equal(sim.advance_held(twin, t_end), sim.advance_held(a, t_end))
        assert _same(_arrays(twin), _arrays(a))
    c = a.stepper.counters  # (both kinds of grid step: the start transient's Newton ones, then linear)
    assert 0 < c["newton_steps"] < c["grid_steps"]
    before = _arrays(a)
    for t_bad in (a.t, a.t - H, math.nan, math.inf):
        assert sim.advance_held(a, t_bad) is None
    moved = sim.advance(a.copy(), a.t + H, Inputs(speed=1.01 * W))  # off the grid at the new speed
    assert sim.advance_held(moved, moved.t + H) is None
    shaken = a.copy()
    shaken.held = shaken.held[:6] + (1.0,) + shaken.held[7:]  # (a block acceleration held)
    assert sim.advance_held(shaken, a.t + H) is None
    sim.periodic_solver._newton_maxiter = 0  # the kernel fails: declined, its partial writes undone
    a.stepper.ist[kernels.IST_LINEAR] = 0  # (out of the linear grid mode: Newton steps)
    before = _arrays(a)
    assert sim.advance_held(a, a.t + H) is None and _same(_arrays(a), before)
    radau = Simulator(P, "flexible", "speed", CYCLE)
    assert radau.advance_held(radau.initial_state(inp), H) is None


def test_the_facades_lane_in_a_process_of_its_own():
    """tests/_lane_facade_checks.py: the lane gives the general path's numbers bit for bit and
    takes the steady steps, also when a master sets every input at every step; it declines
    other inputs' new values, bad values, wrong times and steps
    (which the general path rejects, nothing half-written); it is not tried where the
    library can never take it."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                          str(root / "tests" / "_lane_facade_checks.py")],
                         cwd=root, env={**__import__("os").environ, "PYTHONPATH": f"{root / 'fmu_src'}:{root}"},
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    assert "7 passed" in run.stdout and "failed" not in run.stdout
