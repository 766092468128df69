"""Tests of ``compressor-fmu sweep`` (issue 7): spec validation, the points of each method,
sweeps on a 2-process LocalCluster and on a separately started ``dask scheduler`` +
``dask worker`` (loopback), resumption (extended spec; SIGINT mid-way), failure recording,
the example spec. Pinned model, one revolution per point (~0.5 s); one flexible point.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
for _p in (str(REPO), str(REPO / "fmu_src")):
    if _p not in sys.path:
        sys.path.insert(0, _p)
# worker processes (LocalCluster spawns them; dask worker) must import harness and the library
os.environ["PYTHONPATH"] = os.pathsep.join([str(REPO / "fmu_src"), str(REPO), os.environ.get("PYTHONPATH", "")])
os.environ.setdefault("MPLBACKEND", "Agg")

from compressor_dynamics_harness import sweep  # noqa: E402
from compressor_dynamics_harness.fmu import RunError  # noqa: E402

ENV = dict(os.environ)


def cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "compressor_dynamics_harness", *map(str, args)], cwd=REPO, env=ENV,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def fmu(compressor_fmu) -> Path:
    return compressor_fmu  # tests/conftest.py: built once per session


@pytest.fixture(scope="module")
def md(fmu):
    from fmpy import read_model_description

    return read_model_description(str(fmu))


@pytest.fixture(scope="module")
def client():
    with sweep.dask_client(workers=2) as c:
        yield c


def write_spec(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


PINNED = """
[sweep]
model = "pinned"
cycles = 1
figures = ["rms_load_N.primary", "torque_Nm.mean"]
"""


def points_spec(clearances) -> str:
    return PINNED + "[vary]\nmethod = \"points\"\n" + "".join(
        f"[[vary.points]]\n\"bearing.primary.clearance\" = {c!r}\n" for c in clearances)


# ---------------------------------------------------------------------- the spec
@pytest.mark.parametrize("text, message", [
    (PINNED + "[vary.parameters]\n\"bearing.primary.clearence\" = [1e-5]\n",
     "[vary.parameters] 'bearing.primary.clearence': unknown FMU parameter (did you mean 'bearing.primary.clearance'?)"),
    ("[fixed]\n\"cylinder.bor\" = 0.02\n[vary.parameters]\nrpm = [3000.0]\n",
     "[fixed] 'cylinder.bor': unknown FMU parameter (did you mean 'cylinder.bore'?)"),
    ("[sweep]\nmodle = 'pinned'\n[vary.parameters]\nrpm = [3000.0]\n", "[sweep]: unknown key 'modle' (did you mean 'model'?)"),
    ("[sweep]\nmodel = 'pined'\n[vary.parameters]\nrpm = [3000.0]\n", "did you mean 'pinned'?"),
    ("[vary]\nmethod = 'sobol'\n[vary.parameters]\nrpm = [3000.0]\n", "[vary] method: expected one of grid, points, random, lhs"),
    ("[vary.parameters]\nrpm = {min = 3000.0, max = 3600.0}\n", "[vary.parameters] rpm: a grid range needs num"),
    ("[vary]\nmethod = 'lhs'\n[vary.parameters]\nrpm = {min = 3000.0, max = 3600.0}\n", "[vary] samples: expected an integer"),
    ("[vary.parameters]\nrpm = {min = 3600.0, max = 3000.0, num = 2}\n", "max 3000.0 < min 3600.0"),
    ("[vary.parameters]\n\"cylinder.bore\" = ['wide']\n", "[vary.parameters] cylinder.bore: expected a number, got 'wide'"),
    ("[sweep]\nfigures = ['rms_load_N.primry']\n[vary.parameters]\nrpm = [3000.0]\n",
     "'rms_load_N.primry' is not a figure of the summary (did you mean 'rms_load_N.primary'?)"),
    ("[sweep]\nfigures = ['orbit_um.primary.max_radius']\n[vary.parameters]\nrpm = [3000.0]\n",
     "exists only for model = 'flexible'"),
    ("[fixed]\nmodel = 'flexible'\n[vary.parameters]\nrpm = [3000.0]\n", "[fixed] 'model': set [sweep] model instead"),
    ("[fixed]\nnominal_speed = 300.0\n[vary.parameters]\nrpm = [3000.0]\n", "give the speed once"),
    ("[fixed]\npressure_source = 'input'\n[vary.parameters]\nrpm = [3000.0]\n", "a sweep supports 'cycle' and 'table'"),
    ("[vary]\nmethod = 'points'\n[[vary.points]]\nrpm = 3000.0\n[[vary.points]]\n\"cylinder.bore\" = 0.02\n",
     "every point must set the same parameters"),
    ("[vary]\nmethod = 'points'\n[[vary.points]]\nrpm = 3000.0\n[[vary.points]]\nrpm = 3000.0\n", "point 1 repeats point 0"),
    ("[sweep]\nmodel = 'pinned'\n", "missing [vary]"),
    ("[vary.parameters\n", "not valid TOML"),
], ids=lambda v: v.split(":")[0][:40] if "\n" not in v else None)
def test_spec_errors_name_the_key(tmp_path, md, text, message):
    path = write_spec(tmp_path / "bad.toml", text)
    with pytest.raises(RunError) as e:
        sweep.plan(sweep.load_spec(path, md))
    assert message in str(e.value)
    assert str(path) in str(e.value)


def test_points_of_each_method(tmp_path, md):
    grid = sweep.load_spec(write_spec(tmp_path / "g.toml", """
[fixed.bearing.eccentric]
clearance = 15e-6                      # nested tables are dotted names
[vary.parameters]
rpm = {min = 3000.0, max = 3600.0, num = 3}
"bearing.primary.clearance" = [10e-6, 20e-6]
"""), md)
    assert grid.fixed == {"bearing.eccentric.clearance": 15e-6}
    pts = sweep.plan(grid)
    assert [p.values["rpm"] for p in pts] == [3000.0, 3000.0, 3300.0, 3300.0, 3600.0, 3600.0]
    assert len({p.key for p in pts}) == 6
    assert sweep.point_key({"b": 1.0, "a": 2.0}) == sweep.point_key({"a": 2.0, "b": 1.0})
    v = sweep.point_values(grid, md, pts[0])
    assert v["nominal_speed"] == pytest.approx(3000 * 2 * 3.141592653589793 / 60)
    assert v["bearing.eccentric.clearance"] == 15e-6 and v["bearing.primary.clearance"] == 10e-6
    for method in ("random", "lhs"):
        text = (f"[vary]\nmethod = '{method}'\nsamples = 10\nseed = 3\n[vary.parameters]\n"
                "'cylinder.bore' = {min = 0.02, max = 0.03}\n"
                "'bearing.eccentric.stiffness.xy' = {min = 1e6, max = 1e8, scale = 'log'}\n"
                "'pressure_source' = ['cycle', 'table']\n")
        s = sweep.load_spec(write_spec(tmp_path / f"{method}.toml", text), md)
        a, b = sweep.plan(s), sweep.plan(s)
        assert [p.key for p in a] == [p.key for p in b]  # seeded: a rerun has the same points
        bores = [p.values["cylinder.bore"] for p in a]
        assert all(0.02 <= x <= 0.03 for x in bores)
        assert all(1e6 <= p.values["bearing.eccentric.stiffness.xy"] <= 1e8 for p in a)
        if method == "lhs":  # one sample in each tenth of the range
            assert sorted(int((x - 0.02) / 0.001 + 1e-9) for x in bores) == list(range(10))
    ex = sweep.load_spec(REPO / "examples" / "sweep_clearance_lhs.toml", md)
    assert ex.model == "flexible" and len(sweep.plan(ex)) == 24
    assert "orbit_um.eccentric.max_eccentricity_ratio" in ex.figures


def test_run_point_flexible_records_orbit_figures(fmu, md, tmp_path):
    spec = sweep.load_spec(write_spec(tmp_path / "f.toml", """
[sweep]
model = "flexible"
cycles = 1
figures = ["orbit_um.eccentric.max_eccentricity_ratio", "rms_load_N.eccentric"]
[vary.parameters]
"bearing.eccentric.clearance" = [15e-6]
"""), md)
    (p,) = sweep.plan(spec)
    rec = sweep.run_point({"index": 0, "key": p.key, "values": p.values, "model": "flexible",
                           "start_values": sweep.point_values(spec, md, p), "step": None, "cycles": 1,
                           "max_cycles": 30, "tol": 2e-4, "fmu_digest": "-", "fmu_path": str(fmu)})
    assert rec["status"] == "ok", rec["error"]
    row = dict(zip(sweep.csv_columns(spec), sweep.csv_row(spec, rec)))
    assert 0 < float(row["orbit_um.eccentric.max_eccentricity_ratio"]) < 5
    assert float(row["rms_load_N.eccentric"]) > 50


# ---------------------------------------------------------------------- on a LocalCluster
def read_rows(out: Path) -> list:
    import csv

    with open(out / "results.csv", newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_local_cluster_failure_recorded_and_resume(fmu, client, tmp_path):
    spec = write_spec(tmp_path / "s.toml", points_spec([10e-6, 12e-6, -1e-6, 15e-6]))
    out = tmp_path / "out"
    res = sweep.run_sweep(spec, out, fmu=fmu, client=client, progress=False)
    assert (res.total, res.ran, res.ok, res.failed, res.workers) == (4, 4, 3, 1, 2)
    rows = read_rows(out)
    assert [r["point"] for r in rows] == ["0", "1", "2", "3"]
    assert list(rows[0])[:4] == ["point", "key", "bearing.primary.clearance", "rms_load_N.primary"]
    bad = rows[2]
    assert bad["status"] == "failed" and bad["rms_load_N.primary"] == ""
    assert "bearing.primary.clearance must be >= 1e-07, got -1e-06" in bad["error"]
    for r in (rows[0], rows[1], rows[3]):
        assert r["status"] == "ok" and r["error"] == "" and 100 < float(r["rms_load_N.primary"]) < 1000
        assert float(r["wall_time_s"]) > 0 and ":" in r["worker"]
    assert len({r["worker"] for r in rows}) >= 1
    assert sorted(p.name for p in (out / "plots").iterdir()) == ["rms_load_N.primary.png", "torque_Nm.mean.png"]
    stamps = {f.name: f.stat().st_mtime_ns for f in (out / "points").iterdir()}
    assert len(stamps) == 4

    # resume: an extended spec runs only its new points; the failed one is not retried
    write_spec(spec, points_spec([10e-6, 12e-6, -1e-6, 15e-6, 20e-6, 25e-6]))
    res = sweep.run_sweep(spec, out, fmu=fmu, client=client, progress=False, plots=False)
    assert (res.total, res.skipped, res.ran, res.ok, res.failed) == (6, 4, 2, 5, 1)
    assert {f.name: f.stat().st_mtime_ns for f in (out / "points").iterdir() if f.name in stamps} == stamps
    assert [r["status"] for r in read_rows(out)] == ["ok", "ok", "failed", "ok", "ok", "ok"]
    # nothing left: a rerun runs nothing; --retry-failed reruns the failed point only
    assert sweep.run_sweep(spec, out, fmu=fmu, client=client, progress=False, plots=False).ran == 0
    res = sweep.run_sweep(spec, out, fmu=fmu, client=client, progress=False, plots=False, retry_failed=True)
    assert (res.ran, res.failed) == (1, 1)
    # another setting is another sweep: refused unless --fresh
    write_spec(spec, points_spec([10e-6]).replace("cycles = 1", "cycles = 2"))
    with pytest.raises(RunError, match="holds a sweep with other settings \\(cycles differ\\)"):
        sweep.run_sweep(spec, out, fmu=fmu, client=client, progress=False)


def test_example_spec_runs(fmu, client, tmp_path):
    from compressor_dynamics_harness.plots import PLOT_SIZES  # noqa: F401 -- the harness's plots import cleanly alongside

    out = tmp_path / "small"
    res = sweep.run_sweep(REPO / "examples" / "sweep_small.toml", out, fmu=fmu, client=client, progress=False)
    assert (res.total, res.ok) == (6, 6)
    rows = read_rows(out)
    assert {r["rpm"] for r in rows} == {"3000.0", "3600.0"}
    # the discharge pressure raises every load
    by = {(r["rpm"], float(r["cycle.discharge_pressure"])): float(r["rms_load_N.primary"]) for r in rows}
    assert by[("3000.0", 1.0e6)] < by[("3000.0", 1.3e6)] < by[("3000.0", 1.6e6)]
    assert len(res.plots) == 7 and all(p.stat().st_size > 10_000 for p in res.plots)
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["ok"] == 6 and meta["spec"]["varied"] == ["rpm", "cycle.discharge_pressure"]


# ---------------------------------------------------------------------- separate processes
def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop(proc: subprocess.Popen) -> None:
    """Stop a process started here (its own session: it and its children), bounded."""
    if proc.poll() is None:
        with _suppress():
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            with _suppress():
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)


def _suppress():
    import contextlib

    return contextlib.suppress(ProcessLookupError, PermissionError)


def test_sweep_on_separately_started_scheduler_and_worker(fmu, tmp_path):
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = [open(tmp_path / n, "w") for n in ("scheduler.log", "worker.log")]
    procs = []
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(port),
             "--no-dashboard"], env=ENV, stdout=logs[0], stderr=subprocess.STDOUT, start_new_session=True))
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nworkers", "1", "--nthreads", "1",
             "--no-dashboard", "--host", "127.0.0.1", "--death-timeout", "60"],
            env=ENV, cwd=tmp_path, stdout=logs[1], stderr=subprocess.STDOUT, start_new_session=True))
        spec = write_spec(tmp_path / "s.toml", points_spec([10e-6, 14e-6, 0.0]))
        r = cli("sweep", spec, "-o", tmp_path / "out", "--fmu", fmu, "--scheduler", address, "--workers", "1",
                "--no-plots", timeout=90)
        assert r.returncode == 0, r.stderr + (tmp_path / "worker.log").read_text()
        assert "3 points: 0 already done, 3 run" in r.stdout and "2 ok, 1 failed" in r.stdout
        rows = read_rows(tmp_path / "out")
        assert [r["status"] for r in rows] == ["ok", "ok", "failed"]
        assert len({r["worker"] for r in rows}) == 1 and all(str(os.getpid()) not in r["worker"] for r in rows)
    finally:
        for p in reversed(procs):
            stop(p)
        for f in logs:
            f.close()


def test_interrupted_sweep_resumes_without_redoing_points(fmu, tmp_path):
    spec = write_spec(tmp_path / "s.toml", points_spec([(10 + i) * 1e-6 for i in range(8)]))
    out = tmp_path / "out"
    args = [sys.executable, "-m", "compressor_dynamics_harness", "sweep", str(spec), "-o", str(out), "--fmu", str(fmu),
            "--workers", "1", "--no-plots", "-q"]
    proc = subprocess.Popen(args, cwd=REPO, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(list((out / "points").glob("*.json"))) < 2:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        stop(proc)
    done = {f.name: f.stat().st_mtime_ns for f in (out / "points").glob("*.json")}
    assert proc.returncode == 130, err
    assert "interrupted" in err and "rerun the same command to resume" in err
    assert 2 <= len(done) < 8
    assert len(read_rows(out)) == len(done)  # the table holds what finished
    r = cli(*args[3:-1], timeout=90)
    assert r.returncode == 0, r.stderr
    assert f"8 points: {len(done)} already done, {8 - len(done)} run" in r.stdout
    assert {n: m for n, m in ((f.name, f.stat().st_mtime_ns) for f in (out / "points").glob("*.json"))
            if n in done} == done
    assert [r["status"] for r in read_rows(out)] == ["ok"] * 8


def test_cli_errors_and_dry_run(fmu, tmp_path):
    spec = write_spec(tmp_path / "s.toml", PINNED + "[vary.parameters]\n\"cylinder.offst\" = [0.0, 1e-3]\n")
    r = cli("sweep", spec, "--fmu", fmu)
    assert r.returncode == 1 and r.stderr.count("\n") == 1
    assert "compressor-fmu sweep: error:" in r.stderr and "did you mean 'cylinder.offset'?" in r.stderr
    write_spec(spec, PINNED + "[vary.parameters]\n\"cylinder.offset\" = [0.0, 1e-3]\n")
    r = cli("sweep", spec, "--fmu", fmu, "--dry-run")
    assert r.returncode == 0 and "2 points (grid, model pinned" in r.stdout
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "thesis.tex").write_text("x")
    r = cli("sweep", spec, "--fmu", fmu, "-o", tmp_path / "busy")
    assert r.returncode == 1 and "not a sweep result" in r.stderr
