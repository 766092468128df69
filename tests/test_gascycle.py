"""GasCycle: the ideal model against gas.IdealCycle, the valve model's periodic cycle
(mass, energy, over/under-pressure, indicated work), and the FMU.

pythonfmu FMUs run inside this process: the facade script and fmu_support are never imported here.
"""
from __future__ import annotations

import math
import sys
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
from compressor_dynamics import gas, kinematics, parameters, valves  # noqa: E402
from _fmi import Instance as _Instance  # noqa: E402  (tests/_fmi.py: the shared fmpy driver)

P0 = parameters.preset("kurka2012")
CYCLE = gas.IdealCycle(P0)
OMEGA = 3261 * 2 * math.pi / 60
PERIOD = 2 * math.pi / OMEGA
O = valves.OUT


def volume(t):
    kin = kinematics.slider_crank(P0, np.asarray(OMEGA * np.asarray(t)), omega=OMEGA)
    return kinematics.cylinder_volume(P0, kin.x)


def volume_rate(t):
    kin = kinematics.slider_crank(P0, np.asarray(OMEGA * np.asarray(t)), omega=OMEGA)
    return -P0.cylinder.area * kin.x_d


# ---------------------------------------------------------------------- ideal model
def test_ideal_model_reproduces_gas_ideal_cycle():
    phi = np.linspace(0, 2 * math.pi, 721)
    kin = kinematics.slider_crank(P0, phi, omega=OMEGA)
    v = kinematics.cylinder_volume(P0, kin.x)
    vd = -P0.cylinder.area * kin.x_d
    ref = CYCLE.pressure(phi)
    np.testing.assert_allclose(valves.ideal_pressure(CYCLE, v, vd), ref, rtol=1e-12, atol=0)
    m = valves.GasCycleModel(model="ideal")
    for k in range(0, 721, 15):  # scalar path and the model's outputs
        inp = valves.GasCycleInputs(float(v[k]), float(vd[k]))
        assert valves.ideal_pressure(CYCLE, v[k], vd[k]) == pytest.approx(ref[k], rel=1e-12)
        out = m.outputs(m.initial_state(inp), inp)
        assert out[O["cylinder.pressure"]] == pytest.approx(ref[k], rel=1e-12)
    # the direction decides the branch mid-stroke: compression vs re-expansion
    vm = 0.5 * (CYCLE.v_clearance + CYCLE.v_max)
    assert valves.ideal_pressure(CYCLE, vm, -1e-3) > valves.ideal_pressure(CYCLE, vm, 1e-3)


def test_ideal_model_work_and_mass_per_cycle():
    m = valves.GasCycleModel(model="ideal", rtol=1e-9)
    f, jac = m.rhs_driven(volume, volume_rate)
    st = m.initial_state(valves.GasCycleInputs(float(volume(0.0)), float(volume_rate(0.0))))
    m.integrator.advance(st.stepper, PERIOD, f, jac)
    acc = st.y
    assert acc[4] == pytest.approx(CYCLE.work_per_cycle(), rel=1e-5)
    assert acc[0] == pytest.approx(acc[1], rel=1e-5)  # suction mass = discharge mass
    rho_s = CYCLE.p_s / (valves.R134A_GAS_CONSTANT * 305.37)
    assert acc[0] == pytest.approx(rho_s * (CYCLE.v_max - CYCLE.v_suction_start), rel=1e-5)


def test_nozzle_flow_limits():
    g, R, T = 1.12, 81.49, 300.0
    p_up = 1e6
    choked = valves.nozzle_mass_flow(1e-5, p_up, T, 1e3, T, g, R)
    crit = (2 / (g + 1)) ** (g / (g - 1))
    psi = math.sqrt(2 * g / (g - 1) * (crit ** (2 / g) - crit ** ((g + 1) / g)))
    assert choked == pytest.approx(1e-5 * p_up / math.sqrt(R * T) * psi, rel=1e-12)
    assert valves.nozzle_mass_flow(1e-5, p_up, T, 0.5 * crit * p_up, T, g, R) == pytest.approx(choked, rel=1e-12)
    # small Δp: incompressible A sqrt(2 ρ Δp) (1 % pressure drop)
    dp = 0.01 * p_up
    rho = p_up / (R * T)
    assert valves.nozzle_mass_flow(1e-5, p_up, T, p_up - dp, T, g, R) == pytest.approx(1e-5 * math.sqrt(2 * rho * dp), rel=0.01)
    # antisymmetric, continuous through Δp = 0
    assert valves.nozzle_mass_flow(1e-5, 1e5, T, 1.1e5, T, g, R) == -valves.nozzle_mass_flow(1e-5, 1.1e5, T, 1e5, T, g, R)
    assert valves.nozzle_mass_flow(1e-5, 1e5, T, 1e5, T, g, R) == 0.0


# ---------------------------------------------------------------------- valve model, periodic
N_CYCLES = 9


@pytest.fixture(scope="module")
def periodic():
    """The valve model driven by the rigid slider-crank volume at 3261 rpm: 9 revolutions, the
    last one sampled at 360 points."""
    # the numpy reference path: the cycle-to-cycle change after N_CYCLES is ~1e-6, at
    # which the compiled path's rounding (equal to 1e-12, the test below) takes another
    # reed-impact sequence
    m = valves.GasCycleModel(model="valves", rtol=1e-8, backend="numpy")
    f, jac = m.rhs_driven(volume, volume_rate)
    st = m.initial_state(valves.GasCycleInputs(float(volume(0.0)), float(volume_rate(0.0))))
    u0 = m.internal_energy(st)
    y0 = st.y.copy()
    starts = []
    for c in range(N_CYCLES - 1):
        starts.append(st.y.copy())
        m.integrator.advance(st.stepper, (c + 1) * PERIOD, f, jac)
    start = st.y.copy()
    rows = []
    for k in range(1, 361):
        t = (N_CYCLES - 1 + k / 360) * PERIOD
        m.integrator.advance(st.stepper, t, f, jac)
        inp = valves.GasCycleInputs(float(volume(t)), float(volume_rate(t)))
        st.t_in, st.v_end = t, float(volume(t))  # driven outside advance(): the state is at V(t)
        rows.append(m.outputs(st, inp))
    return {"model": m, "start": start, "end": st.y.copy(), "rows": np.array(rows), "y0": y0, "u0": u0,
            "u1": m.internal_energy(st), "state": st, "starts": starts}


def test_valve_model_compiled_right_hand_side_equals_the_numpy_one(periodic):
    """The numba kernel against the numpy reference over the states of a periodic cycle
    and through every branch: reeds on the seat and on the stop (contacts), open, back-flow,
    choked and near-equal pressures (the nozzle's linear band), both volume directions."""
    pytest.importorskip("numba")
    m_nb = valves.GasCycleModel(model="valves", backend="numba")
    m_np = valves.GasCycleModel(model="valves", backend="numpy")
    rng = np.random.default_rng(7)
    st = periodic["state"]
    y0 = st.y
    K = 400
    Y = np.tile(y0, (K, 1))
    s, d = m_np.params.suction, m_np.params.discharge
    Y[:, 0] *= rng.uniform(0.3, 3.0, K)  # pressures from below suction to above discharge
    Y[:, 1] *= rng.uniform(0.8, 1.4, K)
    Y[:, 2] = rng.uniform(-0.2, 1.2, K) * s.max_lift
    Y[:, 3] = rng.normal(0.0, 2.0, K)
    Y[:, 4] = rng.uniform(-0.2, 1.2, K) * d.max_lift
    Y[:, 5] = rng.normal(0.0, 2.0, K)
    V = volume(rng.uniform(0.0, PERIOD, K))
    Vd = rng.normal(0.0, 1e-3, K)
    a, b = m_nb.derivatives(Y, V, Vd), m_np.derivatives(Y, V, Vd)
    scale = np.max(np.abs(b), axis=0)
    assert np.max(np.abs(a - b) / scale) < 1e-12
    x, z = m_nb.derivatives(y0, V[0], Vd[0]), m_np.derivatives(y0, V[0], Vd[0])
    assert x.shape == z.shape == (11,) and np.allclose(x, z, rtol=1e-13, atol=0.0)
    with pytest.raises(ValueError, match="backend must be 'auto', 'numba' or 'numpy', got 'c'"):
        valves.GasCycleModel(backend="c")


def test_valve_model_compiled_stepper_follows_the_numpy_one():
    """With numba the valve model steps with the compiled Radau IIA (the same method and
    step control as stepping.Radau5, full LU factors): through advance() over three cycles
    at 360 steps per cycle it follows the numpy stepper to the integration tolerance, with
    the same number of steps; its state copies exactly and pickles."""
    import pickle

    pytest.importorskip("numba")
    h = PERIOD / 360
    runs = {}
    for backend in ("numpy", "numba"):
        m = valves.GasCycleModel(model="valves", backend=backend)
        st = m.initial_state(valves.GasCycleInputs(float(volume(0.0)), float(volume_rate(0.0))))
        rows = []
        for k in range(3 * 360):
            inp = valves.GasCycleInputs(float(volume(k * h)), float(volume_rate(k * h)))
            st = m.advance(st, (k + 1) * h, inp)
            rows.append(m.outputs(st, inp))
            if backend == "numba" and k == 500:
                twin, thawed = st.copy(), pickle.loads(pickle.dumps(st))
                nxt = valves.GasCycleInputs(float(volume((k + 1) * h)), float(volume_rate((k + 1) * h)))
                a, b, c = (m.advance(x, (k + 2) * h, nxt) for x in (st, twin, thawed))
                assert np.array_equal(a.y, b.y) and np.array_equal(a.y, c.y)
        runs[backend] = (np.array(rows), st.stepper.counters)
    (a, ca), (b, cb) = runs["numpy"], runs["numba"]
    assert type(st.stepper).__name__ == "CompiledStepperState"
    rel = np.max(np.abs(a - b), axis=0) / np.max(np.abs(a), axis=0)
    assert rel.max() < 1e-4, rel  # measured 3.2e-5 (suction lift); the numpy stepper at rtol 1e-9 differs from itself at 1e-7 by 5e-4
    assert abs(cb.nstep / ca.nstep - 1) < 0.05  # measured 4995 vs 5020


def test_valve_model_reaches_a_periodic_cycle_with_mass_conservation(periodic):
    d = periodic["end"] - periodic["start"]
    m_in, m_out = d[6], d[7]
    assert abs(m_in - m_out) / m_in < 1e-6, (m_in, m_out)
    # the cylinder state repeats: the start transient has decayed by 1e4 from the first
    # revolution's change. (It shrinks ~4x per revolution down to a floor of 1e-7..1e-6
    # relative, the adaptive stepper's rtol 1e-8 through the reed impacts, reached from the
    # 8th revolution on: a fixed 1e-6 sat on that floor and failed with other numpy/scipy
    # builds.)
    y0, y1 = periodic["starts"][0], periodic["starts"][1]
    for i in (0, 1):  # cylinder gas mass and temperature
        first = abs(y1[i] / y0[i] - 1)
        last = abs(periodic["end"][i] / periodic["start"][i] - 1)
        assert last < 1e-4 * first, (i, first, last)
    # mass per cycle: below the ideal cycle's (valve losses and heating of the suction gas)
    ideal = CYCLE.p_s * (CYCLE.v_max - CYCLE.v_suction_start) / (valves.R134A_GAS_CONSTANT * 305.37)
    assert 0.85 * ideal < m_in < 1.0 * ideal
    print(f"\nvalve model: mass per cycle {m_in:.6e} kg (ideal cycle {ideal:.6e} kg), imbalance {(m_in - m_out) / m_in:.2e}")


def test_valve_model_over_and_under_pressure_work_and_lifts(periodic):
    rows = periodic["rows"]
    m = periodic["model"]
    p = rows[:, O["cylinder.pressure"]]
    p_s, p_d = m.params.suction_pressure, m.params.discharge_pressure
    assert p.max() > p_d and p.min() < p_s
    d = periodic["end"] - periodic["start"]
    ratio = d[10] / CYCLE.work_per_cycle()
    assert 1.0 < ratio < 1.4
    xs, xd = rows[:, O["suction.lift"]], rows[:, O["discharge.lift"]]
    assert xs.min() >= 0 and xs.max() <= m.params.suction.max_lift and xs.max() > 0.5 * m.params.suction.max_lift
    assert xd.min() >= 0 and xd.max() <= m.params.discharge.max_lift and xd.max() > 0.5 * m.params.discharge.max_lift
    # the raw reed states penetrate the stops by little (stiff contact)
    st = periodic["state"]
    assert -0.02 * m.params.suction.max_lift < st.y[2] < 1.02 * m.params.suction.max_lift
    print(f"p_max {p.max():.1f} Pa ({p.max() / p_d:.3f} p_d), p_min {p.min():.1f} Pa ({p.min() / p_s:.3f} p_s), "
          f"indicated work {d[10]:.5f} J = {ratio:.4f} x ideal {CYCLE.work_per_cycle():.5f} J")


def test_valve_model_energy_balance(periodic):
    m = periodic["model"]
    y1 = periodic["end"]
    du = periodic["u1"] - periodic["u0"]
    h_in, h_out, w = y1[8], y1[9], y1[10]
    assert du == pytest.approx(h_in - h_out + w, abs=1e-7 * h_in)
    dm = y1[0] - periodic["y0"][0]
    assert dm == pytest.approx(y1[6] - y1[7], abs=1e-9 * y1[6])
    # the enthalpy leaving per cycle = enthalpy in + work (adiabatic cylinder, periodic)
    d = periodic["end"] - periodic["start"]
    assert d[9] == pytest.approx(d[8] + d[10], rel=1e-5)
    assert m.params.cp == pytest.approx(1.12 * 81.49 / 0.12)


def test_valve_model_sampled_volume_input_is_second_order():
    """Co-simulation use: V and dV/dt at each step start, extrapolated. The jump at each
    communication point is taken up adiabatically, so the per-cycle work converges at O(h²)."""
    m = valves.GasCycleModel(model="valves")
    works = []
    for n in (100, 200):
        h = PERIOD / n
        st = m.initial_state(valves.GasCycleInputs(float(volume(0.0)), float(volume_rate(0.0))))
        w = []
        for k in range(2 * n):
            t = k * h
            st = m.advance(st, t + h, valves.GasCycleInputs(float(volume(t)), float(volume_rate(t))))
            if k % n == n - 1:
                w.append(st.y[10])
        works.append(w[1] - w[0])
    # against the exactly driven model's second cycle (3.1240 J at the default tolerances)
    assert abs(works[1] - works[0]) < 0.01 * works[1]
    assert 1.0 < works[1] / CYCLE.work_per_cycle() < 1.4


@pytest.mark.parametrize("change,message", [
    (dict(gamma=1.0), "gamma must be >= 1.01"),
    (dict(suction_temperature=-1.0), "suction_temperature must be >= 150"),
])
def test_bad_parameters_are_named(change, message):
    with pytest.raises(ValueError, match=message):
        valves.GasCycleParams(**change)
    import dataclasses
    with pytest.raises(ValueError, match="discharge.max_lift must be >= 0.0001"):
        dataclasses.replace(valves.discharge_valve_default(), max_lift=0.0)
    with pytest.raises(ValueError, match="model must be one of"):
        valves.GasCycleModel(model="real")
    m = valves.GasCycleModel()
    with pytest.raises(ValueError, match="volume must be within"):
        m.initial_state(valves.GasCycleInputs(-1e-6, 0.0))


# ---------------------------------------------------------------------- FMU
@pytest.fixture(scope="module")
def fmu(gascycle_fmu) -> Path:
    return gascycle_fmu  # tests/conftest.py: built once per session


class Instance(_Instance):
    """The shared driver; messages are texts, get() returns an array, outputs() = valves.OUTPUT_NAMES.
    ``enter``/``init`` set ``volume_source = input`` (the volume inputs drive it, as these tests
    were written for) unless ``port_defaults`` is False or a test sets its own."""

    text_messages = True
    output_names = valves.OUTPUT_NAMES
    default_name = "g"
    port_defaults = True

    def enter(self, **values):
        if self.port_defaults:
            values = {"volume_source": "input", **values}
        return super().enter(**values)

    def get(self, *names):
        return np.array(super().get(*names))

    def run(self, n, h=1e-4):
        rows = []
        for _ in range(n):
            self.set(**{"cylinder.volume": float(volume(self.t)), "cylinder.volume_rate": float(volume_rate(self.t))})
            self.step(h)
            rows.append(self.outputs())
        return np.array(rows)


def test_fmu_validates_with_units_and_descriptions(fmu):
    assert validate_fmu(str(fmu)) == []
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    svs = {sv.get("name"): sv for sv in root.find("ModelVariables")}
    for name, sv in svs.items():
        assert sv.get("description"), name
        assert sv.find("Real") is None or sv.find("Real").get("unit"), name
    assert [n for n, sv in svs.items() if sv.get("causality") == "output"] == list(valves.OUTPUT_NAMES)
    assert [n for n, sv in svs.items() if sv.get("causality") == "input"] == ["cylinder.volume", "cylinder.volume_rate"]
    assert svs["cylinder.pressure"].find("Real").get("unit") == "Pa"
    assert float(svs["cycle.suction_pressure"].find("Real").get("start")) == 114800.0
    md = read_model_description(str(fmu), validate_model_structure=True)
    deps = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    assert deps["cylinder.pressure"] == {"cylinder.volume", "cylinder.volume_rate"}
    assert deps["suction.lift"] == set()


def test_fmu_defaults_run_the_gas_on_the_slider_crank(fmu):
    """Nothing set (issue 16): volume_source = crank moves the piston of the kurka2012 slider-crank
    at crank.speed (default the paper's speed) -- the run a master gives by feeding the rigid
    slider-crank's volume and rate at each step's start, bit for bit; a real cycle (the
    pressure spans suction to above discharge, the valves open, positive indicated work)."""
    a = Instance(fmu, "crank")
    a.port_defaults = False
    a.enter(**{"crank.speed": OMEGA})
    assert a.get("crank.speed", "initial_crank_angle").tolist() == [OMEGA, 0.0]
    a.fmu.exitInitializationMode()
    n = int(round(2 * PERIOD / 1e-4))
    rows = [a.outputs()]
    for _ in range(n):
        a.step(1e-4)
        rows.append(a.outputs())
    a.close()
    b = Instance(fmu, "fed").init(**{"cylinder.volume": float(volume(0.0)), "cylinder.volume_rate": float(volume_rate(0.0))})
    fed = np.vstack([b.outputs(), b.run(n)])
    b.close()
    assert np.array_equal(np.array(rows), fed)
    p = fed[:, O["cylinder.pressure"]]
    assert p.min() < P0.cycle.suction_pressure < P0.cycle.discharge_pressure < p.max()
    assert fed[:, O["suction.lift"]].max() > 0 and fed[:, O["discharge.lift"]].max() > 0
    assert fed[-1, O["work_total"]] > 2.0  # two revolutions of ~3.1 J (docs/gascycle.md)
    md = read_model_description(str(fmu))
    starts = {v.name: v.start for v in md.modelVariables}
    assert starts["volume_source"] == "crank" and float(starts["crank.speed"]) == P0.speed


def test_fmu_crank_source_refuses_bad_values(fmu):
    for values, message in (({"volume_source": "piston"}, "volume_source must be one of 'crank', 'input'"),
                            ({"volume_source": "crank", "crank.speed": 0.0}, "crank.speed must be")):
        inst = Instance(fmu)
        inst.port_defaults = False
        inst.enter(**values)
        with pytest.raises(FMICallException):
            inst.fmu.exitInitializationMode()
        assert any(message in m for m in inst.messages), inst.messages


def test_fmu_ideal_model_gives_the_ideal_cycle(fmu):
    inst = Instance(fmu).init(model="ideal")
    rows = inst.run(40)
    t = np.arange(1, 41) * 1e-4
    # outputs after a step: the volume extrapolated to the step end, the direction of the step
    t0 = t - 1e-4
    v_end = volume(t0) + volume_rate(t0) * 1e-4
    np.testing.assert_allclose(rows[:, 0], valves.ideal_pressure(CYCLE, v_end, volume_rate(t0)), rtol=1e-12)
    # direct feedthrough: at a set volume and direction, the ideal cycle exactly
    phi = 2.0
    inst.set(**{"cylinder.volume": float(CYCLE.volume(phi)), "cylinder.volume_rate": float(volume_rate(phi / OMEGA))})
    assert inst.get("cylinder.pressure")[0] == pytest.approx(CYCLE.pressure(phi), rel=1e-12)
    inst.close()


def test_fmu_valves_agree_with_the_library(fmu):
    inst = Instance(fmu).init(**{"cylinder.volume": float(volume(0.0)), "cylinder.volume_rate": float(volume_rate(0.0))})
    rows = inst.run(20)
    m = valves.GasCycleModel()
    st = m.initial_state(valves.GasCycleInputs(float(volume(0.0)), float(volume_rate(0.0))))
    t = 0.0
    for k in range(20):
        inp = valves.GasCycleInputs(float(volume(t)), float(volume_rate(t)))
        st = m.advance(st, t + 1e-4, inp)
        t += 1e-4
        np.testing.assert_array_equal(rows[k], m.outputs(st, inp))
    inst.close()


def test_fmu_state_get_set_is_bit_for_bit(fmu):
    inst = Instance(fmu).init()
    inst.run(4)
    state, t = inst.fmu.getFMUstate(), inst.t
    first = inst.run(5)
    inst.fmu.setFMUstate(state)
    inst.t = t
    second = inst.run(5)
    assert np.array_equal(first, second)
    inst.fmu.freeFMUstate(state)
    inst.close()


def test_fmu_serialized_state_continues_in_a_fresh_instance(fmu):
    a = Instance(fmu, "a").init(**{"suction.temperature": 300.0, "discharge.stiffness": 4000.0})
    a.run(4)
    blob = a.fmu.serializeFMUstate(a.fmu.getFMUstate())
    expected = a.run(5)
    a.close()
    b = Instance(fmu, "b").init()
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
    b.t = 4e-4
    assert np.array_equal(b.run(5), expected)
    b.close()


def test_fmu_bad_input_discards_the_step_and_keeps_the_state(fmu):
    ref = Instance(fmu, "ref").init()
    clean = ref.run(6)
    ref.close()
    inst = Instance(fmu).init()
    inst.run(3)
    before = inst.outputs()
    inst.set(**{"cylinder.volume": -1e-6})
    with pytest.raises(FMICallException):
        inst.fmu.doStep(inst.t, 1e-4)
    assert any("volume must be within" in m for m in inst.messages), inst.messages
    assert np.array_equal(inst.outputs(), before)
    assert np.array_equal(inst.run(3), clean[3:])
    with pytest.raises(FMICallException):
        inst.set(**{"cylinder.volume_rate": float("inf")})
    inst.close()


@pytest.mark.parametrize("values,message", [
    ({"model": "real"}, "model must be one of"),
    ({"gas.gamma": 2.0}, "gamma must be <= 1.7"),
    ({"discharge.contact_stiffness": 100.0}, "discharge.contact_stiffness must be >= 1e+06"),
    ({"cycle.discharge_pressure": 3e5, "cycle.suction_pressure": 5e5},  # (each within its range)
     "cycle.discharge_pressure must be > cycle.suction_pressure"),
])
def test_fmu_bad_parameter_fails_initialization_with_its_name(fmu, values, message):
    inst = Instance(fmu)
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.set(**values)
    with pytest.raises(FMICallException):
        inst.fmu.exitInitializationMode()
    assert any(message in m for m in inst.messages), inst.messages
