"""The pressure input's steady step without the general path's bookkeeping:
``Simulator.advance_pressure`` (in place, no Inputs, no state copy) and the facades' lane
(``SimulatorFacade._lane_step``: no rollback snapshot, no inputs object). Both must give the
numbers of the general path bit for bit, take the steady steps, and leave everything
untouched where they decline a step (docs/performance.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compressor_dynamics import _compiled, gas, parameters
from compressor_dynamics.simulation import OUTPUT_NAMES, Inputs, Simulator

pytestmark = pytest.mark.skipif(not _compiled.available(), reason="the periodic solver needs numba")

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
    assert st.stepper.lin[_compiled.LN_MODE] == 1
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
    for k in range(200):  # across several checks (the lane takes them too)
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
    assert taken == 200  # (none failed)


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
    st.stepper.lin[_compiled.LN_SINCE] = 10 ** 6
    before = _arrays(st)
    sim._linear_tol = -1.0
    assert sim.advance_pressure(st, t_end, p, r) is None
    assert _same(_arrays(st), before)
    # ... and where it passes, the check and the step are taken in place, as advance takes them
    sim._linear_tol = Simulator._linear_tol
    other = st.copy()
    out = sim.advance_pressure(st, t_end, p, r)
    ref = sim.advance(other, t_end, Inputs(speed=W, pressure=p, pressure_rate=r))
    assert st.stepper.counters["input_checks"] == before[2][_compiled.LN_CHECKS] + 1
    assert np.array_equal(out, ref.out) and _same(_arrays(st), _arrays(ref))
    # out of the linear mode (a fresh start), another solver, a pressure source
    fresh = sim.initial_state(Inputs(speed=W, pressure=p))
    assert sim.advance_pressure(fresh, H, p, r) is None
    radau = Simulator(P, "flexible", "speed", None)
    assert radau.advance_pressure(radau.initial_state(Inputs(speed=W, pressure=p)), H, p, r) is None
    cyc = Simulator(P, "flexible", "speed", CYCLE, solver="periodic")
    assert cyc.advance_pressure(cyc.initial_state(Inputs(speed=W)), H, p, r) is None


# ---------------------------------------------------------------------------- the facade's lane
@pytest.fixture()
def facades(monkeypatch):
    """Two CompressorDynamics facades in this process (no pythonfmu wrapper), the pressure
    input, the periodic solver; the second never takes the lane."""
    from CompressorDynamics import CompressorDynamics

    def make(lane):
        f = CompressorDynamics(instance_name="lane" if lane else "general", resources=None)
        vr = {v.name: v.value_reference for v in f.vars.values()}
        f.setup_experiment(0.0)
        f.enter_initialization_mode()
        f.set_string([vr["pressure_source"], vr["solver.method"]], ["input", "periodic"])
        f.set_real([vr["speed"], vr["pressure"]], [W, float(CYCLE.pressure(0.0))])
        f.exit_initialization_mode()
        if not lane:
            f._lane_step = lambda t, dt: False
        calls = []
        inner = f.advance_lane
        f.advance_lane = lambda *a: calls.append(inner(*a)) or calls[-1]
        return f, vr, calls
    return make(True), make(False)


def _drive(f, vr, k0, n):
    out_vrs = [vr[n] for n in OUTPUT_NAMES]
    rows = []
    for k in range(k0, k0 + n):
        p, r = _feed(f.get_real([vr["crank.angle"]])[0])
        f.set_real([vr["pressure"], vr["pressure_rate"]], [p, r])
        assert f.do_step(k * H, H)
        rows.append(f.get_real(out_vrs))
    return rows


def test_lane_gives_the_general_paths_numbers_and_takes_the_steady_steps(facades):
    (lane, vr, calls), (general, vr2, _) = facades
    assert np.array_equal(_drive(lane, vr, 0, 500), _drive(general, vr2, 0, 500))
    taken = sum(c is not None for c in calls)
    assert taken >= 250  # the linear mode starts after a revolution (184 steps); checks every 32
    assert lane.time == general.time


def test_lane_declines_what_only_the_general_path_may_take(facades):
    """Another input set, a bad pressure, a wrong time or step: the general path takes or
    rejects the step (its messages), nothing is half-written."""
    (f, vr, calls), _ = facades
    _drive(f, vr, 0, 300)
    k = 300
    n_calls = len(calls)
    f.set_real([vr["torque"]], [0.0])  # another input set (the same value): the general path
    p, r = _feed(f.get_real([vr["crank.angle"]])[0])
    f.set_real([vr["pressure"], vr["pressure_rate"]], [p, r])
    assert f.do_step(k * H, H) and len(calls) == n_calls
    k += 1
    _drive(f, vr, k, 3)
    k += 3
    t, state_t = f.time, f.state.t
    outs = f.get_real([vr["bearing.primary.force.x"]])
    f.set_real([vr["pressure"]], [-5.0])  # out of bounds: the library's message, the step discarded
    assert not f.do_step(k * H, H)
    assert f.time == t and f.state.t == state_t and f.get_real([vr["bearing.primary.force.x"]]) == outs
    p, r = _feed(f.get_real([vr["crank.angle"]])[0])
    f.set_real([vr["pressure"], vr["pressure_rate"]], [p, r])
    assert not f.do_step((k + 1) * H, H)  # the wrong communication point
    assert not f.do_step(k * H, 2.0)  # above max_communication_step
    assert f.time == t and f.state.t == state_t
    assert f.do_step(k * H, H)


def test_no_lane_where_the_library_can_never_take_it():
    """An internal pressure source (or the adaptive Radau): the facade does not try the lane at
    every step (lane_possible), and asks again when the simulator is rebuilt."""
    from CompressorDynamics import CompressorDynamics

    f = CompressorDynamics(instance_name="cycle", resources=None)
    vr = {v.name: v.value_reference for v in f.vars.values()}
    f.setup_experiment(0.0)
    f.enter_initialization_mode()
    f.set_string([vr["pressure_source"], vr["solver.method"]], ["cycle", "periodic"])
    f.exit_initialization_mode()
    for k in range(5):
        assert f.do_step(k * H, H)
    assert "_lane_names" not in f.__dict__ and not f.lane_possible()
