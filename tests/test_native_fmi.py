"""The native FMI layer of the product FMUs (fmu_support/native, docs/native.md).

A C host with nothing preloaded runs each FMU (outputs equal fmpy's, exit 0, no abort),
bad input gives fmi2Error / fmi2Discard with the state intact and the instance going on,
state blobs of garbage or of another FMU are refused, instantiate refuses bad arguments,
log messages are data, an internal failure is fmi2Fatal and the instance then only
answers fmi2Error; a bounded fuzz run and libcosim.

The FMUs are built once per run (tests/conftest.py; set NATIVE_FMI_FMUS to a folder of
already built FMUs to reuse them while developing).
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
from ctypes import byref, c_char, c_double, c_int, c_void_p
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))
from _fmi import Instance  # noqa: E402

NAMES = ("CompressorDynamics", "InductionMotor", "Suspension", "GasCycle")
HOST_C = Path(__file__).parent / "c_host" / "fmi2_host.c"


@pytest.fixture(scope="session")
def fmus(product_fmu) -> dict:
    reuse = os.environ.get("NATIVE_FMI_FMUS")
    if reuse:
        paths = {n: Path(reuse, f"{n}.fmu") for n in NAMES}
    else:  # tests/conftest.py: built once per run
        paths = {n: product_fmu(n) for n in NAMES}
    for name, path in paths.items():
        if f"binaries/linux64/{name}_py.so" not in zipfile.ZipFile(path).namelist():
            pytest.skip(f"{name}.fmu has pythonfmu's stock binary (no C compiler when it was built): "
                        f"the native layer is not there to test")
    return paths


@pytest.fixture(scope="session")
def host(tmp_path_factory) -> Path:
    if not shutil.which("cc"):
        pytest.skip("no system C compiler (cc): the C host cannot be compiled")
    exe = tmp_path_factory.mktemp("c_host") / "fmi2_host"
    subprocess.run(["cc", "-O1", "-o", str(exe), str(HOST_C), "-ldl"], check=True)
    return exe


@pytest.fixture(scope="session")
def unzipped(fmus, tmp_path_factory) -> dict:
    out = {}
    for name, path in fmus.items():
        d = tmp_path_factory.mktemp(f"unzip_{name}")
        zipfile.ZipFile(path).extractall(d)
        out[name] = d
    return out


def _host_args(name: str, folder: Path) -> list:
    md = read_model_description(str(folder))
    vrs = ",".join(str(u.variable.valueReference) for u in md.outputs)
    return [str(folder / "binaries" / "linux64" / f"{name}.so"), md.guid, (folder / "resources").as_uri(), vrs]


def _run_host(host: Path, start, stop, step, order, *groups) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "LD_PRELOAD", "PYTHONHOME")}
    args = [str(host), repr(start), repr(stop), repr(step), order] + [a for g in groups for a in g]
    return subprocess.run(args, capture_output=True, text=True, env=env, timeout=600)


def _outputs(stdout: str) -> dict:
    rows = {}
    for line in stdout.splitlines():
        if line.startswith("OUT "):
            parts = line.split()
            rows[int(parts[1])] = [float(x) for x in parts[2:]]
    return rows


def _fmpy_outputs(fmu: Path, start: float, stop: float, step: float) -> list:
    """The same grid as the C host (t = start + k h) through fmpy in this process."""
    inst = Instance(fmu, logging_on=False)
    md = inst.md
    vrs = [u.variable.valueReference for u in md.outputs]
    inst.fmu.setupExperiment(startTime=start, stopTime=stop)
    inst.fmu.enterInitializationMode()
    inst.fmu.exitInitializationMode()
    n = int((stop - start) / step + 0.5)
    t = start
    for k in range(n):
        inst.fmu.doStep(t, step)
        t = start + (k + 1) * step
    out = [t] + list(inst.fmu.getReal(vrs))
    inst.close()
    return out


# ---------------------------------------------------------------------- C host
def test_c_host_runs_each_fmu_like_fmpy_with_nothing_preloaded(fmus, unzipped, host):
    """The default experiment of each FMU in a C host (nothing preloaded): exit 0, no abort,
    the outputs bit for bit those of fmpy on the same grid; then 16 more short runs (20 in
    all, every one exit 0), and all four FMUs in one host process freed in both orders."""
    runs = 0
    for name in NAMES:
        md = read_model_description(str(fmus[name]))
        de = md.defaultExperiment
        start, stop, step = float(de.startTime), float(de.stopTime), float(de.stepSize)
        if name in ("InductionMotor", "Suspension"):
            stop = start + 0.25  # (2500 steps: the whole default second adds nothing but time)
        run = _run_host(host, start, stop, step, "fwd", _host_args(name, unzipped[name]))
        runs += 1
        assert run.returncode == 0, (name, run.returncode, run.stderr[-2000:])
        got = _outputs(run.stdout)[0]
        assert got == _fmpy_outputs(fmus[name], start, stop, step), name
    from concurrent.futures import ThreadPoolExecutor

    short = [(name, "rev" if k % 2 else "fwd") for k in range(4) for name in NAMES]
    with ThreadPoolExecutor(2) as pool:  # (two host processes at a time)
        done = list(pool.map(lambda job: (job[0], _run_host(host, 0.0, 10 * 1e-4, 1e-4, job[1],
                                                            _host_args(job[0], unzipped[job[0]]))), short))
    for name, run in done:
        runs += 1
        assert run.returncode == 0 and "OUT 0" in run.stdout, (name, run.returncode, run.stderr[-2000:])
    assert runs == 20
    for order in ("fwd", "rev"):
        run = _run_host(host, 0.0, 5e-4, 1e-4, order, *[_host_args(n, unzipped[n]) for n in NAMES])
        assert run.returncode == 0, (order, run.stderr[-2000:])
        assert sorted(_outputs(run.stdout)) == [0, 1, 2, 3]


def test_the_four_fmus_one_after_another_in_one_process(fmus):
    """simulate_fmu deletes each FMU's extraction after its run; the next FMU (another one
    shipping the same content-named library) must not import the library's submodules from
    that folder: it failed to instantiate (ImportError: cannot import name 'valves'), and
    libcosim's process then died of SIGSEGV. Each FMU, then CompressorDynamics again."""
    order = [*NAMES, "CompressorDynamics"]
    code = textwrap.dedent(f"""
        from fmpy import simulate_fmu
        for path in {[str(fmus[n]) for n in order]!r}:
            r = simulate_fmu(path, stop_time=2e-3, output_interval=1e-3)
            print("ran", float(r["time"][-1]))
        """)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    assert run.stdout.split().count("ran") == len(order) and "ImportError" not in run.stderr, run.stdout + run.stderr[-2000:]


# ---------------------------------------------------------------------- error statuses
def _status(call, *args) -> int:
    try:
        call(*args)
    except FMICallException as exc:
        return exc.status
    return 0


def _last_time(inst) -> float:
    t = c_double()
    assert inst.fmu.fmi2GetRealStatus(inst.fmu.component, 2, byref(t)) == 0
    return t.value


def _terminated(inst) -> bool:
    v = c_int(7)
    assert inst.fmu.fmi2GetBooleanStatus(inst.fmu.component, 3, byref(v)) == 0
    return bool(v.value)


@pytest.mark.parametrize("name, var, nonfinite, out_of_range, good, setting", [
    ("InductionMotor", "load_torque", float("nan"), 1000.0, 0.5, {}),
    ("CompressorDynamics", "speed", float("-inf"), -5.0, 340.0, {}),
    # the volume inputs drive the cycle only with volume_source = input (the default moves its own crank)
    ("GasCycle", "cylinder.volume", float("inf"), -1e-6, 1.1e-5, {"volume_source": "input"}),
    ("Suspension", "block.force.x", float("nan"), None, 1.0, {}),
])
def test_bad_value_is_refused_state_intact_and_the_instance_goes_on(fmus, name, var, nonfinite, out_of_range, good,
                                                                    setting):
    inst = Instance(fmus[name], logging_on=False)
    inst.init(**setting)
    for _ in range(3):
        inst.step()
    outs = [u.variable.valueReference for u in inst.md.outputs]
    before, t_before = inst.fmu.getReal(outs), _last_time(inst)
    assert t_before == inst.t
    saved = inst.fmu.getFMUstate()
    # a non-finite value: fmi2Error from fmi2SetReal, nothing changed
    assert _status(inst.fmu.setReal, [inst.vr[var]], [nonfinite]) == 3
    assert inst.fmu.getReal(outs) == before and _last_time(inst) == t_before
    assert "must be finite" in inst.error_text() and var in inst.error_text()
    if out_of_range is not None:  # outside min/max: taken, then the step is discarded
        inst.set(**{var: out_of_range})
        assert _status(inst.fmu.doStep, inst.t, inst.h) == 2
        assert inst.fmu.getReal(outs) == before and _last_time(inst) == t_before
        assert not _terminated(inst)  # (a Discard means: fix the input and repeat the step)
        # the same step again, nothing changed: it would fail alike. Discarded at once, and
        # fmi2Terminated tells a master that retries it unchanged (fmpy's simulate_fmu) to stop
        assert _status(inst.fmu.doStep, inst.t, inst.h) == 2
        assert _terminated(inst) and "discarded already" in inst.error_text()
        assert inst.fmu.getReal(outs) == before and _last_time(inst) == t_before
    # fix the input and repeat: the step goes on and equals one from the saved state
    inst.set(**{var: good})
    inst.step()
    assert not _terminated(inst)
    after_fix = inst.fmu.getReal(outs)
    inst.fmu.setFMUstate(saved)
    inst.t -= inst.h
    assert _last_time(inst) == t_before
    inst.set(**{var: good})
    inst.step()
    assert inst.fmu.getReal(outs) == after_fix
    inst.fmu.freeFMUstate(saved)
    inst.close()


def test_calls_in_the_wrong_state_and_bad_setup_are_errors(fmus):
    inst = Instance(fmus["InductionMotor"], logging_on=False)
    assert _status(inst.fmu.doStep, 0.0, 1e-4) == 3  # before initialization
    assert _status(inst.fmu.exitInitializationMode) == 3
    for start, stop, tol in [(float("nan"), None, None), (float("inf"), None, None), (1.0, 0.5, None),
                             (0.0, None, 0.0), (0.0, None, -1.0), (0.0, float("nan"), None)]:
        assert _status(inst.fmu.setupExperiment, tol, start, stop) == 3, (start, stop, tol)
    assert _last_time(inst) == 0.0
    inst.init()
    assert _status(inst.fmu.enterInitializationMode) == 3
    assert _status(inst.fmu.setInteger, [inst.vr["load_torque"]], [1]) == 3  # wrong type
    assert _status(inst.fmu.setReal, [123456789], [1.0]) == 3  # unknown reference
    inst.step()
    assert inst.t == _last_time(inst)
    inst.close()


def test_serialized_state_garbage_foreign_truncated_refused(fmus):
    a = Instance(fmus["GasCycle"], logging_on=False)
    a.init()
    a.step()
    blob = bytes(a.fmu.serializeFMUstate(a.fmu.getFMUstate()))
    other = Instance(fmus["InductionMotor"], logging_on=False)
    other.init()
    foreign = bytes(other.fmu.serializeFMUstate(other.fmu.getFMUstate()))
    other.close()
    import pickle

    flipped = bytearray(blob)
    flipped[len(blob) // 2] ^= 0x10
    version = blob[:8] + b"\x02\x00" + blob[10:]
    for bad in (b"garbage", blob[:-1], blob + b"\0", bytes(flipped), version, foreign,
                pickle.dumps({"values": {}}), b"FMUSTATE"):
        ptr = c_void_p()
        buf = (c_char * len(bad)).from_buffer_copy(bad)
        assert _status(a.fmu.fmi2DeSerializeFMUstate, a.fmu.component, buf, len(bad), byref(ptr)) == 3
        assert not ptr.value
    assert "not of this FMU" in a.error_text() and "checksum" in a.error_text()
    # a state pointer that is not one: fmi2Error, never a crash
    assert _status(a.fmu.fmi2SetFMUstate, a.fmu.component, c_void_p(0x1234560)) == 3
    # the good blob still works, in a fresh instance too
    b = Instance(fmus["GasCycle"], logging_on=False)
    b.init()
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
    outs = [u.variable.valueReference for u in a.md.outputs]
    a.step()
    b.t = a.t - a.h
    b.step()
    assert a.fmu.getReal(outs) == b.fmu.getReal(outs)
    a.close()
    b.close()


def test_a_state_blob_never_runs_code(fmus, tmp_path):
    """A pickle crafted to create a file is refused and runs nothing (the old pickle.loads did)."""
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    import pickle

    payload = pickle.dumps({"values": Evil()})
    inst = Instance(fmus["InductionMotor"], logging_on=False)
    ptr = c_void_p()
    buf = (c_char * len(payload)).from_buffer_copy(payload)
    assert _status(inst.fmu.fmi2DeSerializeFMUstate, inst.fmu.component, buf, len(payload), byref(ptr)) == 3
    assert not marker.exists()
    inst.fmu.freeInstance()


def test_instantiate_refuses_bad_arguments_with_a_message(fmus):
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmus["InductionMotor"]))
    where = extract(str(fmus["InductionMotor"]))
    probe = Instance(fmus["InductionMotor"], logging_on=False)  # (its callbacks and logger)
    uri = Path(where, "resources").as_uri().encode()
    cases = {
        "wrong guid": (b"x", 1, b"{not-the-guid}", uri, "is not this FMU's GUID"),
        "model exchange": (b"x", 0, md.guid.encode(), uri, "Co-Simulation only"),
        "no resources": (b"x", 1, md.guid.encode(), None, "fmuResourceLocation is NULL"),
        "empty resources": (b"x", 1, md.guid.encode(), b"", "fmuResourceLocation is empty"),
        "missing resources": (b"x", 1, md.guid.encode(), b"file:///nonexistent/resources", "is not a folder"),
        "not a file URI": (b"x", 1, md.guid.encode(), b"http://example.com/r", "not a file: URI"),
        "non-UTF-8 name": (b"x\xff\xfe", 1, md.guid.encode(), uri, "instanceName is not valid UTF-8"),
    }
    for what, (name, kind, guid, res, expect) in cases.items():
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=where, modelIdentifier="InductionMotor", instanceName="x")
        del probe.messages[:]
        c = fmu.fmi2Instantiate(name, kind, guid, res, byref(probe._cb), 0, 0)
        assert not c, what
        assert any(expect in m[2] for m in probe.messages), (what, probe.messages)
    probe.fmu.freeInstance()


def test_a_percent_in_a_logged_string_is_data(fmus):
    inst = Instance(fmus["CompressorDynamics"], logging_on=True)
    inst.enter(pressure_source="table", pressure_table="/nonexistent/%s%n%x.csv")
    assert _status(inst.fmu.exitInitializationMode) == 3
    assert "/nonexistent/%s%n%x.csv" in inst.error_text()
    inst.set(pressure_source="input", pressure_table="")
    inst.fmu.exitInitializationMode()
    inst.step()
    inst.close()


FATAL_SLAVE = '''
from pythonfmu import Fmi2Slave, Fmi2Causality, Real


class Boom(Fmi2Slave):
    """do_step raises a RuntimeError (an internal failure, not bad input) when boom > 0."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.boom = 0.0
        self.y = 0.0
        self.register_variable(Real("boom", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, t, dt):
        if self.boom > 0:
            raise RuntimeError("internal failure %s%n")
        self.y += dt
        return True
'''


def test_internal_failure_is_fatal_then_every_call_is_error(tmp_path, host):
    from bench_fmu_overhead import plain_fmu

    fmu = plain_fmu(FATAL_SLAVE, "Boom")  # (a plain pythonfmu slave, the native layer put in)
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from ctypes import byref, c_double, c_void_p
        from _fmi import Instance
        from fmpy.fmi1 import FMICallException
        inst = Instance({str(fmu)!r}, logging_on=False)
        inst.init()
        inst.step(0.1)
        inst.set(boom=1.0)
        try:
            inst.step(0.1)
        except FMICallException as exc:
            assert exc.status == 4, exc.status
        else:
            raise AssertionError("the internal failure was not reported")
        c, f = inst.fmu.component, inst.fmu

        def status(call, *args):
            try:
                return call(*args)
            except FMICallException as exc:
                return exc.status

        statuses = [status(f.fmi2DoStep, c, 0.1, 0.1, 1), status(f.fmi2SetFMUstate, c, c_void_p(1)),
                    status(f.fmi2GetRealStatus, c, 2, byref(c_double())), status(f.fmi2Terminate, c),
                    status(f.fmi2Reset, c)]
        assert statuses == [3] * 5, statuses
        assert any("internal failure %s%n" in m[2] for m in inst.messages), inst.messages
        inst.fmu.freeInstance()
        print("survived")
        """)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and "survived" in run.stdout, run.stderr[-2000:]


# ---------------------------------------------------------------------- fuzzing and libcosim
def test_bounded_fuzz_run_finds_nothing(fmus, tmp_path):
    """240 random call sequences (60 per FMU, fixed seeds), each in its own process:
    0 crashes, 0 hangs, 0 bad inputs accepted, 0 refused calls that changed the state."""
    import fuzz_fmi

    summary = fuzz_fmi.fuzz([fmus[n] for n in NAMES], sequences=60, seed=1000, calls=25, jobs=2, timeout=60,
                            replay_dir=tmp_path / "replay", log=lambda *_: None)
    assert summary["sequences"] == 240
    assert summary["failures"] == [] and summary["ok"] == 240, json.dumps(summary["failures"][:5], indent=1)
    assert summary["refused_calls"] > 1000  # (the sequences did exercise refusals)


def test_libcosim_reports_the_bad_step_and_carries_on(fmus):
    """libcosim (which aborts on fmi2Fatal) with InductionMotor fed a load torque outside
    its range for one step: the step fails with the FMU's message, libcosim does not abort,
    and after the good value is back the run continues exactly as a run without the bad
    step. (libcosimpy has no API to save/restore FMU states: the FMU's own rollback of the
    refused step is what is tested.)"""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    def run(bad: bool):
        ex = CosimExecution.from_step_size(step_size=100_000)
        i = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmus["InductionMotor"]), instance_name="m"))
        refs = {v.name.decode(): v.reference for v in ex.slave_variables(i)}
        man = CosimManipulator.create_override()
        ex.add_manipulator(man)
        obs = CosimObserver.create_last_value()
        ex.add_observer(obs)
        rows, oks = [], []
        for k in range(6):
            if k == 2:
                man.slave_real_values(i, [refs["load_torque"]], [1000.0 if bad else 0.25])
            if k == 3 and bad:
                man.slave_real_values(i, [refs["load_torque"]], [0.25])
            oks.append(ex.step())
            if oks[-1]:
                rows.append(obs.last_real_values(i, [refs["speed"], refs["torque"]]) + [ex.status().current_time])
        return oks, rows

    oks, rows = run(bad=True)
    assert oks == [True, True, False, True, True, True]
    ref_oks, ref_rows = run(bad=False)  # the good value at the same time, no bad step
    assert ref_oks == [True] * 6
    assert rows == ref_rows[:5]  # the same values at the same times: the bad step left no trace


def test_no_gascycle_parameter_makes_a_step_run_without_end(fmus):
    """discharge.preload = 1e300 hung the first doStep (issue 17): now outside its range, refused
    at initialization with its name; a very light reed (inside the range, 1e-5 kg) used to
    run for more than a minute per 20 ms: the integrator's step budget discards the step."""
    import time

    inst = Instance(fmus["GasCycle"], logging_on=False)
    inst.enter(**{"discharge.preload": 1e300})
    assert _status(inst.fmu.exitInitializationMode) == 3
    assert "discharge.preload must be <= 1000" in inst.error_text()
    inst.set(**{"discharge.preload": 1000.0})
    inst.fmu.exitInitializationMode()
    inst.step(1e-3)  # (the valve stays shut; the step ends)
    inst.fmu.freeInstance()
    light = Instance(fmus["GasCycle"], logging_on=False)
    light.init(**{"discharge.mass": 1e-5, "suction.mass": 1e-5, "volume_source": "input"})  # the piston held
    start = time.monotonic()
    status = 0
    for _ in range(20):
        status = _status(light.fmu.doStep, light.t, 1e-3)
        if status:
            break
        light.t += 1e-3
    assert status == 2 and "step budget ran out" in light.error_text()
    assert time.monotonic() - start < 60
    light.fmu.freeInstance()
