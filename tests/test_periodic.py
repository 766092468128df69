"""The periodic solver (compressor_dynamics.periodic) against the adaptive Radau of the same
equations: its orbit is the exact model's steady state, its transient the exact transient,
and it hands over to Radau wherever its case ends (derivation §6, docs/performance.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compressor_dynamics import gas, kernels, parameters, periodic, steady
from compressor_dynamics.flexible import NQ
from compressor_dynamics.simulation import OUT, Inputs, Simulator

pytestmark = pytest.mark.skipif(not kernels.available(), reason="the periodic solver needs numba")

P = parameters.preset()
W = P.speed
T_REV = 2 * math.pi / W
CYCLE = gas.IdealCycle(P)
INP = Inputs(speed=W)
M = 90  # samples per revolution
FORCES = slice(OUT["bearing.primary.force.x"], OUT["pin.force.z"] + 1)


def exact(seconds, times=None, speed=W):
    """Adaptive Radau at rtol 1e-9 from the quasi-static start: outputs at ``times``."""
    sim = Simulator(P, "flexible", "speed", CYCLE, rtol=1e-9, backend="numba")
    inp = Inputs(speed=speed)
    st = sim.initial_state(inp)
    st, out = sim.trajectory(st, times, inp)
    return st, out


@pytest.fixture(scope="module")
def steady_exact():
    """The exact model's 13th revolution (the start transient has decayed by e^-15)."""
    times = 12 * T_REV + T_REV / M * np.arange(1, M + 1)
    return times, exact(None, times)[1]


def orbit_outputs(sim, orb, times):
    rows = []
    for t in times:
        out = np.empty(len(OUT))
        kernels.flex_outputs(t, orb.orbit_state(W * t), orb.md, sim._vol, sim._clear, out)
        rows.append(out)
    return np.array(rows)


def max_err(a, b):
    """Largest force difference relative to the largest primary-bearing force."""
    return np.max(np.abs(a[:, FORCES] - b[:, FORCES])) / np.max(np.abs(b[:, :3]))


def summary_err(a, b):
    sa, sb = steady.summarize(a, "flexible"), steady.summarize(b, "flexible")
    return max(abs(sa[g][k] / sb[g][k] - 1) for g in ("rms_load_N", "max_load_N") for k in parameters.BEARINGS)


def test_orbit_is_the_steady_state_of_the_exact_model_and_converges_with_the_grid(steady_exact):
    times, ref = steady_exact
    errs = []
    for n_grid in (24, 48, 96):
        sim = Simulator(P, "flexible", "speed", CYCLE, solver="periodic", n_grid=n_grid)
        rows = orbit_outputs(sim, sim.orbit(W), times)
        errs.append((max_err(rows, ref), summary_err(rows, ref)))
    # measured 4.5e-4 / 1.7e-5 at the default 48 (61 steps per revolution); 2.0e-4 summaries at 24
    assert errs[1][0] < 1e-3 and errs[1][1] < 1e-4, errs
    assert errs[0][1] < 1e-3, errs
    assert errs[2][0] < errs[1][0] < errs[0][0], errs  # converges with the grid


def test_orbit_is_periodic_under_independent_integration():
    """The adaptive Radau started on the orbit at a grid point returns to it one revolution later."""
    sim = Simulator(P, "flexible", "speed", CYCLE, solver="periodic")
    orb = sim.orbit(W)
    y0 = orb.Y[0].copy()
    ex = Simulator(P, "flexible", "speed", CYCLE, rtol=1e-10, backend="numba")
    st = ex.initial_state(INP)
    st.stepper.y[:] = y0
    t0 = y0[4] / W
    st.stepper.sc[kernels.SC_T] = t0
    st = ex.advance(st, t0 + T_REV, INP)
    scale = ex.integrator.atol
    d = (st.y - y0)[periodic.FIDX] / scale[periodic.FIDX]
    defl = orb.deflection_scale  # the orbit's largest deflection from the rigid motion, same units
    assert np.max(np.abs(d)) < 1e-3 * defl, (np.max(np.abs(d)), defl)
    # and the orbit is not the rigid motion: its deflections are what the test resolves
    assert defl > 1e4


def test_transient_from_the_quasi_static_start_is_the_exact_one():
    times = 1e-3 * np.arange(1, 151)
    _, ref = exact(None, times)
    sim = Simulator(P, "flexible", "speed", CYCLE, solver="periodic")
    st, rows = sim.trajectory(sim.initial_state(INP), times, INP)
    c = st.stepper.counters
    assert c["linear"] and c["newton_steps"] > 0 and c["grid_steps"] > 0
    n = int(round(T_REV / 1e-3))
    assert max_err(rows[:n], ref[:n]) < 1e-3  # the first revolution (Newton on the exact equations)
    assert max_err(rows, ref) < 1e-3  # measured 4.8e-4


def test_trajectory_equals_advance_and_a_copied_state_continues_identically():
    sim = Simulator(P, "flexible", "speed", CYCLE, solver="periodic")
    st = sim.initial_state(INP)
    rows, h = [], 1e-3
    for k in range(1, 41):
        st = sim.advance(st, k * h, INP)
        rows.append(sim.outputs(st, INP))
        if k == 20:
            saved = st.copy()
    _, traj = sim.trajectory(sim.initial_state(INP), h * np.arange(1, 41), INP)
    assert np.array_equal(np.array(rows), traj)
    again = [sim.outputs(s, INP) for s in [saved] for _ in [0]]
    for k in range(21, 41):
        saved = sim.advance(saved, k * h, INP)
        again.append(sim.outputs(saved, INP))
    assert np.array_equal(np.array(again[1:]), traj[20:])


def test_communication_points_inside_grid_steps_do_not_change_the_solution():
    """Outputs at 1e-4 s and at 1e-3 s steps agree where they coincide (dense output only)."""
    sim = Simulator(P, "flexible", "speed", CYCLE, solver="periodic")
    _, fine = sim.trajectory(sim.initial_state(INP, start="periodic"), 1e-4 * np.arange(1, 301), INP)
    _, coarse = sim.trajectory(sim.initial_state(INP, start="periodic"), 1e-3 * np.arange(1, 31), INP)
    assert max_err(fine[9::10], coarse) < 1e-12


def test_speed_ramp_and_new_speed_leave_and_rejoin_the_grid():
    """Constant speed, a ramp (adaptive Radau), a new constant speed (a second orbit): the same
    as the adaptive Radau throughout, and the grid takes over again."""
    h = 1e-3
    w2 = 1.05 * W
    schedule = [Inputs(speed=W)] * 30 + [Inputs(speed=W + (w2 - W) * k / 20, speed_rate=(w2 - W) / (20 * h)) for k in range(20)]
    schedule += [Inputs(speed=w2)] * 120
    runs = []
    for solver in ("radau", "periodic"):
        sim = Simulator(P, "flexible", "speed", CYCLE, solver=solver, rtol=1e-8 if solver == "radau" else 1e-6,
                        backend="numba")
        st = sim.initial_state(schedule[0])
        rows = []
        for k, inp in enumerate(schedule):
            st = sim.advance(st, (k + 1) * h, inp)
            rows.append(sim.outputs(st, inp))
        runs.append((sim, st, np.array(rows)))
    (_, _, ref), (sim, st, rows) = runs
    assert set(sim.periodic_solver._orbits) == {W, w2}
    assert st.stepper.radau is None and st.stepper.counters["linear"]
    assert max_err(rows, ref) < 1e-3, max_err(rows, ref)
    assert abs(rows[-1, OUT["crank.speed"]] - w2) < 1e-9 * w2


def test_block_motion_falls_back_to_radau():
    from compressor_dynamics.flexible import Frame

    moving = Inputs(speed=W, frame=Frame(acceleration=[0.5, 0.0, 0.0]))
    sim = Simulator(P, "flexible", "speed", CYCLE, solver="periodic")
    ref = Simulator(P, "flexible", "speed", CYCLE, backend="numba")
    a, b = sim.initial_state(moving), ref.initial_state(moving)
    for k in range(1, 6):
        a, b = sim.advance(a, k * 1e-3, moving), ref.advance(b, k * 1e-3, moving)
    assert a.stepper.radau is not None
    assert np.array_equal(sim.outputs(a, moving), ref.outputs(b, moving))


def test_grid_puts_every_breakpoint_on_a_grid_point_and_refines_after_it():
    n = 48
    phi = periodic._grid(n, CYCLE.breakpoints())
    assert phi[-1] - phi[0] == pytest.approx(2 * math.pi, abs=1e-12)
    assert np.all(np.diff(phi) > 0)
    u = 2 * math.pi / n
    for b in CYCLE.breakpoints():
        i = np.argmin(np.abs(np.mod(phi - b + math.pi, 2 * math.pi) - math.pi))
        assert abs(np.mod(phi[i] - b + math.pi, 2 * math.pi) - math.pi) < 1e-12
        assert phi[(i + 1) % (phi.size - 1)] - phi[i % (phi.size - 1)] == pytest.approx(u / 16, rel=1e-9) or i == phi.size - 1
    assert np.max(np.diff(phi)) <= u * (1 + 1e-9)
    assert np.array_equal(periodic._grid(n, ()), np.linspace(0, 2 * math.pi, n + 1))


@pytest.mark.parametrize("inverse", ["_newton_inverse", "_newton_inverse_reference"])
def test_newton_inverse_by_schur_complement_is_the_inverse(inverse):
    """Both the compiled Schur-complement inverse and its numpy formula invert M_k, the compiled
    one with the stage Jacobians interpolated from grid Jacobians as it does it (periodic._lerp
    is its reference)."""
    rng = np.random.default_rng(3)
    nf, m = periodic.NF, periodic.NF // 2
    Jg = np.zeros((6, nf, nf))  # grid Jacobians
    Jg[:, :m, m:] = np.eye(m)
    Jg[:, m:, :] = rng.normal(size=(6, m, nf)) * 1e4
    k = rng.integers(0, 5, size=(4, 3))
    w = rng.uniform(size=(4, 3))
    J = periodic._lerp(Jg, k, w[..., None, None])  # (4, 3, nf, nf)
    h = np.array([1e-4, 3e-4, 5e-5, 2e-5])
    Minv = periodic._newton_inverse((Jg, k, w), h) if inverse == "_newton_inverse" else periodic._newton_inverse_reference(J, h)
    for k in range(4):
        Mk = np.eye(3 * nf)
        for i in range(3):
            for j in range(3):
                Mk[i * nf:(i + 1) * nf, j * nf:(j + 1) * nf] -= h[k] * periodic.A_RADAU[i, j] * J[k, j]
        assert np.abs(Minv[k] @ Mk - np.eye(3 * nf)).max() < 1e-10


@pytest.mark.parametrize("kw,message", [
    (dict(model="pinned", drive="torque"), "solver 'periodic' needs the flexible model, the speed drive"),
    (dict(drive="torque"), "the speed drive"),
    (dict(backend="numpy"), "the compiled backend"),
    (dict(n_grid=4), "n_grid must be an integer within [8, 4096], got 4"),
    (dict(n_grid=48.5), "n_grid must be an integer"),
    (dict(solver="bdf"), "solver must be 'auto', 'radau' or 'periodic', got 'bdf'"),
])
def test_bad_solver_settings_are_named(kw, message):
    args = dict(model="flexible", drive="speed", pressure=CYCLE, solver="periodic")
    args.update(kw)
    with pytest.raises(ValueError, match=None) as exc:
        Simulator(P, args.pop("model"), args.pop("drive"), args.pop("pressure"), **args)
    assert message in str(exc.value)


def test_periodic_start_needs_the_periodic_solver():
    sim = Simulator(P, "flexible", "speed", CYCLE)
    with pytest.raises(ValueError, match=r"start must be one of \('quasi-static', 'rigid'\), got 'periodic'"):
        sim.initial_state(INP, start="periodic")
    per = Simulator(P, "flexible", "speed", CYCLE, solver="periodic")
    st = per.initial_state(INP, start="periodic")
    assert st.y[NQ + 4] == W and st.stepper.counters["linear"]


def test_a_decayed_deviation_becomes_zero_not_subnormal():
    """e decays as e^-80t; left alone it reaches subnormal numbers after ~9 s, where every
    product is ~100x slower (measured: 20 s took 1.1 s instead of 0.17 s)."""
    sim = Simulator(P, "flexible", "speed", CYCLE, solver="periodic")
    st, _ = sim.trajectory(sim.initial_state(INP), 1e-2 * np.arange(1, 1201), INP)
    e = st.stepper.e
    assert st.stepper.counters["linear"]
    assert np.all((e == 0.0) | (np.abs(e) > np.finfo(float).tiny)), e
    assert np.all(e == 0.0)  # 12 s: long decayed below 1e-12 tolerance units


def test_table_source_puts_its_large_kinks_on_the_grid():
    """The shipped 1° ideal-cycle table: its valve-event kinks become breakpoints, and the
    periodic solver then matches the adaptive Radau fed the same table (1.7 % off without)."""
    table = gas.CrankAngleTable.from_csv(gas.IDEAL_CYCLE_CSV)
    bp = np.degrees(table.breakpoints())
    events = np.degrees(CYCLE.breakpoints())
    assert 4 <= bp.size <= 64
    for ev in events[[0, 3]]:  # discharge start and TDC: the sharpest, on a knot near each
        assert np.min(np.abs((bp - ev + 180) % 360 - 180)) <= 1.0, (ev, bp)
    times = 12 * T_REV + T_REV / M * np.arange(1, M + 1)
    ex = Simulator(P, "flexible", "speed", table, rtol=1e-9, backend="numba")
    _, ref = ex.trajectory(ex.initial_state(INP), times, INP)
    sim = Simulator(P, "flexible", "speed", table, solver="periodic")
    _, rows = sim.trajectory(sim.initial_state(INP, start="periodic"), times, INP)
    assert summary_err(rows, ref) < 3e-4 and max_err(rows, ref) < 2e-3  # measured 8e-5, 8e-4


def test_start_time_and_crank_angle_and_any_communication_steps():
    """t0 and φ0 not zero; the solution at a time does not depend on the communication
    points before it (big steps, tiny steps, one trajectory: the same numbers)."""
    t0, phi0 = 0.37, 1.0
    times = t0 + 1e-3 * np.arange(1, 151)
    ex = Simulator(P, "flexible", "speed", CYCLE, rtol=1e-9, backend="numba")
    _, ref = ex.trajectory(ex.initial_state(INP, t0=t0, crank_angle=phi0), times, INP)
    sim = Simulator(P, "flexible", "speed", CYCLE, solver="periodic")
    _, rows = sim.trajectory(sim.initial_state(INP, t0=t0, crank_angle=phi0), times, INP)
    assert max_err(rows, ref) < 1e-3  # measured 1.4e-4
    big = sim.initial_state(INP, t0=t0, crank_angle=phi0)
    for k in range(1, 4):
        big = sim.advance(big, t0 + 0.05 * k, INP)
    assert np.array_equal(sim.outputs(big, INP), rows[149])
    tiny = sim.initial_state(INP, t0=t0, crank_angle=phi0, start="periodic")
    for k in range(1, 501):
        tiny = sim.advance(tiny, t0 + 1e-6 * k, INP)
    _, one = sim.trajectory(sim.initial_state(INP, t0=t0, crank_angle=phi0, start="periodic"), [t0 + 5e-4], INP)
    assert np.array_equal(sim.outputs(tiny, INP), one[0])


def test_no_orbit_falls_back_to_radau_and_a_periodic_start_is_refused():
    """Bearings 100x softer (deflections far beyond the clearances): the orbit's Newton
    diverges; the periodic solver then integrates with the adaptive Radau (the same numbers
    as solver='radau'), and start='periodic' names the problem."""
    flat = P.to_flat()
    soft = parameters.from_flat({k: v * 0.01 if (".stiffness." in k or ".damping." in k) else v
                                 for k, v in flat.items()})
    cyc = gas.IdealCycle(soft)
    per = Simulator(soft, "flexible", "speed", cyc, solver="periodic")
    rad = Simulator(soft, "flexible", "speed", cyc, backend="numba")
    with pytest.raises(ValueError, match="no periodic orbit at .* diverged"):
        per.initial_state(INP, start="periodic")
    a, b = per.initial_state(INP), rad.initial_state(INP)
    for k in range(1, 4):
        a, b = per.advance(a, k * 1e-3, INP), rad.advance(b, k * 1e-3, INP)
    assert a.stepper.radau is not None
    assert np.array_equal(per.outputs(a, INP), rad.outputs(b, INP))


def _fed(sim, n, h=1e-4, schedule=None, crank_angle=0.0):
    """Drive ``sim`` with the ideal cycle through the pressure input (first-order hold, its
    rate the chord to the next step) for n steps of h from ``crank_angle``; outputs after each step."""
    st = sim.initial_state(Inputs(speed=W, pressure=CYCLE.pressure(crank_angle)), crank_angle=crank_angle)
    rows, t = [], 0.0
    for k in range(n):
        speed, rate = schedule(k) if schedule else (W, 0.0)
        phi = st.y[4]
        p0, p1 = CYCLE.pressure(phi), CYCLE.pressure(phi + speed * h)
        inp = Inputs(speed=speed, speed_rate=rate, pressure=p0, pressure_rate=(p1 - p0) / h)
        t = t + h
        st = sim.advance(st, t, inp)
        rows.append(sim.outputs(st, inp))
    return st, np.array(rows)


def test_pressure_input_table_steps_match_the_exact_model():
    """The periodic solver with the pressure on the input (fixed-size steps, tabulated Newton
    matrices, no orbit) against the adaptive Radau at rtol 1e-9 fed the same input."""
    n = 1500
    _, ref = _fed(Simulator(P, "flexible", "speed", None, rtol=1e-9, backend="numba"), n)
    st, rows = _fed(Simulator(P, "flexible", "speed", None, solver="periodic", input_response="exact"), n)
    rev = int(round(T_REV / 1e-4))
    # every step a table step: the speed the state started at gets its table at once
    assert st.stepper.radau is None and st.stepper.counters["newton_steps"] == n
    assert max_err(rows, ref) < 1e-3  # measured 3.1e-4 (fixed 2° steps across the input's kinks)
    assert summary_err(rows[-rev:], ref[-rev:]) < 1e-3  # measured 4.9e-4
    with pytest.raises(ValueError, match="start 'periodic' needs an internal pressure source"):
        Simulator(P, "flexible", "speed", None, solver="periodic").initial_state(Inputs(speed=W, pressure=2e5), start="periodic")


def test_a_speed_that_changes_at_every_step_builds_no_tables():
    """A motor's speed held over each step, a new value at every step (a master without the
    speed_rate input): the adaptive Radau's steps, no step table built (a table costs many
    steps' worth, wasted on a speed that does not hold); then a speed that holds gets its table
    after a third of a revolution, and the speed the state started at at its first held step."""
    h = 1e-4
    sim = Simulator(P, "flexible", "speed", None, solver="periodic")
    ref = Simulator(P, "flexible", "speed", None)
    a = sim.initial_state(Inputs(speed=W, pressure=CYCLE.pressure(0.0)))
    b = ref.initial_state(Inputs(speed=W, pressure=CYCLE.pressure(0.0)))
    for k in range(80):
        inp = Inputs(speed=W * (1 + 1e-4 * math.sin((k + 1) / 10)), pressure=CYCLE.pressure(a.y[4]))
        a, b = sim.advance(a, (k + 1) * h, inp), ref.advance(b, (k + 1) * h, inp)
    assert not sim.periodic_solver._tables and np.array_equal(sim.outputs(a, inp), ref.outputs(b, inp))
    w2 = 1.01 * W
    third = math.ceil(2 * math.pi / 3 / (w2 * h))  # steps in a third of a revolution
    for k in range(80, 80 + third):
        assert not sim.periodic_solver._tables and a.stepper.radau is not None
        a = sim.advance(a, (k + 1) * h, Inputs(speed=w2, pressure=CYCLE.pressure(a.y[4])))
    assert list(sim.periodic_solver._tables) == [(w2, h)] and a.stepper.radau is None
    k = 80 + third
    a = sim.advance(a, (k + 1) * h, Inputs(speed=W, pressure=CYCLE.pressure(a.y[4])))
    # (its Newton matrices the linear response's, built at once: no step table of its own)
    assert list(sim.periodic_solver._tables) == [(w2, h)] and sim.periodic_solver._responses[(W, h)] is not None and a.stepper.radau is None


def test_table_newton_stops_on_the_estimated_error_left():
    """The table steps stop Newton when θ/(1-θ) x the last correction is below 0.03 atol
    units: on most steps after one iteration, with the numbers of a Newton converged to
    1e-6 atol units (the estimate is right: the error left is θ-small)."""
    n = 600
    sim = Simulator(P, "flexible", "speed", None, solver="periodic", input_response="exact")
    st, rows = _fed(sim, n)
    tight = Simulator(P, "flexible", "speed", None, solver="periodic", input_response="exact")
    tight.periodic_solver._table_newton_tol = 1e-6
    st_t, rows_t = _fed(tight, n)
    assert max_err(rows, rows_t) < 1e-6  # measured 2.2e-7 (the step's own error: 3e-4)
    assert 0.0 < st.stepper.theta[0] < 0.05  # measured 2.4e-3
    per_step = st.stepper.counters["rhs_calls"] / n
    assert per_step < 5.0 < st_t.stepper.counters["rhs_calls"] / n  # measured 4.7 (one iteration: 3) and 9.6


def test_pressure_input_speed_ramp_takes_radau_and_returns():
    h, w2 = 1e-4, 1.02 * W

    def schedule(k):
        if k < 100:
            return W, 0.0
        if k < 200:
            return W + (w2 - W) * (k - 100) / 100, (w2 - W) / (100 * h)
        return w2, 0.0

    _, ref = _fed(Simulator(P, "flexible", "speed", None, rtol=1e-9, backend="numba"), 400, schedule=schedule)
    sim = Simulator(P, "flexible", "speed", None, solver="periodic")
    st, rows = _fed(sim, 400, schedule=schedule)
    # the start speed's Newton matrices are its linear response's (built at once), w2's a step
    # table's (after a third of a revolution; its response would come after a revolution)
    assert st.stepper.radau is None and set(k[0] for k in sim.periodic_solver._tables) == {w2} and sim.periodic_solver._responses[(W, h)] is not None
    assert max_err(rows, ref) < 1e-3


def test_when_grid_newton_never_converges_every_step_falls_back_to_radau():
    """Forced failure of every grid / table Newton step: the run goes on with the adaptive
    Radau (no lost step, no error), with the exact model's numbers. (It once asked Radau for
    a step of 1e-20 s after a fallback that ended on a grid point.)"""
    times = 1e-3 * np.arange(1, 31)
    _, ref = exact(None, times)
    sim = Simulator(P, "flexible", "speed", CYCLE, solver="periodic")
    sim.periodic_solver._newton_tol = 0.0  # no correction is ever below zero: Newton cannot converge
    st, rows = sim.trajectory(sim.initial_state(INP), times, INP)
    assert st.stepper.counters["grid_steps"] == 0 and st.stepper.radau is not None
    assert max_err(rows, ref) < 1e-4  # measured 1.4e-6 (Radau at rtol 1e-6 throughout)
    inp_sim = Simulator(P, "flexible", "speed", None, solver="periodic")
    inp_sim.periodic_solver._table_newton_tol = 0.0
    st2, rows2 = _fed(inp_sim, 50)
    _, ref2 = _fed(Simulator(P, "flexible", "speed", None, rtol=1e-9, backend="numba"), 50)
    assert st2.stepper.radau is not None and max_err(rows2, ref2) < 1e-4


# -- the pressure input's linear response around the reference cycle's orbit (derivation §6.7)

def _fed_scaled(sim, n, shape, h=1e-4):
    """As _fed, with the input pressure shape(p_cycle) instead of the ideal cycle itself."""
    st = sim.initial_state(Inputs(speed=W, pressure=float(shape(CYCLE.pressure(0.0)))))
    rows = []
    for k in range(n):
        phi = st.y[4]
        p0, p1 = float(shape(CYCLE.pressure(phi))), float(shape(CYCLE.pressure(phi + W * h)))
        inp = Inputs(speed=W, pressure=p0, pressure_rate=(p1 - p0) / h)
        st = sim.advance(st, (k + 1) * h, inp)
        rows.append(sim.outputs(st, inp))
    return st, np.array(rows)


@pytest.fixture(scope="module")
def fed_exact_scaled():
    """The adaptive Radau at rtol 1e-9 fed 1.2 x and 0.5 x + 0.5 p_s of the ideal cycle."""
    shapes = {"x1.2": lambda p: 1.2 * p, "x0.5": lambda p: 0.5 * p + 0.5 * CYCLE.p_s}
    return shapes, {k: _fed_scaled(Simulator(P, "flexible", "speed", None, rtol=1e-9, backend="numba"), 1500, f)[1]
                    for k, f in shapes.items()}


def test_pressure_input_linear_response_matches_the_exact_model():
    """The default with the pressure input: the tables are built at the first step (the speed
    the state started at), the checks hand the start transient to the exact table steps
    (measured: three failed checks, the last at step 50; linear from step 115), then every
    step is linear around the ideal cycle's orbit, checked against the exact model every 32
    steps (every 128 after a check well inside the tolerance: here all of them), and the
    numbers are the exact model's."""
    n = 1500
    _, ref = _fed(Simulator(P, "flexible", "speed", None, rtol=1e-9, backend="numba"), n)
    sim = Simulator(P, "flexible", "speed", None, solver="periodic")
    st, _ = _fed(sim, 200)
    c200 = st.stepper.counters
    st, rows = _fed(sim, n)
    c = st.stepper.counters
    rev = int(round(T_REV / 1e-4))
    assert c["input_failed_checks"] == c200["input_failed_checks"] <= 4
    assert (n - 200) / 128 <= c["input_checks"] - c200["input_checks"] < (n - 200) / 32
    assert c["input_linear_steps"] > n - 200 and c["newton_steps"] == n - c["input_linear_steps"]
    # measured 4.5e-4 at 15.7° (the orbit's own error there); 1.07e-3 at the first point after
    # the discharge start without its kink correction (derivation §6.7); the exact table steps 3.1e-4
    assert max_err(rows, ref) < 1e-3
    # measured 4.9e-4 over the revolution to 0.15 s (7.1e-4 without the kink correction); the
    # exact table steps 4.9e-4
    assert summary_err(rows[-rev:], ref[-rev:]) < 1e-3


@pytest.mark.parametrize("after", [0.05, 0.35, 0.65])
def test_linear_response_right_after_the_discharge_kink(after):
    """Communication points ``after`` a step past the ideal cycle's discharge start (its kink at
    332.9°; the phases a 0.5 s run at 1e-4 s steps reaches in its revolutions 22-27, the points
    drifting by 0.0074 step per revolution), three revolutions from the start. The linear step
    across the kink is off by the orbit's one-step defect there, which the kink inside the
    deviation's forcing makes hundreds of tolerance units; with it subtracted (derivation §6.7)
    the step is the exact table step's. Measured, the largest force error at the five points
    from two before to three after the kink: 3.3e-4, 2.4e-4, 2.0e-4, the exact steps' own
    (the second point after the kink: the input's slope changes at its step's start), against
    2.6e-3, 3.6e-3, 5.1e-4 without the correction (at the first point after the kink); there
    the linear and the exact steps agree within 1.8e-5 (2.6e-3 without)."""
    h = 1e-4
    step = W * h
    K = 3 * 184  # the point after the kink: the K-th
    phi0 = CYCLE.breakpoints()[-1] + after * step - K * step
    n = K + 2
    _, ref = _fed(Simulator(P, "flexible", "speed", None, rtol=1e-9, backend="numba"), n, crank_angle=phi0)
    _, ex = _fed(Simulator(P, "flexible", "speed", None, solver="periodic", input_response="exact"), n,
                 crank_angle=phi0)
    st, rows = _fed(Simulator(P, "flexible", "speed", None, solver="periodic"), n, crank_angle=phi0)
    c = st.stepper.counters
    assert c["input_linear_steps"] > n - 200 and st.stepper.lin[kernels.LN_MODE] == 1  # (the last 300 steps linear)
    assert abs(np.degrees(rows[K - 1, OUT["crank.angle"]]) % 360 - (332.916 + after * np.degrees(step))) < 1e-3
    scale = np.max(np.abs(ref[:, :3]))  # (max_err's scale, over the whole run)
    near = slice(K - 3, K + 2)
    assert np.max(np.abs(rows[near, FORCES] - ref[near, FORCES])) / scale < 5e-4
    assert np.max(np.abs(rows[K - 1, FORCES] - ex[K - 1, FORCES])) / scale < 5e-5


def test_kink_corrections_are_the_orbits_radau_step_defects():
    """The tabulated defects (periodic.InputResponse._kink_defects, kernels.input_response.orbit_defects)
    against one exact table step (kernels.table_advance: another Newton, the reference cycle as
    the model's own pressure source) from the orbit: d = ȳ(φ + Ωh) - the step's end; large
    within the discharge kink's window, small at its ends (where the correction stops)."""
    h = 1e-4
    sim = Simulator(P, "flexible", "speed", None, solver="periodic")
    _fed(sim, 2)
    resp = sim.periodic_solver._responses[(W, h)]
    tab = sim.periodic_solver._step_table(W, h)
    md = Simulator(P, "flexible", "speed", CYCLE, solver="periodic")._build_model_data(Inputs(speed=W))
    fidx, scale = periodic.FIDX, resp._scale
    kinks = np.mod(CYCLE.breakpoints(), 2 * math.pi)
    assert np.allclose(resp.KPHI, np.sort(kinks))
    b = int(np.argmin(np.abs(resp.KPHI - kinks[-1])))  # the discharge kink
    sizes = []
    for i in range(0, resp.KU.shape[1], 16):
        phi = resp.KPHI[b] + resp.KU[b, i] * W * h
        y = resp.orbit.orbit_state(phi)
        ist, theta = np.zeros(7, dtype=np.int64), np.zeros(1)
        assert kernels.table_advance(phi / W, 1, h, y, np.zeros((3, periodic.NF)), ist, theta, tab.table, md, scale,
                                     1e-6, 40) == 1
        d = (resp.orbit.orbit_state(phi + W * h) - y)[fidx]
        # (the build's Newton stops at a correction below 2 units, contracting by ~3e-3: measured 7.2e-3)
        assert np.max(np.abs(d - resp.KD[b, i]) / scale) < 5e-2, i
        sizes.append(np.max(np.abs(d) / scale))
    # measured 253 at these nodes (536 at most), 6.0 and 0.9 at the ends
    assert max(sizes) > 100 and sizes[0] < 10 and sizes[-1] < 10, sizes
    # the bottom dead centre's defects stay below a unit (measured 0.03): no correction there
    bdc = int(np.argmin(np.abs(resp.KPHI - math.pi)))
    assert np.all(resp.KD[bdc] == 0.0) and np.all(resp.KD[b] != 0.0)
    # a start is looked up only in the table angles' intervals that reach a window (two steps
    # wide: three of them per kink corrected)
    assert 3 * (len(kinks) - 1) <= resp.KF.sum() <= 4 * (len(kinks) - 1)  # (measured 9)


def test_linear_response_is_the_derivative_of_the_exact_step():
    """Independent check of the tables: central differences of one exact Radau IIA step (the
    nonlinear collocation equations, Newton to 1e-9 units) from the orbit, in the state and in
    the pressure, against the interpolated S and T at a start angle between table entries."""
    h = 1e-4
    sim = Simulator(P, "flexible", "speed", None, solver="periodic")
    _fed(sim, 200)
    resp, tab = sim.periodic_solver._responses[(W, h)], sim.periodic_solver._step_table(W, h)
    phi0 = 2.0 + 0.37 * resp.dphi  # between two table angles
    j, w = int(phi0 // resp.dphi), (phi0 / resp.dphi) % 1.0
    R = (1 - w) * resp.S[j, 2] + w * resp.S[j + 1, 2]
    Q = ((1 - w) * resp.T[j, 2] + w * resp.T[j + 1, 2]).sum(axis=1)  # a pressure held over the step
    y0 = resp.orbit.orbit_state(phi0)
    p = float(CYCLE.pressure(phi0))
    fidx = periodic.FIDX

    def step(y, pressure):
        y = y.copy()
        md = sim._build_model_data(Inputs(speed=W, pressure=pressure), None)
        ist, theta = np.zeros(7, dtype=np.int64), np.zeros(1)
        done = kernels.table_advance(phi0 / W, 1, h, y, np.zeros((3, periodic.NF)), ist, theta, tab.table, md,
                                       tab._scale, 1e-9, 40)
        assert done == 1
        return y[fidx]

    rng = np.random.default_rng(1)
    scale = tab._scale
    for _ in range(3):
        v = rng.standard_normal(periodic.NF) * scale * 50.0  # 50 tolerance units: µm-small
        yp, ym = y0.copy(), y0.copy()
        yp[fidx] += v
        ym[fidx] -= v
        fd = (step(yp, p) - step(ym, p)) / 2
        # measured 4.1e-6 to 2.0e-5 with the tables a step apart (7.6e-6 half a step apart,
        # 4.7e-6 on a table angle: the rest is the interpolation); with the hybrid Jacobian of
        # the Newton matrices instead of differences 8.2e-4
        assert np.max(np.abs(fd - R @ v) / scale) < 3e-5 * np.max(np.abs(fd) / scale)
    dp = 1e3
    fd = (step(y0, p + dp) - step(y0, p - dp)) / (2 * dp)
    assert np.max(np.abs(fd - Q) / scale) < 1e-4 * np.max(np.abs(fd) / scale)  # measured 4.6e-5 (2.9e-5 half a step apart)


@pytest.mark.parametrize("shape, linear", [("x1.2", True), ("x0.5", False)])
def test_linear_response_check_hands_a_large_deviation_to_the_exact_steps(fed_exact_scaled, shape, linear):
    """An input 20 % above the reference cycle stays mostly linear; one that never reaches the
    discharge pressure (0.5 p + 0.5 p_s; with the check's threshold at 30 instead of 3, 1100
    linear steps and a largest force error of 2.8e-3) fails its checks and is taken by the
    exact table steps: both within the target of the adaptive Radau fed the same input."""
    shapes, refs = fed_exact_scaled
    n = 1500
    st, rows = _fed_scaled(Simulator(P, "flexible", "speed", None, solver="periodic"), n, shapes[shape])
    c = st.stepper.counters
    rev = int(round(T_REV / 1e-4))
    if linear:  # measured: 1184 of the 1500 steps, 13 of 41 checks failed
        assert c["input_linear_steps"] > 0.5 * (n - rev)
    else:  # measured: no linear steps, 7 of 7 checks failed
        assert c["input_failed_checks"] > 0 and c["input_linear_steps"] < 0.1 * (n - rev)
    assert summary_err(rows[-rev:], refs[shape][-rev:]) < 1e-3  # measured 4.6e-4 (x1.2), 6.2e-4 (x0.5)
    assert max_err(rows, refs[shape]) < 1e-3  # measured 3.6e-4 (7.2e-4 without the kink correction), 3.7e-4


@pytest.fixture(scope="module")
def valve_pressure():
    """The GasCycle valve model's cylinder pressure over its 5th revolution at this speed,
    driven by the rigid slider-crank volume, as a periodic function of the crank angle."""
    from compressor_dynamics import kinematics, valves

    def vol(t):
        return kinematics.cylinder_volume(P, kinematics.slider_crank(P, np.asarray(W * t), omega=W).x)

    def vol_rate(t):
        return -P.cylinder.area * kinematics.slider_crank(P, np.asarray(W * t), omega=W).x_d

    m = valves.GasCycleModel(model="valves", rtol=1e-8, backend="numpy")
    f, jac = m.rhs_driven(vol, vol_rate)
    st = m.initial_state(valves.GasCycleInputs(float(vol(0.0)), float(vol_rate(0.0))))
    m.integrator.advance(st.stepper, 4 * T_REV, f, jac)
    phi, p = [0.0], []
    for k in range(1, 721):
        t = (4 + k / 720) * T_REV
        m.integrator.advance(st.stepper, t, f, jac)
        st.t_in, st.v_end = t, float(vol(t))
        phi.append(2 * math.pi * k / 720)
        p.append(m.outputs(st, valves.GasCycleInputs(float(vol(t)), float(vol_rate(t))))[valves.OUT["cylinder.pressure"]])
    p = [p[-1]] + p
    return lambda x: float(np.interp(np.mod(x, 2 * math.pi), phi, p))


def test_linear_response_with_the_valve_models_pressure(valve_pressure):
    """The pressure a gas model with valve dynamics gives (up to 26 % of the discharge pressure
    off the ideal cycle at the valve events, 3.4 % rms): linear once the start transient has
    decayed, within the target of the adaptive Radau fed the same input."""
    n = 2500
    dev = max(abs(valve_pressure(x) - CYCLE.pressure(x)) for x in np.linspace(0, 2 * math.pi, 721))
    assert 0.2 * CYCLE.p_d < dev < 0.3 * CYCLE.p_d  # the input is far from the reference at the valve events


    def fed(sim):
        st = sim.initial_state(Inputs(speed=W, pressure=valve_pressure(0.0)))
        rows = []
        for k in range(n):
            phi = st.y[4]
            p0, p1 = valve_pressure(phi), valve_pressure(phi + W * 1e-4)
            inp = Inputs(speed=W, pressure=p0, pressure_rate=(p1 - p0) / 1e-4)
            st = sim.advance(st, (k + 1) * 1e-4, inp)
            rows.append(sim.outputs(st, inp))
        return st, np.array(rows)

    _, ref = fed(Simulator(P, "flexible", "speed", None, rtol=1e-9, backend="numba"))
    st, rows = fed(Simulator(P, "flexible", "speed", None, solver="periodic"))
    c = st.stepper.counters
    rev = int(round(T_REV / 1e-4))
    # measured: 2450 of 2500 (the start transient's 2 of 42 checks failed, none after; 2 of 79 with
    # every regular check 32 steps apart)
    assert c["input_linear_steps"] > 0.9 * (n - rev)
    # measured 3.3e-4 and 3.4e-4 at 0.25 s (6.5e-4 without the kink correction, derivation §6.7;
    # at 0.35 s: 3.5e-4 and 7.5e-4, the exact steps 3.5e-4 and 3.0e-4, before it)
    assert summary_err(rows[-rev:], ref[-rev:]) < 1e-3
    assert max_err(rows[-rev:], ref[-rev:]) < 1e-3


def test_linear_response_state_copies_continue_identically():
    sim = Simulator(P, "flexible", "speed", None, solver="periodic")
    st, _ = _fed(sim, 260)
    assert st.stepper.lin[kernels.LN_MODE] == 1
    a, b = st, st.copy()
    for k in range(140):  # across a check (at most 128 steps apart)
        phi = a.y[4]
        inp = Inputs(speed=W, pressure=float(CYCLE.pressure(phi)), pressure_rate=0.0)
        a = sim.advance(a, a.t + 1e-4, inp)
        b = sim.advance(b, b.t + 1e-4, inp)
        assert np.array_equal(sim.outputs(a, inp), sim.outputs(b, inp)) and np.array_equal(a.y, b.y)
    assert a.stepper.counters["input_checks"] > st.stepper.counters["input_checks"]


def test_input_response_setting_is_validated():
    with pytest.raises(ValueError, match="input_response must be 'linear' or 'exact', got 'fast'"):
        Simulator(P, "flexible", "speed", None, solver="periodic", input_response="fast")


def test_tables_built_in_threads_are_those_of_one_call(monkeypatch):
    """The batch kernels of the orbit, the step table and the input response run on row chunks
    in threads (periodic._rows, each with its own copy of the model data): the tables are bit
    for bit those of one call (here three uneven chunks; _THREADS = 1: no threads)."""
    h = 1e-4
    started = []

    class Thread(periodic.threading.Thread):
        def start(self):
            started.append(self)
            super().start()

    monkeypatch.setattr(periodic.threading, "Thread", Thread)

    def build(threads):
        monkeypatch.setattr(periodic, "_THREADS", threads)
        sim = Simulator(P, "flexible", "speed", None, solver="periodic")
        resp = sim.periodic_solver._input_response(W, h, 10 ** 6)
        return resp.orbit, sim.periodic_solver._step_table(W, h), resp

    orb1, tab1, resp1 = build(1)
    assert not started
    orb3, tab3, resp3 = build(3)
    assert len(started) >= 2 * 8  # (two worker threads per batch)
    for name in ("Minv", "S", "Y", "Z"):
        assert np.array_equal(getattr(orb3, name), getattr(orb1, name)), name
    assert np.array_equal(tab3.Minv, tab1.Minv)
    for name in ("S", "T", "C", "D", "ON", "data"):
        assert np.array_equal(getattr(resp3, name), getattr(resp1, name)), name
    # the reference pressures by one compiled call, as by one call per angle
    phi = np.linspace(-1.0, 8.0, 301)
    nowhere = np.zeros(1)
    one = [kernels.source_pressure(x, 0.0, kernels.SRC_CYCLE, resp1.cons, nowhere, nowhere) for x in phi]
    assert np.array_equal(resp1._pbar(phi), one)
