"""Validate the built FMUs (``compressor-fmu validate``).

For every ``*.fmu`` of a folder: ``fmpy validate`` (fmpy.validation.validate_fmu: the
modelDescription against the FMI 2.0 schema and rules), then a short run under libcosim
(libcosimpy) with the FMU's default start values. The libcosim run happens in a child
process: libcosim aborts the whole process when an FMU reports a fatal error during
initialisation.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from .fmu_build import REPO

# the child: run_with_libcosim for N steps of the default experiment's step size
_CHILD = r"""
import json, sys
from fmpy import read_model_description
fmu, steps = sys.argv[1], int(sys.argv[2])
de = read_model_description(fmu).defaultExperiment
h = float(de.stepSize) if de is not None and de.stepSize else 1e-3
from compressor_dynamics_harness.cosim_libcosim import run_with_libcosim
import numpy as np
res = run_with_libcosim(fmu, h, steps * h, {})
bad = [k for k, v in res.items() if not np.all(np.isfinite(v))]
print(json.dumps({"samples": int(len(res["time"])), "stop": float(res["time"][-1]),
                  "outputs": len(res) - 1, "non_finite": bad}))
"""


@dataclass
class FmuCheck:
    fmu: Path
    problems: list = field(default_factory=list)  # fmpy validate
    cosim_ok: Optional[bool] = None  # None: skipped
    cosim_message: str = ""

    @property
    def ok(self) -> bool:
        return not self.problems and self.cosim_ok is not False


def libcosim_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("libcosimpy") is not None


def libcosim_run(fmu: Path, steps: int = 20, timeout: float = 300.0) -> tuple[bool, str]:
    """Run ``fmu`` for ``steps`` steps under libcosim in a child process: (ok, message)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    try:
        r = subprocess.run([sys.executable, "-c", _CHILD, str(fmu), str(int(steps))], capture_output=True,
                           text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return False, f"no result within {timeout:g} s"
    if r.returncode != 0:
        lines = [ln for ln in (r.stderr or r.stdout).strip().splitlines() if ln.strip()]
        how = f"exit code {r.returncode}" if r.returncode > 0 else f"killed by signal {-r.returncode}"
        return False, f"{how}: {lines[-1] if lines else 'no message'}"
    try:
        info = json.loads(r.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        return False, f"unexpected output: {r.stdout.strip()[-200:]!r}"
    if info["non_finite"]:
        return False, f"non-finite outputs: {', '.join(info['non_finite'][:3])}"
    return True, f"{info['samples']} steps to t = {info['stop']:g} s, {info['outputs']} outputs finite"


def validate_fmus(folder="build", steps: int = 20, cosim: bool = True, log=None) -> list[FmuCheck]:
    """Check every ``*.fmu`` in ``folder``; ``log(str)`` receives one line per result."""
    from fmpy.validation import validate_fmu

    fmus = sorted(Path(folder).glob("*.fmu"))
    if not fmus:
        raise FileNotFoundError(f"no FMU in {folder} (build them first: compressor-fmu build)")
    checks = []
    run_cosim = cosim and libcosim_available()
    for fmu in fmus:
        c = FmuCheck(fmu, problems=list(validate_fmu(str(fmu))))
        if log:
            log(f"{fmu.name}: fmpy validate: " + ("OK" if not c.problems else f"{len(c.problems)} problem(s)"))
            for p in c.problems:
                log(f"  {p}")
        if run_cosim:
            c.cosim_ok, c.cosim_message = libcosim_run(fmu, steps)
            if log:
                log(f"{fmu.name}: libcosim run: {'OK' if c.cosim_ok else 'FAILED'} ({c.cosim_message})")
        elif log:
            c.cosim_message = ("skipped (--no-libcosim)" if not cosim else
                               "skipped: libcosimpy is not installed (pip install -e '.[test]')")
            log(f"{fmu.name}: libcosim run: {c.cosim_message}")
        checks.append(c)
    return checks
