"""Speed of the flexible model with the hydrodynamic journal laws (issue 15), beside the linear law.

    python benchmarks/bench_film_laws.py [--laws linear short finite] [--repeat 3]

The paper's conditions (3261 rpm, the ideal cycle, speed-driven), the three journals on one law,
1 s simulated, outputs every 1e-3 s, the periodic solver (bench_speed.py's patterns):

  * library, ``trajectory()``, quasi-static start, a fresh simulator: everything included (the
    periodic orbit: with a film law its guess from the adaptive Radau, derivation §6.8), "cold"
    (an empty orbit cache) and "stored" (the orbit an earlier run stored, checked by its Newton);
  * the orbit alone, and the steady cost: the next simulated second on the same simulator;
  * the FMU through fmpy at 1e-3 s steps (fmi2DoStep + fmi2GetReal of every output into
    preallocated arrays), fresh instance: per simulated second, and its second half per step;
  * the adaptive Radau (library), for scale.

Best of ``--repeat`` runs (the machine is shared: single runs vary by 2x).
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

from compressor_dynamics import gas, parameters  # noqa: E402
from compressor_dynamics.parameters import JOURNALS  # noqa: E402
from compressor_dynamics.simulation import Inputs, Simulator  # noqa: E402

H = 1e-3


def params(law):
    return parameters.preset().replace(**{f"bearing.{b}.law": law for b in JOURNALS})


def fresh_orbit_cache():
    """A new empty folder for the film orbits' disk cache (solvers.orbits._orbit_path): a cold start."""
    from compressor_dynamics.solvers import orbits

    d = tempfile.mkdtemp(prefix="bench_film_orbits_")
    orbits._orbit_path = lambda key: str(Path(d) / f"orbit-{key}.npz")
    return d


def library(law, seconds=1.0, solver="periodic"):
    p = params(law)
    inp = Inputs(speed=p.speed)
    times = H * np.arange(1, int(round(seconds / H)) + 1)
    t0 = time.perf_counter()
    sim = Simulator(p, "flexible", "speed", gas.IdealCycle(p), solver=solver)
    st, out = sim.trajectory(sim.initial_state(inp), times, inp)
    wall = time.perf_counter() - t0
    t1 = time.perf_counter()
    st, out2 = sim.trajectory(st, times + times[-1], inp)
    steady = time.perf_counter() - t1
    return wall, steady, sim, out2


def orbit_alone(law):
    p = params(law)
    sim = Simulator(p, "flexible", "speed", gas.IdealCycle(p), solver="periodic")
    t0 = time.perf_counter()
    orb = sim.orbit(p.speed)
    return time.perf_counter() - t0, orb


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--laws", nargs="+", default=["linear", "finite"], choices=parameters.BEARING_LAWS)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-fmu", action="store_true")
    args = ap.parse_args(argv)
    for law in args.laws:  # warm: kernels compiled or loaded, the finite law's table read
        library(law, 0.01)
    print(f"flexible model, speed-driven, 3261 rpm, ideal cycle, 1 s simulated, outputs every {H:g} s; "
          f"best of {args.repeat}")
    for law in args.laws:
        for cache in ("cold", "stored"):  # the film orbit computed / taken from the disk cache
            runs, orbits = [], []
            for _ in range(args.repeat):
                if cache == "cold":
                    fresh_orbit_cache()
                runs.append(library(law))
                if cache == "cold":
                    fresh_orbit_cache()
                orbits.append(orbit_alone(law))
            wall = min(r[0] for r in runs)
            steady = min(r[1] for r in runs)
            sim, out = runs[0][2], runs[0][3]
            o = min(orbits, key=lambda r: r[0])
            eps = {b: float(out[:, sim_out(f"bearing.{b}.eccentricity_ratio")].max()) for b in JOURNALS}
            print(f"{law:7s} {cache:6s} library, periodic, trajectory(), fresh simulator: {wall:7.4f} s per simulated s "
                  f"(target <= 0.03); the orbit alone {o[0] * 1e3:7.1f} ms ({o[1].iterations} Newton iterations, "
                  f"{getattr(o[1], 'tables', 1)} tables); the next simulated s {steady:7.4f} s; "
                  f"fallbacks to Radau {sim.periodic_solver._fallbacks}; max eps " + ", ".join(f"{b} {e:.3f}" for b, e in eps.items()))
            if law == "linear":
                break  # (no film: nothing stored)
    for law in args.laws:
        w = min(library(law, 0.1, solver="radau")[0] for _ in range(1)) / 0.1
        print(f"{law:7s} library, adaptive Radau (0.1 s): {w:7.3f} s per simulated s")
    if args.no_fmu:
        return 0
    from bench_speed import fmu_run

    from compressor_dynamics_harness.build import build_one

    fmu = build_one("CompressorDynamics", tempfile.mkdtemp(prefix="bench_film_"))
    print("FMU: the user's orbit cache (the FMU's own: an instance takes a film orbit an earlier one stored; the "
          "first run below computes it)")
    for law in args.laws:
        laws = {f"bearing.{b}.law": law for b in JOURNALS}
        runs = []
        for _ in range(args.repeat + 1):
            wall, rows, t_init = fmu_run(fmu, 1.0, H, port=False, **{"solver.method": "periodic"}, **laws)
            runs.append((wall, t_init, fmu_run.second_half_per_step))
        first = runs[0]
        wall, t_init, per_step = min(runs[1:])
        print(f"{law:7s} FMU, internal cycle, {H:g} s steps, periodic solver, fresh instance: {wall:7.4f} s per "
              f"simulated s (target <= 0.05; {wall + t_init:.4f} s with instantiation + initialisation); "
              f"second half {per_step * 1e6:.1f} us per step; the first instance {first[0]:.4f} s")
    return 0


def sim_out(name):
    from compressor_dynamics.simulation import OUT

    return OUT[name]


if __name__ == "__main__":
    sys.exit(main())
