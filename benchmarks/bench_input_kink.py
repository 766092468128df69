"""The pressure input's linear response right after the ideal cycle's kinks (derivation §6.7).

    python benchmarks/bench_input_kink.py [--seconds 0.5] [--h 1e-4] [--cache DIR]

Feeds the ideal cycle through the pressure input (first-order hold, its rate the chord to the
next step, as tests/test_periodic.py's ``_fed``) for ``--seconds`` at steps of ``--h``, to the
periodic solver's linear response and to the adaptive Radau at rtol 1e-9 (the reference; cached
in ``--cache`` as it takes minutes), and prints per revolution the largest force error (of the
largest primary-bearing force), its crank angle, and the phase of the communication points
against the discharge breakpoint (the fraction of a step from the kink to the next point).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "fmu_src")]

from compressor_dynamics import gas, parameters, steady  # noqa: E402
from compressor_dynamics.simulation import OUT, Inputs, Simulator  # noqa: E402

P = parameters.preset()
W = P.speed
CYCLE = gas.IdealCycle(P)
FORCES = slice(OUT["bearing.primary.force.x"], OUT["pin.force.z"] + 1)


def fed(sim, n, h):
    """Outputs, states and start angles of n steps of h with the ideal cycle on the input."""
    st = sim.initial_state(Inputs(speed=W, pressure=CYCLE.pressure(0.0)))
    rows, ys, phis, t = [], [], [], 0.0
    for _ in range(n):
        phi = st.y[4]
        phis.append(phi)
        p0, p1 = CYCLE.pressure(phi), CYCLE.pressure(phi + W * h)
        inp = Inputs(speed=W, pressure=p0, pressure_rate=(p1 - p0) / h)
        t = t + h
        st = sim.advance(st, t, inp)
        rows.append(sim.outputs(st, inp))
        ys.append(np.array(st.y))
    return st, np.array(rows), np.array(ys), np.array(phis)


def reference(n, h, cache: Path):
    f = cache / f"ref_{n}_{h:g}.npz"
    if f.exists():
        d = np.load(f)
        return d["rows"], d["ys"]
    t0 = time.perf_counter()
    _, rows, ys, _ = fed(Simulator(P, "flexible", "speed", None, rtol=1e-9, backend="numba"), n, h)
    print(f"(reference: {time.perf_counter() - t0:.0f} s)")
    cache.mkdir(parents=True, exist_ok=True)
    np.savez(f, rows=rows, ys=ys)
    return rows, ys


def per_revolution(rows, ref, phis, h):
    """Rows (revolution, largest error, its angle in degrees, the kink's phase)."""
    scale = np.max(np.abs(ref[:, :3]))
    err = np.max(np.abs(rows[:, FORCES] - ref[:, FORCES]), axis=1) / scale
    end = phis + W * h  # the communication points' angles
    rev = np.floor(end / (2 * math.pi)).astype(int)
    kink = CYCLE.breakpoints()[-1]
    out = []
    for r in np.unique(rev):
        sel = np.flatnonzero(rev == r)
        i = sel[np.argmax(err[sel])]
        # the point just after the discharge kink: its distance from the kink in steps
        after = np.mod(end[sel] - kink, 2 * math.pi) / (W * h)
        out.append((r, err[i], math.degrees(end[i] % (2 * math.pi)), float(np.min(after))))
    return err, out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=0.5)
    ap.add_argument("--h", type=float, default=1e-4)
    ap.add_argument("--cache", type=Path, default=Path("/tmp/input_kink"))
    ap.add_argument("--exact", action="store_true", help="the exact table steps instead of the linear response")
    a = ap.parse_args()
    n = int(round(a.seconds / a.h))
    ref, ref_y = reference(n, a.h, a.cache)
    sim = Simulator(P, "flexible", "speed", None, solver="periodic", input_response="exact" if a.exact else "linear")
    st, rows, ys, phis = fed(sim, n, a.h)
    err, revs = per_revolution(rows, ref, phis, a.h)
    print("rev  max error  at (deg)  first point after the discharge kink (steps)")
    for r, e, ang, after in revs:
        print(f"{r:3d}  {e:9.2e}  {ang:8.2f}  {after:6.3f}")
    late = err[int(20 * 2 * math.pi / W / a.h):]
    print(f"largest {err.max():.2e}" + (f"; after revolution 20: {late.max():.2e}" if late.size else ""))
    rev = int(round(2 * math.pi / W / a.h))
    sa, sb = steady.summarize(rows[-rev:], "flexible"), steady.summarize(ref[-rev:], "flexible")
    summ = max(abs(sa[g][k] / sb[g][k] - 1) for g in ("rms_load_N", "max_load_N") for k in parameters.BEARINGS)
    print(f"last revolution's summaries (rms and largest bearing loads) within {summ:.2e}")
    c = st.stepper.counters
    print("counters:", {k: c[k] for k in ("input_linear_steps", "input_checks", "input_failed_checks", "newton_steps")})


if __name__ == "__main__":
    main()
