"""The compiled (numba) kernels against the numpy reference: same equations, same numbers."""

import math

import numpy as np
import pytest

from compressor_dynamics import _compiled, gas, parameters, steady
from compressor_dynamics.flexible import Frame
from compressor_dynamics.simulation import OUT, Inputs, Simulator

pytestmark = pytest.mark.skipif(not _compiled.available(), reason="numba not installed")

P = parameters.preset()


def _rhs_pair(drive, source, inputs):
    a = Simulator(P, "flexible", drive, source, backend="numpy")
    b = Simulator(P, "flexible", drive, source, backend="numba")
    return a, b


@pytest.mark.parametrize("drive", ["speed", "torque"])
@pytest.mark.parametrize("source", ["cycle", "table", "input"])
def test_compiled_rhs_equals_numpy_rhs(drive, source):
    src = {"cycle": gas.IdealCycle(P), "table": gas.CrankAngleTable.from_csv(gas.IDEAL_CYCLE_CSV), "input": None}[source]
    inputs = Inputs(speed=P.speed, torque=0.35, pressure=6.5e5, frame=Frame([0.3, -0.2, 0.1], [0.5, -1.0, 2.0], [30.0, 20.0, -10.0]))
    a, b = _rhs_pair(drive, src, inputs)
    st = a.advance(a.initial_state(inputs), 2e-3, inputs)
    rng = np.random.default_rng(3)
    for _ in range(5):
        y = st.y + rng.normal(size=st.y.size) * np.concatenate([np.full(11, 1e-7), np.full(11, 1e-4)])
        f_ref = a.rhs(inputs)[0](0.0, y)
        md = b._model_data(inputs, 0.0)
        out = np.empty_like(y)
        _compiled.flex_rhs(0.0, y, md, out)
        np.testing.assert_allclose(out, f_ref, rtol=1e-10, atol=1e-10 * np.abs(f_ref).max())


def test_compiled_jacobian_matches_differences():
    inputs = Inputs(speed=P.speed)
    b = Simulator(P, "flexible", "speed", gas.IdealCycle(P), backend="numba")
    st = b.advance(b.initial_state(inputs), 1e-3, inputs)
    y = st.y.copy()
    md = b._model_data(inputs, st.t)
    f0 = np.empty(22)
    _compiled.flex_rhs(0.0, y, md, f0)
    J = np.empty((22, 22))
    _compiled.hybrid_jacobian(0.0, y, f0, md, b.integrator.atol, J)
    # central differences of the numpy reference rhs
    f = Simulator(P, "flexible", "speed", gas.IdealCycle(P), backend="numpy").rhs(inputs)[0]
    Jc = np.empty_like(J)
    for j in range(22):
        dy = np.zeros(22)
        dy[j] = max(abs(y[j]) * 1e-7, b.integrator.atol[j] * 0.1)
        Jc[:, j] = (f(0.0, y + dy) - f(0.0, y - dy)) / (2 * dy[j])
    assert np.linalg.norm(J - Jc) / np.linalg.norm(Jc) < 1e-5


def test_compiled_run_reproduces_the_numpy_run():
    # The two paths integrate the same equations with different linear algebra (the
    # compiled Radau factorises m x m Schur complements, the reference the full n x n
    # matrices), so their step sequences differ; their difference must then be the
    # integration error, shrinking with the tolerance.
    def pair(rtol, atol):
        kw = dict(cycles=2, samples_per_cycle=90, rtol=rtol, atol=atol)
        a = steady.run_periodic(P, "flexible", "speed", backend="numpy", **kw)
        b = steady.run_periodic(P, "flexible", "speed", backend="numba", **kw)
        rms = max(abs(a.summary["rms_load_N"][k] / b.summary["rms_load_N"][k] - 1) for k in parameters.BEARINGS)
        out = np.max(np.abs(a.outputs - b.outputs) / (np.abs(a.outputs).max(axis=0) + 1e-30))
        return rms, out

    rms_tight, out_tight = pair(1e-8, 1e-6)
    assert rms_tight < 1e-8 and out_tight < 1e-6
    rms_default, out_default = pair(1e-6, 1e-4)
    assert rms_default < 1e-5 and out_default < 1e-3
    assert out_tight < 0.05 * out_default


def test_compiled_state_copies_exactly_and_pickles():
    import pickle

    sim = Simulator(P, "flexible", "torque", gas.IdealCycle(P), backend="numba")
    inp = Inputs(speed=P.speed, torque=0.47)
    s = sim.advance(sim.initial_state(inp), 2e-3, inp)
    c = pickle.loads(pickle.dumps(s.copy()))
    x1 = sim.advance(s, 4e-3, inp)
    x2 = sim.advance(c, 4e-3, inp)
    assert np.array_equal(x1.y, x2.y)
    assert x1.stepper.counters == x2.stepper.counters


def test_auto_backend_choice():
    assert Simulator(P, "flexible").backend == "numba"
    assert Simulator(P, "pinned").backend == "numpy"
    assert Simulator(P, "flexible", "torque", gas.IdealCycle(P), torque=lambda phi: 0.4).backend == "numpy"
    with pytest.raises(ValueError, match="backend 'numba' supports"):
        Simulator(P, "pinned", backend="numba")


@pytest.mark.parametrize("drive", ["speed", "torque"])
def test_compiled_outputs_equal_numpy_outputs(drive):
    inputs = Inputs(speed=P.speed, torque=0.35, pressure=6.5e5, frame=Frame([0.3, -0.2, 0.1], [0.5, -1.0, 2.0], [30.0, 20.0, -10.0]))
    a = Simulator(P, "flexible", drive, None, backend="numpy")
    b = Simulator(P, "flexible", drive, None, backend="numba")
    st = b.advance(b.initial_state(inputs), 2e-3, inputs)
    ref = a.outputs_batch(st.y[None, :], inputs)[0]
    got = b.outputs(st, inputs)
    scale = np.maximum(np.abs(ref), 1e-12)
    bad = [(n, ref[i], got[i]) for n, i in OUT.items() if abs(got[i] - ref[i]) > 1e-9 * scale[i] + 1e-15]
    assert not bad


@pytest.mark.parametrize("drive", ["speed", "torque"])
def test_input_ramps_agree_between_backends(drive):
    inputs = Inputs(speed=P.speed, torque=0.4, pressure=4e5, speed_rate=50.0, torque_rate=30.0, pressure_rate=2e8)
    a = Simulator(P, "flexible", drive, None, backend="numpy")
    b = Simulator(P, "flexible", drive, None, backend="numba")
    s0 = a.initial_state(inputs)
    sa = a.advance(s0, 1e-3, inputs)
    sb = b.advance(b.initial_state(inputs), 1e-3, inputs)
    oa, ob = a.outputs(sa, inputs), b.outputs(sb, inputs)
    i = OUT["cylinder.pressure"]
    assert oa[i] == pytest.approx(4e5 + 2e8 * 1e-3, rel=1e-12)
    assert ob[i] == pytest.approx(oa[i], rel=1e-12)
    if drive == "speed":
        assert ob[OUT["crank.speed"]] == pytest.approx(P.speed + 50.0 * 1e-3, rel=1e-12)
    else:
        assert ob[OUT["shaft.torque"]] == pytest.approx(0.4 + 30.0 * 1e-3, rel=1e-12)
    scale = np.abs(oa) + 1e-9 * np.abs(oa).max()
    assert np.max(np.abs(oa - ob) / scale) < 1e-5
