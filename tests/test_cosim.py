"""Co-simulation master (harness/cosim.py): convergence to the monolithic reference,
energy, SSP export run by fmpy and libcosim, failure handling, step rejection.

Systems under test (harness/system.py): motor + compressor (ideal cycle, fixed housing),
0-0.04 s; and the full system (motor + gas valves model + compressor + suspension), 0-0.04 s
(the suspension modes at 5-17 Hz are slow: the window is the last revolution of a start-up,
compared with the monolithic reference over the same window). See docs/cosim.md.
The coupled references (several co-simulations against the monolithic solution each) are
marked ``slow``: part of every full run, ``-m "not slow"`` leaves them out.
"""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from compressor_dynamics_harness import monolithic, ssp
from compressor_dynamics_harness.cosim import CosimOptions, instantiate_system, compare, fmus_of, run_cosim, run_system, summarize
from compressor_dynamics_harness.system import Connection, compressor_system, subsystem

STOP = 0.04  # s: two revolutions and a bit
STOP_FULL = 0.04  # s: full system (monolithic reference ~40 s); energy needs a near-periodic last revolution


@pytest.fixture(scope="module")
def system():
    return compressor_system(gas=False, suspension=False)


@pytest.fixture(scope="module")
def fmus(system, build_dir):
    return fmus_of(system, build_dir)


@pytest.fixture(scope="module")
def reference(system):
    times = np.arange(int(round(STOP / 1e-4)) + 1) * 1e-4
    return monolithic.solve(system, times)


@pytest.fixture(scope="module")
def best_runs(system, fmus):
    return {h: run_cosim(system, fmus, CosimOptions(step=h, stop=STOP, scheme="gauss-seidel", order=2))
            for h in (4e-4, 2e-4, 1e-4)}


def _assert_common_figures_agree(err, bound=5e-3):
    """Mean speed, speed ripple, RMS bearing loads and motor current and power within ``bound``."""
    assert err["mean_speed_rad_s"] < bound
    assert err["speed_ripple_rad_s"] < bound
    for b, e in err["rms_load_N"].items():
        assert e < bound, b
    assert err["motor"]["current"]["rms"] < bound
    assert err["motor"]["power"]["mean"] < bound


@pytest.mark.slow
def test_agreement_with_monolithic_reference_at_1e_4(best_runs, reference):
    s, r = summarize(best_runs[1e-4]), summarize(reference)
    err = compare(s, r)
    _assert_common_figures_agree(err)


@pytest.mark.slow
def test_convergence_order_of_the_best_scheme(best_runs, reference):
    e = [monolithic.trajectory_error(best_runs[h], reference) for h in (4e-4, 2e-4, 1e-4)]
    orders = [math.log2(e[i] / e[i + 1]) for i in range(2)]
    assert e[0] > e[1] > e[2]
    assert min(orders) > 1.4, (e, orders)  # second order (ramped speed, mean-held torque)


@pytest.mark.slow
def test_order_zero_is_first_order(system, fmus, reference):
    e = [monolithic.trajectory_error(run_cosim(system, fmus, CosimOptions(step=h, stop=STOP, scheme="jacobi",
                                                                           order=0)), reference)
         for h in (2e-4, 1e-4)]
    assert 0.7 < math.log2(e[0] / e[1]) < 1.4


@pytest.mark.slow
def test_energy_balance_and_coupling_residual(system, fmus, best_runs):
    s = summarize(best_runs[1e-4])
    e = s["energy_J"]
    assert abs(e["motor_residual"]) < 5e-3 * e["electrical_input"]  # magnetic energy change left
    assert abs(e["mechanism_residual"]) < 5e-3 * e["shaft_work"]
    r0 = run_cosim(system, fmus, CosimOptions(step=2e-4, stop=STOP, scheme="jacobi", order=0))
    r1 = run_cosim(system, fmus, CosimOptions(step=1e-4, stop=STOP, scheme="jacobi", order=0))
    a0 = summarize(r0)["coupling"]["shaft"]["residual_abs_sum_J"]
    a1 = summarize(r1)["coupling"]["shaft"]["residual_abs_sum_J"]
    assert a1 < 0.7 * a0  # shrinks with the step
    c = s["coupling"]["shaft"]
    assert c["residual_rel"] < 1e-3



def _export_ssp(system, fmus, folder):
    """The system as <folder>/<name>.ssp, with the master's initial exchange as start values (as
    ``compressor-fmu build`` writes build/CompressorSystem.ssp: tests/test_ssp.py)."""
    start = ssp.initial_exchange(system, fmus)
    return ssp.export_ssp(system, fmus, Path(folder) / f"{system.name}.ssp", start), start

def test_ssp_fmpy_and_libcosim_match_the_master(system, fmus, tmp_path):
    path, start = _export_ssp(system, fmus, tmp_path)
    h, T = 1e-4, 0.01
    master = run_cosim(system, fmus, CosimOptions(step=h, stop=T, scheme="jacobi", order=0))
    fm = ssp.run_fmpy(path, system, h, T, start)
    variables = ["motor.speed", "compressor.shaft.load_torque"]
    for v in variables:
        np.testing.assert_allclose(fm[v], master.series(v)[1:], rtol=1e-9, atol=1e-9)
    lc = ssp.run_libcosim(ssp.extract(path, tmp_path / "ssp"), h, T, variables)
    assert len(lc["motor.speed"]) == master.steps
    # libcosim runs the same SSP; it propagates outputs to inputs during initialization
    # mode, where the FMUs now publish the outputs of their initial state
    err = np.max(np.abs(np.asarray(lc["motor.speed"]) / master.series("motor.speed")[1:] - 1))
    assert err < 1e-9


def test_fmu_error_stops_the_run_and_keeps_results(system, build_dir, tmp_path):
    bad = system.__class__(system.name, system.components,
                           tuple(Connection(k.src, k.dst, 150.0 if k.dst == "motor.load_torque" else k.gain)
                                 for k in system.connections), system.power_pairs)
    out = tmp_path / "res"
    s = run_system(out, bad, CosimOptions(step=1e-4, stop=0.01), build_dir=build_dir, plots=False)
    assert s["complete"] is False
    assert "motor" in s["error"] and "fmi2DoStep" in s["error"] and "t = " in s["error"]
    saved = json.loads((out / "summary.json").read_text())
    assert saved["complete"] is False
    rows = (out / "cosim.csv").read_text().splitlines()
    assert len(rows) >= 2  # header + the points before the failure


def test_step_rejection(system, fmus):
    r = run_cosim(system, fmus, CosimOptions(step=4e-4, stop=0.01, scheme="gauss-seidel", order=1, reject_tol=1e-4))
    assert r.complete and r.rejected > 0
    assert np.all(np.diff(r.time) > 0)
    assert abs(r.time[-1] - 0.01) < 1e-12


# ---------------------------------------------------------------------- the full system
@pytest.fixture(scope="module")
def full():
    return subsystem("all")


@pytest.fixture(scope="module")
def full_fmus(full, build_dir):
    return fmus_of(full, build_dir)


@pytest.fixture(scope="module")
def full_runs(full, full_fmus):
    return {h: run_cosim(full, full_fmus, CosimOptions(step=h, stop=STOP_FULL, scheme="gauss-seidel", order=2))
            for h in (4e-4, 2e-4, 1e-4)}


@pytest.fixture(scope="module")
def full_reference(full, full_runs):
    r = full_runs[1e-4]
    return monolithic.solve(full, r.time, initial_inputs=r.init_values)


def test_full_system_wiring_matches_the_fmus(full, full_fmus):
    slaves, _, init = instantiate_system(full, full_fmus)  # checks every name against the modelDescriptions
    for s in slaves.values():
        s.close()
    assert init["suspension.motor.reaction_torque"] < 0  # -T_em: the stator's reaction
    bore = full.component("compressor").parameters["cylinder.bore"]
    k = next(k for k in full.connections if k.dst == "gas.cylinder.volume_rate")
    assert k.src == "compressor.piston.velocity" and k.gain == pytest.approx(-math.pi * bore ** 2 / 4)
    assert init["compressor.pressure"] > 0  # the gas model's pressure, not a start value


@pytest.mark.slow
def test_full_system_agreement_with_monolithic_reference_at_1e_4(full_runs, full_reference):
    s, r = summarize(full_runs[1e-4]), summarize(full_reference)
    err = compare(s, r)
    _assert_common_figures_agree(err)
    # block amplitude (half peak-to-peak of the block displacement over the last revolution,
    # per axis) and the largest |displacement|, 0-0.04 s at 1e-4 s: 1.1 %, 0.05 %, 0.08 % with the
    # block motion held over each step; 0.59 %, 0.13 %, 0.05 % (max |u| 0.08 %) since the master
    # ramps the compressor's angular-acceleration inputs (block.angular_acceleration_rate.*,
    # harness.system.RAMPED_BLOCK_MOTION): the zero-order hold of the base excitation was the
    # larger part of the first-order error (docs/cosim.md). x still misses the 0.5 % goal by a
    # little; the bound is the measured value with the margin the old bound had (1.1 -> 1.5 %).
    # Not the Suspension's held inputs: ramping them (its *_rate inputs) is worse in isolation
    # and unstable in the loop; not the start transient (test_periodic_suspension_start_...)
    for e in err["block"]["displacement"]["amplitude"]:
        assert e < 8e-3
    assert err["block"]["displacement"]["max_norm"] < 5e-3


@pytest.mark.slow
def test_full_system_convergence_of_the_best_scheme(full_runs, full_reference):
    e = [monolithic.trajectory_error(full_runs[h], full_reference) for h in (4e-4, 2e-4, 1e-4)]
    assert e[0] > e[1] > e[2]
    assert math.log2(e[0] / e[2]) / 2 > 1.0, e  # observed orders: docs/cosim.md


@pytest.mark.slow
def test_full_system_energy(full, full_fmus, full_runs):
    s = summarize(full_runs[1e-4])
    e = s["energy_J"]
    assert abs(e["motor_residual"]) < 5e-3 * e["electrical_input"]
    assert abs(e["mechanism_residual"]) < 1e-2 * e["shaft_work"]
    assert abs(e["suspension_residual"]) < 1e-2 * abs(e["block_work_by_mechanism"])
    r0 = run_cosim(full, full_fmus, CosimOptions(step=2e-4, stop=0.01, scheme="jacobi", order=0))
    r1 = run_cosim(full, full_fmus, CosimOptions(step=1e-4, stop=0.01, scheme="jacobi", order=0))
    for name in ("shaft", "gas", "block.force.x", "block.moment.y", "block.moment.z"):
        a0 = float(np.sum(np.abs(r0.residual[name])))
        a1 = float(np.sum(np.abs(r1.residual[name])))
        assert a1 < 0.7 * a0, name


def test_full_system_summary_json(full, build_dir, tmp_path):
    out = tmp_path / "res"
    s = run_system(out, full, CosimOptions(step=1e-4, stop=0.025), build_dir=build_dir, plots=False)
    saved = json.loads((out / "summary.json").read_text())
    assert saved["complete"] and s["complete"]
    for key in ("mean_speed_rad_s", "speed_ripple_rad_s", "motor", "block", "spring_forces_N", "energy_J"):
        assert key in saved, key
    assert {"current", "power"} <= set(saved["motor"])
    assert len(saved["spring_forces_N"]) == 12


def test_full_system_ssp_fmpy_matches_the_master(full, full_fmus, tmp_path):
    path, start = _export_ssp(full, full_fmus, tmp_path)
    h, T = 1e-4, 0.01
    master = run_cosim(full, full_fmus, CosimOptions(step=h, stop=T, scheme="jacobi", order=0))
    fm = ssp.run_fmpy(path, full, h, T, start)
    for v in ("motor.speed", "compressor.shaft.load_torque", "gas.cylinder.pressure",
              "suspension.block.acceleration.x", "suspension.block.angular_velocity.z"):
        np.testing.assert_allclose(fm[v], master.series(v)[1:], rtol=1e-6, atol=1e-6 * np.abs(fm[v]).max())
    variables = ["motor.speed", "compressor.shaft.load_torque", "gas.cylinder.pressure", "suspension.block.acceleration.x"]
    lc = ssp.run_libcosim(ssp.extract(path, tmp_path / "ssp_full"), h, T, variables)
    for v in variables:
        got = np.asarray(lc[v])
        np.testing.assert_allclose(got, master.series(v)[1:], rtol=1e-6, atol=1e-6 * np.abs(got).max())


def test_outputs_in_initialization_mode_are_those_of_the_initial_state(full_fmus):
    """Importers that propagate outputs to inputs during initialization (libcosim) must see
    the initial state's outputs, not the start values (a motor at speed 0, pressure 0)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    for name, outs in (("motor", ["speed", "torque"]), ("gas", ["cylinder.pressure"]),
                       ("compressor", ["shaft.load_torque"]), ("suspension", ["block.acceleration.z"])):
        fmu = full_fmus[name]
        md = read_model_description(str(fmu))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        inst = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                         modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        inst.instantiate()
        inst.setupExperiment(startTime=0.0)
        inst.enterInitializationMode()
        if name == "suspension":  # a load off the static equilibrium's (at rest, the FMU's default, it is 0)
            inst.setReal([vr["block.force.z"]], [0.0])
        during = inst.getReal([vr[o] for o in outs])
        inst.exitInitializationMode()
        after = inst.getReal([vr[o] for o in outs])
        inst.terminate()
        inst.freeInstance()
        assert during == after, name
        assert any(x != 0.0 for x in during), name


@pytest.mark.slow
def test_periodic_suspension_start_same_for_master_and_reference_and_measured(build_dir):
    """--suspension-start periodic: the Suspension FMU and the monolithic reference start
    from the same harmonic-balance state; it removes the reference's start transient (block x
    amplitude of the last revolution 35.5 vs 53.8 µm, 0-0.04 s) but not the co-simulation's
    error: the absolute block x amplitude error is the same as from rest (0.54 vs 0.55 µm at
    1e-4 s; docs/cosim.md: a drift first order in the step, accumulated over the run)."""
    errs, amps = {}, {}
    for start in ("rest", "periodic"):
        sysm = subsystem("+suspension", suspension_start=start)
        fm = fmus_of(sysm, build_dir)
        params = sysm.component("suspension").parameters
        slaves, y0, _ = instantiate_system(sysm, fm)
        for s in slaves.values():
            s.close()
        names = slaves["suspension"].outputs
        _, ys0 = monolithic._suspension_of(sysm)
        got = [y0["suspension"][names.index(f"block.{g}.{a}")] for g in
               ("displacement", "rotation", "velocity", "angular_velocity") for a in "xyz"]
        np.testing.assert_array_equal(got, ys0)
        if start == "periodic":
            assert len(params) == 12 and abs(params["initial_displacement.x"]) > 1e-6
        else:
            assert params == {} and not np.any(ys0)
        r = run_cosim(sysm, fm, CosimOptions(step=1e-4, stop=STOP, scheme="gauss-seidel", order=2))
        ref = monolithic.solve(sysm, r.time, initial_inputs=r.init_values)
        a_c = summarize(r)["block"]["displacement"]["amplitude"][0]
        a_r = summarize(ref)["block"]["displacement"]["amplitude"][0]
        errs[start], amps[start] = abs(a_c - a_r), a_r
    assert amps["periodic"] < 0.75 * amps["rest"]
    assert 0.8 < errs["periodic"] / errs["rest"] < 1.25, errs


def test_a_changed_suspension_closes_the_energy_balance(build_dir):
    """The energy balance of the block uses the system's own suspension, not the FMU's defaults:
    with a heavier block on stiffer, more damped springs (+suspension, 0-0.04 s) it closes as
    the default one does, and the same run summarised with the default block's matrices does
    not (the default's damping and spring energy are not those of this block). The periodic
    start and the monolithic reference read the changed block too."""
    from dataclasses import replace

    from compressor_dynamics_harness.system import suspension_params, suspension_periodic_start

    changed = {"mass": 7.0, "axial_stiffness": 9000.0, "lateral_stiffness": 4000.0,
               "axial_damping": 15.0, "lateral_damping": 6.0}
    sysm = subsystem("+suspension", suspension_parameters=changed)
    comp = sysm.component("suspension")
    assert comp.parameters == changed
    assert suspension_params(comp).mass == 7.0 and monolithic._suspension_of(sysm)[0].params.mass == 7.0
    r = run_cosim(sysm, fmus_of(sysm, build_dir), CosimOptions(step=1e-4, stop=STOP, scheme="gauss-seidel", order=2))
    assert r.complete, r.error
    e = summarize(r)["energy_J"]
    assert abs(e["suspension_residual"]) < 1e-2 * abs(e["block_work_by_mechanism"]), e
    e_default = summarize(replace(r, system=subsystem("+suspension")))["energy_J"]
    assert abs(e_default["suspension_residual"]) > 10 * abs(e["suspension_residual"]), (e, e_default)
    c, m = sysm.component("compressor"), sysm.component("motor")
    assert suspension_periodic_start(c, m, suspension=changed) != suspension_periodic_start(c, m)
    with pytest.raises(ValueError, match="'spring5.position.x': not a parameter of the Suspension FMU"):
        subsystem("+suspension", suspension_parameters={"spring5.position.x": 0.1})
    with pytest.raises(ValueError, match="mass"):
        subsystem("+suspension", suspension_parameters={"mass": -1.0})


# ---------------------------------------------------------------------- coupling iteration
@pytest.fixture(scope="module")
def susp_all_ramped():
    return subsystem("+suspension", ramped_block_motion=("acceleration", "angular_velocity", "angular_acceleration"))


@pytest.fixture(scope="module")
def susp_reference(susp_all_ramped, build_dir):
    fm = fmus_of(susp_all_ramped, build_dir)
    r = run_cosim(susp_all_ramped, fm, CosimOptions(step=1e-4, stop=1e-3))
    times = np.arange(int(round(STOP / 1e-4)) + 1) * 1e-4
    return monolithic.solve(susp_all_ramped, times, initial_inputs=r.init_values)


@pytest.mark.slow
def test_coupling_iteration_makes_the_fully_ramped_block_motion_stable(susp_all_ramped, susp_reference, build_dir):
    """All nine block-motion inputs ramped (+suspension, GS 2, 1e-4 s, 0-0.04 s): explicit, the
    ramps end at the master's extrapolation and the block-acceleration loop oscillates (secondary
    bearing RMS error ~1 %); with one coupling iteration (the ramps end at the Suspension's own
    end-of-step outputs of the first pass) it is stable (measured 2e-4), and a second pass changes
    the coupled outputs ~10x less than the first (a contraction)."""
    fm = fmus_of(susp_all_ramped, build_dir)
    errs, its = {}, {}
    for n in (0, 1, 2):
        r = run_cosim(susp_all_ramped, fm, CosimOptions(step=1e-4, stop=STOP, scheme="gauss-seidel", order=2,
                                                        iterations=n))
        assert r.complete, r.error
        errs[n] = max(compare(summarize(r), summarize(susp_reference))["rms_load_N"].values())
        its[n] = r.iterations
    assert errs[0] > 5e-3 and errs[1] < 1e-3 and errs[2] < 1e-3, errs
    assert its[0]["extra_passes"] == 0 and its[1]["extra_passes"] == its[1]["steps"] == 400
    assert its[2]["last_change"]["median"] < 0.3 * its[1]["last_change"]["median"], its


def test_coupling_iteration_counts_in_summary_json(build_dir, tmp_path):
    out = tmp_path / "res"
    s = run_system(out, subsystem("+suspension"), CosimOptions(step=1e-4, stop=0.002, iterations=3,
                                                               iteration_tol=1e-3), build_dir=build_dir, plots=False)
    saved = json.loads((out / "summary.json").read_text())
    assert saved["complete"] and saved["iterations"] == 3 and saved["iteration_tol"] == 1e-3
    it = saved["coupling_iterations"]
    assert it["steps"] == s["steps"] == 20
    assert 1 <= it["max_extra_passes"] <= 3 and it["extra_passes"] >= it["steps"]  # at least one redo per step
    assert it["unconverged_steps"] < it["steps"]  # the tolerance stops it early


def _figures_beyond(err, bound):
    worst = {"mean speed": err["mean_speed_rad_s"], "speed ripple": err["speed_ripple_rad_s"],
             **{f"RMS load {b}": e for b, e in err["rms_load_N"].items()},
             **{f"block amplitude {a}": e for a, e in zip("xyz", err["block"]["displacement"]["amplitude"])},
             "block max |u|": err["block"]["displacement"]["max_norm"]}
    if "motor" in err:
        worst["motor current RMS"] = err["motor"]["current"]["rms"]
        worst["motor power mean"] = err["motor"]["power"]["mean"]
    return {k: v for k, v in worst.items() if not v < bound}


RECOMMENDED = dict(scheme="gauss-seidel", order=2, iterations=1)  # + subsystem(..., suspension_rates=True)


@pytest.mark.slow
def test_recommended_implicit_step_meets_half_a_percent_at_1e_4(full_fmus, full_reference, susp_reference,
                                                                build_dir):
    """The recommended setting (docs/cosim.md): GS order 2 with rates, one coupling iteration, the
    Suspension's wrench inputs ramped too (their ramps end at the compressor's end-of-step wrench;
    the compressor's angular-acceleration ramps at the Suspension's end values of the first pass).
    Measured at 1e-4 s, 0-0.04 s: block x amplitude error 0.065 % (all) and 0.33 % (+suspension),
    against 0.59 % / 0.51 % explicit; every figure within 0.5 % in both systems. Explicit (no
    iteration) the Suspension's ramps are unstable."""
    for name, ref in (("all", full_reference), ("+suspension", susp_reference)):
        sysm = subsystem(name, suspension_rates=True)
        r = run_cosim(sysm, full_fmus if name == "all" else fmus_of(sysm, build_dir),
                      CosimOptions(step=1e-4, stop=STOP_FULL, **RECOMMENDED))
        assert r.complete, r.error
        assert r.iterations["extra_passes"] == r.steps
        err = compare(summarize(r), summarize(ref))
        assert not _figures_beyond(err, 5e-3), (name, _figures_beyond(err, 5e-3))


def test_cli_coupling_defaults_follow_the_system(tmp_path, capsys):
    """compressor-fmu cosim: with the Suspension the default is the setting that meets 0.5 %
    (one iteration, the Suspension's wrench ramped); without it, the explicit scheme. The
    unstable combination (Suspension ramps, no iteration) is refused before anything runs."""
    from compressor_dynamics_harness.cli import coupling_defaults, main

    assert coupling_defaults(None, None, suspension=True) == (1, True)
    assert coupling_defaults(None, None, suspension=False) == (0, False)
    assert coupling_defaults(0, None, suspension=True) == (0, False)
    assert coupling_defaults(2, False, suspension=True) == (2, False)
    with pytest.raises(ValueError, match="needs --iterations >= 1"):
        coupling_defaults(0, True, suspension=True)
    with pytest.raises(ValueError, match="needs the Suspension FMU"):
        coupling_defaults(1, True, suspension=False)
    rc = main(["cosim", "--system", "+suspension", "--iterations", "0", "--suspension-rates",
               "-o", str(tmp_path / "out"), "--build-dir", str(tmp_path / "build")])
    assert rc == 1
    assert "--suspension-rates needs --iterations >= 1" in capsys.readouterr().err
    assert not (tmp_path / "out").exists() and not (tmp_path / "build").exists()
