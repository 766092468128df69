"""Benchmark: building one impedance table, and the cost of one call of each bearing law (issue 15).

    PYTHONPATH=fmu_src:. python benchmarks/bench_bearing_table.py [--ld 0.5]

Builds the table of L/D (the default grid of reynolds.py; no cache is read or written), after
one small warm-up solve so that numba's compilation is not counted, and prints the wall and
the process CPU time (target <= 10 s; on a shared machine the CPU time is the fair figure). Then times film_short and film_finite called from a numba loop (the way the
compiled kernels call them) and from Python.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
for _p in (str(REPO), str(REPO / "fmu_src")):
    if _p not in sys.path:
        sys.path.insert(0, _p)

from compressor_dynamics import film, reynolds  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ld", type=float, default=0.5)
    a = ap.parse_args()
    reynolds.solve(0.5, 0.3, a.ld, 16, 4)
    t0, c0 = time.perf_counter(), time.process_time()
    table = reynolds.build_table(a.ld)
    t_build, c_build = time.perf_counter() - t0, time.process_time() - c0
    print(f"table L/D {a.ld}: {reynolds.TABLE_N_EPS} x {reynolds.TABLE_N_BETA} nodes on a "
          f"{reynolds.GRID_THETA} x {reynolds.GRID_Z} grid, built in {t_build:.2f} s wall, {c_build:.2f} s CPU")
    try:
        import numba
    except ImportError:  # pragma: no cover
        numba = None
    R, L, c, mu = 9e-3, 9e-3, 12e-6, 2.85e-3
    n = 200000
    if numba is not None:
        short, finite = film.film_short, film.film_finite

        @numba.njit
        def loop_short(n):
            s = 0.0
            for i in range(n):
                r = short(9e-6 * (i % 97) / 97, 2e-6, 1e-4, -2e-4, 341.0, 0.0, R, L, c, mu)
                s += r[0] + r[5]
            return s

        @numba.njit
        def loop_finite(n, table):
            s = 0.0
            for i in range(n):
                r = finite(9e-6 * (i % 97) / 97, 2e-6, 1e-4, -2e-4, 341.0, 0.0, R, L, c, mu, table)
                s += r[0] + r[5]
            return s

        loop_short(10)
        loop_finite(10, table)
        t0 = time.perf_counter()
        loop_short(n)
        ts = (time.perf_counter() - t0) / n * 1e6
        t0 = time.perf_counter()
        loop_finite(n, table)
        tf = (time.perf_counter() - t0) / n * 1e6
        print(f"per call inside numba: film_short {ts:.2f} us, film_finite {tf:.2f} us")
    m = 20000
    t0 = time.perf_counter()
    for i in range(m):
        film.film_finite(9e-6 * (i % 97) / 97, 2e-6, 1e-4, -2e-4, 341.0, 0.0, R, L, c, mu, table)
    print(f"per call from Python: film_finite {(time.perf_counter() - t0) / m * 1e6:.2f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
