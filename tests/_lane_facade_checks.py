"""The facades' lane (``SimulatorFacade._lane_step``) checked on CompressorDynamics facade
objects in this process, without pythonfmu. Run by tests/test_pressure_lane.py in a
subprocess: a test process must not import fmu_support or a facade script, which the FMUs it
loads would then share (tests/test_fmu_compressor.py)."""

from __future__ import annotations

import numpy as np
import pytest

from compressor_dynamics.simulation import OUTPUT_NAMES
from test_pressure_lane import CYCLE, H, W, _feed  # (the library checks: their input and constants)


def _facade(name, source, solver, **reals):
    """A CompressorDynamics facade in this process (no pythonfmu wrapper), initialised with
    the pressure source and solver method given and the Real start values ``reals``: (f, vr)."""
    from CompressorDynamics import CompressorDynamics

    f = CompressorDynamics(instance_name=name, resources=None)
    vr = {v.name: v.value_reference for v in f.vars.values()}
    f.setup_experiment(0.0)
    f.enter_initialization_mode()
    f.set_string([vr["pressure_source"], vr["solver.method"]], [source, solver])
    if reals:
        f.set_real([vr[n] for n in reals], list(reals.values()))
    f.exit_initialization_mode()
    return f, vr


@pytest.fixture()
def facades():
    """Two CompressorDynamics facades, the pressure input, the periodic solver; the second
    never takes the lane."""

    def make(lane):
        f, vr = _facade("lane" if lane else "general", "input", "periodic", speed=W, pressure=float(CYCLE.pressure(0.0)))
        if not lane:
            f._lane_step = lambda t, dt: False
        return (f, vr, _count_lane(f))
    return make(True), make(False)


def _count_lane(f) -> list:
    """What each try of ``f``'s lane returns, recorded in the list returned."""
    calls = []
    inner = f.lane_advance

    def counted():
        lane = inner()
        if lane is None:
            return None
        step, names = lane
        return (lambda *a: calls.append(step(*a)) or calls[-1]), names
    f.lane_advance = counted
    return calls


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
    f.set_real([vr["torque"]], [1.0])  # another input's new value (ignored in speed drive): the general path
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
    """The adaptive Radau: the facade does not try the lane at every step (lane_advance)."""
    f, vr = _facade("radau", "cycle", "radau")
    for k in range(5):
        assert f.do_step(k * H, H)
    assert "_lane_names" not in f.__dict__ and f.lane_advance() is None


@pytest.mark.parametrize("h", [H, 1e-3])
def test_the_internal_cycles_lane_gives_the_general_paths_numbers(h):
    """An internal pressure source with the periodic solver: the steps after which nothing was
    set (or inputs to the same values) are the lane's (Simulator.advance_held, in place), bit for
    bit the general path's; an input set to a new value goes through the general path."""
    (lane, vr), (general, _) = (_facade(name, "cycle", "periodic", speed=W) for name in ("lane", "general"))
    calls = _count_lane(lane)
    general._lane_step = lambda t, dt: False
    out_vrs = [vr[n] for n in OUTPUT_NAMES]

    def run(f, k0, n, speed_set=False):
        rows = []
        for k in range(k0, k0 + n):
            if speed_set:
                f.set_real([vr["speed"]], [W])  # (the value it holds)
            assert f.do_step(k * h, h)
            rows.append(f.get_real(out_vrs))
        return rows

    assert np.array_equal(run(lane, 0, 100), run(general, 0, 100))
    assert np.array_equal(run(lane, 100, 20, True), run(general, 100, 20, True))
    assert sum(c is not None for c in calls) >= 100  # the steady steps (the start's first is the general path's)
    n0 = len(calls)
    lane.set_real([vr["speed"]], [1.01 * W])  # a new speed: the general path
    general.set_real([vr["speed"]], [1.01 * W])
    assert np.array_equal(run(lane, 120, 3), run(general, 120, 3))
    assert len(calls) == n0 + 2  # (the first of them through the general path; then the new speed is held)
    assert lane.time == general.time and lane.state.t == general.state.t


def test_a_master_that_sets_every_input_keeps_the_lane(facades):
    """Other inputs set at every step to the values the last step was taken with keep the lane
    (fmpy's simulate_fmu sets every input of its table at every step); one that differs, even
    after it was set back and forth between steps, does not."""
    (f, vr, calls), (general, vr2, _) = facades
    _drive(f, vr, 0, 300)
    _drive(general, vr2, 0, 300)
    out_vrs = [vr[n] for n in OUTPUT_NAMES]

    def step(inst, k, speed, between=None):
        p, r = _feed(inst.get_real([vr["crank.angle"]])[0])
        if between is not None:  # set, read (the feedthrough refreshes the outputs), set back
            inst.set_real([vr["speed"]], [between])
            inst.get_real(out_vrs)
        inst.set_real([vr["speed"], vr["pressure"], vr["pressure_rate"], vr["torque"]], [speed, p, r, 0.0])
        assert inst.do_step(k * H, H)
        return inst.get_real(out_vrs)

    n0 = len(calls)
    rows = [step(f, k, W) for k in range(300, 340)]
    assert np.array_equal(rows, [step(general, k, W) for k in range(300, 340)])
    assert sum(c is not None for c in calls[n0:]) >= 35  # the lane, but for a check
    n0 = len(calls)
    assert np.array_equal(step(f, 340, W, between=1.01 * W), step(general, 340, W, between=1.01 * W))
    assert len(calls) == n0 + 1  # speed back at the step's value: the lane was tried
    f.set_real([vr["speed"]], [1.01 * W])
    f.get_real(out_vrs)
    n0 = len(calls)
    p, r = _feed(f.get_real([vr["crank.angle"]])[0])
    f.set_real([vr["pressure"], vr["pressure_rate"]], [p, r])
    assert f.do_step(341 * H, H) and len(calls) == n0  # another speed: the general path


def test_the_lane_leaves_no_objects_behind(facades):
    """A run's steady steps (set the pressure, step, read every output) leave no object for the
    garbage collector: its collections would otherwise walk the importer's whole heap during a
    run (a full one is ~50 ms in a process with fmpy and numba loaded). The importer keeps
    what it reads; here the rows are dropped."""
    import gc

    (f, vr, calls), _ = facades
    _drive(f, vr, 0, 300)  # into the linear mode, the tables built
    out_vrs = [vr[n] for n in OUTPUT_NAMES]
    feeds = [_feed(W * H * k) for k in range(300, 1300)]  # (the ideal cycle's own angles)
    gc.collect()
    gc.disable()
    try:
        before = len(gc.get_objects())
        n0 = len(calls)
        for k, (p, r) in enumerate(feeds, start=300):
            f.set_real([vr["pressure"], vr["pressure_rate"]], [p, r])
            assert f.do_step(k * H, H)
            f.get_real(out_vrs)
        after = len(gc.get_objects())
    finally:
        gc.enable()
    assert sum(c is not None for c in calls[n0:]) >= 900  # the lane took them, but for the checks
    # (calls keeps each step's outputs: arrays, which the collector does not track; a few
    # objects are the bounded memos' entries, one per new span of the master's steps)
    assert after - before < 50, f"{after - before} objects left by 1000 steps"
