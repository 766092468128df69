"""Wall time of the co-simulated system per simulated second (docs/performance.md item 12).

Runs ``python -m harness cosim --system S --stop T --no-plots -q`` (the CLI's defaults: 1e-4 s
steps, with the Suspension one coupling iteration) for a short and a longer stop time and
prints the difference per simulated second -- process start, FMU instantiation and
initialisation cancel out -- with the wall times themselves (best of --repeat each).

    python benchmarks/bench_cosim.py [--system all] [--stops 0.02 0.12] [--repeat 3]
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def wall(system: str, stop: float, build_dir: Path) -> float:
    with tempfile.TemporaryDirectory(prefix="bench_cosim_") as out:
        cmd = [sys.executable, "-m", "compressor_dynamics_harness", "cosim", "--system", system, "--stop", str(stop), "--no-plots", "-q",
               "-o", str(Path(out) / "r"), "--build-dir", str(build_dir)]
        t0 = time.perf_counter()
        subprocess.run(cmd, cwd=REPO, check=True, capture_output=True)
        return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--system", default="all", choices=("motor+compressor", "+gas", "+suspension", "all"))
    ap.add_argument("--stops", type=float, nargs=2, default=(0.02, 0.12), metavar=("SHORT", "LONG"))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--build-dir", type=Path, default=REPO / "build")
    args = ap.parse_args(argv)
    short, long_ = args.stops
    wall(args.system, short, args.build_dir)  # builds the FMUs if needed, warms the kernel cache
    w_short = min(wall(args.system, short, args.build_dir) for _ in range(args.repeat))
    w_long = min(wall(args.system, long_, args.build_dir) for _ in range(args.repeat))
    print(f"system {args.system}: {short:g} s simulated in {w_short:.2f} s, {long_:g} s in {w_long:.2f} s "
          f"(best of {args.repeat}); {(w_long - w_short) / (long_ - short):.1f} s of wall time per simulated second")
    return 0


if __name__ == "__main__":
    sys.exit(main())
