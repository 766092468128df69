"""Tests of the shared FMU infrastructure (fmu_support + harness.fmu_build +
harness.cosim_libcosim), proven on the ToyOscillator and ToyGain toy FMUs.

pythonfmu FMUs run inside this process: the test process must not import
fmu_support or the toy scripts itself, or the FMUs would use those copies.
"""
from __future__ import annotations

import math
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from compressor_dynamics_harness.fmu_build import build_fmu, fmu_up_to_date, shipped_as  # noqa: E402
from _fmi import Instance as _Instance  # noqa: E402  (tests/_fmi.py: the shared fmpy driver)
from _fmi import expect_failure as _expect_failure  # noqa: E402

TOY = REPO / "fmu_src" / "ToyOscillator.py"
TOY_GAIN_SRC = textwrap.dedent('''\
    """Second toy FMU: y = gain * u (direct feedthrough)."""
    from fmu_support import DefaultExperiment, Facade


    class ToyGain(Facade):
        description = "Static gain (test model of fmu_support)"
        default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=0.1)

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.declare("gain", "parameter", 2.0, "1", "Gain factor")
            self.declare("sig.in.u", "input", 0.0, "V", "Input signal")
            self.declare("sig.out.y", "output", 0.0, "V", "gain * u", depends_on=("sig.in.u",),
                         initial_depends_on=("gain", "sig.in.u"))

        def initialize(self):
            self.step(self.time, 0.0)

        def step(self, t, dt):
            self.values["sig.out.y"] = self.values["gain"] * self.values["sig.in.u"]
    ''')


@pytest.fixture(scope="session")
def gain_script(tmp_path_factory) -> Path:
    script = tmp_path_factory.mktemp("gain_src") / "ToyGain.py"
    script.write_text(TOY_GAIN_SRC)
    return script


@pytest.fixture(scope="session")
def gain_fmu(tmp_path_factory, gain_script) -> Path:
    return build_fmu(gain_script, tmp_path_factory.mktemp("gain"), [], [])


class Instance(_Instance):
    """The shared driver (messages: (status, category, message)); run() from t0 without its clock."""

    def run(self, t0, n, h=0.01, outputs=("x", "v")):
        rows = []
        for k in range(n):
            self.fmu.doStep(t0 + k * h, h)
            rows.append(self.get(*outputs))
        return np.array(rows)



# ---------------------------------------------------------------------- model description
def test_fmpy_validate_reports_no_problems(toy_fmu, gain_fmu):
    assert validate_fmu(str(toy_fmu)) == []
    assert validate_fmu(str(gain_fmu)) == []
    run = subprocess.run([sys.executable, "-m", "fmpy.cli", "validate", str(toy_fmu)],
                         capture_output=True, text=True)
    assert run.returncode == 0 and "No problems found" in run.stdout


def test_model_description_is_complete(toy_fmu):
    with zipfile.ZipFile(toy_fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
        assert z.read("resources/requirements.txt").decode() == "numpy\n"
        assert f"resources/{shipped_as(toy_fmu)['fmu_support']}/facade.py" in z.namelist()
    cs = root.find("CoSimulation")
    assert cs.get("canGetAndSetFMUstate") == "true" and cs.get("canSerializeFMUstate") == "true"
    units = {u.get("name"): u.find("BaseUnit").attrib for u in root.iter("Unit")}
    assert units["N"] == {"kg": "1", "m": "1", "s": "-2"}
    assert units["N.s/m"] == {"kg": "1", "s": "-1"}
    variables = root.find("ModelVariables")
    for sv in variables:
        assert sv.get("description"), sv.get("name")
        real = sv.find("Real")
        assert real.get("unit") in units, sv.get("name")
        if sv.get("causality") == "parameter" and sv.get("name") in ("stiffness", "damping"):
            assert real.get("min") == "0"
        if sv.get("name") == "mass":  # mass > 0: FMI's min is inclusive, so the smallest double above 0
            assert float(real.get("min")) == math.nextafter(0.0, 1.0)
    assert root.find("DefaultExperiment").attrib == {"startTime": "0.0", "stopTime": "2.0",
                                                     "stepSize": "0.01"}
    names = [sv.get("name") for sv in variables]
    idx = {n: str(i + 1) for i, n in enumerate(names)}
    outputs = {u.get("index"): u.get("dependencies") for u in root.find("ModelStructure/Outputs")}
    assert outputs == {idx["x"]: "", idx["v"]: ""}  # no direct feedthrough of F
    initial = {u.get("index"): u.get("dependencies")
               for u in root.find("ModelStructure/InitialUnknowns")}
    assert initial == {idx["x"]: idx["x0"], idx["v"]: idx["v0"]}


def test_structured_names_and_feedthrough(gain_fmu):
    md = read_model_description(str(gain_fmu), validate_model_structure=True)
    (out,) = md.outputs
    assert out.variable.name == "sig.out.y" and [d.name for d in out.dependencies] == ["sig.in.u"]
    assert {u.name for u in md.unitDefinitions} == {"1", "V"}


# ---------------------------------------------------------------------- behaviour
def test_outputs_valid_after_initialization(toy_fmu):
    inst = Instance(toy_fmu).init(x0=0.3, v0=-0.2)
    assert inst.get("x", "v") == [0.3, -0.2]
    inst.close()


def test_simulation_matches_analytic_solution(toy_fmu):
    m, k, c, x0 = 2.0, 50.0, 1.0, 0.1
    res = simulate_fmu(str(toy_fmu), stop_time=1.0, output_interval=0.01,
                       start_values={"mass": m, "stiffness": k, "damping": c, "x0": x0})
    wd = math.sqrt(k / m - (c / (2 * m)) ** 2)
    zeta_w = c / (2 * m)
    t = res["time"]
    exact = x0 * np.exp(-zeta_w * t) * (np.cos(wd * t) + zeta_w / wd * np.sin(wd * t))
    assert np.max(np.abs(res["x"] - exact)) < 1e-9


def test_get_set_state_reproduces_bit_for_bit(toy_fmu):
    inst = Instance(toy_fmu).init(mass=1.5)
    inst.set(F=2.0)
    inst.run(0.0, 10)
    saved = inst.get("x", "v")
    state = inst.fmu.getFMUstate()
    first = inst.run(0.1, 20)
    inst.fmu.setFMUstate(state)
    assert inst.get("x", "v") == saved  # outputs are part of the state
    second = inst.run(0.1, 20)
    inst.fmu.setFMUstate(state)  # the saved state must not have been mutated by the replay
    third = inst.run(0.1, 20)
    assert np.array_equal(first, second) and np.array_equal(first, third)
    inst.fmu.freeFMUstate(state)
    inst.close()


def test_state_restores_inputs_and_outputs(toy_fmu):
    inst = Instance(toy_fmu).init()
    inst.set(F=1.0)
    inst.run(0.0, 5)
    before = inst.get("x", "v", "F")
    state = inst.fmu.getFMUstate()
    inst.set(F=-3.0)
    inst.run(0.05, 5)
    inst.fmu.setFMUstate(state)
    assert inst.get("x", "v", "F") == before
    inst.close()


def test_serialized_state_continues_in_fresh_instance(toy_fmu):
    a = Instance(toy_fmu, "a").init(stiffness=40.0)
    a.set(F=1.0)
    a.run(0.0, 15)
    blob = a.fmu.serializeFMUstate(a.fmu.getFMUstate())
    expected = a.run(0.15, 25)

    b = Instance(toy_fmu, "b").init()  # default parameters: everything comes from the blob
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
    assert np.array_equal(b.run(0.15, 25), expected)
    a.close()
    b.close()


def test_two_instances_with_different_parameters_are_independent(toy_fmu):
    def solo(mass):
        inst = Instance(toy_fmu, f"solo{mass}").init(mass=mass)
        out = inst.run(0.0, 30)
        inst.close()
        return out

    a = Instance(toy_fmu, "a").init(mass=1.0)
    b = Instance(toy_fmu, "b").init(mass=4.0)
    rows_a, rows_b = [], []
    for k in range(30):  # interleaved stepping
        rows_a.append(a.run(k * 0.01, 1)[0])
        rows_b.append(b.run(k * 0.01, 1)[0])
    assert np.array_equal(np.array(rows_a), solo(1.0))
    assert np.array_equal(np.array(rows_b), solo(4.0))
    assert not np.allclose(rows_a, rows_b)
    a.close()
    b.close()


def test_two_different_fmus_in_one_process(toy_fmu, gain_fmu):
    osc = Instance(toy_fmu, "osc").init()
    gain = Instance(gain_fmu, "gain")
    gain.fmu.setupExperiment(startTime=0.0)
    gain.fmu.enterInitializationMode()
    gain.set(gain=3.0, **{"sig.in.u": 2.0})
    gain.fmu.exitInitializationMode()
    assert gain.get("sig.out.y") == [6.0]  # valid right after initialization
    for k in range(10):
        x, _ = osc.run(k * 0.01, 1)[0]
        gain.set(**{"sig.in.u": x})
        gain.fmu.doStep(k * 0.01, 0.01)
        assert gain.get("sig.out.y") == [3.0 * x]
    osc.close()
    gain.close()


# ---------------------------------------------------------------------- errors
def test_an_unknown_value_reference_is_named(toy_fmu):
    inst = Instance(toy_fmu).init()
    for get in (inst.fmu.getReal, inst.fmu.getInteger, inst.fmu.getBoolean, inst.fmu.getString):
        assert _expect_failure(get, [1000000]) == 3  # fmi2Error, the instance goes on
    assert sum("unknown value reference 1000000" in m[2] for m in inst.errors()) == 4, inst.errors()
    assert not any("KeyError" in m[2] for m in inst.errors())
    inst.run(0.0, 2)
    inst.close()


def test_the_declared_bounds_are_accepted_and_the_next_values_refused(toy_fmu):
    # FMI's min/max are inclusive: the declared min of mass (> 0 in the model) is taken, 0 refused
    lo = math.nextafter(0.0, 1.0)
    inst = Instance(toy_fmu)
    inst.set(mass=lo)
    inst.fmu.enterInitializationMode()
    inst.fmu.exitInitializationMode()
    inst.close()
    inst = Instance(toy_fmu)
    inst.set(mass=0.0)
    inst.fmu.enterInitializationMode()
    assert _expect_failure(inst.fmu.exitInitializationMode) != 0
    assert "mass must be > 0" in " ".join(m[2] for m in inst.errors())
    inst.close()


def test_negative_mass_fails_exit_initialization_with_message(toy_fmu):
    inst = Instance(toy_fmu)
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.set(mass=-1.0)
    status = _expect_failure(inst.fmu.exitInitializationMode)
    assert status == 3  # fmi2Error: bad input (fmu_support.native; pythonfmu 0.7's binary gave fmi2Fatal)
    assert (3, "logStatusError", "fmi2ExitInitializationMode: mass must be > 0, got -1") \
        in inst.messages
    # the instance survived: fix the parameter and go on
    inst.set(mass=1.0)
    inst.fmu.exitInitializationMode()
    assert inst.get("x") == [0.1]
    inst.run(0.0, 3)
    inst.close()


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_input_is_rejected_and_state_kept(toy_fmu, bad):
    ref = Instance(toy_fmu, "ref").init()
    ref.set(F=1.0)
    expected = ref.run(0.0, 10)
    ref.close()

    inst = Instance(toy_fmu).init()
    inst.set(F=1.0)
    first = inst.run(0.0, 5)
    _expect_failure(inst.fmu.setReal, [inst.vr["F"]], [bad])
    assert any("F must be finite" in m[2] and m[1] == "logStatusError" for m in inst.errors())
    assert inst.get("F") == [1.0]
    assert np.array_equal(np.vstack([first, inst.run(0.05, 5)]), expected)
    inst.close()


@pytest.mark.parametrize("h", [0.0, -0.01, float("nan")])
def test_bad_communication_step_is_discarded(toy_fmu, h):
    inst = Instance(toy_fmu).init()
    inst.run(0.0, 3)
    before = inst.get("x", "v")
    assert _expect_failure(inst.fmu.doStep, 0.03, h) == 2  # fmi2Discard
    assert any("communication step size must be finite and > 0" in m[2] for m in inst.errors())
    assert inst.get("x", "v") == before
    inst.run(0.03, 3)
    inst.close()


def test_calls_out_of_order_are_rejected(toy_fmu):
    inst = Instance(toy_fmu)
    # pythonfmu itself does not guard this: fmi2DoStep before initialization would return OK
    assert _expect_failure(inst.fmu.doStep, 0.0, 0.01) == 3  # fmi2Error: not in step mode (fmu_support.native)
    assert any("not allowed in instantiated" in m[2] for m in inst.errors())
    _expect_failure(inst.fmu.exitInitializationMode)
    inst.init()
    _expect_failure(inst.fmu.setReal, [inst.vr["mass"]], [2.0])  # fixed parameter
    _expect_failure(inst.fmu.setReal, [inst.vr["x"]], [2.0])  # output
    assert any("mass is a fixed parameter" in m[2] for m in inst.errors())
    inst.run(0.0, 2)
    inst.fmu.terminate()
    _expect_failure(inst.fmu.doStep, 0.02, 0.01)
    inst.fmu.freeInstance()


def test_errors_do_not_crash_the_process(toy_fmu):
    # In a child process, so that a crash at garbage collection or interpreter exit
    # (pythonfmu over-releases objects after an exception) is seen as a return code.
    code = textwrap.dedent(f"""
        import gc, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_fmu_support import Instance
        from fmpy.fmi1 import FMICallException
        from pathlib import Path
        for i in range(5):
            inst = Instance(Path({str(toy_fmu)!r}), f"i{{i}}")
            inst.fmu.setupExperiment(startTime=0.0)
            inst.fmu.enterInitializationMode()
            inst.set(mass=-1.0)
            try:
                inst.fmu.exitInitializationMode()
            except FMICallException:
                pass
            gc.collect()
            inst.set(mass=1.0)
            inst.fmu.exitInitializationMode()
            try:
                inst.set(F=float("nan"))
            except FMICallException:
                pass
            gc.collect()
            inst.run(0.0, 3)
            inst.close()
            gc.collect()
        print("survived")
        """)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "survived" in run.stdout
    assert "mass must be > 0, got -1" in run.stderr  # echoed to stderr as well


def test_the_process_exits_cleanly_after_several_fmu_copies(toy_fmu):
    """pythonfmu 0.7's wrapper frees its interpreter state at exit() and then writes into it
    (from its library destructor) in the first copy of the FMU's binary loaded in a process,
    which stays loaded: glibc aborted one run in ~12 ("corrupted double-linked list") after a
    run's output, 0 in 100 with the facade's exit hook, which releases that state through the
    wrapper's own finalizePythonInterpreter before exit() (valgrind: the invalid access is gone).
    Here: each instance from an extraction of its own (as fmpy.simulate_fmu and the
    benchmarks do), the hook registered once with every copy's binary, and a clean exit."""
    native = zipfile.Path(toy_fmu, "binaries/linux64/ToyOscillator_py.so").exists()  # fmu_support.native
    code = textwrap.dedent(f"""
        import atexit, shutil, sys
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        fmu = {str(toy_fmu)!r}
        md = read_model_description(fmu)
        registered, register = [], atexit.register
        atexit.register = lambda f, *a, **k: registered.append(f.__name__) or register(f, *a, **k)
        for i in range(4):
            where = extract(fmu)
            inst = FMU2Slave(guid=md.guid, unzipDirectory=where, modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName=f"copy{{i}}")
            inst.instantiate()
            inst.setupExperiment(startTime=0.0)
            inst.enterInitializationMode()
            inst.exitInitializationMode()
            for k in range(10):
                inst.doStep(0.01 * k, 0.01)
            inst.terminate()
            inst.freeInstance()
            shutil.rmtree(where)  # (a loaded copy stays mapped)
        facade, = [m for n, m in sys.modules.items()  # (the FMUs' copy, under its content name)
                   if n.startswith("fmu_support_") and n.endswith(".facade")]
        binaries = list(facade._PYTHONFMU_BINARIES)
        if {native!r}:  # our binary: pythonfmu's exit workaround is not needed, not registered
            assert not binaries and "_release_pythonfmu_states" not in registered, (binaries, registered)
        else:
            assert len(binaries) == 4 and all(b.endswith(".so") for b in binaries), binaries
            assert registered.count("_release_pythonfmu_states") == 1, registered  # (one hook for all)
        print("survived")
        """)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "survived" in run.stdout


def test_missing_requirement_fails_instantiation_naming_module(tmp_path):
    fmu = build_fmu(TOY, tmp_path, [], ["numpy", "nonexistent_module_xyz>=1.0"])
    messages = []
    with pytest.raises(Exception, match="Failed to instantiate"):
        Instance(fmu, "missing", messages=messages)
    assert any("nonexistent_module_xyz" in m[2] and "cannot be imported" in m[2] for m in messages)


def test_failing_physics_step_is_discarded_and_rolled_back(toy_fmu):
    inst = Instance(toy_fmu).init()
    inst.run(0.0, 2)
    before = inst.get("x", "v")
    inst.set(F=1e308)  # finite, but the state overflows during the step
    with np.errstate(all="ignore"):
        assert _expect_failure(inst.fmu.doStep, 0.02, 0.01) == 2
    assert any("state became non-finite" in m[2] for m in inst.errors())
    assert inst.get("x", "v") == before
    inst.set(F=0.0)
    inst.run(0.02, 2)
    inst.close()


def test_fmpy_simulate_stops_at_a_step_that_fails_every_time(toy_fmu):
    """fmpy's simulate_fmu repeats a discarded step unchanged until fmi2Terminated is true: a
    step that fails alike every time (here the state overflows) looped forever, recording a
    sample per pass (gigabytes in minutes). The repeat is answered at once with fmi2Terminated
    = true (our native layer): the run stops with what it has and the reason in the log."""
    if not zipfile.Path(toy_fmu, "binaries/linux64/ToyOscillator_py.so").exists():
        pytest.skip("pythonfmu's stock binary (no C compiler at build time): no fmi2Terminated to give")
    code = textwrap.dedent(f"""
        import numpy as np, fmpy
        np.seterr(all="ignore")
        r = fmpy.simulate_fmu({str(toy_fmu)!r}, stop_time=1.0, output_interval=float("nan"))
        print("nan step", len(r))  # (a NaN step or time is no key to a repeat: terminal at once)
        r = fmpy.simulate_fmu({str(toy_fmu)!r}, stop_time=1.0, output_interval=0.01, start_values={{"F": 1e308}})
        print("times", len(r), float(r["time"][-1]))
        """)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "nan step" in run.stdout
    n, t_last = run.stdout.split("times")[-1].split()
    assert int(n) <= 3 and float(t_last) == 0.0, run.stdout  # (fmpy samples t = 0 on each pass)
    log = run.stdout + run.stderr
    assert "state became non-finite" in log and "discarded already" in log


def test_same_script_name_with_other_code_runs_its_own_code(toy_fmu, tmp_path):
    """Two builds of the script ToyOscillator.py, the second with a spring law of twice the
    stiffness, loaded in one process: each FMU runs the code it ships (content-named
    modules), so the second with stiffness k gives the first's numbers with stiffness 2 k."""
    script = tmp_path / "src" / "ToyOscillator.py"
    script.parent.mkdir()
    law = "(f - k * y[0] - c * y[1]) / m"
    assert law in TOY.read_text()
    script.write_text(TOY.read_text().replace(law, "(f - 2.0 * k * y[0] - c * y[1]) / m"))
    first = Instance(toy_fmu, "first")
    first.init(stiffness=200.0)
    other = Instance(build_fmu(script, tmp_path / "out", [], ["numpy"]), "other")
    other.init(stiffness=100.0)
    a, b = first.run(0.0, 50), other.run(0.0, 50)
    assert np.abs(a[:, 0]).max() > 0.05  # (it oscillates)
    assert np.array_equal(a, b)
    plain = Instance(toy_fmu, "plain")  # and the first build is still the original law
    plain.init(stiffness=100.0)
    assert not np.allclose(plain.run(0.0, 50), b, atol=1e-3)
    for inst in (first, other, plain):
        inst.close()


# ---------------------------------------------------------------------- build + libcosim
def test_fmu_up_to_date(toy_fmu, gain_script, gain_fmu, tmp_path):
    assert fmu_up_to_date(TOY, [], toy_fmu)
    assert fmu_up_to_date(TOY, [], toy_fmu, requirements=["numpy"])
    assert not fmu_up_to_date(TOY, [], toy_fmu, requirements=["numpy", "scipy"])
    assert not fmu_up_to_date(TOY, [], tmp_path / "missing.fmu")
    extra = tmp_path / "extra_pkg"
    extra.mkdir()
    (extra / "__init__.py").write_text("")
    assert not fmu_up_to_date(TOY, [extra], toy_fmu)
    copy = tmp_path / "ToyGain.py"  # the digest covers file name and content, not location
    copy.write_text(gain_script.read_text())
    assert fmu_up_to_date(copy, [], gain_fmu)
    copy.write_text(gain_script.read_text() + "\n# edited\n")
    assert not fmu_up_to_date(copy, [], gain_fmu)


def test_libcosim_gives_same_outputs_as_fmpy(toy_fmu):
    from compressor_dynamics_harness.cosim_libcosim import run_with_libcosim

    start = {"mass": 2.0, "damping": 0.3}
    lib = run_with_libcosim(toy_fmu, 0.01, 0.5, start, {"F": lambda t: 1.0 + t})
    times = np.arange(0.0, 0.51, 0.01)
    signal = np.array(list(zip(times, 1.0 + times)), dtype=[("time", float), ("F", float)])
    ref = simulate_fmu(str(toy_fmu), stop_time=0.5, output_interval=0.01, start_values=start,
                       input=signal)
    assert np.allclose(lib["time"], ref["time"][1:], atol=1e-12)
    for name in ("x", "v"):
        assert np.allclose(lib[name], ref[name][1:], rtol=0, atol=1e-12), name
