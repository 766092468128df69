"""The FMU at its defaults (issue 16 item 4): solver auto against radau.

    python benchmarks/bench_defaults.py [--repeat N]

Prints, per solver (the FMU's solver.method):
  * ``compressor-fmu run --model flexible --cycles 54 --step 1e-3`` (harness.run.run_paper, no
    plots) in a fresh process: summary.json's wall_time_s / simulated_time_s, and its split
    into setup (instantiation -- a process's first loads the compiled kernels -- and the
    initial state) and the stepping;
  * ``fmpy.simulate_fmu`` of the FMU with nothing else set, 1 s at a 1e-3 s output interval, in
    a fresh process: the stepping (after the first step: the once-only orbit and the kernel
    loads are in it) per simulated second, the whole call, and its second call in the same
    process (the kernels loaded).
Each measurement runs in its own process (best of ``--repeat``); the machine's load average
is printed with them (the figures scale with it).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO / "fmu_src"), str(REPO),
                                                     os.environ.get("PYTHONPATH", "")])}

RUN = """
import json, sys, tempfile
from compressor_dynamics_harness.run import run_paper
out = tempfile.mkdtemp()
s = run_paper(out + "/r", ("flexible",), build_dir=sys.argv[1], cycles=54, step=1e-3, solver=sys.argv[2], plots=False)
f = s["flexible"]
print(json.dumps({"ratio": f["wall_time_s"] / f["simulated_time_s"], "wall": f["wall_time_s"],
                  "setup": f["setup_wall_time_s"], "sim": f["simulated_time_s"],
                  "stepping_per_s": (f["wall_time_s"] - f["setup_wall_time_s"]) / f["simulated_time_s"]}))
"""

SIMULATE = """
import json, sys, time
from fmpy import extract, simulate_fmu
fmu, solver = sys.argv[1], sys.argv[2]
where = extract(fmu)
res = []
for k in range(2):
    marks = []
    def step_finished(t, recorder):
        if not marks:
            marks.append(time.perf_counter())
        return True
    t0 = time.perf_counter()
    simulate_fmu(where, stop_time=1.0, output_interval=1e-3, step_finished=step_finished,
                 start_values={} if solver == "default" else {"solver.method": solver})
    t1 = time.perf_counter()
    res.append({"total": t1 - t0, "stepping_per_s": (t1 - marks[0]) / (1.0 - 1e-3)})
print(json.dumps(res))
"""


def _child(code: str, *args) -> dict:
    out = subprocess.run([sys.executable, "-c", code, *args], env=ENV, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="fresh processes per figure (best of; default 3)")
    ap.add_argument("--build-dir", default=str(REPO / "build"))
    args = ap.parse_args(argv)
    sys.path[:0] = [str(REPO), str(REPO / "fmu_src")]
    from compressor_dynamics_harness.build import build_one

    fmu = str(build_one("CompressorDynamics", args.build_dir))
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    for solver in ("auto", "radau"):
        runs = [_child(RUN, args.build_dir, solver) for _ in range(args.repeat)]
        best = min(runs, key=lambda r: r["ratio"])
        print(f"run --model flexible --cycles 54 --step 1e-3, solver {solver}: wall/simulated "
              f"{best['ratio']:.3f} (setup {best['setup']:.3f} s, stepping {best['stepping_per_s']:.3f} s per "
              f"simulated s); all: " + ", ".join(f"{r['ratio']:.3f}" for r in runs))
    for solver in ("default", "radau"):
        runs = [_child(SIMULATE, fmu, solver) for _ in range(args.repeat)]
        first = min(r[0]["stepping_per_s"] for r in runs)
        again = min(r[1]["stepping_per_s"] for r in runs)
        total = min(r[0]["total"] for r in runs)
        print(f"fmpy simulate_fmu 1 s at 1e-3 s, solver.method {solver}: stepping {first:.3f} s per simulated s "
              f"(fresh process; whole call {total:.2f} s), {again:.3f} (second call)")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
