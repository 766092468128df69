"""Acceptance tests of the CompressorDynamics FMU (GitHub issue 3).

The FMU is built once per session into a temporary folder (tests/conftest.py).
pythonfmu FMUs run inside this process: never import fmu_support or the facade
script here (the FMU would use that copy). The physics library itself is imported
to drive a reference Simulator directly; the FMU then shares that module, which is
the same code as the one it ships (built from the same tree in this session).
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
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

REPO = Path(__file__).resolve().parents[1]
for _p in (str(REPO), str(REPO / "fmu_src")):
    if _p not in sys.path:
        sys.path.insert(0, _p)
from compressor_dynamics import gas, parameters, simulation  # noqa: E402
from compressor_dynamics.flexible import Frame  # noqa: E402
from compressor_dynamics_harness.build import REQUIREMENTS, build_one, interface_markdown  # noqa: E402
from compressor_dynamics_harness.fmu_build import shipped_as  # noqa: E402
from _fmi import expect_failure  # noqa: E402  (tests/_fmi.py: the shared fmpy driver)
from _fmi import Instance as _Instance  # noqa: E402

NAMES = simulation.OUTPUT_NAMES
OUT = simulation.OUT
P0 = parameters.preset("kurka2012")
OMEGA = 3261 * 2 * math.pi / 60  # the paper's speed [rad/s]
H = 1e-4  # communication step [s]
N_REV = int(round(2 * math.pi / OMEGA / H))  # steps in one revolution (184)
CYCLE = gas.IdealCycle(P0)
LOADS = {"primary": "xy", "secondary": "xy", "eccentric": "xy", "piston_skirt": "y", "piston_top": "y"}


# ---------------------------------------------------------------------- fixtures and helpers
@pytest.fixture(scope="session")
def fmu(compressor_fmu) -> Path:
    return compressor_fmu  # tests/conftest.py: built once per session (the toy FMU too: toy_fmu)


# The FMU's defaults these tests were written for (before issue 16 made the internal ideal
# cycle and solver auto the defaults): set explicitly by Instance.enter unless a test sets its own.
OLD_DEFAULTS = {"pressure_source": "input", "solver.method": "radau"}


class Instance(_Instance):
    """The shared driver; outputs() = simulation.OUTPUT_NAMES (none for the toy FMU).
    ``enter``/``init`` set :data:`OLD_DEFAULTS` first (``old_defaults = False``: the FMU's own)."""

    output_names = NAMES
    old_defaults = True

    def enter(self, **values):
        if self.old_defaults and "pressure_source" in self.vr:  # (not the toy FMU)
            values = {**OLD_DEFAULTS, **values}
        return super().enter(**values)

    def run(self, n, pressure=None, h=H) -> np.ndarray:
        """n steps; rows = outputs after each step. ``pressure(phi)`` feeds the input port."""
        rows = []
        for _ in range(n):
            if pressure is not None:
                self.set(pressure=pressure(self.get("crank.angle")[0]))
            self.step(h)
            rows.append(self.outputs())
        return np.array(rows)


def library_run(n, model="flexible", pressure="cycle", params=P0, speed=OMEGA, h=H, feed=None, solver="radau"):
    """The Simulator driven directly: outputs at t0 and after each of n steps of h."""
    src = gas.IdealCycle(params) if pressure == "cycle" else pressure
    sim = simulation.Simulator(params, model=model, pressure=src, solver=solver)
    inputs = simulation.Inputs(speed=speed, pressure=None if src is not None else feed(0.0))
    state = sim.initial_state(inputs)
    rows = [sim.outputs(state, inputs)]
    t = 0.0
    for _ in range(n):
        if feed is not None:
            inputs = simulation.Inputs(speed=speed, pressure=feed(rows[-1][OUT["crank.angle"]]))
        state = sim.advance(state, t + h, inputs)
        t = t + h
        rows.append(sim.outputs(state, inputs))
    return np.array(rows)


def rms_loads(rows: np.ndarray) -> dict:
    res = {}
    for b, axes in LOADS.items():
        comps = [rows[:, OUT[f"bearing.{b}.force.{a}"]] for a in axes]
        res[b] = float(np.sqrt(np.mean(sum(c ** 2 for c in comps))))
    return res


def assert_close(a, b, rtol=1e-4):
    """Equal within rtol relative to each output's scale over the run (zero-crossing signals)."""
    a, b = np.asarray(a), np.asarray(b)
    scale = np.maximum(np.max(np.abs(b), axis=0), 1e-300)
    err = np.max(np.abs(a - b), axis=0) / scale
    worst = int(np.argmax(err))
    assert err[worst] <= rtol, f"{NAMES[worst]}: relative difference {err[worst]:.3g}"


def _pinned_speed_works() -> bool:
    try:
        library_run(2, model="pinned")
        return True
    except Exception:
        return False


PINNED_OK = _pinned_speed_works()
needs_pinned = pytest.mark.skipif(
    not PINNED_OK, reason="compressor_dynamics cannot advance the speed-driven pinned model "
                          "(Radau5._predict: 0.0 ** -0.25 when the error estimate is exactly 0)")


@pytest.fixture(scope="session")
def flexible_reference():
    """One revolution of the flexible model with the internal ideal cycle, 3261 rpm."""
    return library_run(N_REV)


# ---------------------------------------------------------------------- model description
def test_fmpy_validate_is_clean(fmu):
    assert validate_fmu(str(fmu)) == []
    run = subprocess.run([sys.executable, "-m", "fmpy.cli", "validate", str(fmu)],
                         capture_output=True, text=True)
    assert run.returncode == 0 and "No problems found" in run.stdout, run.stdout + run.stderr


def test_model_description_units_descriptions_bounds(fmu):
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
        assert z.read("resources/requirements.txt").decode() == "".join(f"{r}\n" for r in REQUIREMENTS)
        lib = shipped_as(fmu)["compressor_dynamics"]
        assert f"resources/{lib}/data/ideal_cycle_kurka2012.csv" in z.namelist()
    assert root.find("DefaultExperiment").attrib == {"startTime": "0.0", "stopTime": "0.2", "stepSize": "0.0001"}
    svs = {sv.get("name"): sv for sv in root.find("ModelVariables")}
    causality = {}
    for name, sv in svs.items():
        assert sv.get("description"), name
        causality.setdefault(sv.get("causality"), []).append(name)
        if sv.find("Real") is not None:
            assert sv.find("Real").get("unit"), name
    assert causality["output"] == list(NAMES)
    assert len(causality["input"]) == 24 and "speed" in causality["input"] and "pressure_rate" in causality["input"]
    assert "block.angular_acceleration_rate.z" in causality["input"]
    extra = {"model", "drive", "pressure_source", "pressure_table", "initial_crank_angle", "solver.rtol", "solver.atol",
             "solver.max_step", "solver.method", "solver.grid_steps", "solver.input_response", "initial_state"}
    assert len(causality["parameter"]) == len(parameters.PARAMETER_INFO) + len(extra)
    assert extra <= set(causality["parameter"])
    assert svs["solver.grid_steps"].find("Integer").attrib == {"start": "48", "min": "8", "max": "4096"}
    assert svs["solver.method"].find("String").get("start") == "auto"
    for info in parameters.PARAMETER_INFO:
        name = "nominal_speed" if info.name == "speed" else info.name
        if info.is_string:  # (the bearing laws)
            assert svs[name].find("String").get("start") == P0.to_flat()[info.name], name
            continue
        real = svs[name].find("Real")
        assert real.get("unit") == info.unit, name
        assert float(real.get("start")) == P0.to_flat()[info.name], name
        for bound in ("min", "max"):
            want = getattr(info, bound)  # (the library's range, declared as it is)
            assert (real.get(bound) is None) == (want is None), (name, bound)
            if want is not None:
                assert float(real.get(bound)) == want
    for name in ("rotor.mass", "rod.mass", "piston.mass", "bearing.eccentric.clearance", "cylinder.bore"):
        real = svs[name].find("Real")
        assert real.get("min") and real.get("max"), name
    for name, start in (("model", "flexible"), ("drive", "speed"), ("pressure_source", "cycle"),
                        ("pressure_table", "")):
        assert svs[name].find("String").get("start") == start


def test_feedthrough_declared_in_model_structure(fmu):
    md = read_model_description(str(fmu), validate_model_structure=True)
    deps = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    assert set(deps) == set(NAMES)
    assert "pressure" in deps["bearing.primary.force.x"]  # pinned model: loads follow the gas force
    assert deps["cylinder.pressure"] == {"pressure", "pressure_rate"}
    assert deps["crank.angle"] == set() and deps["bearing.primary.orbit.x"] == set()
    assert not any("speed" in d for d in deps.values())  # no algebraic loop with a motor model


@pytest.mark.parametrize("model,drive", [("pinned", "speed"), ("pinned", "torque"),
                                         ("flexible", "speed"), ("flexible", "torque")])
def test_declared_feedthrough_covers_the_library(fmu, model, drive):
    """Every output that changes with an input at a fixed state is declared dependent on it."""
    md = read_model_description(str(fmu))
    deps = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    sim = simulation.Simulator(P0, model=model, drive=drive, pressure=None)
    base = dict(speed=OMEGA, torque=0.5, pressure=5e5)
    state = sim.initial_state(simulation.Inputs(**base), crank_angle=1.0)
    y0 = sim.outputs(state, simulation.Inputs(**base))
    changes = {"speed": dict(speed=OMEGA + 10), "torque": dict(torque=0.9), "pressure": dict(pressure=6e5)}
    for name, kw in changes.items():
        y = sim.outputs(state, simulation.Inputs(**{**base, **kw}))
        for i in np.flatnonzero(y != y0):
            assert name in deps[NAMES[i]], f"{NAMES[i]} depends on {name} ({model}, {drive})"
    if model == "flexible":
        for group, field in (("acceleration", "acceleration"), ("angular_velocity", "omega"),
                             ("angular_acceleration", "alpha")):
            for k, a in enumerate("xyz"):
                vec = np.zeros(3)
                vec[k] = 1.0
                y = sim.outputs(state, simulation.Inputs(**base, frame=Frame(**{field: vec})))
                for i in np.flatnonzero(y != y0):
                    assert f"block.{group}.{a}" in deps[NAMES[i]], (NAMES[i], group, a)
                # the rate inputs: at the end of a step the ramp ran over (t_in 1 ms before), the
                # outputs of the ramp's end value (vec)
                y_end = y
                y = sim.outputs(state, simulation.Inputs(**base, frame_rate=Frame(**{field: vec * 1e3})),
                                t_in=state.t - 1e-3)
                np.testing.assert_array_equal(y, y_end)
                for i in np.flatnonzero(y != y0):
                    assert f"block.{group}_rate.{a}" in deps[NAMES[i]], (NAMES[i], group, a)


def test_interface_document_is_generated_from_the_fmu(fmu):
    doc = (REPO / "docs" / "fmu_interface.md").read_text(encoding="utf-8")
    assert doc == interface_markdown(fmu), "regenerate: compressor-fmu build --docs docs/fmu_interface.md"


def test_build_skips_unchanged_fmu_and_cli(fmu, build_dir, capsys):  # build_dir: every FMU in fmu's folder
    mtime = fmu.stat().st_mtime_ns
    assert build_one("CompressorDynamics", fmu.parent) == fmu and fmu.stat().st_mtime_ns == mtime
    from compressor_dynamics_harness.cli import main

    assert main(["build", "-o", str(fmu.parent)]) == 0
    assert "up to date" in capsys.readouterr().out
    run = subprocess.run([sys.executable, "-m", "compressor_dynamics_harness", "build", "--help"], cwd=REPO,
                         capture_output=True, text=True)
    assert run.returncode == 0 and "--force" in run.stdout


# ---------------------------------------------------------------------- against the library
def test_outputs_valid_after_initialization(fmu):
    inst = Instance(fmu).init(pressure_source="cycle", speed=OMEGA)
    assert np.array_equal(inst.outputs(), library_run(0)[0])
    inst.close()


def test_defaults_run_the_papers_case_on_the_internal_cycle(fmu):
    """Nothing set (fmpy simulate of the FMU as shipped, issue 16): the flexible model at the
    paper's 3261 rpm on its internal ideal cycle with solver auto (the periodic solver) -- the
    library's run of the kurka2012 preset with gas.IdealCycle, bit for bit, within the periodic
    solver's accuracy of the adaptive Radau's (tests/test_periodic.py: 1e-3 of the largest
    primary-bearing force); the cylinder pressure spans suction to discharge."""
    inst = Instance(fmu)
    inst.old_defaults = False
    inst.init()
    assert inst.get("nominal_speed", "speed") == [P0.speed, P0.speed] and P0.speed == pytest.approx(OMEGA, rel=1e-4)
    rows = np.vstack([inst.outputs(), inst.run(N_REV)])
    inst.close()
    ref = library_run(N_REV, speed=P0.speed, solver="auto")
    assert np.array_equal(rows, ref)
    forces = slice(OUT["bearing.primary.force.x"], OUT["pin.force.z"] + 1)
    radau = library_run(N_REV, speed=P0.speed)
    assert np.max(np.abs(rows[:, forces] - radau[:, forces])) < 1e-3 * np.max(np.abs(radau[:, :3]))
    p = rows[:, OUT["cylinder.pressure"]]
    assert p.min() == pytest.approx(P0.cycle.suction_pressure, rel=1e-9)
    assert p.max() == pytest.approx(P0.cycle.discharge_pressure, rel=1e-9)


def test_cycle_source_reproduces_library_over_one_revolution(fmu, flexible_reference):
    inst = Instance(fmu).init(pressure_source="cycle", speed=OMEGA)
    rows = np.vstack([inst.outputs(), inst.run(N_REV)])
    inst.close()
    assert_close(rows, flexible_reference, rtol=1e-4)
    assert np.max(np.abs(rows - flexible_reference)) == 0.0  # same code, same steps: bit for bit


def test_pressure_input_port_reproduces_the_library_over_one_revolution(fmu, flexible_reference):
    """Ideal-cycle pressure fed through the input port at 1e-4 s steps, with its rate.

    The master sets the pressure at the step's start and ``pressure_rate``, the chord to
    the pressure at the step's end (the first-order hold FMI 2.0 provides through input
    derivatives): the RMS loads then match the internal (continuous) cycle within 0.2 %.
    """

    def feed_with_rate(phi):
        p0 = CYCLE.pressure(phi)
        return p0, (CYCLE.pressure(phi + OMEGA * H) - p0) / H

    inst = Instance(fmu).init(speed=OMEGA, pressure=CYCLE.pressure(0.0))
    rows = [inst.outputs()]
    for _ in range(N_REV):
        p0, rate = feed_with_rate(inst.get("crank.angle")[0])
        inst.set(pressure=p0, pressure_rate=rate)
        inst.step()
        rows.append(inst.outputs())
    inst.close()
    got, want = rms_loads(np.array(rows)[1:]), rms_loads(flexible_reference[1:])
    for b in LOADS:
        assert abs(got[b] / want[b] - 1) < 2e-3, (b, got[b], want[b])


def test_pressure_input_held_over_the_step_equals_the_library_fed_the_same_way(fmu):
    """Zero-order hold (pressure_rate = 0): the FMU equals the library driven the same way.

    Measured against the continuous cycle (docs/coupling.md): holding the pressure over
    1e-4 s steps lowers the flexible RMS loads by 0.4 % (journals) and 5 % (piston
    supports) -- the supports' force follows the gas force directly, so the half-step lag
    of a held input shows; hence the rate input above.
    """
    feed = CYCLE.pressure
    n = 40
    inst = Instance(fmu).init(speed=OMEGA, pressure=feed(0.0))
    rows = np.vstack([inst.outputs(), inst.run(n, pressure=feed)])
    inst.close()
    assert np.array_equal(rows, library_run(n, pressure=None, feed=feed))


@needs_pinned
def test_pinned_model_over_one_revolution(fmu):
    """Internal cycle: equal to the library; input port: RMS loads within 0.2 % of it."""
    ref = library_run(N_REV, model="pinned")
    inst = Instance(fmu, "cycle").init(model="pinned", pressure_source="cycle")
    rows = np.vstack([inst.outputs(), inst.run(N_REV)])
    inst.close()
    assert_close(rows, ref, rtol=1e-4)
    inst = Instance(fmu, "port").init(model="pinned", pressure=CYCLE.pressure(0.0))
    rows = [inst.outputs()]
    for _ in range(N_REV):
        inst.step()
        inst.set(pressure=CYCLE.pressure(inst.get("crank.angle")[0]))
        rows.append(inst.outputs())
    inst.close()
    got, want = rms_loads(np.array(rows)[1:]), rms_loads(ref[1:])
    for b in LOADS:
        assert abs(got[b] / want[b] - 1) < 2e-3, (b, got[b], want[b])


def test_table_source_and_initial_crank_angle(fmu):
    table = gas.CrankAngleTable.from_csv(gas.IDEAL_CYCLE_CSV)
    sim = simulation.Simulator(P0, pressure=table)
    inputs = simulation.Inputs(speed=300.0)
    state = sim.initial_state(inputs, crank_angle=1.5)
    ref = [sim.outputs(state, inputs)]
    t = 0.0
    for _ in range(10):
        state = sim.advance(state, t + H, inputs)  # the same float times as Instance.step
        t += H
        ref.append(sim.outputs(state, inputs))
    inst = Instance(fmu).init(pressure_source="table", speed=300.0, initial_crank_angle=1.5)
    rows = np.vstack([inst.outputs(), inst.run(10)])
    inst.close()
    assert_close(rows, np.array(ref), rtol=1e-12)


@pytest.mark.parametrize("n, settings", [
    (30, {}),
    # the periodic solver with the pressure input: the tables built on two threads inside the
    # C++ host's call at the first step, the lane, the checks
    (400, {"pressure_source": "input", "solver.method": "periodic"}),
], ids=["radau", "periodic-input"])
def test_libcosim_gives_the_same_outputs_as_fmpy(fmu, n, settings):
    from compressor_dynamics_harness.cosim_libcosim import run_with_libcosim

    def pressure(t):
        return CYCLE.pressure(OMEGA * t)

    lib = run_with_libcosim(fmu, H, n * H, {"speed": OMEGA, "pressure": pressure(0.0), **OLD_DEFAULTS, **settings},
                            {"pressure": pressure})
    inst = Instance(fmu).init(speed=OMEGA, pressure=pressure(0.0), **settings)
    rows = []
    for k in range(n):
        inst.set(pressure=pressure(k * H))
        inst.step()
        rows.append(inst.outputs())
    inst.close()
    rows = np.array(rows)
    assert np.allclose(lib["time"], H * np.arange(1, n + 1), rtol=0, atol=1e-12)
    # libcosim's communication points are integer nanoseconds: times differ by ulps
    assert_close(np.column_stack([lib[name] for name in NAMES]), rows, rtol=1e-7)


def test_two_instances_with_different_parameters_are_independent(fmu):
    def solo(name, **values):
        inst = Instance(fmu, name).init(**values)
        rows = inst.run(8)
        inst.close()
        return rows

    pa = dict(pressure_source="cycle")
    pb = dict(pressure_source="cycle", **{"rotor.mass": 1.2, "cylinder.bore": 0.03}, speed=300.0)
    a, b = Instance(fmu, "a").init(**pa), Instance(fmu, "b").init(**pb)
    rows_a, rows_b = [], []
    for _ in range(8):  # interleaved
        rows_a.append(a.run(1)[0])
        rows_b.append(b.run(1)[0])
    a.close()
    b.close()
    assert np.array_equal(rows_a, solo("sa", **pa)) and np.array_equal(rows_b, solo("sb", **pb))
    assert not np.allclose(rows_a, rows_b)


def test_with_the_toy_fmu_in_one_process(fmu, toy_fmu):
    comp = Instance(fmu, "comp").init(pressure_source="cycle")
    toy = Instance(toy_fmu, "toy").init()
    rows, xs = [], []
    for k in range(8):
        rows.append(comp.run(1)[0])
        toy.fmu.doStep(k * 0.01, 0.01)
        xs.append(toy.get("x", "v"))
    comp.close()
    toy.close()
    assert np.array_equal(np.array(rows), library_run(8)[1:])
    ref = Instance(toy_fmu, "toy_solo").init()
    xs_ref = []
    for k in range(8):
        ref.fmu.doStep(k * 0.01, 0.01)
        xs_ref.append(ref.get("x", "v"))
    ref.close()
    assert xs == xs_ref and xs[0] != xs[-1]


def test_get_real_of_any_list_of_references(fmu):
    """fmi2GetReal of outputs, parameters and inputs mixed, in any order, one or all (libcosim
    reads every variable; a reader of outputs only once answered a mixed list starting with
    an output with one value, and pythonfmu passed -1 for the rest), in initialization and in
    step mode: each value its own, the outputs those of the all-outputs call."""
    inst = Instance(fmu).enter(speed=OMEGA, pressure=2e5)
    names = ["bearing.primary.force.x", "nominal_speed", "speed", "shaft.torque", "pressure"]
    for phase in ("initialization", "step"):
        if phase == "step":
            inst.fmu.exitInitializationMode()
            inst.step()
        every = dict(zip(simulation.OUTPUT_NAMES, inst.outputs()))
        expected = [every[names[0]], P0.speed, OMEGA, every[names[3]], 2e5]
        assert inst.get(*names) == expected
        assert inst.get(*names[::-1]) == expected[::-1]
        assert inst.get(names[0]) == [every[names[0]]] and inst.get(names[1]) == [P0.speed]
        assert inst.get(*simulation.OUTPUT_NAMES[::-1]) == list(every.values())[::-1]
    inst.close()


def test_the_harness_reader_into_rows_gives_what_get_gives(fmu):
    """compressor_dynamics_harness.fmu.RealIO.get_into (fmi2GetReal into a row of the caller's array, a lean
    master's storage: bench_speed) reads what get reads; row_views names what it needs."""
    from compressor_dynamics_harness.fmu import RealIO

    inst = Instance(fmu).enter(speed=OMEGA, pressure=2e5)
    inst.fmu.exitInitializationMode()
    io = RealIO(inst.fmu, inst.out_vrs)
    store = np.full((3, len(NAMES)), np.nan)
    views = io.row_views(store)
    for k in range(3):
        inst.step()
        io.get_into(views[k])
        assert store[k].tolist() == io.get() == list(inst.outputs())
    for bad in (np.zeros((2, len(NAMES) + 1)), np.zeros((2, len(NAMES)), dtype=np.float32),
                np.zeros((len(NAMES), 2)).T):
        with pytest.raises(ValueError, match=rf"C-contiguous float64 array of shape \(k, {len(NAMES)}\)"):
            io.row_views(bad)
    inst.close()


# ---------------------------------------------------------------------- FMU state
def test_get_step_set_step_is_bit_for_bit(fmu):
    inst = Instance(fmu).init()
    feed = CYCLE.pressure
    inst.run(5, pressure=feed)
    saved, t = inst.outputs(), inst.t
    state = inst.fmu.getFMUstate()
    first = inst.run(6, pressure=feed)
    inst.fmu.setFMUstate(state)
    inst.t = t
    assert np.array_equal(inst.outputs(), saved)
    second = inst.run(6, pressure=feed)
    inst.fmu.setFMUstate(state)  # the saved state was not mutated by the replay
    inst.t = t
    third = inst.run(6, pressure=feed)
    assert np.array_equal(first, second) and np.array_equal(first, third)
    inst.fmu.freeFMUstate(state)
    inst.close()


def test_serialized_state_continues_in_a_fresh_instance(fmu):
    values = dict(pressure_source="cycle", speed=320.0, **{"cylinder.bore": 0.028, "rod.mass": 0.04})
    a = Instance(fmu, "a").init(**values)
    a.run(5)
    blob = a.fmu.serializeFMUstate(a.fmu.getFMUstate())
    expected = a.run(6)
    a.close()
    b = Instance(fmu, "b").init()  # default parameters, pressure input: all comes from the blob
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
    b.t = 5 * H
    assert np.array_equal(b.run(6), expected)
    b.close()


# ---------------------------------------------------------------------- bad input
@pytest.fixture(scope="session")
def clean_run(fmu):
    """Reference: 6 steps at the default inputs (pressure input held at suction pressure)."""
    inst = Instance(fmu, "clean").init()
    rows = inst.run(6)
    inst.close()
    return rows


def _check_rejected_then_continues(inst, clean_run, call, message):
    inst.run(3)
    before = inst.outputs()
    expect_failure(*call(inst))
    assert message in inst.error_text(), inst.error_text()
    assert any(m[1] == "logStatusError" for m in inst.errors())
    assert np.array_equal(inst.outputs(), before)
    inst.set(speed=P0.speed, pressure=P0.cycle.suction_pressure)  # repair
    assert np.array_equal(inst.outputs(), before)
    rest = inst.run(3)  # time unchanged: the FMU accepts the old communication point
    assert np.array_equal(rest, clean_run[3:])
    inst.close()


@pytest.mark.parametrize("name", ["speed", "pressure"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_input_is_rejected(fmu, clean_run, name, bad):
    _check_rejected_then_continues(
        Instance(fmu).init(), clean_run,
        lambda i: (i.fmu.setReal, [i.vr[name]], [bad]), f"{name} must be finite")


@pytest.mark.parametrize("name,bad,message", [
    ("speed", -1.0, "speed must be >= 0, got -1"),  # (the declared bounds: the library's)
    ("pressure", -1.0, "pressure must be >= 1, got -1"),
    ("pressure", 0.0, "pressure must be >= 1, got 0"),
    ("pressure", 2e9, "pressure must be <= 1e+08, got 2e+09"),
    ("block.acceleration.x", 1.0, "block motion inputs need the flexible model"),
])
def test_out_of_range_input_discards_the_step(fmu, clean_run, name, bad, message):
    model = "pinned" if name.startswith("block") else "flexible"
    inst = Instance(fmu).init(model=model)
    if model == "pinned":  # only the message and the rollback matter here
        inst.set(**{name: bad})
        assert expect_failure(inst.fmu.doStep, 0.0, H) == 2  # fmi2Discard: the input is refused, the step not taken
        assert message in inst.error_text()
        inst.close()
        return

    def call(i):
        i.set(**{name: bad})
        return i.fmu.doStep, i.t, H

    _check_rejected_then_continues(inst, clean_run, call, message)


@pytest.mark.parametrize("h,message", [(0.0, "communication step size must be finite and > 0"),
                                       (-1e-4, "communication step size must be finite and > 0"),
                                       (float("nan"), "communication step size must be finite and > 0"),
                                       (float("inf"), "communication step size must be finite and > 0, got inf"),
                                       (2.0, "communication step size 2 s exceeds the maximum of 1 s")])
def test_bad_communication_step_is_discarded(fmu, clean_run, h, message):
    def call(i):
        return i.fmu.doStep, i.t, h

    inst = Instance(fmu).init()
    inst.run(3)
    with pytest.raises(FMICallException) as info:
        inst.fmu.doStep(inst.t, h)
    assert info.value.status == 2  # fmi2Discard
    assert message in inst.error_text()
    assert np.array_equal(inst.run(3), clean_run[3:])
    inst.close()


def test_wrong_communication_point_is_discarded(fmu, clean_run):
    inst = Instance(fmu).init()
    inst.run(3)
    assert expect_failure(inst.fmu.doStep, inst.t + H, H) == 2
    assert "does not match the FMU's time" in inst.error_text()
    assert np.array_equal(inst.run(3), clean_run[3:])
    inst.close()


@pytest.fixture
def bad_tables(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("angle,p\n0,1e5\n")
    return {"missing": str(tmp_path / "missing.csv"), "malformed": str(bad)}


@pytest.mark.parametrize("values,message", [
    ({"rotor.mass": -1.0}, "rotor.mass must be >= 0.01"),
    ({"rotor.inertia.zz": 1e-5, "rotor.inertia.xz": 3.5e-4}, "positive definite"),  # (each within its range)
    ({"bearing.primary.clearance": 0.0}, "bearing.primary.clearance must be >= 1e-07"),
    ({"nominal_speed": 0.0}, "nominal_speed must be >= 10"),
    ({"speed": -10.0}, "fmi2ExitInitializationMode: speed must be >= 0, got -10"),  # (the input)
    ({"initial_crank_angle": 1e300}, "initial_crank_angle must be <= 10000"),  # (overflowed in every step)
    ({"model": "rigid"}, "model must be one of"),
    ({"drive": "power"}, "drive must be one of"),
    ({"pressure_source": "file"}, "pressure_source must be one of 'input', 'table', 'cycle', got 'file'"),
    ({"solver.rtol": 0.0}, "solver.rtol must be >= 1e-10, got 0"),
    ({"solver.method": "euler"}, "solver.method must be 'auto', 'radau' or 'periodic', got 'euler'"),
    ({"solver.input_response": "fast"}, "solver.input_response must be 'linear' or 'exact', got 'fast'"),
    ({"pressure_source": "cycle", "solver.method": "periodic", "solver.grid_steps": 2},
     "solver.grid_steps must be >= 8, got 2"),
    ({"initial_state": "periodic"}, "initial_state must be one of ('quasi-static', 'rigid'), got 'periodic'"),
    ({"solver.method": "periodic", "initial_state": "periodic"}, "initial_state 'periodic' needs an internal pressure source"),
    ({"pressure_source": "table", "pressure_table": "missing"}, "pressure table file not found"),
    ({"pressure_source": "table", "pressure_table": "malformed"}, "header column 1 must be 'crank_angle_deg'"),
])
def test_bad_parameters_fail_initialization_and_can_be_fixed(fmu, bad_tables, values, message):
    values = {k: bad_tables.get(v, v) if k == "pressure_table" else v for k, v in values.items()}
    inst = Instance(fmu).enter(**values)
    expect_failure(inst.fmu.exitInitializationMode)
    assert "fmi2ExitInitializationMode" in inst.error_text() and message in inst.error_text(), inst.error_text()
    defaults = {"rotor.mass": P0.rotor.mass, "rotor.inertia.zz": P0.rotor.inertia[2, 2], "rotor.inertia.xz": P0.rotor.inertia[0, 2], "bearing.primary.clearance": 12e-6,
                "nominal_speed": P0.speed, "speed": P0.speed, "initial_crank_angle": 0.0, "model": "flexible", "drive": "speed", "pressure_source": "input",
                "solver.rtol": 1e-6, "solver.method": "radau", "solver.grid_steps": 48, "initial_state": "quasi-static",
                "solver.input_response": "linear"}
    inst.set(**{k: defaults[k] for k in values if k in defaults})
    if "pressure_table" in values:
        inst.set(pressure_table="")  # the shipped table
    inst.fmu.exitInitializationMode()
    inst.run(2)
    inst.close()


def test_calls_out_of_order_are_rejected(fmu):
    inst = Instance(fmu)
    assert expect_failure(inst.fmu.doStep, 0.0, H) == 3  # fmi2Error: not in step mode (fmu_support.native)
    assert "not allowed in instantiated" in inst.error_text()
    expect_failure(inst.fmu.exitInitializationMode)
    inst.init()
    before = inst.outputs()
    expect_failure(inst.fmu.setReal, [inst.vr["rotor.mass"]], [2.0])
    expect_failure(inst.fmu.setString, [inst.vr["model"]], ["pinned"])
    expect_failure(inst.fmu.setReal, [inst.vr["shaft.torque"]], [1.0])
    assert "rotor.mass is a fixed parameter" in inst.error_text()
    assert "shaft.torque has causality output" in inst.error_text()
    assert np.array_equal(inst.outputs(), before)
    inst.run(2)
    inst.fmu.terminate()
    expect_failure(inst.fmu.doStep, inst.t, H)
    inst.fmu.freeInstance()


def test_errors_do_not_crash_the_process(fmu):
    code = textwrap.dedent(f"""
        import gc, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_fmu_compressor import Instance
        from fmpy.fmi1 import FMICallException
        from pathlib import Path
        for i in range(3):
            inst = Instance(Path({str(fmu)!r}), f"i{{i}}").enter(**{{"rotor.mass": -1.0}})
            try:
                inst.fmu.exitInitializationMode()
            except FMICallException:
                pass
            gc.collect()
            inst.set(**{{"rotor.mass": 1.0}})
            inst.fmu.exitInitializationMode()
            for bad in (float("nan"), -5.0):
                try:
                    inst.set(speed=bad)
                    inst.step()
                except FMICallException:
                    pass
                gc.collect()
            inst.set(speed=300.0)
            inst.run(2)
            inst.close()
            gc.collect()
        print("survived")
        """)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "survived" in run.stdout
    assert "rotor.mass must be >= 0.01" in run.stderr


# ---------------------------------------------------------------------- periodic solver
def test_periodic_method_equals_the_library_and_restores_state(fmu):
    """solver.method = periodic through fmpy at 1e-3 s steps: the library's numbers bit for bit,
    from a quasi-static start (adaptive Radau, grid Newton, then the linear deviation) and
    from the periodic orbit; get/set state replays bit for bit."""
    h, n = 1e-3, 60
    for start in ("quasi-static", "periodic"):
        sim = simulation.Simulator(P0, pressure=CYCLE, solver="periodic")
        inputs = simulation.Inputs(speed=OMEGA)
        times = np.cumsum(np.full(n, h))  # t + h + h ..., as the FMU's clock runs
        _, expected = sim.trajectory(sim.initial_state(inputs, start=start), times, inputs)
        inst = Instance(fmu).init(pressure_source="cycle", speed=OMEGA, **{"solver.method": "periodic"},
                                  initial_state=start)
        rows = inst.run(n // 2, h=h)
        state = inst.fmu.getFMUstate()
        t = inst.t
        rows = np.vstack([rows, inst.run(n // 2, h=h)])
        inst.fmu.setFMUstate(state)
        inst.t = t
        again = inst.run(n // 2, h=h)
        inst.fmu.freeFMUstate(state)
        inst.close()
        assert np.array_equal(rows, expected), start
        assert np.array_equal(again, expected[n // 2:]), start


def test_periodic_method_state_serializes_into_a_fresh_instance(fmu):
    values = dict(pressure_source="cycle", speed=OMEGA, **{"solver.method": "periodic"})
    a = Instance(fmu, "a").init(**values)
    a.run(25, h=1e-3)  # through the Radau start, the grid Newton and into the linear phase
    blob, t = a.fmu.serializeFMUstate(a.fmu.getFMUstate()), a.t
    expected = a.run(10, h=1e-3)
    a.close()
    b = Instance(fmu, "b").init()  # default parameters (Radau, pressure input): all from the blob
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
    b.t = t
    assert np.array_equal(b.run(10, h=1e-3), expected)
    b.close()


@pytest.mark.parametrize("response", ["linear", "exact"])
def test_periodic_method_with_the_pressure_input_equals_the_library(fmu, response):
    """solver.method = periodic with pressure_source = input through fmpy at 1e-4 s, the
    pressure and its rate set every step: the library's numbers bit for bit, through the first
    revolution of exact table steps and into the linear response (derivation §6.7) with its
    checks; a state saved in the linear mode replays bit for bit, in this instance and
    deserialized in a fresh one."""
    n, h, k_save = 300, 1e-4, 240
    feed = CYCLE.pressure
    sim = simulation.Simulator(P0, pressure=None, solver="periodic", input_response=response)
    st = sim.initial_state(simulation.Inputs(speed=OMEGA, pressure=feed(0.0)))
    expected, t = [], 0.0
    for _ in range(n):
        phi = st.y[4]
        p0 = feed(phi)
        inp = simulation.Inputs(speed=OMEGA, pressure=p0, pressure_rate=(feed(phi + OMEGA * h) - p0) / h)
        t = t + h
        st = sim.advance(st, t, inp)
        expected.append(sim.outputs(st, inp))
    c = st.stepper.counters
    if response == "linear":  # the linear mode is reached
        assert c["input_linear_steps"] > 80 and c["input_checks"] >= 3
    else:
        assert c["input_linear_steps"] == 0 and c["newton_steps"] == n  # (the start speed's table at once)

    def drive(inst, count):
        rows = []
        for _ in range(count):
            phi = inst.get("crank.angle")[0]
            p0 = feed(phi)
            inst.set(pressure=p0, pressure_rate=(feed(phi + OMEGA * h) - p0) / h)
            inst.step(h)
            rows.append(inst.outputs())
        return rows

    inst = Instance(fmu).init(speed=OMEGA, pressure=feed(0.0),
                              **{"solver.method": "periodic", "solver.input_response": response})
    rows = drive(inst, k_save)
    state, t_save = inst.fmu.getFMUstate(), inst.t
    blob = inst.fmu.serializeFMUstate(state)
    rows += drive(inst, n - k_save)
    inst.fmu.setFMUstate(state)
    inst.t = t_save
    again = drive(inst, n - k_save)
    inst.fmu.freeFMUstate(state)
    inst.close()
    assert np.array_equal(np.array(rows), np.array(expected))
    assert np.array_equal(np.array(again), np.array(expected[k_save:]))
    fresh = Instance(fmu, "fresh").init()
    fresh.fmu.setFMUstate(fresh.fmu.deSerializeFMUstate(blob))
    fresh.t = t_save
    assert np.array_equal(np.array(drive(fresh, n - k_save)), np.array(expected[k_save:]))
    fresh.close()
