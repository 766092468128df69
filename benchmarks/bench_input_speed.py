"""Per-step cost of the pressure input's linear response (derivation §6.7), the part of
bench_speed.py that times it, alone: the FMU through fmpy at 1e-4 s steps (fmi2SetReal
pressure + rate, fmi2DoStep, fmi2GetReal of all outputs into preallocated arrays), and the
library's linear step kernel called directly (kernels.linear_input_advance, one step of
1e-4 s from a state in the linear mode, the input the ideal cycle's chord). Best of --repeat.

    PYTHONPATH=fmu_src:. python benchmarks/bench_input_speed.py [--repeat 3] [--no-fmu]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "fmu_src"), str(REPO / "benchmarks")]

from compressor_dynamics import gas, kernels, parameters  # noqa: E402
from compressor_dynamics.simulation import Inputs, Simulator  # noqa: E402

P = parameters.preset()
W = P.speed
CYCLE = gas.IdealCycle(P)


def kernel_per_step(n=20000, h=1e-4):
    """Microseconds per call of kernels.linear_input_advance (one step, no check due), over
    n steps around the crank circle after a revolution's start."""
    sim = Simulator(P, "flexible", "speed", None, solver="periodic")
    st = sim.initial_state(Inputs(speed=W, pressure=CYCLE.pressure(0.0)))
    t = 0.0
    for _ in range(400):  # into the linear mode
        phi = st.y[4]
        p0, p1 = CYCLE.pressure(phi), CYCLE.pressure(phi + W * h)
        t += h
        st = sim.advance(st, t, Inputs(speed=W, pressure=p0, pressure_rate=(p1 - p0) / h))
    s = st.stepper
    assert s.lin[kernels.LN_MODE] == 1
    resp = sim.periodic_solver._responses[(W, sim.periodic_solver._substeps(h, W)[1])]
    phi = s.yg[4] + W * h * np.arange(n + 1)
    pr = CYCLE.pressure(phi)
    feed = np.stack([pr[:-1], np.diff(pr) / h], axis=1)
    out = np.empty(resp.n_out)
    lin, lok, e, y = s.lin, s.lok, s.e, s.yg
    s.lin[kernels.LN_SINCE] = -10 ** 9  # no regular check due in the loop (the kernel's step alone)
    lok[0] = 1e30
    t0 = time.perf_counter()
    for k in range(n):
        kernels.linear_input_advance(1, h, feed[k, 0], feed[k, 1], resp.data, resp.meta, lin, lok, e, y, out, False)
    return (time.perf_counter() - t0) / n * 1e6


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-fmu", action="store_true")
    a = ap.parse_args(argv)
    kernel_per_step(200)  # (compiled)
    ks = [kernel_per_step() for _ in range(a.repeat)]
    print(f"kernel linear_input_advance, one 1e-4 s step: best {min(ks):.2f} us ({', '.join(f'{x:.2f}' for x in ks)})")
    if a.no_fmu:
        return 0
    from bench_speed import fmu_run
    from compressor_dynamics_harness.build import build_one

    fmu = build_one("CompressorDynamics", tempfile.mkdtemp(prefix="bench_input_speed_"))
    runs = []
    for _ in range(a.repeat):
        wall, _, _ = fmu_run(fmu, 1.0, 1e-4, port=True, **{"solver.method": "periodic"})
        runs.append((wall, fmu_run.second_half_per_step))
    wall, half = min(runs)
    print(f"FMU, pressure input + rate, 1e-4 s, periodic solver (linear response): best {wall:.3f} s per simulated s "
          f"({', '.join(f'{w:.3f}' for w, _ in runs)}); the second half {half * 1e6:.1f} us per step "
          f"({', '.join(f'{x * 1e6:.1f}' for _, x in runs)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
