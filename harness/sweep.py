"""Parameter sweeps of the CompressorDynamics FMU on Dask (``compressor-fmu sweep SPEC``).

* :func:`load_spec` -- read and validate a SPEC (TOML, docs/sweep.md) against the FMU's
  modelDescription; every error names the key (nearest FMU parameter name suggested);
* :func:`plan` -- the points of a spec (grid, explicit points, random, Latin hypercube),
  each keyed by a hash of its parameter values;
* :func:`run_point` -- one point on a worker: :func:`harness.run.run_model` to the periodic
  steady state, :func:`harness.run.model_summary` of it; a failure is a record, not an
  exception;
* :func:`run_sweep` -- the points not yet done, on a Dask cluster (a LocalCluster of one
  single-threaded worker process per core, or an existing scheduler), each result written
  to ``OUT/points/KEY.json`` as it arrives and appended to ``OUT/results.csv``; then the
  table rewritten in point order and the plots drawn.

Each worker process receives the FMU once (a worker plugin writes it to the worker's local
directory); :class:`harness.fmu.FmuInstance` extracts it once per process and every point
instantiates it afresh (cheap next to a run: docs/sweep.md) -- pythonfmu runs the model
inside the worker process.
"""
from __future__ import annotations

import contextlib
import csv
import fnmatch
import hashlib
import itertools
import json
import logging
import math
import os
import re
import socket
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np
from distributed.diagnostics.plugin import WorkerPlugin

from compressor_dynamics import parameters, steady
from compressor_dynamics.simulation import OUTPUT_NAMES

from . import run as hrun
from .fmu import RunError
from .options import MAX_CYCLES, TOL
from .results import atomic_write

METHODS = ("grid", "points", "random", "lhs")
SECTIONS = {"sweep": "run settings", "fixed": "fixed parameter overrides", "vary": "what to vary"}
SWEEP_KEYS = ("name", "model", "preset", "params_file", "figures", "cycles", "max_cycles", "tol", "step")
VARY_KEYS = ("method", "parameters", "points", "samples", "seed")
RANGE_KEYS = ("min", "max", "num", "scale")
SCALES = ("linear", "log")
RPM = "rpm"  # pseudo-parameter: nominal_speed in revolutions per minute
DEFAULT_FIGURES = ("rms_load_N.*", "torque_Nm.mean")
MAX_POINTS = 1_000_000
# columns of results.csv after the parameters and the figures
STATUS_COLUMNS = ("status", "error", "converged", "cycles_used", "warnings", "wall_time_s", "worker")
NOT_SETTABLE = {
    "model": "set [sweep] model instead",
    "drive": "a sweep runs the speed drive (the nominal speed is imposed)",
}


class SpecError(RunError):
    """The sweep specification is invalid; the message names the file and the key."""


# ---------------------------------------------------------------------- the spec
@dataclass
class Axis:
    """One varied parameter: explicit ``values`` or a range ``lo``..``hi``."""

    name: str
    values: Optional[list] = None  # a list (grid / choices), or None for a range
    lo: Optional[float] = None
    hi: Optional[float] = None
    num: Optional[int] = None  # grid ranges only
    scale: str = "linear"

    def grid_values(self) -> list:
        if self.values is not None:
            return list(self.values)
        if self.num == 1:
            return [self.lo]
        v = (np.geomspace(self.lo, self.hi, self.num) if self.scale == "log"
             else np.linspace(self.lo, self.hi, self.num))
        return [float(x) for x in v]

    def sample(self, u: float):
        """The value at the unit coordinate ``u`` in [0, 1)."""
        if self.values is not None:
            return self.values[min(int(u * len(self.values)), len(self.values) - 1)]
        if self.scale == "log":
            return float(math.exp(math.log(self.lo) + u * (math.log(self.hi) - math.log(self.lo))))
        return float(self.lo + u * (self.hi - self.lo))


@dataclass
class Spec:
    """A validated sweep specification (docs/sweep.md)."""

    path: Path
    name: str
    model: str
    preset: str
    params_file: Optional[Path]
    fixed: dict  # name -> value (FMU names, plus "rpm")
    method: str
    axes: list  # [Axis] (grid / random / lhs)
    points: list  # [dict] (method = points)
    samples: Optional[int]
    seed: int
    figures: list  # resolved figure paths
    cycles: Optional[int]
    max_cycles: int
    tol: float
    step: Optional[float]
    raw: dict = field(default_factory=dict)

    @property
    def varied(self) -> list:
        """The varied parameter names, in spec order."""
        return [a.name for a in self.axes] if self.method != "points" else list(self.points[0])


def _flatten(table: dict, prefix: str = "", stop=None) -> dict:
    """Nested TOML tables -> dotted names (``[fixed.bearing.primary] clearance = 1`` is
    ``bearing.primary.clearance``); ``stop(dict)`` True keeps a dict as a value."""
    out = {}
    for k, v in table.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict) and not (stop and stop(v)):
            out.update(_flatten(v, name + ".", stop))
        else:
            out[name] = v
    return out


def _nearest(name: str, names) -> str:
    import difflib

    close = difflib.get_close_matches(name, list(names), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _unknown_keys(where: str, table: dict, allowed) -> None:
    for k in table:
        if k not in allowed:
            raise SpecError(f"{where}: unknown key {k!r}{_nearest(k, allowed)}; "
                            f"allowed: {', '.join(allowed)}")


def _is_range(v) -> bool:
    return isinstance(v, dict) and bool(v) and set(v) <= set(RANGE_KEYS) and "min" in v


def _number(where: str, v, *, positive=False, integer=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
        raise SpecError(f"{where}: expected {'an integer' if integer else 'a number'}, got {v!r}")
    if not math.isfinite(v):
        raise SpecError(f"{where}: the value must be finite, got {v!r}")
    if positive and v <= 0:
        raise SpecError(f"{where}: must be > 0, got {v!r}")
    return v


class _Checker:
    """Checks parameter names and value types against the FMU's modelDescription."""

    def __init__(self, md, where: str):
        self.known = hrun.fmu_parameters(md)
        self.where = where

    def name(self, section: str, name: str) -> None:
        w = f"{self.where}: [{section}] {name!r}"
        if name in NOT_SETTABLE:
            raise SpecError(f"{w}: {NOT_SETTABLE[name]}")
        if name == RPM or name in self.known:
            return
        hint = _nearest(name, [*self.known, RPM])
        if not hint and name in hrun.LIB_TO_FMI:
            hint = f" (the FMU calls it {hrun.LIB_TO_FMI[name]!r}, or use {RPM!r})"
        raise SpecError(f"{w}: unknown FMU parameter{hint}")

    def value(self, section: str, name: str, v):
        w = f"{self.where}: [{section}] {name}"
        var_type = "Real" if name == RPM else self.known[name].type
        if var_type == "Real":
            _number(w, v, positive=(name == RPM))
            return float(v)
        if var_type == "Integer":
            return _number(w, v, integer=True)
        if var_type == "Boolean":
            if not isinstance(v, bool):
                raise SpecError(f"{w}: expected true or false, got {v!r}")
            return v
        if not isinstance(v, str):
            raise SpecError(f"{w}: {name} is a String parameter, got {v!r}")
        if name == "pressure_source" and v == "input":
            raise SpecError(f"{w}: pressure_source = 'input' needs a gas model feeding the pressure "
                            "input; a sweep supports 'cycle' and 'table'")
        if name == "pressure_table" and v:
            path = (self.base / v) if not Path(v).is_absolute() else Path(v)
            if not path.is_file():
                raise SpecError(f"{w}: no such file {str(path)!r}")
            return str(path.resolve())
        return v

    base = Path(".")


def figure_paths(model: str) -> list:
    """Every numeric figure of a run's summary (docs/harness.md, summary.json MODEL entry),
    as dotted paths, from the harness's own summary of a dummy run."""
    n = len(OUTPUT_NAMES)
    s = steady.summarize(np.ones((4, n)), model)
    dummy = hrun.ModelRun(model=model, drive="speed", rpm=0.0, step_s=0.0, samples_per_cycle=4,
                          cycles_used=1, converged=True, summary=s, last_time=np.zeros(4),
                          last_outputs=np.ones((4, n)), wall_time_s=0.0, simulated_time_s=0.0)
    flat = _flatten(hrun.model_summary(dummy))
    return [k for k, v in flat.items() if isinstance(v, (int, float)) and not isinstance(v, str)]


def _figures(where: str, items, model: str) -> list:
    allowed = figure_paths(model)
    if isinstance(items, str) or not isinstance(items, list) or not items:
        raise SpecError(f"{where}: expected a non-empty list of summary paths, e.g. "
                        f"[\"rms_load_N.primary\", \"torque_Nm.mean\"]")
    out = []
    for f in items:
        if not isinstance(f, str):
            raise SpecError(f"{where}: {f!r} is not a string")
        hits = [a for a in allowed if fnmatch.fnmatchcase(a, f)]
        if not hits:
            other = "flexible" if model == "pinned" else "pinned"
            if any(fnmatch.fnmatchcase(a, f) for a in figure_paths(other)):
                raise SpecError(f"{where}: {f!r} exists only for model = {other!r}")
            raise SpecError(f"{where}: {f!r} is not a figure of the summary{_nearest(f, allowed)}; "
                            f"e.g. {', '.join(allowed[:3])}, ... (docs/harness.md, summary.json)")
        out += [h for h in hits if h not in out]
    return out


def load_spec(path, md) -> Spec:
    """Read and validate a sweep SPEC (TOML) against the FMU's modelDescription ``md``.

    Raises :class:`SpecError` (a :class:`~harness.run.RunError`) naming the key.
    """
    import tomllib

    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise SpecError(f"{path}: cannot read the spec ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from None
    w = str(path)
    _unknown_keys(w, raw, SECTIONS)
    for s in raw:
        if not isinstance(raw[s], dict):
            raise SpecError(f"{w}: [{s}] must be a table")
    sw, fixed_raw, vary = raw.get("sweep", {}), raw.get("fixed", {}), raw.get("vary")
    _unknown_keys(f"{w}: [sweep]", sw, SWEEP_KEYS)
    if vary is None:
        raise SpecError(f"{w}: missing [vary] (what to vary: method and parameters or points)")
    _unknown_keys(f"{w}: [vary]", vary, VARY_KEYS)

    model = sw.get("model", "pinned")
    if model not in hrun.MODELS:
        raise SpecError(f"{w}: [sweep] model: expected one of {', '.join(hrun.MODELS)}, got {model!r}"
                        f"{_nearest(str(model), hrun.MODELS)}")
    preset = sw.get("preset", parameters.DEFAULT_PRESET)
    if preset not in parameters.PRESETS:
        raise SpecError(f"{w}: [sweep] preset: unknown preset {preset!r}{_nearest(str(preset), parameters.PRESETS)}; "
                        f"known: {', '.join(parameters.PRESETS)}")
    params_file = None
    if "params_file" in sw:
        params_file = (path.parent / str(sw["params_file"])).resolve()
        if not params_file.is_file():
            raise SpecError(f"{w}: [sweep] params_file: no such file {str(params_file)!r}")
    cycles = sw.get("cycles")
    if cycles is not None:
        _number(f"{w}: [sweep] cycles", cycles, positive=True, integer=True)
    max_cycles = _number(f"{w}: [sweep] max_cycles", sw.get("max_cycles", MAX_CYCLES),
                         positive=True, integer=True)
    tol = float(_number(f"{w}: [sweep] tol", sw.get("tol", TOL), positive=True))
    step = sw.get("step")
    if step is not None:
        step = float(_number(f"{w}: [sweep] step", step, positive=True))
    name = sw.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise SpecError(f"{w}: [sweep] name: expected a non-empty string")

    chk = _Checker(md, w)
    chk.base = path.parent
    fixed = {}
    for k, v in _flatten(fixed_raw).items():
        chk.name("fixed", k)
        fixed[k] = chk.value("fixed", k, v)

    method = vary.get("method", "grid" if "parameters" in vary else "points" if "points" in vary else None)
    if method not in METHODS:
        raise SpecError(f"{w}: [vary] method: expected one of {', '.join(METHODS)}, got {method!r}"
                        f"{_nearest(str(method), METHODS)}")
    axes, points, samples, seed = [], [], None, 0
    if method == "points":
        for k in ("parameters", "samples", "seed"):
            if k in vary:
                raise SpecError(f"{w}: [vary] {k}: not used with method = 'points' (give [[vary.points]])")
        pts = vary.get("points")
        if not isinstance(pts, list) or not pts or not all(isinstance(p, dict) for p in pts):
            raise SpecError(f"{w}: [vary] points: expected a non-empty array of tables, "
                            "e.g. [[vary.points]] with one NAME = VALUE per parameter")
        names = None
        for i, p in enumerate(pts):
            flat = _flatten(p)
            if not flat:
                raise SpecError(f"{w}: [vary] points[{i}]: empty point")
            if names is None:
                names = list(flat)
            elif set(flat) != set(names):
                diff = sorted(set(flat) ^ set(names))
                raise SpecError(f"{w}: [vary] points[{i}]: sets {sorted(flat)}, points[0] sets {names}: "
                                f"every point must set the same parameters (differs: {', '.join(diff)})")
            point = {}
            for k in names:
                chk.name(f"vary.points[{i}]", k)
                point[k] = chk.value(f"vary.points[{i}]", k, flat[k])
            points.append(point)
    else:
        if "points" in vary:
            raise SpecError(f"{w}: [vary] points: only with method = 'points'")
        table = vary.get("parameters")
        if not isinstance(table, dict) or not table:
            raise SpecError(f"{w}: [vary.parameters]: expected a table of NAME = [values] or "
                            "NAME = {min = ..., max = ...}")
        sampling = method in ("random", "lhs")
        if sampling:
            samples = _number(f"{w}: [vary] samples", vary.get("samples", "(missing)"), positive=True, integer=True)
            seed = _number(f"{w}: [vary] seed", vary.get("seed", 0), integer=True)
        else:
            for k in ("samples", "seed"):
                if k in vary:
                    raise SpecError(f"{w}: [vary] {k}: only with method = 'random' or 'lhs'")
        for k, v in _flatten(table, stop=_is_range).items():
            chk.name("vary.parameters", k)
            where = f"{w}: [vary.parameters] {k}"
            if isinstance(v, list):
                if not v:
                    raise SpecError(f"{where}: empty list of values")
                axes.append(Axis(k, values=[chk.value("vary.parameters", k, x) for x in v]))
            elif isinstance(v, dict):
                _unknown_keys(where, v, RANGE_KEYS)
                if "max" not in v:
                    raise SpecError(f"{where}: a range needs min and max")
                lo = chk.value("vary.parameters", k, v["min"])
                hi = chk.value("vary.parameters", k, v["max"])
                if not isinstance(lo, float):
                    raise SpecError(f"{where}: a range needs a Real parameter; give a list of values")
                if hi < lo:
                    raise SpecError(f"{where}: max {hi!r} < min {lo!r}")
                scale = v.get("scale", "linear")
                if scale not in SCALES:
                    raise SpecError(f"{where}: scale: expected one of {', '.join(SCALES)}, got {scale!r}")
                if scale == "log" and lo <= 0:
                    raise SpecError(f"{where}: scale = 'log' needs min > 0")
                num = None
                if sampling:
                    if "num" in v:
                        raise SpecError(f"{where}: num: not used with method = {method!r} ([vary] samples sets the count)")
                else:
                    if "num" not in v:
                        raise SpecError(f"{where}: a grid range needs num (the number of values, min and max included)")
                    num = _number(f"{where}: num", v["num"], positive=True, integer=True)
                axes.append(Axis(k, lo=lo, hi=hi, num=num, scale=scale))
            else:
                raise SpecError(f"{where}: expected a list of values or a range {{min = ..., max = ...}}, got {v!r}")
    varied = [a.name for a in axes] if axes else list(points[0])
    both = [k for k in varied if k in fixed]
    if both:
        raise SpecError(f"{w}: {both[0]!r} is both in [fixed] and varied")
    speeds = [k for k in (*fixed, *varied) if k in (RPM, "nominal_speed")]
    if len(speeds) > 1:
        raise SpecError(f"{w}: give the speed once: either {RPM!r} [rpm] or 'nominal_speed' [rad/s]")
    figures = _figures(f"{w}: [sweep] figures", sw.get("figures", list(DEFAULT_FIGURES)), model)
    clash = [f for f in figures if f in varied]
    if clash:
        raise SpecError(f"{w}: [sweep] figures: {clash[0]!r} is also a varied parameter (column names clash)")
    spec = Spec(path=path, name=name, model=model, preset=preset, params_file=params_file, fixed=fixed,
                method=method, axes=axes, points=points, samples=samples, seed=seed, figures=figures,
                cycles=cycles, max_cycles=max_cycles, tol=tol, step=step, raw=raw)
    n = count_points(spec)
    if n > MAX_POINTS:
        raise SpecError(f"{w}: [vary] {n} points (more than {MAX_POINTS}); reduce the grid")
    return spec


# ---------------------------------------------------------------------- the points
def count_points(spec: Spec) -> int:
    if spec.method == "points":
        return len(spec.points)
    if spec.method == "grid":
        return math.prod(len(a.grid_values()) for a in spec.axes)
    return spec.samples


def point_key(values: dict) -> str:
    """The key of a point: a hash of its parameter values (names and values, order-free)."""
    text = json.dumps(values, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Point:
    index: int
    key: str
    values: dict  # varied name -> value


def plan(spec: Spec) -> list:
    """The points of a spec, in order. Random and Latin-hypercube samples are a function of
    the seed (numpy default_rng), so a rerun of the same spec has the same points and keys."""
    if spec.method == "points":
        rows = [dict(p) for p in spec.points]
    elif spec.method == "grid":
        names = [a.name for a in spec.axes]
        rows = [dict(zip(names, combo)) for combo in itertools.product(*(a.grid_values() for a in spec.axes))]
    else:
        rng = np.random.default_rng(spec.seed)
        n, d = spec.samples, len(spec.axes)
        if spec.method == "random":
            u = rng.random((n, d))
        else:  # Latin hypercube: one sample in each of n equal strata per dimension
            u = np.empty((n, d))
            for j in range(d):
                u[:, j] = (rng.permutation(n) + rng.random(n)) / n
        rows = [{a.name: a.sample(float(u[i, j])) for j, a in enumerate(spec.axes)} for i in range(n)]
    points, seen = [], {}
    for i, r in enumerate(rows):
        key = point_key(r)
        if key in seen:
            raise SpecError(f"{spec.path}: [vary] point {i} repeats point {seen[key]} ({r})")
        seen[key] = i
        points.append(Point(i, key, r))
    return points


def _settings(values: dict) -> tuple[list, Optional[float]]:
    """(name, text) settings for :func:`harness.run.start_values`, and the rpm."""
    out, rpm = [], None
    for k, v in values.items():
        if k == RPM:
            rpm = float(v)
        elif isinstance(v, bool):
            out.append((k, "true" if v else "false"))
        elif isinstance(v, float):
            out.append((k, repr(v)))
        else:
            out.append((k, str(v)))
    return out, rpm


def point_values(spec: Spec, md, point: Point) -> dict:
    """FMU start values of a point: preset < params_file < [fixed] < the point's values,
    through :func:`harness.run.start_values` (the harness's one definition)."""
    settings, rpm = _settings({**spec.fixed, **point.values})
    try:
        return hrun.start_values(md, spec.preset, spec.params_file, settings, rpm)
    except RunError as exc:
        raise SpecError(f"{spec.path}: point {point.index} {point.values}: {exc}") from None


def fingerprint(spec: Spec, md, solver: Optional[str] = None) -> str:
    """Hash of everything but the varied values and the figures: results with another
    fingerprint are not the same sweep (they cannot be resumed). ``solver``: the command's
    --solver (None: not given, the spec's or the FMU's solver.method)."""
    pf = spec.params_file
    d = {
        "model": spec.model, "preset": spec.preset, "fixed": spec.fixed,
        "params_file": [str(pf), hashlib.sha256(pf.read_bytes()).hexdigest()] if pf else None,
        "cycles": spec.cycles, "max_cycles": spec.max_cycles, "tol": spec.tol, "step": spec.step,
        "varied": sorted(spec.varied),
        **({"solver": solver} if solver is not None else {}),
    }
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


# ---------------------------------------------------------------------- on a worker
_WORKER_FMUS: dict = {}  # FMU digest -> local path, in a worker process
_RUN_LOCK = threading.Lock()  # one FMU run at a time per process (pythonfmu: in-process, stderr)


class FmuPlugin(WorkerPlugin):
    """Dask worker plugin: writes the FMU (bytes) once into each worker's local directory,
    also on workers that join later. Works on a remote cluster without a shared filesystem."""

    def __init__(self, data: bytes, filename: str):
        self.data = data
        self.digest = hashlib.sha256(data).hexdigest()[:16]
        self.filename = filename
        self.name = f"compressor-fmu-{self.digest}"

    def setup(self, worker):
        folder = Path(worker.local_directory) / "compressor-fmu" / self.digest
        target = folder / self.filename
        if not target.is_file():  # same digest, same file: keep its mtime (FmuInstance's extract cache)
            folder.mkdir(parents=True, exist_ok=True)
            atomic_write(target, self.data)
        _WORKER_FMUS[self.digest] = target

    def teardown(self, worker):
        _WORKER_FMUS.pop(self.digest, None)


def worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def run_point(task: dict) -> dict:
    """Run one point (on a worker). Returns a record; a point the FMU rejects (or any
    other exception) is a record with status ``failed`` and the error."""
    t0, c0 = time.perf_counter(), time.process_time()
    rec = {"index": task["index"], "key": task["key"], "values": task["values"], "status": "failed",
           "error": "", "summary": None, "worker": worker_id()}
    fmu = _WORKER_FMUS.get(task["fmu_digest"]) or Path(task["fmu_path"])
    with _RUN_LOCK, hrun.quiet_stderr():
        try:
            if not Path(fmu).is_file():
                raise RunError(f"the FMU is not available on worker {worker_id()} ({fmu})")
            r = hrun.run_model(fmu, task["model"], task["start_values"], step=task["step"],
                               cycles=task["cycles"], max_cycles=task["max_cycles"], tol=task["tol"])
            rec["summary"] = hrun.model_summary(r)
            rec["status"] = "ok"
        except RunError as exc:
            rec["error"] = str(exc)
        except Exception as exc:  # noqa: BLE001 -- recorded, the sweep goes on
            rec["error"] = f"{type(exc).__name__}: {exc}"
    rec["wall_time_s"] = time.perf_counter() - t0
    rec["cpu_time_s"] = time.process_time() - c0  # the worker process's CPU time (all its threads)
    return rec


# ---------------------------------------------------------------------- results
def figure_value(summary: Optional[dict], path: str):
    node = summary
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def csv_columns(spec: Spec) -> list:
    return ["point", "key", *spec.varied, *spec.figures, *STATUS_COLUMNS]


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def csv_row(spec: Spec, rec: dict) -> list:
    s = rec.get("summary")
    row = [rec["index"], rec["key"], *(rec["values"].get(k) for k in spec.varied),
           *(figure_value(s, f) for f in spec.figures),
           rec["status"], rec.get("error", ""),
           None if s is None else s.get("converged"), None if s is None else s.get("cycles_used"),
           " | ".join(s.get("warnings", [])) if s else "", round(rec.get("wall_time_s", 0.0), 4),
           rec.get("worker", "")]
    return [_fmt(v) for v in row]


def write_table(spec: Spec, path: Path, records: list) -> None:
    """results.csv of ``records`` in point order (atomic)."""
    import io

    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(csv_columns(spec))
    for rec in sorted(records, key=lambda r: r["index"]):
        w.writerow(csv_row(spec, rec))
    atomic_write(path, buf.getvalue())


class SweepFolder:
    """The output folder of a sweep: sweep.json, points/KEY.json (one per finished point,
    written atomically as it arrives), results.csv, plots/. Resumable by design (not
    replaced as a whole): a rerun keeps the finished points."""

    def __init__(self, out, spec: Spec, fp: str, fresh: bool = False):
        self.out = Path(out).expanduser()
        self.points = self.out / "points"
        meta = self.out / "sweep.json"
        if self.out.exists() and not self.out.is_dir():
            raise RunError(f"--out {self.out}: exists and is not a folder")
        if self.out.is_dir() and any(self.out.iterdir()) and not meta.is_file():
            raise RunError(f"--out {self.out}: refusing to use a folder that is not a sweep result "
                           "(no sweep.json); choose another --out")
        if meta.is_file() and not fresh:
            try:
                old = json.loads(meta.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                old = {}
            if old.get("fingerprint") != fp:
                changed = [k for k in ("model", "preset", "params_file", "fixed", "cycles", "max_cycles",
                                       "tol", "step", "varied") if old.get("spec", {}).get(k) != _spec_meta(spec)[k]]
                raise RunError(f"--out {self.out}: holds a sweep with other settings "
                               f"({', '.join(changed) or 'fingerprint'} differ); rerun with --fresh to discard "
                               "its points, or choose another --out")
        if fresh and self.points.is_dir():
            import shutil

            shutil.rmtree(self.points)
        try:
            self.points.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RunError(f"--out {self.out}: cannot write there ({exc.strerror or exc})") from None

    def done(self) -> dict:
        """Finished points: key -> record (unreadable files are ignored: those points rerun)."""
        out = {}
        for f in self.points.glob("*.json"):
            try:
                rec = json.loads(f.read_text(encoding="utf-8"))
                out[rec["key"]] = rec
            except (OSError, ValueError, KeyError, TypeError):
                continue
        return out

    def save(self, rec: dict) -> None:
        atomic_write(self.points / f"{rec['key']}.json", json.dumps(rec, indent=1) + "\n")


def _spec_meta(spec: Spec) -> dict:
    return {"name": spec.name, "model": spec.model, "preset": spec.preset,
            "params_file": str(spec.params_file) if spec.params_file else None, "fixed": spec.fixed,
            "method": spec.method, "varied": spec.varied, "figures": spec.figures, "cycles": spec.cycles,
            "max_cycles": spec.max_cycles, "tol": spec.tol, "step": spec.step}


# ---------------------------------------------------------------------- the cluster
@contextlib.contextmanager
def dask_client(scheduler: Optional[str] = None, workers: Optional[int] = None, timeout: float = 60.0):
    """A distributed Client: on ``scheduler`` (an address; waits for ``workers`` workers if
    given), else on a new LocalCluster of ``workers`` (default: one per core) single-threaded
    worker processes, closed on exit."""
    from distributed import Client, LocalCluster

    if workers is not None and workers < 1:
        raise RunError(f"--workers {workers}: at least one worker is needed")
    if scheduler:
        try:
            client = Client(scheduler, timeout=timeout)
        except (OSError, TimeoutError) as exc:
            raise RunError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        try:
            try:
                client.wait_for_workers(workers or 1, timeout=timeout)
            except TimeoutError:
                raise RunError(f"--scheduler {scheduler}: fewer than {workers or 1} worker(s) connected "
                               f"within {timeout:g} s") from None
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=logging.ERROR)
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


# ---------------------------------------------------------------------- the sweep
@dataclass
class SweepResult:
    out: Path
    total: int
    skipped: int  # already done before this run
    ran: int  # finished in this run
    ok: int  # over the whole plan (done points)
    failed: int
    missing: int  # not done (interrupted)
    interrupted: bool
    wall_time_s: float  # this run, cluster start-up included
    compute_s: float = 0.0  # first submission to last result
    plots: list = field(default_factory=list)
    workers: int = 0
    records: list = field(default_factory=list)  # the records of the points run now


def prepare(spec_path, fmu=None, build_dir="build", solver: Optional[str] = None):
    """(fmu, md, spec, points, {key: start values}): the FMU (built if ``fmu`` is None), the
    validated spec and its points; every point's start values are checked before any runs.
    ``solver``: the FMU's solver.method for every point (over the spec's; None: the spec's or
    the FMU's default, auto)."""
    from fmpy import read_model_description

    if fmu is None:
        from .build import build_all

        try:
            (fmu,) = [f for f in build_all(build_dir) if f.stem == "CompressorDynamics"]
        except (RuntimeError, OSError, ValueError) as exc:
            raise RunError(f"building the FMU failed: {exc}") from None
    fmu = Path(fmu).resolve()
    if not fmu.is_file():
        raise RunError(f"--fmu {fmu}: no such file")
    md = read_model_description(str(fmu))
    spec = load_spec(spec_path, md)
    points = plan(spec)
    if solver is not None and solver not in hrun.SOLVERS:
        raise RunError(f"--solver {solver!r}: must be one of {', '.join(hrun.SOLVERS)}")
    values = {p.key: point_values(spec, md, p) for p in points}
    if solver is not None:
        for v in values.values():
            v["solver.method"] = solver
    return fmu, md, spec, points, values


def dry_run_text(spec_path, fmu=None, build_dir="build", limit: int = 20, solver: Optional[str] = None) -> str:
    """What ``sweep --dry-run`` prints: the validated spec and its first points."""
    _, md, spec, points, _ = prepare(spec_path, fmu, build_dir, solver)
    lines = [f"{spec.path}: valid; {len(points)} points ({spec.method}, model {spec.model}, preset {spec.preset})",
             f"fixed: {spec.fixed or '-'}", f"figures: {', '.join(spec.figures)}",
             "point  key               " + "  ".join(spec.varied)]
    for p in points[:limit]:
        lines.append(f"{p.index:>5}  {p.key}  " + "  ".join(_short(p.values[k]) for k in spec.varied))
    if len(points) > limit:
        lines.append(f"... ({len(points) - limit} more)")
    return "\n".join(lines)


def run_sweep(spec_path, out=None, *, fmu=None, build_dir="build", scheduler=None, workers=None,
              client=None, fresh=False, retry_failed=False, plots=True, progress=True,
              log: Optional[Callable[[str], None]] = None, solver: Optional[str] = None) -> SweepResult:
    """Run the sweep of ``spec_path`` into ``out`` (default ``sweep_<spec stem>``).

    ``client``: an existing distributed Client (else one from :func:`dask_client`).
    Finished points in ``out`` (same spec fingerprint) are not rerun; failed ones only with
    ``retry_failed``. Interrupted (KeyboardInterrupt): the finished points are kept, the
    table is written, and the result says ``interrupted``.
    """
    log = log or (lambda m: None)
    fmu, md, spec, points, tasks_values = prepare(spec_path, fmu, build_dir, solver)
    fp = fingerprint(spec, md, solver)
    folder = SweepFolder(out if out is not None else Path(f"sweep_{Path(spec_path).stem}"), spec, fp, fresh)
    meta = {"fingerprint": fp, "spec_file": str(Path(spec_path).resolve()), "spec": _spec_meta(spec),
            "fmu": str(fmu), "guid": md.guid, "points": len(points), "columns": csv_columns(spec)}
    atomic_write(folder.out / "sweep.json", json.dumps(meta, indent=2) + "\n")

    keys = {p.key for p in points}
    done = {k: r for k, r in folder.done().items() if k in keys}
    if retry_failed:
        done = {k: r for k, r in done.items() if r.get("status") == "ok"}
    other_guid = sum(1 for r in done.values() if r.get("guid") not in (None, md.guid))
    if other_guid:
        log(f"note: {other_guid} finished point(s) were run with another build of the FMU (guid differs)")
    todo = [p for p in points if p.key not in done]
    log(f"{spec.name}: {len(points)} points ({spec.method}, {spec.model}); "
        f"{len(done)} already done, running {len(todo)}")
    table = folder.out / "results.csv"
    records = dict(done)
    write_table(spec, table, list(records.values()))
    t0 = time.perf_counter()
    interrupted = False
    n_workers = 0
    compute = 0.0
    if todo:
        data = fmu.read_bytes()
        plugin = FmuPlugin(data, fmu.name)
        ctx = contextlib.nullcontext(client) if client is not None else dask_client(scheduler, workers)
        with ctx as cl, open(table, "a", newline="", encoding="utf-8") as fh:
            from distributed import as_completed

            n_workers = len(cl.scheduler_info(n_workers=-1).get("workers", {})) if _takes_n_workers(cl) \
                else len(cl.scheduler_info().get("workers", {}))
            log(f"dask: {n_workers} worker(s) at {cl.scheduler.address}")
            cl.register_plugin(plugin, name=plugin.name)
            t_submit = time.perf_counter()
            writer = csv.writer(fh)
            base = {"model": spec.model, "step": spec.step, "cycles": spec.cycles,
                    "max_cycles": spec.max_cycles, "tol": spec.tol, "fmu_digest": plugin.digest,
                    "fmu_path": str(fmu)}
            futures = {}
            for p in todo:
                task = {**base, "index": p.index, "key": p.key, "values": p.values,
                        "start_values": tasks_values[p.key]}
                f = cl.submit(run_point, task, key=f"sweep-{fp}-{p.key}", pure=False, retries=0)
                futures[f] = p
            bar = None
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=len(points), initial=len(done), desc=spec.name[:20], unit="pt",
                           file=sys.stderr, dynamic_ncols=True, mininterval=0.5)
            n_failed = sum(1 for r in done.values() if r.get("status") != "ok")
            try:
                for f in as_completed(list(futures)):
                    p = futures[f]
                    try:
                        rec = f.result()
                    except Exception as exc:  # noqa: BLE001 -- e.g. KilledWorker: the point's worker died
                        rec = {"index": p.index, "key": p.key, "values": p.values, "status": "failed",
                               "error": f"{type(exc).__name__}: {exc}", "summary": None, "worker": "",
                               "wall_time_s": 0.0}
                    rec["guid"] = md.guid
                    folder.save(rec)
                    records[p.key] = rec
                    writer.writerow(csv_row(spec, rec))
                    fh.flush()
                    if rec["status"] != "ok":
                        n_failed += 1
                    if bar is not None:
                        bar.update(1)
                        if n_failed:
                            bar.set_postfix_str(f"{n_failed} failed", refresh=False)
            except KeyboardInterrupt:
                interrupted = True
                for f in futures:
                    f.cancel()
            finally:
                if bar is not None:
                    bar.close()
                compute = time.perf_counter() - t_submit
                with contextlib.suppress(Exception):
                    cl.unregister_worker_plugin(plugin.name)
    wall = time.perf_counter() - t0
    write_table(spec, table, list(records.values()))
    ok = sum(1 for r in records.values() if r.get("status") == "ok")
    pngs = []
    if plots and records:
        pngs = plot_sweep(spec, list(records.values()), folder.out / "plots", md)
    meta.update({"done": len(records), "ok": ok, "failed": len(records) - ok,
                 "plots": [str(p.relative_to(folder.out)) for p in pngs]})
    atomic_write(folder.out / "sweep.json", json.dumps(meta, indent=2) + "\n")
    return SweepResult(out=folder.out, total=len(points), skipped=len(done), ran=len(records) - len(done),
                       ok=ok, failed=len(records) - ok, missing=len(points) - len(records),
                       interrupted=interrupted, wall_time_s=wall, compute_s=compute, plots=pngs, workers=n_workers,
                       records=[r for k, r in records.items() if k not in done])


# ---------------------------------------------------------------------- plots
def figure_unit(path: str) -> str:
    if path.startswith(("rms_load_N", "max_load_N")):
        return "N"
    if path.startswith("torque_Nm"):
        return "N·m"
    if path.startswith("orbit_um"):
        return "1" if path.endswith("eccentricity_ratio") else "µm"
    return {"wall_time_s": "s", "simulated_time_s": "s", "step_s": "s", "rpm": "rpm"}.get(path, "")


def plot_sweep(spec: Spec, records: list, folder, md=None) -> list:
    """One PNG per figure: a panel per varied parameter, the figure against it. A grid's
    points that share the other parameters' values are joined by a line; failed points
    are red crosses along the bottom edge. Returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import EngFormatter, LogLocator, NullFormatter

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    units = {v.name: (v.unit or "") for v in md.modelVariables} if md is not None else {}
    units[RPM] = "rpm"
    varied = spec.varied
    recs = sorted(records, key=lambda r: r["index"])
    ok = [r for r in recs if r.get("status") == "ok"]
    bad = [r for r in recs if r.get("status") != "ok"]
    ncols = min(len(varied), 3)
    nrows = math.ceil(len(varied) / ncols)
    paths = []
    for fig_path in spec.figures:
        fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 3.6 * nrows), squeeze=False,
                                 constrained_layout=True)
        yunit = figure_unit(fig_path)
        for i, name in enumerate(varied):
            ax = axes[i // ncols][i % ncols]
            axis = next((a for a in spec.axes if a.name == name), None)
            numeric = all(isinstance(r["values"][name], (int, float)) for r in recs)
            others = [o for o in varied if o != name]
            groups = {}
            for r in ok:
                y = figure_value(r["summary"], fig_path)
                if y is None:
                    continue
                g = tuple(r["values"][o] for o in others) if spec.method == "grid" else ()
                groups.setdefault(g, []).append((r["values"][name], float(y)))
            cmap = plt.get_cmap("viridis")
            many = len(groups) > 8
            for j, (g, xy) in enumerate(sorted(groups.items(), key=lambda kv: str(kv[0]))):
                xy.sort(key=lambda t: (str(type(t[0])), t[0]))
                xs, ys = [t[0] for t in xy], [t[1] for t in xy]
                colour = cmap(j / max(len(groups) - 1, 1)) if len(groups) > 1 else "C0"
                label = None
                if g and not many:
                    label = ", ".join(f"{o}={_short(v, units.get(o, ''))}" for o, v in zip(others, g))
                style = "-o" if spec.method == "grid" else "o"
                ax.plot(xs, ys, style, color=colour, ms=4, lw=1.2 if not many else 0.6, label=label,
                        alpha=0.9 if not many else 0.6)
            if bad:
                ax.plot([r["values"][name] for r in bad], [0.02] * len(bad), "x", color="red", ms=7, mew=2,
                        transform=ax.get_xaxis_transform(), label=f"failed ({len(bad)})", clip_on=False)
            if axis is not None and axis.scale == "log":
                ax.set_xscale("log")
            if numeric and units.get(name) and units[name] not in ("1", "rpm"):
                ax.xaxis.set_major_formatter(EngFormatter(unit=units[name], places=None, sep=" "))
                if axis is not None and axis.scale == "log":  # (labels at 1, 2, 5 x 10^k, all in the unit)
                    ax.xaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
                    ax.xaxis.set_minor_formatter(NullFormatter())
                ax.set_xlabel(name)
            else:
                ax.set_xlabel(f"{name} [{units[name]}]" if units.get(name) else name)
            ax.set_ylabel(f"{fig_path} [{yunit}]" if yunit else fig_path)
            ax.grid(True, alpha=0.3)
            handles, labels = ax.get_legend_handles_labels()
            if labels:
                ax.legend(fontsize=7, loc="best", title=None if not others or spec.method != "grid" else None)
            for tick in ax.get_xticklabels():
                tick.set_rotation(20)
        for k in range(len(varied), nrows * ncols):
            axes[k // ncols][k % ncols].set_visible(False)
        fig.suptitle(f"{spec.name}: {fig_path} ({spec.model}, {len(ok)} ok"
                     f"{f', {len(bad)} failed' if bad else ''})", fontsize=11)
        path = folder / f"{re.sub(r'[^A-Za-z0-9_.-]+', '_', fig_path)}.png"
        atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
        plt.close(fig)
        paths.append(path)
    return paths


def _short(v, unit: str = "") -> str:
    if isinstance(v, float):
        if unit and unit not in ("1", "rpm"):
            from matplotlib.ticker import EngFormatter

            return EngFormatter(unit=unit, sep=" ")(v)
        return f"{v:.4g}"
    return str(v)


def _takes_n_workers(client) -> bool:
    import inspect

    try:
        return "n_workers" in inspect.signature(client.scheduler_info).parameters
    except (TypeError, ValueError):
        return False
