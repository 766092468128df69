"""The journal-bearing laws inside the flexible model (issue 15 part B; derivation §4.9).

- ``linear`` (the default) stays bit for bit: tests/data/linear_reference.npz holds the outputs
  of the code before the film laws (the Radau on both backends, the periodic solver, Table 3);
- the parameters enter validated (an unknown law, μ <= 0, L/D out of the finite range);
- the numpy reference and the compiled kernels give the same right-hand side and outputs with
  the short law, and the same trajectory to the integrators' tolerance;
- the kinematics the law sees: journal spin ω_j and sleeve spin ω_s (rod for the crank pin);
- a film law keeps the orbit inside the clearance at the paper's operating point;
- energy over a steady cycle: shaft work = gas work + film dissipation + friction work.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from compressor_dynamics import bearings, gas, kernels, parameters, simulation, steady
from compressor_dynamics.flexible import I_PHI, NQ
from compressor_dynamics.periodic import FIDX
from compressor_dynamics.parameters import BEARINGS, JOURNALS
from compressor_dynamics.simulation import OUT, Inputs, Simulator
from compressor_dynamics.solvers import orbits

P0 = parameters.preset()
REF = Path(__file__).parent / "data" / "linear_reference.npz"
needs_numba = pytest.mark.skipif(not kernels.available(), reason="numba not installed")


@pytest.fixture(autouse=True)
def _own_orbit_cache(tmp_path, monkeypatch):
    """Each test its own film-orbit cache (Simulator's disk cache): an orbit stored by an earlier
    run would change what the tests measure (the orbit's computation)."""
    monkeypatch.setattr(orbits, "_orbit_path", lambda key: str(tmp_path / f"orbit-{key}.npz"))


def with_law(law: str, p=P0, **extra):
    return p.replace(**{**{f"bearing.{b}.law": law for b in JOURNALS}, **extra})


def _linear_outputs(p, tag):
    inp = Inputs(speed=p.speed)
    kw = {"radau_numba": dict(backend="numba"), "periodic": dict(backend="numba", solver="periodic"),
          "numpy": dict(backend="numpy")}[tag]
    sim = Simulator(p, pressure=gas.IdealCycle(p), **kw)
    T = 0.002 if tag == "numpy" else 0.02
    _, out = sim.trajectory(sim.initial_state(inp), np.linspace(T / 4, T, 4), inp)
    return out


# ------------------------------------------------------------------------------ linear law
@needs_numba
@pytest.mark.parametrize("tag", ["radau_numba", "periodic", "numpy"])
def test_linear_law_is_bit_for_bit_the_code_before_the_film_laws(tag):
    ref = np.load(REF)[tag]
    out = _linear_outputs(P0, tag)
    np.testing.assert_array_equal(out[:, : ref.shape[1]], ref)


def test_table3_pinned_is_bit_for_bit():
    r = steady.run_periodic(P0, "pinned", "speed")
    np.testing.assert_array_equal([r.summary["rms_load_N"][b] for b in BEARINGS], np.load(REF)["table3_pinned"])


@needs_numba
def test_film_data_do_not_touch_the_linear_law():
    q = P0.replace(**{"bearing.primary.viscosity": 9e-3, "bearing.eccentric.diameter": 0.03})
    np.testing.assert_array_equal(_linear_outputs(q, "radau_numba"), _linear_outputs(P0, "radau_numba"))


def test_linear_law_film_outputs():
    sim = Simulator(P0, pressure=gas.IdealCycle(P0), backend="numpy")
    inp = Inputs(speed=P0.speed)
    out = sim.outputs(sim.initial_state(inp), inp)
    for b in JOURNALS:
        e = out[OUT[f"bearing.{b}.eccentricity_ratio"]]
        c = P0.bearings[b].clearance
        assert out[OUT[f"bearing.{b}.min_film"]] == pytest.approx(c * (1 - e), rel=1e-12)
        for k in ("friction_torque", "friction_power", "max_pressure"):
            assert out[OUT[f"bearing.{b}.{k}"]] == 0.0


# ------------------------------------------------------------------------------ parameters
@pytest.mark.parametrize(
    "change, match",
    [
        ({"bearing.primary.law": "shrot"}, r"bearing.primary.law must be one of .*did you mean 'short'"),
        ({"bearing.secondary.viscosity": 0.0}, r"bearing.secondary.viscosity must be"),
        ({"bearing.eccentric.viscosity": -1e-3}, r"bearing.eccentric.viscosity must be"),
        ({"bearing.primary.law": "finite", "bearing.primary.length": 2e-3, "bearing.primary.diameter": 0.1},  # (each within its range)
         r"bearing.primary.length / bearing.primary.diameter \(L/D\)"),
        ({"bearing.eccentric.law": "finite", "bearing.eccentric.length": 0.04}, r"L/D\) must be within"),
        ({"bearing.primary.law": 3.0}, r"bearing.primary.law must be one of"),
    ],
)
def test_bad_film_parameters_raise_naming_the_parameter(change, match):
    with pytest.raises(ValueError, match=match):
        P0.replace(**change)


def test_the_finite_range_is_the_tables():
    from compressor_dynamics import reynolds

    assert parameters.FINITE_L_OVER_D == reynolds.L_OVER_D_RANGE


def test_film_parameters_round_trip_through_files(tmp_path):
    q = with_law("short", **{"bearing.primary.viscosity": 5e-3, "bearing.secondary.law": "linear"})
    for ext in ("toml", "json"):
        parameters.save(q, tmp_path / f"p.{ext}")
        assert parameters.load(tmp_path / f"p.{ext}").to_flat() == q.to_flat()
    (tmp_path / "part.toml").write_text('[bearing.eccentric]\nlaw = "short"\nlength = 0.012\n')
    b = parameters.load(tmp_path / "part.toml").bearings["eccentric"]
    assert (b.law, b.length, b.diameter, b.viscosity) == ("short", 0.012, 18e-3, 2.85e-3)
    assert P0.bearings["primary"].law == "linear"


def test_piston_supports_stay_linear():
    with pytest.raises(ValueError, match="piston_skirt.law must be 'linear'"):
        parameters.Bearing(np.zeros((3, 3)), np.zeros((3, 3)), 4e-6, name="piston_skirt", law="short")


# ------------------------------------------------------------------------------ kinematics
def test_the_law_sees_the_journal_and_sleeve_spins():
    """Primary and secondary: the shaft's ω about z and a sleeve at rest; eccentric: the crank pin's ω
    and the rod's (ψ_c' cos θ about z), read from the model's state, not assumed."""
    p = with_law("short")
    sim = Simulator(p, pressure=gas.IdealCycle(p), backend="numpy")
    q, v, _ = sim.flex.rigid_state(0.7, p.speed)
    q[[0, 1]] = 2e-6, -3e-6
    ev = sim.flex.evaluate(q, v, 5e5)
    rod_rate = v[5]
    for b in ("primary", "secondary"):
        wj, ws = ev.spin[b]
        assert wj[0] == pytest.approx(p.speed, rel=1e-14) and ws[0] == 0.0
    wj, ws = ev.spin["eccentric"]
    assert wj[0] == pytest.approx(p.speed, rel=1e-14) and ws[0] == pytest.approx(rod_rate, rel=1e-14)
    # the film's force is the law's at the displacement and rate the model computed
    for b in JOURNALS:
        law = sim.flex.laws[b]
        wj, ws = ev.spin[b]
        want = law._point(*ev.d[b][0, :2], *ev.d_rate[b][0, :2], wj[0], ws[0])
        assert ev.force[b][0, :2] == pytest.approx(want[:2], rel=1e-14)
        assert ev.force[b][0, 2] == 0.0


# ------------------------------------------------------------------------------ both paths
def _states_near_the_orbit(p, n=6, seed=3):
    rng = np.random.default_rng(seed)
    sim = Simulator(p, pressure=gas.IdealCycle(p), backend="numpy")
    Y = []
    for phi in rng.uniform(0, 2 * math.pi, n):
        q, v = sim._quasi_static(phi, p.speed, Inputs(speed=p.speed))
        y = np.concatenate([q, v])
        y[[0, 1, 6, 7, 8]] += rng.normal(scale=3e-7, size=5)
        y[NQ:][[0, 1, 5, 6]] += rng.normal(scale=3e-4, size=4)
        Y.append(y)
    return np.array(Y)


@needs_numba
@pytest.mark.parametrize("drive", ["speed", "torque"])
def test_numpy_and_compiled_agree_with_the_short_law(drive):
    p = with_law("short")
    inp = Inputs(speed=p.speed, torque=0.7)
    num = Simulator(p, drive=drive, pressure=gas.IdealCycle(p), backend="numpy")
    com = Simulator(p, drive=drive, pressure=gas.IdealCycle(p), backend="numba")
    assert com.backend == "numba"
    Y = _states_near_the_orbit(p)
    f, _ = num.rhs(inp)
    F = f(0.0, Y)
    md = com._model_data(inp, 0.0)
    out = np.empty(len(simulation.OUTPUT_NAMES))
    # The law's numbers are the same in both (film.py's source, compiled or not: the kinematics
    # test above checks the force at the model's d, d'); the two paths' kinematics differ in their
    # roundings (~1e-16), which the squeeze velocity w = d' - ω̄ e_z x d, a difference of mm/s
    # terms, amplifies: measured 9e-7 of the crank pin's force, 5e-9 of the accelerations
    for k, y in enumerate(Y):
        fk = np.empty(2 * NQ)
        kernels.flex_rhs(0.0, y, md, fk)
        np.testing.assert_allclose(fk, F[k], rtol=1e-8, atol=1e-8 * np.abs(F[k]).max())
        kernels.flex_outputs(0.0, y, md, com._vol, com._clear, out)
        want = num.outputs_batch(y[None], inp)[0]
        np.testing.assert_allclose(out, want, rtol=5e-6, atol=1e-12)


@needs_numba
def test_hybrid_jacobian_of_a_film_law_matches_finite_differences():
    p = with_law("short")
    com = Simulator(p, pressure=gas.IdealCycle(p), backend="numba")
    md = com._model_data(Inputs(speed=p.speed), 0.0)
    y = _states_near_the_orbit(p, n=1)[0]
    atol = com.integrator.atol
    f0 = np.empty(2 * NQ)
    kernels.flex_rhs(0.0, y, md, f0)
    J = np.empty((2 * NQ, 2 * NQ))
    kernels.hybrid_jacobian(0.0, y, f0, md, atol, J)
    Jfd = np.empty_like(J)
    for k in range(2 * NQ):
        # 1e-3 of each state's natural scale (1e-3 c for a displacement): the film force's
        # rounding noise (~1e-7 of it, see above) stays 1e-4 of the differences
        h = 10.0 * atol[k]
        fp, fm = np.empty(2 * NQ), np.empty(2 * NQ)
        yy = y.copy()
        yy[k] += h
        kernels.flex_rhs(0.0, yy, md, fp)
        yy[k] -= 2 * h
        kernels.flex_rhs(0.0, yy, md, fm)
        Jfd[:, k] = (fp - fm) / (2 * h)
    Jfd[NQ + I_PHI] = 0.0  # (speed drive: φ'' is prescribed)
    acc = slice(NQ, 2 * NQ)
    # the bearing columns (displacements, rates): the law's stiffness and damping
    cols = [0, 1, 6, 7, 8] + list(range(NQ, 2 * NQ))
    err = np.abs(J[acc][:, cols] - Jfd[acc][:, cols]).max(axis=0) / np.abs(Jfd[acc][:, cols]).max(axis=0)
    # displacements: exact up to the differences' error (without the friction torques' terms the
    # rod's row was 2e-2 off); rates: the hybrid Jacobian's neglected velocity-dependent inertia
    # terms, 7e-4 of a column with the linear law too
    assert err[:5].max() < 1e-5, err
    assert err[5:].max() < 2e-3, err


@needs_numba
def test_numpy_and_compiled_trajectories_agree_with_the_short_law():
    p = with_law("short")
    inp = Inputs(speed=p.speed)
    outs = []
    for be in ("numpy", "numba"):
        sim = Simulator(p, pressure=gas.IdealCycle(p), backend=be, rtol=1e-8, atol=1e-6)
        _, out = sim.trajectory(sim.initial_state(inp), np.linspace(1e-4, 1e-3, 4), inp)
        outs.append(out)
    for b in JOURNALS:
        i = OUT[f"bearing.{b}.force.x"]
        scale = np.abs(outs[0][:, i:i + 2]).max()
        np.testing.assert_allclose(outs[1][:, i:i + 2], outs[0][:, i:i + 2], atol=1e-5 * scale)


def test_laws_argument_takes_the_compiled_path_when_the_kernels_know_the_law():
    p = with_law("short")
    if kernels.available():
        assert Simulator(p, laws=bearings.laws_of(p), backend="auto").backend == "numba"

    laws = bearings.laws_of(P0)
    laws["primary"] = type("Custom", (bearings.BearingLaw,), {"force": lambda self, d, v, *a: -1e7 * d,
                                                               "name": "primary", "clearance": 1e-5})()
    sim = Simulator(P0, laws=laws, pressure=gas.IdealCycle(P0), backend="auto")
    assert sim.backend == "numpy"
    inp = Inputs(speed=P0.speed)
    out = sim.outputs(sim.initial_state(inp), inp)  # (a law of force(d, d') alone: no spins, no film outputs)
    assert np.all(np.isfinite(out)) and out[OUT["bearing.primary.friction_power"]] == 0.0
    if kernels.available():
        with pytest.raises(ValueError, match="backend 'numba' supports.*not .*Custom"):
            Simulator(P0, laws=laws, backend="numba")


# ------------------------------------------------------------------------------ physics
@needs_numba
def test_short_law_keeps_the_orbits_inside_the_clearance_at_the_paper_point():
    p = with_law("short")
    run = steady.run_periodic(p, "flexible", "speed", backend="numba", samples_per_cycle=180)
    out = run.outputs
    for b in JOURNALS:
        eps = out[:, OUT[f"bearing.{b}.eccentricity_ratio"]]
        assert eps.max() < 1.0, b
        # the film carries the load at a realistic eccentricity (issue 15: ε ≈ 0.8-0.9 for 150-380 N)
        assert 0.5 < eps.max(), b
        hmin = out[:, OUT[f"bearing.{b}.min_film"]]
        c = p.bearings[b].clearance
        np.testing.assert_allclose(hmin, c * (1 - eps), rtol=1e-6, atol=1e-12)
        assert np.all(out[:, OUT[f"bearing.{b}.friction_power"]] > 0)
        assert np.all(out[:, OUT[f"bearing.{b}.max_pressure"]] > 0)


@needs_numba
@pytest.mark.parametrize("law", ["short", "finite"])
def test_periodic_orbit_of_a_film_law_is_the_adaptive_radaus(law):
    """The periodic solver's orbit with its tables at the orbit (derivation §6.8): one revolution
    of the independent adaptive Radau (tight tolerance) from the orbit's state at a crank angle
    comes back to the orbit, and passes through its states on the way, to 1e-3 of the primary
    bearing's force scale (tests/test_periodic.py's measure for the linear law's grid)."""
    p = with_law(law)
    cyc = gas.IdealCycle(p)
    per = Simulator(p, pressure=cyc, solver="periodic")
    orb = per.orbit(p.speed)
    assert 2 <= orb.tables <= 3  # (a guess far from the orbit: tables at the iterate, then at the orbit)
    # periodic: the grid's last state is its first (free coordinates), and the outputs continuous
    # across the grid's start (a guess's mismatch kept by the closure once made a 5 % jump in ε there)
    assert np.max(np.abs(orb.Y[-1, FIDX] - orb.Y[0, FIDX]) / orb._scale) < 1.0  # (tolerance units)
    around = orb.phi[0] + np.array([-1e-3, 1e-3])
    e = per.outputs_batch(orb.states(around), Inputs(speed=p.speed))[:, OUT["bearing.primary.eccentricity_ratio"]]
    assert abs(e[1] - e[0]) < 1e-3
    rad = Simulator(p, pressure=cyc, backend="numba", rtol=1e-9, atol=1e-7)
    phi0 = 0.3
    st = simulation.SimState(kernels.CompiledStepperState(phi0 / p.speed, orb.orbit_state(phi0), 1e-6),
                             t_in=phi0 / p.speed)
    inp = Inputs(speed=p.speed)
    phis = phi0 + np.linspace(0.25, 1.0, 4) * 2 * math.pi
    _, got = rad.trajectory(st, phis / p.speed, inp)
    want = np.array([per.outputs_batch(orb.states([ph]), inp)[0] for ph in phis])
    scale = np.abs(want[:, OUT["bearing.primary.force.x"]:OUT["bearing.primary.force.x"] + 2]).max()
    for b in JOURNALS:
        i = OUT[f"bearing.{b}.force.x"]
        np.testing.assert_allclose(got[:, i:i + 2], want[:, i:i + 2], atol=1e-3 * scale)  # measured 4e-4
        assert got[:, OUT[f"bearing.{b}.eccentricity_ratio"]].max() < 1.0


@needs_numba
def test_the_orbit_newton_matrices_from_the_stage_jacobians_are_the_formula():
    """PeriodicOrbit._tabulate_stages (derivation §6.8): M_k⁻¹ from the Jacobians at each step's
    three stage states (the third the next grid state) equals the block formula
    (periodic._newton_inverse_reference) with Jacobians computed one state at a time."""
    from compressor_dynamics.periodic import NF, _newton_inverse_reference

    p = with_law("finite")
    sim = Simulator(p, pressure=gas.IdealCycle(p), solver="periodic")
    orb = sim.orbit(p.speed)
    atol = np.asarray(sim.integrator.atol, dtype=float)
    orb._tabulate_stages(p, atol, orb.Y, orb.Z)
    N = orb.n
    J = np.empty((N, 3, NF, NF))
    for k in range(N):
        for j in range(3):
            y = orb.Y[k].copy()
            y[FIDX] += orb.Z[k, j]
            y[I_PHI] = orb.phi_stage[k, j]
            kernels.rigid_jacobians(y[None], np.array([orb.phi_stage[k, j] / p.speed]), orb.md, atol,
                                    FIDX.astype(np.int64), J[k, j][None])
    want = _newton_inverse_reference(J, orb.h)
    # (difference quotients in both: measured within 2.4e-8 of the largest entry; the grid's
    # Jacobians interpolated to the stages are 0.16 off, two stages swapped 0.11)
    np.testing.assert_allclose(orb.Minv, want, rtol=0, atol=1e-7 * np.abs(want).max())
    assert orb.jacobians.shape == (N + 1, NF, NF)  # (what a stored orbit keeps: the grid's)


@needs_numba
@pytest.mark.parametrize("name, scale", [("clearance", 1.0), ("clearance", 2.0), ("viscosity", 0.5)])
def test_a_film_orbit_converges_in_a_few_newton_iterations_near_the_wall(name, scale, monkeypatch):
    """The film orbit's Newton from its guess (derivation §6.8) with matrices from the stage
    states' Jacobians, then the run's tables at the orbit: 2 tables and at most 7 iterations at
    the paper's point and with the journals nearer their walls (measured 4-5; the grid's
    Jacobians interpolated to the stages needed 13-33 iterations and 3-5 tables, near the limit
    of 5 at clearance x2); periodic to < 1 atol unit. (On the base grid: the refined grid's
    orbit is a second Newton from this one, measured 5-7 iterations and 1-2 tables more.)"""
    monkeypatch.setattr(orbits.PeriodicSolver, "_refine_defect", None)
    base = P0.to_flat()
    p = with_law("finite", **{f"bearing.{b}.{name}": scale * base[f"bearing.{b}.{name}"] for b in JOURNALS})
    orb = Simulator(p, pressure=gas.IdealCycle(p), solver="periodic").orbit(p.speed)
    assert orb.tables == 2 and orb.iterations <= 7
    assert np.max(np.abs(orb.Y[-1, FIDX] - orb.Y[0, FIDX]) / orb._scale) < 1.0


@needs_numba
@pytest.mark.parametrize("name, scale", [("clearance", 1.0), ("viscosity", 0.5)])
def test_a_film_orbit_is_accurate_between_its_grid_points(name, scale, monkeypatch):
    """Between grid points (an FMU's communication points) the outputs come from the steps'
    collocation polynomials. Where a film runs near its wall those were 6.3e-3 of the primary
    force scale off on the base grid (measured, 27 deg after top dead centre); the film orbit's
    grid is refined where their defect is large (derivation §6.8): within 1.5e-3 of the adaptive
    Radau at rtol 1e-10 at 720 crank angles of a revolution (measured 8.0e-4 at the paper's
    point, 1.04e-3 with half the viscosity, where the orbit's own error at a grid point reaches
    6.3e-4), with 8-9 more steps; the base grid's error there is above 3e-3 (measured 6.3e-3
    and 8.9e-3), so the refinement is what makes the difference."""
    base = P0.to_flat()
    p = with_law("finite", **{f"bearing.{b}.{name}": scale * base[f"bearing.{b}.{name}"] for b in JOURNALS})
    cyc = gas.IdealCycle(p)
    inp = Inputs(speed=p.speed)
    rad = Simulator(p, pressure=cyc, backend="numba", rtol=1e-10, atol=1e-8)

    def error(orb, sim):
        phi0 = orb.phi[0]
        st = simulation.SimState(kernels.CompiledStepperState(phi0 / p.speed, orb.orbit_state(phi0), 1e-7),
                                 t_in=phi0 / p.speed)
        phis = phi0 + np.arange(1, 721) / 720 * 2 * math.pi
        _, want = rad.trajectory(st, phis / p.speed, inp)
        got = sim.outputs_batch(orb.states(phis), inp)
        forces = slice(OUT["bearing.primary.force.x"], OUT["pin.force.z"] + 1)
        return np.max(np.abs(got[:, forces] - want[:, forces])) / np.max(np.abs(want[:, :3]))

    sim = Simulator(p, pressure=cyc, solver="periodic")
    orb = sim.orbit(p.speed)
    monkeypatch.setattr(orbits.PeriodicSolver, "_refine_defect", None)
    coarse_sim = Simulator(p, pressure=cyc, solver="periodic")
    coarse = coarse_sim.orbit(p.speed)
    assert 4 <= orb.n - coarse.n <= 16 and np.all(np.isin(coarse.phi, orb.phi))
    assert error(orb, sim) < 1.5e-3
    assert error(coarse, coarse_sim) > 3e-3


@needs_numba
def test_a_slow_shaft_keeps_the_base_grid_where_the_refined_orbit_fails(caplog):
    """At 60 rad/s (the journals at their walls) the refined grid's Newton from the base orbit's
    polynomials diverges (measured: 46 of 61 steps to split); the base grid's orbit is kept,
    said in the log, instead of losing the periodic solver (which before the refinement did
    not converge at this speed either). It is periodic and inside the clearance."""
    p = with_law("finite", speed=60.0)
    with caplog.at_level("INFO", logger="compressor_dynamics.simulation"):
        sim = Simulator(p, pressure=gas.IdealCycle(p), solver="periodic")
        orb = sim.orbit(60.0)
    assert "keeps its base grid" in caplog.text and orb.refine_failure
    from compressor_dynamics.periodic import _grid

    assert np.array_equal(orb.phi, _grid(sim.n_grid, gas.IdealCycle(p).breakpoints()))  # (the base grid)
    assert np.max(np.abs(orb.Y[-1, FIDX] - orb.Y[0, FIDX]) / orb._scale) < 1.0
    out = sim.outputs_batch(orb.states(np.linspace(0, 2 * math.pi, 181)), Inputs(speed=60.0))
    assert all(out[:, OUT[f"bearing.{b}.eccentricity_ratio"]].max() < 1.0 for b in JOURNALS)


@needs_numba
def test_the_quasi_static_start_from_the_orbit_is_the_same_equilibrium():
    """With the periodic solver the film law's quasi-static Newton starts from the orbit's
    coordinates (Simulator._near_orbit, derivation §5.1): the equilibrium it finds is the one
    from the centred journals (measured within 5e-16 m)."""
    from compressor_dynamics.flexible import FREE

    p = with_law("finite")
    sim = Simulator(p, pressure=gas.IdealCycle(p), solver="periodic")
    inp = Inputs(speed=p.speed)
    for phi in (0.0, 2.5):
        near = sim._near_orbit(phi, p.speed)
        assert near is not None and np.max(np.abs(near[FREE] - sim.flex.rigid_state(phi, p.speed)[0][FREE])) > 1e-6
        q_orbit, _ = sim._quasi_static(phi, p.speed, inp, near)
        q_centre, _ = sim._quasi_static(phi, p.speed, inp)
        np.testing.assert_allclose(q_orbit, q_centre, rtol=0, atol=1e-13)
        np.testing.assert_array_equal(sim.initial_state(inp, crank_angle=phi).y[:NQ], q_orbit)
    assert Simulator(with_law("linear"), pressure=gas.IdealCycle(p), solver="periodic")._near_orbit(0.0, p.speed) is None


@needs_numba
def test_periodic_solver_with_the_finite_law_runs_on_its_grid():
    p = with_law("finite")
    sim = Simulator(p, pressure=gas.IdealCycle(p), solver="periodic")
    inp = Inputs(speed=p.speed)
    st, _ = sim.trajectory(sim.initial_state(inp), [0.1], inp)
    # (the start transient's grid steps too far from the orbit for its tabulated Newton matrices:
    # Newton with matrices built at them, on the grid; they once went to the adaptive Radau)
    assert sim.periodic_solver._fallbacks == 0
    st, out = sim.trajectory(st, np.linspace(0.11, 0.3, 20), inp)
    c = st.stepper.counters
    assert c["radau"] is None and c["linear"] and c["grid_steps"] > 900
    assert sim.periodic_solver._fallbacks == 0
    for b in JOURNALS:
        assert out[:, OUT[f"bearing.{b}.eccentricity_ratio"]].max() < 0.95


def _start_transient_at_grid_points(p, revolutions: int):
    """The periodic solver's first ``revolutions`` from the quasi-static start at its grid points
    (where Radau IIA is of order 5) and the adaptive Radau's at rtol 1e-9 there: (the periodic
    simulator, its orbit, outputs, exact outputs, the force error per point relative to the
    primary bearing's peak force)."""
    inp = Inputs(speed=p.speed)
    sim = Simulator(p, pressure=gas.IdealCycle(p), solver="periodic")
    orb = sim.orbit(p.speed)
    T = 2 * math.pi / p.speed
    times = np.concatenate([r * T + orb.phi[:-1] / p.speed for r in range(revolutions)])
    times = times[times > 0]
    _, got = sim.trajectory(sim.initial_state(inp), times, inp)
    exact = Simulator(p, pressure=gas.IdealCycle(p), rtol=1e-9, backend="numba")
    _, want = exact.trajectory(exact.initial_state(inp), times, inp)
    forces = slice(OUT["bearing.primary.force.x"], OUT["pin.force.z"] + 1)
    err = np.max(np.abs(got[:, forces] - want[:, forces]), axis=1) / np.max(np.abs(want[:, :3]))
    return sim, orb, got, want, err


@needs_numba
def test_the_start_transient_of_the_finite_law_on_the_grid_is_the_exact_one():
    """The first three revolutions from the quasi-static start with the finite law: the grid
    steps whose tabulated Newton fails take Newton matrices built at the step
    (kernels.periodic_grid._fresh_newton), and the transient is the adaptive Radau's at rtol
    1e-9 to the accuracy of the orbit itself."""
    sim, orb, _, _, err = _start_transient_at_grid_points(with_law("finite"), 3)
    assert sim.periodic_solver._fallbacks == 0
    assert err[:orb.n].max() < 1e-3  # the first revolution, the fresh Newton's: measured 4.3e-4
    assert err.max() < 1e-3  # measured 4.4e-4, the orbit's own error at its grid points


@needs_numba
@pytest.mark.parametrize("name, scale", [("clearance", 1.5), ("viscosity", 0.5)])
def test_the_fresh_newton_near_the_wall_off_the_paper_point(name, scale):
    """Journals closer to their walls than at the paper's point (ε up to 0.97): the start
    transient's grid steps still converge on the grid (none to the adaptive Radau) and its first
    two revolutions are the exact ones at the grid points (measured 4.1e-4 and 6.4e-4)."""
    base = P0.to_flat()
    p = with_law("finite", **{f"bearing.{b}.{name}": scale * base[f"bearing.{b}.{name}"] for b in JOURNALS})
    sim, _, got, _, err = _start_transient_at_grid_points(p, 2)
    assert sim.periodic_solver._fallbacks == 0
    assert max(got[:, OUT[f"bearing.{b}.eccentricity_ratio"]].max() for b in JOURNALS) > 0.95
    assert err.max() < 1e-3


@needs_numba
def test_a_state_copied_in_the_fresh_mode_continues_identically():
    """A state copied while the start transient's grid steps build their own Newton matrices
    (the fresh mode, derivation §6.9) continues with the same numbers as the original."""
    p = with_law("finite")
    inp = Inputs(speed=p.speed)
    sim = Simulator(p, pressure=gas.IdealCycle(p), solver="periodic")
    st = sim.advance(sim.initial_state(inp), 4e-4, inp)
    assert st.stepper.radau is None and st.stepper.ist[kernels.IST_CALM] == -1
    twin = st.copy()
    for k in range(1, 30):
        st, twin = (sim.advance(s, 4e-4 + k * 1e-4, inp) for s in (st, twin))
        assert np.array_equal(st.y, twin.y) and np.array_equal(sim.outputs(st, inp), sim.outputs(twin, inp))
    assert st.stepper.ist[kernels.IST_CALM] >= 0  # (back on the tabulated matrices)


@needs_numba
@pytest.mark.parametrize("law, solver", [("short", "radau"), ("finite", "periodic")])
def test_energy_over_a_steady_cycle_with_a_film_law(law, solver):
    """Shaft work = gas work + film dissipation (Σ -F·ḋ) + friction work (Σ -(t_j ω_j + t_s ω_s)),
    derivation eq. 4.21, to 1e-3 of the shaft work, over the last cycle of a steady run."""
    p = with_law(law)
    run = steady.run_periodic(p, "flexible", "speed", backend="numba", solver=solver)
    w = steady.work_per_cycle(run, p)
    assert w["friction_J"] > 0
    balance = w["gas_J"] + w["bearing_dissipation_J"] + w["friction_J"]
    assert abs(w["shaft_J"] - balance) < 1e-3 * w["shaft_J"], w
    # the films' friction is what the shaft pays beyond the gas (and the piston supports)
    assert w["friction_J"] > 0.5 * (w["shaft_J"] - w["gas_J"]), w
    s = run.summary
    assert s["bearing_law"] == {b: law for b in JOURNALS}
    for b in JOURNALS:
        assert 0 < s["min_film_um"][b] < p.bearings[b].clearance * 1e6
        assert s["friction_power_W"][b] > 0


# ------------------------------------------------------------------------------ summaries, FMU
def test_a_journal_close_to_its_wall_is_a_warning_with_the_crank_angle():
    n = 360
    out = np.zeros((n, len(simulation.OUTPUT_NAMES)))
    phi = np.radians(np.arange(n, dtype=float))
    out[:, OUT["crank.angle"]] = phi + 4 * math.pi  # (unwrapped, as the FMU gives it)
    for b in JOURNALS:
        c = P0.bearings[b].clearance
        e = 0.5 + 0.47 * np.exp(-((np.degrees(phi) - 33.0) / 10.0) ** 2) if b == "eccentric" else np.full(n, 0.5)
        out[:, OUT[f"bearing.{b}.eccentricity_ratio"]] = e
        out[:, OUT[f"bearing.{b}.min_film"]] = c * (1 - e)
        out[:, OUT[f"bearing.{b}.friction_power"]] = 1.5
    s = steady.summarize(out, "flexible", laws={b: "finite" for b in JOURNALS})
    warned = [w for w in s["warnings"] if w.startswith(("primary", "secondary", "eccentric"))]
    assert len(warned) == 1 and warned[0].startswith("eccentric: eccentricity ratio reaches 0.970 > 0.95 at crank angle 33 deg")
    import re

    assert float(re.search(r"minimum film ([\d.]+) um", warned[0]).group(1)) == pytest.approx(0.375, abs=0.006)
    assert s["min_film_um"]["eccentric"] == pytest.approx(12.5 * 0.03, rel=1e-3)
    assert s["friction_power_W"] == {b: 1.5 for b in JOURNALS}
    assert s["bearing_law"] == {b: "finite" for b in JOURNALS}


@pytest.fixture(scope="module")
def fmu(compressor_fmu):
    return compressor_fmu  # tests/conftest.py: built once per run


@needs_numba
def test_the_fmu_takes_the_laws_as_string_parameters(fmu):
    from _fmi import Instance

    names = simulation.OUTPUT_NAMES
    Instance.output_names = names
    values = {f"bearing.{b}.law": "short" for b in JOURNALS}
    # the library's Simulator defaults to the adaptive Radau; the FMU's solver.method to auto
    inst = Instance(fmu, name="films").init(pressure_source="cycle", **{"solver.method": "radau"}, **values)
    try:
        for _ in range(20):
            inst.step(1e-4)
        out = inst.outputs()
    finally:
        inst.close()
    lib = Simulator(with_law("short"), pressure=gas.IdealCycle(P0), backend="numba")
    inp = Inputs(speed=P0.speed)
    st = lib.initial_state(inp)
    for k in range(1, 21):
        st = lib.advance(st, k * 1e-4, inp)
    np.testing.assert_allclose(out, lib.outputs(st, inp), rtol=1e-9, atol=1e-12)
    for b in JOURNALS:
        assert out[OUT[f"bearing.{b}.friction_power"]] > 0 and out[OUT[f"bearing.{b}.max_pressure"]] > 0
    bad = Instance(fmu, name="bad")
    bad.enter(**{"bearing.primary.law": "shrot"})
    from _fmi import expect_failure

    expect_failure(bad.fmu.exitInitializationMode)
    assert "bearing.primary.law must be one of" in bad.error_text()


@needs_numba
def test_a_film_orbit_is_stored_and_checked_before_it_is_taken(tmp_path, caplog):
    """The film orbit's disk cache (derivation §6.8): a second simulator of the same model takes
    the stored orbit and its Newton matrices after its Newton confirms it (one iteration);
    stored matrices of another grid are rebuilt at the orbit; another model's key differs; a
    stored orbit that is not the model's is refused and the orbit computed anew."""
    p = with_law("finite")
    cyc = gas.IdealCycle(p)
    first = Simulator(p, pressure=cyc, solver="periodic")
    a = first.orbit(p.speed)
    assert a.tables >= 2 and len(list(tmp_path.glob("orbit-*.npz"))) == 1
    second = Simulator(p, pressure=cyc, solver="periodic")
    b = second.orbit(p.speed)
    assert b.tables == 1 and b.iterations <= 2 and np.array_equal(b.phi, a.phi)  # (the refined grid, stored)
    assert np.max(np.abs(b.Y[:, FIDX] - a.Y[:, FIDX]) / b._scale) < 1.0
    assert np.array_equal(b.Minv, a.Minv) and np.array_equal(b.S, a.S)  # (from the Jacobians stored, not new ones)
    (path,) = tmp_path.glob("orbit-*.npz")
    np.savez(path, Y=a.Y, Z=a.Z, J=a.jacobians[:-1], phi=a.phi)  # Jacobians of another grid: rebuilt at the orbit
    c = Simulator(p, pressure=cyc, solver="periodic").orbit(p.speed)
    assert c.tables == 1 and c.iterations <= 2 and not np.array_equal(c.Minv, a.Minv)
    # (the Jacobians at the orbit, not at the cold run's last iterate: close, measured 3e-6)
    assert np.max(np.abs(c.Minv - a.Minv)) < 1e-4 * np.max(np.abs(a.Minv))
    md = first._model_data(Inputs(speed=p.speed), 0.0)
    other = Simulator(p.replace(**{"bearing.primary.viscosity": 3e-3}), pressure=cyc, solver="periodic")
    assert other.periodic_solver._orbit_key(other._model_data(Inputs(speed=p.speed), 0.0), p.speed, cyc) != first.periodic_solver._orbit_key(md, p.speed, cyc)
    # a wrong orbit under this model's key: refused by its Newton, the orbit computed again
    Y, Z = a.Y.copy(), a.Z.copy()
    Y[:, FIDX] += 50 * a._scale  # 50 tolerance units off everywhere
    np.savez(path, Y=Y, Z=Z, J=a.jacobians, phi=a.phi)
    with caplog.at_level("INFO", logger="compressor_dynamics.simulation"):
        c = Simulator(p, pressure=cyc, solver="periodic").orbit(p.speed)
    assert "stored orbit" in caplog.text and "not taken" in caplog.text
    assert c.tables >= 2 and np.max(np.abs(c.Y[:, FIDX] - a.Y[:, FIDX]) / c._scale) < 1.0
    # a stored grid that is not a refinement of this model's grid (its breakpoints moved): refused
    caplog.clear()
    np.savez(path, Y=a.Y, Z=a.Z, J=a.jacobians, phi=a.phi + 1e-3)
    with caplog.at_level("INFO", logger="compressor_dynamics.simulation"):
        c = Simulator(p, pressure=cyc, solver="periodic").orbit(p.speed)
    assert "another grid" in caplog.text and c.tables >= 2 and np.array_equal(c.phi, a.phi)


@needs_numba
def test_run_with_bearings_writes_the_film_summary_and_plots(fmu, tmp_path):
    """compressor-fmu run --bearings short (harness.run.run_paper's ``bearings``): every journal on
    the law, the summary's film keys, torque_Nm with the friction, films.png."""
    from compressor_dynamics_harness.run import run_paper

    s = run_paper(tmp_path / "res", ("flexible",), fmu=fmu, cycles=1, bearings="short",
                  settings=[("bearing.secondary.law", "linear")])
    f = s["flexible"]
    assert f["bearing_law"] == {"primary": "short", "secondary": "linear", "eccentric": "short"}
    assert s["parameters"]["bearing.primary.law"] == "short" and s["bearings"] == "short"
    assert f["friction_power_W"]["primary"] > 0 and f["friction_power_W"]["secondary"] == 0.0
    assert 0 < f["min_film_um"]["primary"] < 12.0
    assert "films.png" in s["plots"] and (tmp_path / "res" / "films.png").stat().st_size > 10_000
    # the shaft pays the films' friction: the mean torque exceeds the linear law's
    lin = run_paper(tmp_path / "lin", ("flexible",), fmu=fmu, cycles=1, plots=False)["flexible"]
    assert f["torque_Nm"]["mean"] > lin["torque_Nm"]["mean"] + 0.5 * (f["friction_power_W"]["primary"]
                                                                     + f["friction_power_W"]["eccentric"]) / P0.speed
