"""Co-simulation master (harness/cosim.py): convergence to the monolithic reference,
energy, SSP export run by fmpy and libcosim, failure handling, step rejection.

System under test: InductionMotor + CompressorDynamics (ideal gas cycle, fixed housing),
harness/system.py's connections. Suspension and gas FMUs are not part of these tests yet
(the monolithic reference does not assemble them; see docs/cosim.md).
"""
import json
import math

import numpy as np
import pytest

from harness import monolithic, ssp
from harness.cosim import CosimOptions, _instantiate, compare, fmus_of, run_cosim, run_system, summarize
from harness.system import Connection, compressor_system

STOP = 0.04  # s: two revolutions and a bit


@pytest.fixture(scope="module")
def system():
    return compressor_system(gas=False, suspension=False)


@pytest.fixture(scope="module")
def fmus(system, tmp_path_factory):
    return fmus_of(system, "build")


@pytest.fixture(scope="module")
def reference(system):
    times = np.arange(int(round(STOP / 1e-4)) + 1) * 1e-4
    return monolithic.solve(system, times)


@pytest.fixture(scope="module")
def best_runs(system, fmus):
    return {h: run_cosim(system, fmus, CosimOptions(step=h, stop=STOP, scheme="gauss-seidel", order=2))
            for h in (4e-4, 2e-4, 1e-4)}


def test_agreement_with_monolithic_reference_at_1e_4(best_runs, reference):
    s, r = summarize(best_runs[1e-4]), summarize(reference)
    err = compare(s, r)
    assert err["mean_speed_rad_s"] < 5e-3
    assert err["speed_ripple_rad_s"] < 5e-3
    for b, e in err["rms_load_N"].items():
        assert e < 5e-3, b
    assert err["motor"]["current"]["rms"] < 5e-3
    assert err["motor"]["power"]["mean"] < 5e-3


def test_convergence_order_of_the_best_scheme(best_runs, reference):
    e = [monolithic.trajectory_error(best_runs[h], reference) for h in (4e-4, 2e-4, 1e-4)]
    orders = [math.log2(e[i] / e[i + 1]) for i in range(2)]
    assert e[0] > e[1] > e[2]
    assert min(orders) > 1.4, (e, orders)  # second order (ramped speed, mean-held torque)


def test_order_zero_is_first_order(system, fmus, reference):
    e = [monolithic.trajectory_error(run_cosim(system, fmus, CosimOptions(step=h, stop=STOP, scheme="jacobi",
                                                                           order=0)), reference)
         for h in (2e-4, 1e-4)]
    assert 0.7 < math.log2(e[0] / e[1]) < 1.4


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


def test_ssp_fmpy_and_libcosim_match_the_master(system, fmus, tmp_path):
    slaves, _, init = _instantiate(system, fmus)
    for s in slaves.values():
        s.close()
    start = {}
    for k, v in init.items():
        c, n = k.split(".", 1)
        start.setdefault(c, {})[n] = v
    path = ssp.export_ssp(system, fmus, "build/CompressorSystem.ssp", start)
    h, T = 1e-4, 0.01
    master = run_cosim(system, fmus, CosimOptions(step=h, stop=T, scheme="jacobi", order=0))
    fm = ssp.run_fmpy(path, system, h, T, start)
    variables = ["motor.speed", "compressor.shaft.load_torque"]
    for v in variables:
        np.testing.assert_allclose(fm[v], master.series(v)[1:], rtol=1e-9, atol=1e-9)
    lc = ssp.run_libcosim(ssp.extract(path, tmp_path / "ssp"), h, T, variables)
    assert len(lc["motor.speed"]) == master.steps
    # libcosim runs the same SSP; its start differs slightly (docs/cosim.md): close, not equal
    np.testing.assert_allclose(lc["motor.speed"], master.series("motor.speed")[1:], rtol=5e-4)


def test_fmu_error_stops_the_run_and_keeps_results(system, tmp_path):
    bad = system.__class__(system.name, system.components,
                           tuple(Connection(k.src, k.dst, 150.0 if k.dst == "motor.load_torque" else k.gain)
                                 for k in system.connections), system.power_pairs)
    out = tmp_path / "res"
    s = run_system(out, bad, CosimOptions(step=1e-4, stop=0.01), plots=False)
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
