"""``python -m compressor_dynamics``: the paper's Table 3, pinned and flexible, from the library.

The product's main job is ``compressor-fmu run`` (through the FMU); this is the library's
own check, with no FMI layer in between.
"""

from __future__ import annotations

import argparse
import sys

from . import parameters, steady


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m compressor_dynamics", description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default=parameters.DEFAULT_PRESET, help=f"one of {', '.join(parameters.PRESETS)}")
    ap.add_argument("--params", help="parameter file (.json or .toml) on top of the preset")
    args = ap.parse_args(argv)
    try:
        p = parameters.load(args.params, base=args.preset) if args.params else parameters.preset(args.preset)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    runs = {m: steady.run_periodic(p, m, "speed") for m in ("pinned", "flexible")}
    print(f"RMS bearing loads [N] at {p.speed * 60 / 6.283185307179586:.0f} rpm, preset {args.preset}")
    print(f"{'bearing':<14}{'paper pinned':>13}{'pinned':>9}{'paper flex':>12}{'flexible':>10}")
    for b in parameters.BEARINGS:
        print(
            f"{b:<14}{steady.PAPER_TABLE3['pinned'][b]:>13.1f}{runs['pinned'].summary['rms_load_N'][b]:>9.1f}"
            f"{steady.PAPER_TABLE3['flexible'][b]:>12.1f}{runs['flexible'].summary['rms_load_N'][b]:>10.1f}"
        )
    for m, r in runs.items():
        t = r.summary["torque_Nm"]
        print(f"{m}: torque mean {t['mean']:.4f} N m (min {t['min']:.3f}, max {t['max']:.3f}); {r.cycles_used} cycles, {r.wall_time_s:.1f} s")
        for w in r.summary["warnings"]:
            print(f"  warning: {w}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
