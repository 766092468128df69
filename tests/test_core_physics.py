"""Physics outcomes of the core library: Table 3, energy, rigid limit, drive modes, convergence.

Reference figures: the paper's Table 3 and docs/parameters.md (an independent derivation).
The flexible runs are shared between tests through module-scoped fixtures.
"""

import math

import numpy as np
import pytest

from compressor_dynamics import gas, parameters, pinned, steady
from compressor_dynamics.parameters import BEARINGS
from compressor_dynamics.simulation import OUT, Inputs, Simulator

P = parameters.preset("kurka2012")


def rel(a, b):
    return abs(a - b) / abs(b)


@pytest.fixture(scope="module")
def pinned_run():
    return steady.run_periodic(P, "pinned", "speed", cycles=2)


@pytest.fixture(scope="module")
def flexible_run():
    return steady.run_periodic(P, "flexible", "speed")


# -- pinned model ----------------------------------------------------------------------------


def test_pinned_rms_loads_match_table3_within_2_5_percent(pinned_run):
    for b, ref in steady.PAPER_TABLE3["pinned"].items():
        got = pinned_run.summary["rms_load_N"][b]
        assert rel(got, ref) < 0.025, (b, got, ref)


def test_pinned_matches_independent_derivation(pinned_run):
    # docs/parameters.md, "Independent figures for the default preset" (4 significant digits).
    ref = {"primary": 376.2, "secondary": 144.6, "eccentric": 233.4, "piston_skirt": 16.36, "piston_top": 15.10}
    for b, r in ref.items():
        assert rel(pinned_run.summary["rms_load_N"][b], r) < 6e-4, b
    t = pinned_run.summary["torque_Nm"]
    assert rel(t["mean"], 0.4709) < 2e-4


def test_pinned_energy_shaft_work_equals_gas_work_to_1e6():
    # Constant speed: ∫τ dφ over a cycle = -∮(p - p_shell) dV (no dissipation, periodic KE/PE).
    src = gas.IdealCycle(P)
    phi = np.linspace(0.0, 2 * math.pi, 200_001)
    tau = pinned.solve_pinned(P, phi, src.pressure(phi)).torque
    shaft = np.trapezoid(tau, phi)
    assert rel(shaft, src.work_per_cycle()) < 1e-6
    assert rel(shaft, 2.9587) < 5e-5  # docs/parameters.md


def test_pinned_torque_is_linear_in_crank_acceleration():
    # The pinned torque is τ0(φ, Ω) + J_eff(φ) α with J_eff ≥ the rotor's polar inertia.
    phi = np.linspace(0, 2 * math.pi, 37)
    pr = gas.IdealCycle(P).pressure(phi)
    t0 = pinned.solve_pinned(P, phi, pr, alpha=0.0).torque
    t1 = pinned.solve_pinned(P, phi, pr, alpha=1.0).torque
    t2 = pinned.solve_pinned(P, phi, pr, alpha=2.0).torque
    np.testing.assert_allclose(t2 - t0, 2 * (t1 - t0), rtol=1e-10)
    assert np.all(t1 - t0 >= P.rotor.inertia[2, 2])


# -- flexible model --------------------------------------------------------------------------


def test_flexible_rms_loads_within_half_percent_of_pinned(flexible_run, pinned_run):
    for b in BEARINGS:
        f, r = flexible_run.summary["rms_load_N"][b], pinned_run.summary["rms_load_N"][b]
        assert rel(f, r) < 0.005, (b, f, r)


def test_flexible_matches_independent_derivation(flexible_run):
    ref = {"primary": 376.5, "secondary": 144.9, "eccentric": 233.5, "piston_skirt": 16.42, "piston_top": 15.15}
    for b, r in ref.items():
        assert rel(flexible_run.summary["rms_load_N"][b], r) < 5e-4, b
    assert rel(flexible_run.summary["torque_Nm"]["mean"], 0.4721) < 3e-4
    ecc = {"primary": 1.01, "secondary": 0.77, "eccentric": 1.08, "piston_skirt": 1.16, "piston_top": 1.07}
    for b, r in ecc.items():
        assert abs(flexible_run.summary["orbit_um"][b]["max_eccentricity_ratio"] - r) < 0.011, b


def test_flexible_reaches_steady_state_and_reports_it(flexible_run):
    assert 2 <= flexible_run.cycles_used < 30
    assert not any("not converged" in w for w in flexible_run.summary["warnings"])


def test_eccentricity_ratio_above_one_is_a_warning(flexible_run):
    warned = {w.split(":")[0] for w in flexible_run.summary["warnings"]}
    over = {b for b, o in flexible_run.summary["orbit_um"].items() if o["max_eccentricity_ratio"] > 1}
    assert over == warned and "eccentric" in over


def test_flexible_energy_shaft_work_equals_gas_work_plus_bearing_dissipation(flexible_run):
    w = steady.work_per_cycle(flexible_run, P)
    assert w["bearing_dissipation_J"] > 0
    assert rel(w["shaft_J"], w["gas_J"] + w["bearing_dissipation_J"]) < 1e-3
    # docs/parameters.md: shaft 2.9663 = gas 2.9463 + dissipation 0.0199
    assert rel(w["bearing_dissipation_J"], 0.0199) < 0.01


def test_stiff_bearings_converge_to_the_pinned_model(pinned_run):
    stiff = steady.run_periodic(P.scaled_bearings(stiffness=1000.0, damping=100.0), "flexible", "speed")
    for b in BEARINGS:
        assert rel(stiff.summary["rms_load_N"][b], pinned_run.summary["rms_load_N"][b]) < 0.001, b
    assert rel(stiff.summary["torque_Nm"]["mean"], pinned_run.summary["torque_Nm"]["mean"]) < 0.001


def test_halving_the_step_changes_the_summaries_by_less_than_0_1_percent(flexible_run):
    # The natural Radau step at the default tolerances is ~4.5e-5 s; cap it at about half.
    fine = steady.run_periodic(P, "flexible", "speed", cycles=flexible_run.cycles_used, max_step=2.5e-5)
    for b in BEARINGS:
        assert rel(fine.summary["rms_load_N"][b], flexible_run.summary["rms_load_N"][b]) < 0.001, b
        assert rel(fine.summary["max_load_N"][b], flexible_run.summary["max_load_N"][b]) < 0.001, b
    assert fine.counters["nstep"] > 1.5 * flexible_run.counters["nstep"]


def test_tightening_the_tolerance_changes_the_summaries_by_less_than_0_1_percent(flexible_run):
    tight = steady.run_periodic(P, "flexible", "speed", cycles=flexible_run.cycles_used, rtol=5e-7, atol=5e-5)
    for b in BEARINGS:
        assert rel(tight.summary["rms_load_N"][b], flexible_run.summary["rms_load_N"][b]) < 0.001, b
        assert rel(tight.summary["max_load_N"][b], flexible_run.summary["max_load_N"][b]) < 0.001, b
        o_t, o_b = tight.summary["orbit_um"][b], flexible_run.summary["orbit_um"][b]
        assert rel(o_t["rms_radius"], o_b["rms_radius"]) < 0.001, b


def test_torque_driven_with_the_pinned_torque_agrees_with_speed_driven():
    # The paper's second step. The pinned torque does not cover the bearing losses, so
    # the speed drifts down slowly (measured -0.08 % after 4 cycles): compare early.
    sp = steady.run_periodic(P, "flexible", "speed", cycles=4)
    tq = steady.run_periodic(P, "flexible", "torque", cycles=4)
    for b in BEARINGS:
        assert rel(tq.summary["rms_load_N"][b], sp.summary["rms_load_N"][b]) < 0.005, b
    speed = tq.outputs[-1, OUT["crank.speed"]]
    assert -2e-3 < speed / P.speed - 1 < 0


def test_torque_driven_with_its_own_torque_reproduces_the_speed_driven_run():
    # Drive with the torque the speed-driven run needed (tabulated in crank angle): the
    # speed then stays put and the loads agree to the interpolation error.
    sp = steady.run_periodic(P, "flexible", "speed", cycles=4)
    o = sp.last_cycle()
    phi = np.mod(o[:, OUT["crank.angle"]], 2 * math.pi)
    order = np.argsort(phi)
    phi_t, tau_t = phi[order], o[order, OUT["shaft.torque"]]

    def tau(ph):
        return np.interp(np.mod(ph, 2 * math.pi), phi_t, tau_t, period=2 * math.pi)

    sim = Simulator(P, "flexible", "torque", gas.IdealCycle(P), torque=tau)
    inp = Inputs(speed=P.speed)
    st = sim.initial_state(inp)
    T = 2 * math.pi / P.speed
    ys = []
    for k in range(1, 4 * 360 + 1):
        st = sim.advance(st, k * T / 360, inp)
        ys.append(st.y.copy())
    s = steady.summarize(sim.outputs_batch(np.array(ys[-360:]), inp), "flexible")
    for b in BEARINGS:
        assert rel(s["rms_load_N"][b], sp.summary["rms_load_N"][b]) < 0.001, b
    assert abs(ys[-1][11 + 4] / P.speed - 1) < 5e-4


# -- the stepping contract -------------------------------------------------------------------


def test_advance_leaves_the_given_state_untouched_and_is_reproducible():
    sim = Simulator(P, "flexible", "speed", gas.IdealCycle(P))
    inp = Inputs(speed=P.speed)
    s0 = sim.initial_state(inp)
    before = s0.copy()
    a = sim.advance(s0, 1e-3, inp)
    assert np.array_equal(s0.y, before.y) and s0.t == before.t
    b = sim.advance(s0, 1e-3, inp)
    assert np.array_equal(a.y, b.y)
    # One long step and many short ones land on the same time and agree closely.
    c = s0
    for k in range(1, 11):
        c = sim.advance(c, k * 1e-4, inp)
    assert c.t == pytest.approx(1e-3, abs=1e-15)
    oa, oc = sim.outputs(a, inp), sim.outputs(c, inp)
    i = OUT["bearing.primary.force.x"]
    assert abs(oa[i] - oc[i]) < 1e-3 * np.abs(oa[i : i + 2]).max()


def test_state_copy_restores_bit_for_bit():
    sim = Simulator(P, "flexible", "speed", None)
    inp = Inputs(speed=P.speed, pressure=5e5)
    s = sim.advance(sim.initial_state(inp), 5e-4, inp)
    saved = s.copy()
    x1 = sim.advance(s, 1e-3, inp)
    x2 = sim.advance(saved, 1e-3, inp)
    assert np.array_equal(x1.y, x2.y)
    assert np.array_equal(sim.outputs(x1, inp), sim.outputs(x2, inp))


@pytest.mark.parametrize(
    "inputs, match",
    [
        (Inputs(speed=float("nan"), pressure=2e5), "speed must be finite"),
        (Inputs(speed=-1.0, pressure=2e5), "speed must be within"),
        (Inputs(speed=300.0, pressure=float("inf")), "pressure"),
        (Inputs(speed=300.0, pressure=-5.0), "pressure"),
        (Inputs(speed=300.0, pressure=2e9), "pressure"),
        (Inputs(speed=300.0, pressure=None), "pressure"),
        # (the pressure input's fast check hands anything out of bounds to the named checks)
        (Inputs(speed=300.0, pressure=2e5, pressure_rate=float("nan")), "pressure_rate must be finite"),
        (Inputs(speed=300.0, pressure=2e5, speed_rate=2e6), "speed_rate must be within"),
        (Inputs(speed=300.0, pressure=2e5, torque_rate=-1e8), "torque_rate must be within"),
        (Inputs.held_housing(3e3, 0.0, 2e5, 0.0, 0.0, 0.0), "speed must be within"),
    ],
)
def test_bad_inputs_raise_value_errors_naming_them(inputs, match):
    sim = Simulator(P, "flexible", "speed", None)
    good = Inputs(speed=300.0, pressure=2e5)
    st = sim.initial_state(good)
    with pytest.raises(ValueError, match=match):
        sim.advance(st, 1e-4, inputs)


def test_inputs_held_housing_is_the_dataclass_object():
    import dataclasses

    a = Inputs.held_housing(300.0, 0.0, 2e5, 1.5, 0.0, -3e6)
    b = Inputs(speed=300.0, pressure=2e5, speed_rate=1.5, pressure_rate=-3e6)
    assert a == b and a.key() == b.key() and repr(a) == repr(b)
    assert a.fixed_housing and a.frame is b.frame
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.pressure = 1e5


def test_bad_end_time_and_options_raise():
    sim = Simulator(P, "pinned", "speed", gas.IdealCycle(P))
    inp = Inputs(speed=300.0)
    st = sim.initial_state(inp)
    for t in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="end time"):
            sim.advance(st, t, inp)
    with pytest.raises(ValueError, match="model"):
        Simulator(P, "rigid")
    with pytest.raises(ValueError, match="drive"):
        Simulator(P, drive="power")


def test_load_torque_excludes_exactly_the_rotor_spin_inertia():
    # Pinned, speed ramp α: τ = τ0 + J_eff α, and the load a motor carrying the rotor's
    # polar inertia sees is τ - I_zz α (the rotor spins about its own z axis here).
    sim = Simulator(P, "pinned", "speed", gas.IdealCycle(P))
    for phi in (0.3, 2.0, 5.0):
        st = sim.initial_state(Inputs(speed=P.speed), crank_angle=phi)
        o0 = sim.outputs(st, Inputs(speed=P.speed))
        o1 = sim.outputs(st, Inputs(speed=P.speed, speed_rate=1000.0))
        d_tau = o1[OUT["shaft.torque"]] - o0[OUT["shaft.torque"]]
        d_load = o1[OUT["shaft.load_torque"]] - o0[OUT["shaft.load_torque"]]
        assert d_tau - d_load == pytest.approx(P.rotor.inertia[2, 2] * 1000.0, rel=1e-12)
        assert o0[OUT["shaft.load_torque"]] == o0[OUT["shaft.torque"]]


def test_pinned_block_wrench_from_reactions_equals_momentum_balance():
    # Two independent routes to the load on the block: the housing's reactions reversed
    # (pinned.block_wrench) and the momentum balance of the moving parts at the rigid state
    # (flexible.block_wrench, derivation eq. 4.17).
    from compressor_dynamics.flexible import FlexibleModel

    src = gas.IdealCycle(P)
    phi = np.linspace(0, 2 * math.pi, 25)
    for alpha in (0.0, 3e3):
        r = pinned.solve_pinned(P, phi, src.pressure(phi), alpha=alpha)
        F, M = pinned.block_wrench(P, r)
        flex = FlexibleModel(P)
        rig = [flex.rigid_state(f, P.speed, alpha) for f in phi]
        ev = flex.evaluate(np.array([x[0] for x in rig]), np.array([x[1] for x in rig]), src.pressure(phi))
        F2, M2 = flex.block_wrench(ev, np.array([x[2] for x in rig]), r.torque)
        np.testing.assert_allclose(F, F2, atol=1e-10 * np.abs(F2).max())
        np.testing.assert_allclose(M, M2, atol=1e-10 * np.abs(M2).max())
