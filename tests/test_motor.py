"""Tests of the induction motor: library (compressor_dynamics.motor) and FMU (InductionMotor).

The FMUs are built once per session into a temporary folder (tests/conftest.py). pythonfmu FMUs run inside this process: never import fmu_support
or the facade scripts here (the FMU would use that copy). The physics library itself is
imported; the FMU shares that module, the same code it ships.
"""
from __future__ import annotations

import math
import pickle
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu
from scipy.optimize import minimize_scalar

REPO = Path(__file__).resolve().parents[1]
for _p in (str(REPO), str(REPO / "fmu_src")):
    if _p not in sys.path:
        sys.path.insert(0, _p)
from compressor_dynamics import motor, parameters  # noqa: E402
from compressor_dynamics.stepping import StepFailure  # noqa: E402
from compressor_dynamics_harness.build import REQUIREMENTS  # noqa: E402
from compressor_dynamics_harness.fmu_build import shipped_as  # noqa: E402
from _fmi import expect_failure  # noqa: E402  (tests/_fmi.py: the shared fmpy driver)
from _fmi import Instance as _Instance  # noqa: E402

P = motor.motor_preset()
T_MEAN = 0.4721  # N m, the compressor's mean load at the paper's conditions
RPM = 60.0 / (2.0 * math.pi)
H = 1e-4  # communication step [s]
NAMES = motor.OUTPUT_NAMES
MOTOR_RANGE = {i.name: (i.min, i.max) for i in motor.MOTOR_PARAMETER_INFO}


def rel(a, b):
    return abs(a - b) / abs(b)


# ====================================================================== library
def test_default_inertia_is_the_compressor_rotor_polar_inertia():
    assert P.inertia == parameters.preset().rotor.inertia[2, 2]
    assert P.extra_inertia == 0.0 and P.friction == 0.0 and P.total_inertia == P.inertia
    assert P.pole_pairs == 1 and P.synchronous_speed() * RPM == pytest.approx(3600.0, rel=1e-15)


def test_preset_runs_at_3261_rpm_under_the_mean_compressor_load():
    w = motor.steady_state_speed(P, T_MEAN)
    assert abs(w * RPM - 3261.0) <= 5.0
    assert motor.slip(P, w) == pytest.approx(0.094, abs=1e-3)
    ec = motor.equivalent_circuit(P, w)
    assert float(ec["torque"]) == pytest.approx(T_MEAN, rel=1e-12)
    # plausible small-motor figures (docs/motor.md): efficiency ~85 % without iron loss
    eff = T_MEAN * w / float(ec["power"])
    assert 0.75 < eff < 0.9 and 0.9 < float(ec["current"]) < 1.3
    assert 2.0 < motor.thevenin(P)["breakdown_torque"] / T_MEAN < 3.0


def test_kloss_formula_is_the_equivalent_circuit_and_peaks_at_the_breakdown_slip():
    th = motor.thevenin(P)
    ws = P.synchronous_speed()
    s = np.linspace(-2.0, 2.0, 4001)
    t_ec = motor.equivalent_circuit_torque(P, ws * (1 - s))
    t_kl = motor.kloss_torque(s, th["breakdown_torque"], th["breakdown_slip"], th["epsilon"])
    assert np.max(np.abs(t_ec - t_kl)) <= 1e-12 * th["breakdown_torque"]
    assert motor.kloss_torque(0.0, 1.0, 0.3) == 0.0 and float(t_ec[2000]) == 0.0  # synchronous speed
    best = minimize_scalar(lambda x: -float(motor.equivalent_circuit_torque(P, ws * (1 - x))),
                           bounds=(0.01, 1.0), method="bounded", options={"xatol": 1e-10})
    assert best.x == pytest.approx(th["breakdown_slip"], rel=1e-6)
    assert -best.fun == pytest.approx(th["breakdown_torque"], rel=1e-12)
    # classic Kloss (epsilon = 0): maximum T_max exactly at s_m
    assert motor.kloss_torque(0.2, 1.5, 0.2) == pytest.approx(1.5, rel=1e-15)


@pytest.mark.parametrize("load", [0.0, 0.2, T_MEAN, 1.0, -0.3])
@pytest.mark.parametrize("changes", [{}, {"friction": 2e-5, "extra_inertia": 1e-4}])
def test_dq_steady_state_equals_the_equivalent_circuit(load, changes):
    p = P.replace(**changes)
    w = motor.steady_state_speed(p, load)
    ec = motor.equivalent_circuit(p, w)
    m = motor.InductionMotor(p, "dq", rtol=1e-9)
    st = m.initial_state(load)
    f, _ = m.rhs(load)
    assert np.max(np.abs(f(0.0, st.y)[:4])) < 1e-10 * 163.0 and abs(f(0.0, st.y)[4]) < 1e-9  # an equilibrium
    st = m.advance(st, 0.2, load)
    out = m.outputs_dict(st, load)
    assert out["speed"] == pytest.approx(w, rel=1e-9)
    for name in ("torque", "power", "current", "loss", "reactive_power"):
        scale = max(abs(float(ec[name])), 1e-3)  # torque is 0 at synchronous no-load
        assert abs(out[name] - float(ec[name])) <= 1e-6 * scale, name
    assert out["torque"] == pytest.approx(load + p.friction * w, rel=1e-6, abs=1e-12)


def test_steady_model_is_the_equivalent_circuit():
    m = motor.InductionMotor(P, "steady")
    st = m.initial_state(T_MEAN)
    out = m.outputs_dict(st, T_MEAN)
    ec = motor.equivalent_circuit(P, motor.steady_state_speed(P, T_MEAN))
    for name in ("torque", "power", "current", "loss"):
        assert out[name] == float(ec[name])


@pytest.mark.parametrize("model", motor.MODELS)
def test_energy_balance_over_a_steady_interval(model):
    p = P.replace(friction=1e-5)
    m = motor.InductionMotor(p, model, rtol=1e-9)
    st = m.initial_state(T_MEAN)
    rows = [m.outputs(st, T_MEAN)]
    for k in range(1, 51):
        st = m.advance(st, k * 2e-3, T_MEAN)
        rows.append(m.outputs(st, T_MEAN))
    rows = np.array(rows)
    o = motor.OUT
    e_in = np.trapezoid(rows[:, o["power"]], dx=2e-3)
    e_out = np.trapezoid(T_MEAN * rows[:, o["speed"]] + rows[:, o["loss"]], dx=2e-3)
    assert rel(e_in, e_out) < 1e-6
    assert np.ptp(rows[:, o["speed"]]) < 1e-6 * rows[0, o["speed"]]


def test_energy_balance_through_the_start_up_includes_the_stored_energy():
    """∫P dt = ∫(T_L ω + loss) dt + Δ(½Jω² + magnetic energy): the dq power and torque
    expressions are consistent (factors of the two-phase equivalent) through a transient."""
    m = motor.InductionMotor(P, "dq", rtol=1e-10, atol=1e-10)
    st = m.initial_state(T_MEAN, start="standstill")
    n, h = 4000, 5e-5  # 0.2 s, 333 samples per supply period
    rows, e0 = [m.outputs(st, T_MEAN)], m.stored_energy(st)
    for k in range(1, n + 1):
        st = m.advance(st, k * h, T_MEAN)
        rows.append(m.outputs(st, T_MEAN))
    rows = np.array(rows)
    o = motor.OUT
    w = np.ones(n + 1)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0  # Simpson
    integ = lambda y: h / 3.0 * float(w @ y)  # noqa: E731
    e_in = integ(rows[:, o["power"]])
    e_out = integ(T_MEAN * rows[:, o["speed"]] + rows[:, o["loss"]]) + m.stored_energy(st) - e0
    assert rel(e_out, e_in) < 1e-6, (e_in, e_out)


@pytest.mark.parametrize("model", motor.MODELS)
def test_start_up_from_standstill_reaches_the_steady_speed(model):
    m = motor.InductionMotor(P, model, rtol=1e-8)
    st = m.initial_state(T_MEAN, start="standstill")
    assert st.speed == 0.0 and np.all(st.y == 0.0)
    w_ss = motor.steady_state_speed(P, T_MEAN)
    t99 = None
    for k in range(1, 101):
        st = m.advance(st, k * 0.01, T_MEAN)
        if t99 is None and st.speed > 0.99 * w_ss:
            t99 = st.t
    assert t99 is not None and 0.15 < t99 < 0.4, t99  # ~0.26 s with J = 0.39e-3 kg m²
    assert rel(st.speed, w_ss) < 1e-6
    assert st.stepper.counters.nstep < 1000  # the synchronous frame: long steps at the steady state


def test_rhs_jacobian_is_the_derivative_and_f_is_vectorised():
    m = motor.InductionMotor(P, "dq")
    f, jac = m.rhs(0.3, voltage=100.0, frequency=50.0)
    y = m.steady_fluxes(250.0) * 1.1 + 0.01
    J = jac(0.0, y)
    eps = 1e-6
    fd = np.column_stack([(f(0.0, y + eps * e) - f(0.0, y - eps * e)) / (2 * eps) for e in np.eye(5)])
    assert np.allclose(J, fd, rtol=1e-7, atol=1e-6)
    Y = np.stack([y, 2 * y, -y])
    assert np.array_equal(f(0.0, Y)[1], f(0.0, 2 * y))
    fs, _ = motor.InductionMotor(P, "steady").rhs(0.3)
    assert fs(0.0, np.array([[300.0], [320.0]])).shape == (2, 1)


def test_supply_overrides_change_the_operating_point():
    m = motor.InductionMotor(P, "dq")
    st = m.initial_state(T_MEAN)
    low = m.advance(st, 0.5, T_MEAN, voltage=100.0)
    assert rel(low.speed, motor.steady_state_speed(P, T_MEAN, voltage=100.0)) < 1e-5
    assert low.speed < st.speed
    f50 = m.advance(st, 1.0, T_MEAN, frequency=50.0)
    assert rel(f50.speed, motor.steady_state_speed(P, T_MEAN, frequency=50.0)) < 1e-5


def test_states_copy_and_pickle_exactly():
    m = motor.InductionMotor(P, "dq")
    st = m.advance(m.initial_state(T_MEAN, start="standstill"), 0.05, T_MEAN)
    again = pickle.loads(pickle.dumps(st))
    a = m.advance(st, 0.08, 0.6)
    b = m.advance(again, 0.08, 0.6)
    c = m.advance(st.copy(), 0.08, 0.6)
    assert np.array_equal(a.y, b.y) and np.array_equal(a.y, c.y) and st.t == 0.05


@pytest.mark.parametrize("changes,message", [
    ({"stator_resistance": -1.0}, "stator_resistance must be >= 0.01"),
    ({"rotor_resistance": float("nan")}, "rotor_resistance must be finite"),
    ({"poles": 3.0}, "poles must be an even integer"),
    ({"poles": 0.0}, "poles must be >= 2"),
    ({"frequency": 0.0}, "frequency must be >= 1 Hz"),
    ({"magnetizing_inductance": 1e3}, "magnetizing_inductance must be <= 20 H"),
    ({"inertia": 0.0}, "inertia must be >= 1e-05"),
    ({"friction": -1e-3}, "friction must be >= 0"),
    ({"voltage": "high"}, "voltage must be a number"),
    ({"typo": 1.0}, "unknown motor parameter"),
])
def test_bad_parameters_raise_value_errors_naming_the_parameter(changes, message):
    with pytest.raises(ValueError, match=message):
        P.replace(**changes)


def test_bad_inputs_and_impossible_loads_raise_and_leave_the_state():
    m = motor.InductionMotor(P, "dq")
    st = m.initial_state(T_MEAN)
    y0 = st.y.copy()
    for bad, message in ((float("nan"), "load_torque must be finite"), (float("inf"), "load_torque must be finite"),
                         (1e3, "load_torque must be within"), ("x", "load_torque must be a number")):
        with pytest.raises(ValueError, match=message):
            m.advance(st, 0.01, bad)
    with pytest.raises(ValueError, match="end time must be"):
        m.advance(st, 0.0, T_MEAN)
    with pytest.raises(ValueError, match="frequency must be >= 1 Hz"):
        m.advance(st, 0.01, T_MEAN, frequency=-1.0)
    assert np.array_equal(st.y, y0) and st.t == 0.0
    with pytest.raises(ValueError, match="exceeds the motor's pull-out torque"):
        motor.steady_state_speed(P, 2.0)
    with pytest.raises(ValueError, match="model must be one of"):
        motor.InductionMotor(P, "abc")
    with pytest.raises(ValueError, match="start must be one of"):
        m.initial_state(T_MEAN, start="running")
    with pytest.raises(ValueError, match="unknown motor preset"):
        motor.motor_preset("hermetic-50Hz")


INVERTER = P.replace(frequency=150.0, voltage=115.0 * 150.0 / 60.0)  # V/f constant: 287.5 V at 150 Hz


def test_an_inverter_motor_at_150_hz_is_taken_and_keeps_its_slip_speed():
    """A variable-speed compressor's inverter at 150 Hz, V/f constant (the old 20-90 Hz range
    refused it), is a valid motor. The constant V/f keeps the flux, hence nearly the torque at a
    given slip speed: under the mean load the slip speed (ω_sync - ω) stays within 10 % of the
    60 Hz one, a little smaller (R_s's drop is a smaller share of the supply at 150 Hz)."""
    w60, w150 = motor.steady_state_speed(P, T_MEAN), motor.steady_state_speed(INVERTER, T_MEAN)
    slip60, slip150 = P.synchronous_speed() - w60, INVERTER.synchronous_speed() - w150
    assert 0.9 * slip60 < slip150 < slip60, (slip60, slip150)
    assert float(motor.equivalent_circuit_torque(INVERTER, w150)) == pytest.approx(T_MEAN, rel=1e-12)


def test_a_weak_supply_is_refused_naming_the_pull_out_rule():
    """40 V (within the voltage range) cannot carry the mean load: the breakdown torque goes with
    V² (the circuit is linear), 1.18 N m × (40/115)² = 0.143 N m; the message names the rule's
    parameters (CROSS_RULES)."""
    weak = P.replace(voltage=40.0)
    assert MOTOR_RANGE["voltage"][0] <= 40.0 <= MOTOR_RANGE["voltage"][1]
    with pytest.raises(ValueError, match="exceeds the motor's pull-out torque") as err:
        motor.steady_state_speed(weak, T_MEAN)
    assert all(n in str(err.value) for n in motor.CROSS_RULES[0][1][1:]), str(err.value)
    pull_out = float(str(err.value).split("pull-out torque ")[1].split(" N.m")[0])
    assert pull_out == pytest.approx(motor.thevenin(P)["breakdown_torque"] * (40.0 / 115.0) ** 2, rel=1e-3)


def test_overload_stalls_the_motor():
    """Above the pull-out torque there is no steady state: the motor decelerates."""
    m = motor.InductionMotor(P, "dq")
    st = m.advance(m.initial_state(T_MEAN), 0.3, 1.5)
    assert st.speed < 0.5 * motor.steady_state_speed(P, T_MEAN)
    assert issubclass(StepFailure, RuntimeError)


# ====================================================================== FMU
@pytest.fixture(scope="session")
def fmus(motor_fmu, compressor_fmu) -> dict:
    return {"InductionMotor": motor_fmu, "CompressorDynamics": compressor_fmu}  # tests/conftest.py


@pytest.fixture(scope="session")
def fmu(fmus) -> Path:
    return fmus["InductionMotor"]


class Instance(_Instance):
    """The shared driver; outputs() = motor.OUTPUT_NAMES (none for other FMUs)."""

    output_names = NAMES

    def run(self, n, loads=None, h=H) -> np.ndarray:
        rows = []
        for k in range(n):
            if loads is not None:
                self.set(load_torque=loads(self.t))
            self.step(h)
            rows.append(self.outputs())
        return np.array(rows)


def pulsating(t):
    """A compressor-like load: mean 0.4721 N m, ±0.9 N m at the shaft frequency."""
    return T_MEAN + 0.9 * math.sin(2 * math.pi * 54.35 * t)


def library_run(n, model="dq", loads=pulsating, start="steady", params=P):
    m = motor.InductionMotor(params, model)
    st = m.initial_state(T_MEAN, start=start)
    rows, t = [m.outputs(st, T_MEAN)], 0.0
    for _ in range(n):
        load = loads(t)
        st = m.advance(st, t + H, load)
        t += H
        rows.append(m.outputs(st, load))
    return np.array(rows)


def test_fmpy_validate_is_clean(fmu):
    assert validate_fmu(str(fmu)) == []
    run = subprocess.run([sys.executable, "-m", "fmpy.cli", "validate", str(fmu)], capture_output=True, text=True)
    assert run.returncode == 0 and "No problems found" in run.stdout, run.stdout + run.stderr


def test_model_description_units_descriptions_bounds(fmu):
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
        assert z.read("resources/requirements.txt").decode() == "".join(f"{r}\n" for r in REQUIREMENTS)
        assert f"resources/{shipped_as(fmu)['compressor_dynamics']}/motor.py" in z.namelist()
    assert root.find("CoSimulation").get("modelIdentifier") == "InductionMotor"
    assert root.find("DefaultExperiment").attrib == {"startTime": "0.0", "stopTime": "1.0", "stepSize": "0.0001"}
    svs = {sv.get("name"): sv for sv in root.find("ModelVariables")}
    by = {}
    for name, sv in svs.items():
        assert sv.get("description"), name
        by.setdefault(sv.get("causality"), []).append(name)
        if sv.find("Real") is not None:
            assert sv.find("Real").get("unit"), name
    assert by["output"] == list(NAMES) and by["input"] == ["load_torque"]
    flat = P.to_flat()
    for info in motor.MOTOR_PARAMETER_INFO:
        real = svs[info.name].find("Real")
        assert real.get("unit") == info.unit and float(real.get("start")) == flat[info.name], info.name
        # (an exclusive bound is declared as the nearest double inside: FMI's min/max are inclusive)
        lo, hi = (math.nextafter(info.min, math.inf), math.nextafter(info.max, -math.inf)) if info.strict_min else (
            info.min, info.max)
        assert float(real.get("min")) == lo and float(real.get("max")) == hi, info.name
        want = "tunable" if info.name in ("voltage", "frequency") else "fixed"
        assert svs[info.name].get("variability") == want, info.name
    assert len(by["parameter"]) == len(motor.MOTOR_PARAMETER_INFO) + 6
    for name, start in (("model", "dq"), ("start", "steady")):
        assert svs[name].find("String").get("start") == start
    units = {u.get("name") for u in root.find("UnitDefinitions")}
    assert {"rad/s", "N.m", "W", "A", "Ohm", "H", "V", "Hz", "kg.m2", "var"} <= units
    md = read_model_description(str(fmu), validate_model_structure=True)
    assert all(not u.dependencies for u in md.outputs)  # no feedthrough: no algebraic loop


def test_outputs_valid_after_initialization(fmu):
    inst = Instance(fmu).init()
    ref = library_run(0)[0]
    assert np.array_equal(inst.outputs(), ref)
    assert abs(inst.get("speed")[0] * RPM - 3261) < 5
    inst.close()
    inst = Instance(fmu).init(start="standstill", model="steady")
    out = dict(zip(NAMES, inst.outputs()))
    assert out["speed"] == 0.0 and out["slip"] == 1.0 and out["current"] > 3.0  # locked-rotor current
    inst.close()


@pytest.mark.parametrize("model", motor.MODELS)
def test_fmu_reproduces_the_library_bit_for_bit(fmu, model):
    inst = Instance(fmu).init(model=model)
    rows = np.vstack([inst.outputs(), inst.run(200, loads=pulsating)])
    inst.close()
    assert np.array_equal(rows, library_run(200, model=model))


def test_fmu_start_up_reaches_the_steady_speed(fmu):
    inst = Instance(fmu).init(start="standstill", model="steady", **{"solver.max_step": 1e-2})
    inst.set(load_torque=T_MEAN)
    inst.run(200, h=5e-3)
    assert rel(inst.get("speed")[0], motor.steady_state_speed(P, T_MEAN)) < 1e-6
    inst.close()


def test_tunable_supply(fmu):
    inst = Instance(fmu).init()
    inst.set(voltage=100.0)
    inst.run(50, h=1e-2)
    assert rel(inst.get("speed")[0], motor.steady_state_speed(P, T_MEAN, voltage=100.0)) < 1e-5
    expect_failure(inst.fmu.setReal, [inst.vr["rotor_resistance"]], [5.0])
    assert "rotor_resistance is a fixed parameter" in inst.error_text()
    # a tunable value set out of its declared bounds between steps: the step is discarded
    # naming it (only what fmi2SetReal changed is checked per step), the state kept
    before, t = inst.outputs(), inst.t
    inst.set(frequency=0.0)
    assert expect_failure(inst.fmu.doStep, t, 1e-2) == 2
    assert "frequency must be >= 1," in inst.error_text()
    assert np.array_equal(inst.outputs(), before)
    inst.set(frequency=P.frequency)
    inst.run(5, h=1e-2)
    assert inst.t > t
    inst.close()


def test_get_step_set_step_is_bit_for_bit(fmu):
    inst = Instance(fmu).init(start="standstill")
    inst.run(50, loads=pulsating)
    saved, t = inst.outputs(), inst.t
    state = inst.fmu.getFMUstate()
    first = inst.run(30, loads=pulsating)
    for _ in range(2):  # the saved state is not mutated by a replay
        inst.fmu.setFMUstate(state)
        inst.t = t
        assert np.array_equal(inst.outputs(), saved)
        assert np.array_equal(inst.run(30, loads=pulsating), first)
    inst.fmu.freeFMUstate(state)
    inst.close()


def test_serialized_state_continues_in_a_fresh_instance(fmu):
    values = dict(rotor_resistance=9.0, extra_inertia=2e-4, start="standstill")
    a = Instance(fmu, "a").init(**values)
    a.run(40, loads=pulsating)
    blob = a.fmu.serializeFMUstate(a.fmu.getFMUstate())
    t = a.t
    expected = a.run(30, loads=pulsating)
    a.close()
    b = Instance(fmu, "b").init()  # default parameters: all comes from the blob
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
    b.t = t
    assert np.array_equal(b.run(30, loads=pulsating), expected)
    b.close()


def test_two_instances_are_independent(fmu):
    a = Instance(fmu, "a").init()
    b = Instance(fmu, "b").init(rotor_resistance=14.0)
    ra, rb = [], []
    for _ in range(20):
        a.set(load_torque=pulsating(a.t))
        b.set(load_torque=pulsating(b.t))
        a.step()
        b.step()
        ra.append(a.outputs())
        rb.append(b.outputs())
    a.close()
    b.close()
    assert np.array_equal(np.array(ra), library_run(20)[1:])
    assert np.array_equal(np.array(rb), library_run(20, params=P.replace(rotor_resistance=14.0))[1:])


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_load_is_rejected_and_the_state_kept(fmu, bad):
    inst = Instance(fmu).init()
    inst.run(3)
    before = inst.outputs()
    expect_failure(inst.fmu.setReal, [inst.vr["load_torque"]], [bad])
    assert "load_torque must be finite" in inst.error_text()
    assert np.array_equal(inst.outputs(), before)
    inst.set(load_torque=T_MEAN)
    inst.run(3)
    assert np.array_equal(inst.outputs(), library_run(6, loads=lambda t: T_MEAN)[-1])
    inst.close()


@pytest.mark.parametrize("call,message", [
    (lambda i: (i.set(load_torque=1e3), (i.fmu.doStep, i.t, H))[1], "load_torque must be <= 100"),
    (lambda i: (i.fmu.doStep, i.t, 0.0), "communication step size must be finite and > 0"),
    (lambda i: (i.fmu.doStep, i.t, 2.0), "exceeds the maximum of 1 s"),
    (lambda i: (i.fmu.doStep, i.t + H, H), "does not match the FMU's time"),
    (lambda i: (i.set(frequency=-5.0), (i.fmu.doStep, i.t, H))[1], "frequency must be >= 1,"),
])
def test_bad_steps_are_discarded_and_the_state_kept(fmu, call, message):
    inst = Instance(fmu).init()
    inst.run(3)
    before = inst.outputs()
    c = call(inst)
    assert expect_failure(*c) == 2  # fmi2Discard
    assert message in inst.error_text(), inst.error_text()
    assert np.array_equal(inst.outputs(), before)
    inst.set(load_torque=T_MEAN, frequency=60.0)  # repair, then continue from the old point
    inst.run(3)
    assert np.array_equal(inst.outputs(), library_run(6, loads=lambda t: T_MEAN)[-1])
    inst.close()


@pytest.mark.parametrize("values,message", [
    ({"stator_resistance": 0.0}, "stator_resistance must be >= 0.01,"),
    ({"poles": 3.0}, "poles must be an even integer"),
    ({"inertia": -1.0}, "inertia must be >= 1e-05"),
    ({"voltage": 5e3}, "voltage must be <= 1000,"),
    ({"model": "transient"}, "model must be one of"),
    ({"start": "running"}, "start must be one of"),
    ({"solver.rtol": 0.0}, "solver.rtol must be >= 1e-10"),
    ({"start_load_torque": 0.9, "rotor_resistance": 100.0}, "start_load_torque 0.9 N.m exceeds the motor's pull-out torque"),  # (each within its range)
])
def test_bad_parameters_fail_initialization_and_can_be_fixed(fmu, values, message):
    inst = Instance(fmu).enter(**values)
    expect_failure(inst.fmu.exitInitializationMode)
    assert "fmi2ExitInitializationMode" in inst.error_text() and message in inst.error_text(), inst.error_text()
    defaults = {**P.to_flat(), "model": "dq", "start": "steady", "solver.rtol": 1e-6, "start_load_torque": T_MEAN}
    inst.set(**{k: defaults[k] for k in values})
    inst.fmu.exitInitializationMode()
    inst.run(2)
    inst.close()


def test_coupled_with_compressor_dynamics_in_one_process(fmus):
    """Motor speed -> compressor speed; compressor shaft.load_torque -> motor load.

    One shaft revolution at 1e-4 s (flexible compressor, ideal cycle), from the motor's
    steady state at the mean load and the compressor at top dead centre. The rotor inertia
    alone (0.39e-3 kg m²) lets the speed swing by ~185 rpm peak to peak under the -0.9..4.2
    N m load (measured; the mean settles to ~3262 rpm within ~8 revolutions, docs/motor.md).
    The motor's library reproduces the run bit for bit when fed the same loads.
    """
    mot = Instance(fmus["InductionMotor"], "motor").init()
    comp = Instance(fmus["CompressorDynamics"], "compressor")
    comp.enter(pressure_source="cycle", speed=mot.get("speed")[0])
    comp.fmu.exitInitializationMode()
    loads, speeds = [], []
    for _ in range(184):
        load = comp.get("shaft.load_torque")[0]
        mot.set(load_torque=load)
        loads.append(load)
        mot.step()
        comp.step()
        comp.set(speed=mot.get("speed")[0])
        speeds.append(mot.get("speed")[0])
    mot.close()
    comp.close()
    speeds = np.array(speeds) * RPM
    assert 3261 < np.mean(speeds) < 3400 and 120 < np.ptp(speeds) < 250, (np.mean(speeds), np.ptp(speeds))
    assert abs(np.mean(loads) - T_MEAN) < 0.05
    ref = library_run(184, loads=lambda t: loads[int(round(t / H))])
    assert np.array_equal(speeds / RPM, ref[1:, motor.OUT["speed"]])


def test_fmu_takes_an_inverter_supply_and_refuses_a_weak_one_naming_the_rule(fmu):
    """150 Hz at 287.5 V (V/f constant) within the declared ranges: the 'steady' start is the
    library's steady state and an equilibrium of the dq model over 0.02 s. 40 V at the default
    start_load_torque is refused at fmi2ExitInitializationMode naming every parameter of the rule."""
    declared = {v.name: v for v in read_model_description(str(fmu)).modelVariables}
    for n in ("frequency", "voltage"):
        assert float(declared[n].min) <= getattr(INVERTER, n) <= float(declared[n].max), n
    inst = Instance(fmu).init(frequency=INVERTER.frequency, voltage=INVERTER.voltage)
    w = motor.steady_state_speed(INVERTER, T_MEAN)
    assert rel(inst.get("speed")[0], w) < 1e-12
    rows = inst.run(200, loads=lambda t: T_MEAN)
    assert np.max(np.abs(rows[:, motor.OUT["speed"]] - w)) < 1e-6 * w
    np.testing.assert_allclose(rows[:, motor.OUT["torque"]], T_MEAN, rtol=1e-6)
    inst.close()
    weak = Instance(fmu, "weak").enter(voltage=40.0)
    expect_failure(weak.fmu.exitInitializationMode)
    text = weak.error_text()
    assert "start_load_torque 0.4721 N.m exceeds the motor's pull-out torque" in text, text
    assert all(n in text for n in motor.CROSS_RULES[0][1]), text
    weak.close()
