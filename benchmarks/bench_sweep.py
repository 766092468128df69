"""Benchmark: the same sweep on 2 Dask worker processes against 1 (issue 7).

    PYTHONPATH=fmu_src:. python benchmarks/bench_sweep.py [--points 16] [--model pinned]

A grid of POINTS cylinder offsets (pinned model: to the periodic steady state, 2
revolutions, ~1 s a point; flexible: 8 points is similar work). For each worker count a
fresh LocalCluster (threads_per_worker=1) is started and warmed up (one point per worker:
the FMU is shipped, extracted and imported once per process), then the sweep is timed from
the first submission to the last result. Prints both wall times and the speed-up; the
whole command's time including cluster start-up is printed too.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
for _p in (str(REPO), str(REPO / "fmu_src")):
    if _p not in sys.path:
        sys.path.insert(0, _p)
os.environ["PYTHONPATH"] = os.pathsep.join([str(REPO / "fmu_src"), str(REPO), os.environ.get("PYTHONPATH", "")])

from compressor_dynamics_harness import sweep  # noqa: E402
from compressor_dynamics_harness.build import build_all  # noqa: E402


def spec_text(model: str, n: int, offset0: float = 0.0) -> str:
    offsets = ", ".join(repr(offset0 + 1e-4 * i) for i in range(n))
    return (f"[sweep]\nmodel = '{model}'\nfigures = ['rms_load_N.*', 'torque_Nm.mean']\n"
            f"[vary.parameters]\n'cylinder.offset' = [{offsets}]\n")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=16)
    ap.add_argument("--model", choices=("pinned", "flexible"), default="pinned")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args()
    (fmu,) = [f for f in build_all(REPO / "build") if f.stem == "CompressorDynamics"]
    print(f"load average before (1, 5, 15 min): {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    times = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        spec = tmp / "bench.toml"
        spec.write_text(spec_text(args.model, args.points))
        for n in args.workers:
            t0 = time.perf_counter()
            with sweep.dask_client(workers=n) as client:
                warm = tmp / f"warm{n}.toml"
                warm.write_text(spec_text(args.model, n, offset0=-1e-3))  # one point per worker, discarded
                sweep.run_sweep(warm, tmp / f"warm{n}", fmu=fmu, client=client, progress=False, plots=False)
                res = sweep.run_sweep(spec, tmp / f"out{n}", fmu=fmu, client=client, progress=False, plots=False)
            total = time.perf_counter() - t0
            assert res.ok == args.points, f"{res.failed} point(s) failed"
            times[n] = res.compute_s
            busy = sum(r["wall_time_s"] for r in res.records)
            cpu = sum(r["cpu_time_s"] for r in res.records)
            print(f"{n} worker(s): {args.points} {args.model} points in {res.compute_s:6.2f} s "
                  f"({res.compute_s / args.points:.2f} s/point; with cluster start-up and warm-up {total:.2f} s); "
                  f"per point: {busy / args.points:.2f} s wall, {cpu / args.points:.2f} s CPU; "
                  f"points running at once: {busy / res.compute_s:.2f}", flush=True)
    print(f"load average (1, 5, 15 min): {', '.join(f'{x:.2f}' for x in os.getloadavg())} -- other processes "
          "on the cores lower the speed-up")
    if 1 in times:
        for n in times:
            if n != 1:
                print(f"speed-up {n} vs 1 worker(s): {times[1] / times[n]:.2f}x (cores: {os.cpu_count()})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
