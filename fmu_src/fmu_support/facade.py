"""Base class of every FMU facade of the project (pythonfmu 0.7, FMI 2.0 CS).

A facade subclasses :class:`Facade`, declares its variables in ``__init__``
with :meth:`Facade.declare` and implements :meth:`Facade.initialize` and
:meth:`Facade.step`. The base class provides

* a complete modelDescription.xml (units, bounds, ModelStructure),
* FMU state get/set/serialize of the whole simulation state (deep copies;
  bytes in :mod:`fmu_support.state_format`, parsed, never executed),
* guarded FMI callbacks: no Python exception reaches pythonfmu unannounced,
  the message is logged in ``logStatusError`` and the state is left as it
  was before the failing call,
* a requirements check at instantiation,
* the FMU's own shipped code and data (:meth:`Facade.shipped_dir`), whatever the
  process imported before (harness.fmu_build ships it under content-derived names).
"""
from __future__ import annotations

import atexit
import copy
import ctypes
import importlib
import math
import operator
import os
import re
import sys
import traceback
from abc import abstractmethod
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence

from pythonfmu import Fmi2Slave
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from . import model_description, state_format
from .native.bootstrap import adopt_shipped
from .variables import VarSpec

INSTANTIATED, INITIALIZING, STEPPING, TERMINATED = (
    "instantiated", "initialization mode", "step mode", "terminated")


# shipped module name -> digest of the sources of the first FMU that loaded it
_LOADED_CODE: Dict[str, str] = {}
# optional requirements found missing (warned about once per process)
_OPTIONAL_SEEN: set = set()


def values_getter(names: Sequence[str]) -> Callable[[dict], tuple]:
    """A function: values dict -> tuple of the values of ``names`` (``operator.itemgetter``:
    the per-step reads run in C, not in a Python comprehension; docs/performance.md)."""
    names = tuple(names)
    if len(names) == 1:
        name = names[0]
        return lambda values: (values[name],)
    if not names:
        return lambda values: ()
    return operator.itemgetter(*names)


class FmuError(Exception):
    """An error detected by a facade; its message is what the importer sees."""


# The FMU binaries (pythonfmu's C++ wrapper) loaded in this process: _release_pythonfmu_states
_PYTHONFMU_BINARIES: Dict[str, None] = {}


def _guard_pythonfmu_exit(resources: Path) -> None:
    """Have :func:`_release_pythonfmu_states` run at interpreter exit for this FMU's binary.

    pythonfmu 0.7.0's C++ wrapper keeps a namespace-scope ``std::shared_ptr<PyState>
    pyState`` (set by fmi2Instantiate) and an ``__attribute__((destructor))`` that assigns
    ``pyState = nullptr``. When the process exits with the library still loaded -- always
    the first copy loaded in a process, which dlclose does not unload (measured; likely its
    STB_GNU_UNIQUE symbols, which make it NODELETE), and any copy never freed -- exit() first
    runs the shared_ptr's C++ destructor (registered with __cxa_atexit at the dlopen, so
    before _dl_fini), which frees the 128-byte PyState block, and then _dl_fini runs the
    destructor function, which decrements a counter inside the freed block: a write into
    freed heap memory (glibc's free-list link there, or a later owner's data), which
    aborts the process now and then with "corrupted double-linked list" after its output
    (valgrind: "Invalid read ... in finalizePythonInterpreter ... inside a block free'd by
    __run_exit_handlers"). Releasing the state through the wrapper's own exported
    ``finalizePythonInterpreter`` before exit() leaves both destructors a null pointer.

    Only where the importer's process hosts Python (a non-empty ``sys.orig_argv``): where
    the wrapper initialized Python itself (a C/C++ importer), its PyState finalizes the
    interpreter and must be left alone."""
    if not sys.platform.startswith("linux") or not getattr(sys, "orig_argv", None):
        return
    binaries = sorted((resources.parent / "binaries" / "linux64").glob("*.so"))
    if len(binaries) != 1:
        return  # (not a pythonfmu FMU's layout, e.g. the builder's own instantiation)
    if not _PYTHONFMU_BINARIES:
        atexit.register(_release_pythonfmu_states)
    _PYTHONFMU_BINARIES[str(binaries[0])] = None


def _release_pythonfmu_states() -> None:
    """At interpreter exit (before C exit(): Python's atexit runs in Py_FinalizeEx): reset
    the PyState of every FMU binary still loaded (:func:`_guard_pythonfmu_exit`). A binary
    dlclose already unloaded is skipped (RTLD_NOLOAD): its destructors ran at the dlclose,
    in the right order."""
    import _ctypes

    for path in _PYTHONFMU_BINARIES:
        try:
            lib = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_NOW)
        except OSError:
            continue  # not loaded any more
        try:
            lib.finalizePythonInterpreter()
        except AttributeError:  # pragma: no cover - not pythonfmu 0.7's wrapper
            pass
        finally:
            _ctypes.dlclose(lib._handle)  # (the reference RTLD_NOLOAD took)


def _prepay_wrapper_decref(*objs: Any) -> None:
    # When a Python exception escapes, pythonfmu 0.7's C wrapper
    # (handle_py_exception -> cleanPyObject) Py_DECREFs the instance, its class
    # and its log list, yet keeps using them and DECREFs them again in
    # fmi2FreeInstance. Without this extra reference the instance is freed as
    # soon as the garbage collector runs and the process segfaults later.
    for obj in objs:
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))


def _guid_next_to(resources: Path) -> str:
    """The GUID in the modelDescription.xml beside ``resources`` ("" where not extracted)."""
    try:
        from xml.etree import ElementTree

        return ElementTree.parse(resources.parent / "modelDescription.xml").getroot().get("guid") or ""
    except (OSError, ValueError, SyntaxError):
        return ""


class Facade(Fmi2Slave):
    """FMI 2.0 co-simulation facade base class.

    Class attributes a facade may override: ``description``, ``author``,
    ``version``, ``default_experiment`` (pythonfmu ``DefaultExperiment``) and
    ``import_names`` (requirement name -> module name when they differ,
    e.g. ``{"pyyaml": "yaml"}``) and ``echo_errors``.

    Attributes
    ----------
    values : dict
        Current value of every declared variable, by FMI name.
    specs : dict
        :class:`VarSpec` of every declared variable, by FMI name.
    state : object
        The facade's simulation state (any deep-copyable, picklable object).
        Everything that evolves in time must live in ``state`` or ``values``:
        nothing else is saved by fmi2GetFMUstate.
    time : float
        Current communication time.
    """

    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-3)
    import_names: Dict[str, str] = {}
    echo_errors = True  # also print error messages to stderr
    # False when step() never mutates self.state in place but rebinds it to a new
    # object (e.g. a library whose advance returns a new state): do_step's rollback
    # snapshot then keeps a reference instead of a deep copy (per-step cost).
    copy_state_on_step = True

    def __init__(self, **kwargs):
        # set by our native FMI layer (fmu_support/native): pythonfmu's wrapper workarounds
        # (_guard_pythonfmu_exit, _prepay_wrapper_decref) are then not needed
        self.native_layer: Optional[str] = kwargs.pop("native_layer", None)
        self.fmu_guid: Optional[str] = kwargs.pop("fmu_guid", None)  # (the native layer knows it)
        super().__init__(**kwargs)
        self.values: Dict[str, Any] = {}
        self.specs: Dict[str, VarSpec] = {}
        self._by_vr: Dict[int, VarSpec] = {}
        self.state: Any = None
        self.time = 0.0
        self.phase = INSTANTIATED
        self._version = 0  # bumped whenever values may have changed (fmi2Set*, a restore)
        self._dirty = None  # names set since the last step's check (None: check them all)
        self._last_real_set = None  # (phase, value references, names) of the last fmi2SetReal plan
        if self.resources:
            resources = Path(self.resources)
            if self.fmu_guid is None:
                self.fmu_guid = _guid_next_to(resources)
            type(self)._resource_roots = frozenset(
                p.stem for p in resources.iterdir() if (p / "__init__.py").is_file() or p.suffix == ".py")
            self._adopt_shipped_code(resources)
            self._check_requirements(resources)
            if not self.native_layer:
                _guard_pythonfmu_exit(resources)

    # ------------------------------------------------------------------ declaration
    def declare(self, name: str, causality: str, start: Any, unit: Optional[str],
                description: str, **options: Any) -> None:
        """Declare one FMI variable (see :class:`VarSpec` for ``options``).

        Examples
        --------
        >>> self.declare("mass", "parameter", 1.0, "kg", "Moving mass", min=0.0, strict=True)
        >>> self.declare("bearing.primary.force.x", "output", 0.0, "N", "Bearing force x",
        ...              depends_on=())
        """
        spec = VarSpec(name, causality, start, unit, description, **options)
        if name in self.specs:
            raise ValueError(f"variable {name!r} declared twice")
        self.specs[name] = spec
        self.values[name] = spec.start
        var = spec.pythonfmu_variable(getter=lambda: self.values[name],
                                      setter=lambda v: self.values.__setitem__(name, v))
        self.register_variable(var, nested=False)
        self._by_vr[var.value_reference] = spec
        if spec.is_real:
            self.__dict__.setdefault("_real_names", {})[var.value_reference] = name

    def to_xml(self, model_options: Optional[Dict[str, Any]] = None):
        """pythonfmu's XML plus units, bounds, UnitDefinitions, ModelStructure."""
        options = {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True,
                   **(model_options or {})}
        return model_description.complete(super().to_xml(options), self.specs)

    # ------------------------------------------------------------------ facade hooks
    @abstractmethod
    def initialize(self) -> None:
        """Build ``self.state`` from the (validated) parameters and set outputs."""

    @abstractmethod
    def step(self, t: float, dt: float) -> None:
        """Advance ``self.state`` from ``t`` to ``t + dt`` and set outputs.

        Raise :class:`FmuError` (or any exception) to reject the step; the base
        class then restores the state from before the call.
        """

    def validate(self) -> None:
        """Extra cross-variable checks; raise :class:`FmuError` on violation."""

    # ------------------------------------------------------------------ error plumbing
    def _report(self, where: str, exc: BaseException) -> str:
        if isinstance(exc, FmuError):
            msg = f"{where}: {exc}"
        else:  # unexpected: keep the origin so the bug can be found from the log alone
            origin = traceback.extract_tb(exc.__traceback__)[-1]
            msg = (f"{where}: {type(exc).__name__}: {exc} "
                   f"({Path(origin.filename).name}:{origin.lineno})")
        self.log(msg, Fmi2Status.error)  # category logStatusError
        if self.echo_errors:
            # pythonfmu drops every log message, errors included, when the importer
            # instantiated with loggingOn=false (fmpy's default): keep errors visible
            print(f"[{self.instance_name}] ERROR {msg}", file=sys.stderr, flush=True)
        return msg

    def _fail(self, where: str, exc: BaseException):
        """Log, then make the FMI call fail without killing the instance."""
        msg = self._report(where, exc)
        if not self.native_layer:
            _prepay_wrapper_decref(self, type(self), self.log_queue)
        # the native layer returns fmi2Error for an FmuError (pythonfmu's wrapper: fmi2Fatal)
        error = FmuError(msg)
        error.logged = True  # (the native layer does not log it a second time)
        raise error from None

    def _snapshot(self, deep: bool = True, outputs_only: bool = False) -> dict:
        """What a failed call must restore. ``outputs_only``: of the values only the outputs
        (a step writes nothing else: inputs and parameters only change through fmi2Set*)."""
        return {"values": self._values_snapshot(outputs_only), "partial": outputs_only,
                "state": copy.deepcopy(self.state) if deep else self.state,
                "phase": self.phase, "time": self.time}

    def _values_snapshot(self, outputs_only: bool):
        return self._output_reader()(self.values) if outputs_only else dict(self.values)

    def _restore_values(self, values, partial: bool) -> None:
        if partial:
            self.values.update(zip(self._output_names_all, values))
        else:
            self.values = dict(values)

    def _output_reader(self) -> Callable[[dict], tuple]:
        reader = self.__dict__.get("_outputs_reader")
        if reader is None:
            self._output_names_all = [n for n, s in self.specs.items() if s.causality == "output"]
            reader = self._outputs_reader = values_getter(self._output_names_all)
        return reader

    def _restore(self, snap: dict) -> None:
        self._version += 1  # values may change: caches keyed by it drop
        self._dirty = None  # (every input is checked at the next step)
        self._restore_values(snap["values"], snap.get("partial"))
        self.state = copy.deepcopy(snap["state"])
        self.phase, self.time = snap["phase"], snap["time"]

    def _check_values(self, causalities) -> None:
        problems = [p for s in self.specs.values() if s.causality in causalities
                    for p in [s.check_value(self.values[s.name])] if p]
        if problems:
            raise FmuError("; ".join(problems))

    def _check_outputs(self) -> None:
        # Per step: all Real outputs finite (one pass: a sum of finite values is finite
        # unless it overflows, which only costs the full check), bounds only where declared.
        cache = self.__dict__.get("_out_check")
        if cache is None:
            reals = [s.name for s in self.specs.values() if s.causality == "output" and s.is_real]
            bounded = [s for s in self.specs.values() if s.causality == "output" and s.bounded]
            cache = self._out_check = (values_getter(reals), bounded)
        reals, bounded = cache
        if bounded or not math.isfinite(sum(reals(self.values))):
            self._check_values(("output",))

    def _check_step_values(self) -> None:
        # Fixed parameters cannot change after initialization (checked there):
        # per step only inputs and tunable parameters need checking, and only when
        # their values differ from the last ones that passed.
        version = self._version
        if version == self.__dict__.get("_step_checked_version"):
            return  # nothing was set since the last check
        dirty = self._dirty
        if dirty is not None:  # the names set through fmi2Set* since the last check
            # (fmi2Set* rejected non-finite values already: only declared bounds are left)
            bounded = self._step_bounded
            problems = [p for n in dirty if n in bounded for p in [self.specs[n].check_value(self.values[n])] if p]
            if problems:
                raise FmuError("; ".join(problems))
            dirty.clear()
            self._step_checked_version = version
            return
        specs = self.__dict__.get("_step_specs")
        if specs is None:
            specs = self._step_specs = [s for s in self.specs.values() if s.causality == "input" or (
                s.causality == "parameter" and s.variability == "tunable")]
            self._step_reader = values_getter([s.name for s in specs])
        current = self._step_reader(self.values)
        last = self.__dict__.get("_step_checked")
        if current != last:
            # only the values that changed since they last passed (usually one or two inputs)
            changed = specs if last is None else [s for s, a, b in zip(specs, current, last) if a != b]
            problems = [p for s in changed for p in [s.check_value(self.values[s.name])] if p]
            if problems:
                raise FmuError("; ".join(problems))
            self._step_checked = current
        self._step_checked_version = version
        self._step_bounded = frozenset(s.name for s in specs if s.bounded)
        self._dirty = set()  # from now on only what fmi2Set* changes needs checking

    def _expect_phase(self, *phases: str) -> None:
        if self.phase not in phases:
            raise FmuError(f"not allowed in {self.phase} (expected {' or '.join(phases)})")

    # ------------------------------------------------------------------ FMI callbacks
    def setup_experiment(self, start_time: float, stop_time: Optional[float] = None,
                         tolerance: Optional[float] = None) -> None:
        try:
            self._expect_phase(INSTANTIATED)
            start = float(start_time)
            if not math.isfinite(start):
                raise FmuError(f"startTime must be finite, got {start_time!r}")
            if stop_time is not None and not (math.isfinite(stop_time) and stop_time >= start):
                raise FmuError(f"stopTime must be finite and >= startTime {start!r}, got {stop_time!r}")
            if tolerance is not None and not (math.isfinite(tolerance) and tolerance > 0.0):
                raise FmuError(f"tolerance must be finite and > 0, got {tolerance!r}")
            self.time = start
        except Exception as exc:
            self._fail("fmi2SetupExperiment", exc)

    def enter_initialization_mode(self) -> None:
        try:
            self._expect_phase(INSTANTIATED)
            self.phase = INITIALIZING
        except Exception as exc:
            self._fail("fmi2EnterInitializationMode", exc)

    def exit_initialization_mode(self) -> None:
        snap = self._snapshot()
        try:
            self._expect_phase(INITIALIZING)
            self._check_values(("parameter", "input"))
            self.validate()
            self.initialize()
            self._check_values(("output", "calculatedParameter"))
            self.phase = STEPPING
        except Exception as exc:
            self._restore(snap)
            self._fail("fmi2ExitInitializationMode", exc)

    def do_step(self, current_time: float, step_size: float) -> Optional[bool]:
        # Failures return False (fmi2Discard): the only non-fatal failure status
        # pythonfmu 0.7 can produce, and the instance stays usable. None (fmi2Discard with
        # fmi2Terminated = true, our native layer): the step that was just discarded, asked
        # again with the same time, step size and inputs -- the model is deterministic, it
        # would fail alike; a master that retries a discarded step unchanged (fmpy's
        # simulate_fmu does, until fmi2Terminated) stops instead of looping.
        if self.phase != STEPPING:  # a call in the wrong state: fmi2Error, not a discarded step
            self._fail(f"fmi2DoStep(t={current_time!r}, h={step_size!r})", FmuError(
                f"not allowed in {self.phase} (expected {STEPPING})"))
        discarded = self.__dict__.get("_discarded_step")
        if discarded is not None and discarded == self._outcome_key(current_time, step_size):
            self._report(f"fmi2DoStep(t={current_time!r}, h={step_size!r})", FmuError(
                "this step was discarded already with the same time, step size and inputs and would fail "
                "again: the instance asks the master to stop (fmi2Terminated = true); a smaller step or "
                "other inputs may succeed"))
            return None
        snap = self._snapshot(deep=self.copy_state_on_step, outputs_only=True)
        try:
            if not (math.isfinite(step_size) and step_size > 0.0):
                raise FmuError(f"communication step size must be finite and > 0, got {step_size!r}")
            self._check_step_values()
            self.validate()
            self.step(current_time, step_size)
            self._check_outputs()
            self.time = current_time + step_size
            self._discarded_step = None
            return True
        except Exception as exc:
            self._restore(snap)
            self._report(f"fmi2DoStep(t={current_time!r}, h={step_size!r})", exc)
            self._discarded_step = self._outcome_key(current_time, step_size)
            if not (math.isfinite(current_time) and math.isfinite(step_size)):
                return None  # (NaN is no key: no repeat could be told, and none can succeed)
            return False

    def _outcome_key(self, current_time: float, step_size: float) -> tuple:
        """What decides a step's outcome besides the state: its time, its size and the values
        of the inputs and tunable parameters."""
        names = self.__dict__.get("_outcome_key_names")
        if names is None:
            names = self._outcome_key_names = [n for n, s in self.specs.items() if s.causality == "input"
                                            or (s.causality == "parameter" and s.variability == "tunable")]
        return (current_time, step_size, self.time, *(self.values[n] for n in names))

    def terminate(self) -> None:
        try:
            self._expect_phase(STEPPING, INITIALIZING, INSTANTIATED)
            self.phase = TERMINATED
        except Exception as exc:
            self._fail("fmi2Terminate", exc)

    def _settable(self, spec: VarSpec) -> Optional[str]:
        if spec.causality in ("output", "local", "calculatedParameter"):
            return f"{spec.name} has causality {spec.causality} and cannot be set"
        if self.phase == TERMINATED:
            return f"{spec.name} cannot be set after fmi2Terminate"
        if self.phase == STEPPING and not (spec.causality == "input" or spec.variability == "tunable"):
            return f"{spec.name} is a {spec.variability} {spec.causality} and cannot be set after initialization"
        return None

    def _set(self, kind: str, vrs: List[int], values: List[Any]) -> None:
        try:
            # the per-step case: Reals that may be set now (the same references as before),
            # all finite (a sum of finite values is finite unless it overflows, which only
            # costs the full path): straight into the values
            plan = self.__dict__.setdefault("_set_plans", {}).get((self.phase, kind, tuple(vrs)))
            if plan is not None and math.isfinite(sum(values)):
                self._last_real_set = (self.phase, list(vrs), plan)
                self._apply_plan(plan, values)
                return
            problems = []
            # per phase, per value reference: (spec, is Real, why it cannot be set or None)
            by_phase = self.__dict__.setdefault("_set_rules", {}).setdefault(self.phase, {})
            for vr, value in zip(vrs, values):  # validate everything before assigning anything
                rule = by_phase.get(vr)
                if rule is None:
                    spec = self._by_vr.get(vr)
                    if spec is None:
                        raise FmuError(f"unknown value reference {vr}")
                    rule = by_phase[vr] = (spec, spec.is_real, self._settable(spec))
                spec, is_real, why = rule
                # bounds are checked at exit_initialization / do_step (values may be
                # set in any order); NaN/inf are never valid and are rejected here
                if is_real and not math.isfinite(value):
                    problems.append(f"{spec.name} must be finite, got {value!r}")
                if why:
                    problems.append(why)
            if problems:
                raise FmuError("; ".join(problems))
            getattr(super(), f"set_{kind}")(vrs, values)
            self._version += 1  # the values changed
            names = tuple(by_phase[vr][0].name for vr in vrs)
            if self._dirty is not None:
                self._dirty.update(names)
            if kind == "real" and all(by_phase[vr][1] for vr in vrs):
                self._set_plans[(self.phase, kind, tuple(vrs))] = names
        except Exception as exc:
            self._fail(f"fmi2Set{kind.capitalize()}", exc)

    def _apply_plan(self, names, values) -> None:
        self.values.update(zip(names, values))
        self._version += 1
        if self._dirty is not None:
            self._dirty.update(names)

    def set_real(self, vrs, values):
        # the per-step call first: the references of the last call that took a plan (_set), in
        # the same phase, every value finite (a sum of finite values is finite unless it
        # overflows, which only costs the full path)
        last = self._last_real_set
        if last is not None and last[1] == vrs and last[0] == self.phase and math.isfinite(sum(values)):
            self._apply_plan(last[2], values)
            return
        self._set("real", vrs, values)

    def set_integer(self, vrs, values):
        self._set("integer", vrs, values)

    def set_boolean(self, vrs, values):
        self._set("boolean", vrs, values)

    def set_string(self, vrs, values):
        self._set("string", vrs, values)

    def _get(self, kind: str, vrs: List[int]) -> list:
        try:
            return getattr(super(), f"get_{kind}")(vrs)
        except KeyError as exc:  # (pythonfmu's raw KeyError: name it as fmi2Set* does)
            self._fail(f"fmi2Get{kind.capitalize()}", FmuError(f"unknown value reference {exc.args[0] if exc.args else '?'}"))
        except Exception as exc:
            self._fail(f"fmi2Get{kind.capitalize()}", exc)

    def get_real(self, vrs):
        try:
            # pythonfmu's get_real calls one bound getter per variable; this reads the
            # values directly (the same values, one C call for the whole list), with
            # the reader of the last list of value references kept (importers repeat it)
            last = self.__dict__.get("_get_real_last")
            if last is None or last[0] != vrs:
                names = self._real_names
                last = self._get_real_last = (list(vrs), values_getter([names[vr] for vr in vrs]))
            return list(last[1](self.values))
        except KeyError:
            return self._get("real", vrs)  # not a Real: pythonfmu raises the right error
        except Exception as exc:
            self._fail("fmi2GetReal", exc)

    def get_integer(self, vrs):
        return self._get("integer", vrs)

    def get_boolean(self, vrs):
        return self._get("boolean", vrs)

    def get_string(self, vrs):
        return self._get("string", vrs)

    # ------------------------------------------------------------------ FMU state
    # pythonfmu calls _get_fmu_state/_set_fmu_state on the instance and keeps the
    # returned object as the fmi2FMUstate; its stock binary calls _fmu_state_to_bytes /
    # _fmu_state_from_bytes on the class (hence class methods), the native layer
    # _native_state_from_bytes on the instance (which also checks the state is this FMU's).
    # The bytes are state_format's: parsed, never executed (no pickle of host bytes).
    def _get_fmu_state(self) -> dict:
        try:
            return {**self._snapshot(), "fmu": self._state_identity()}
        except Exception as exc:
            self._fail("fmi2GetFMUstate", exc)

    def _set_fmu_state(self, state: dict) -> None:
        try:
            self._check_state(state)
            self._restore(state)  # deep copy: the same saved state may be set again
            self._discarded_step = None  # (another state: a discarded step may succeed from it)
        except Exception as exc:
            self._fail("fmi2SetFMUstate", exc)

    def _state_identity(self) -> tuple:
        return (self.fmu_guid or "", type(self).__name__)

    def _check_state(self, state: Any) -> None:
        """FmuError unless ``state`` is a complete state of this FMU."""
        if not isinstance(state, dict) or not isinstance(state.get("fmu"), tuple):
            raise FmuError("not an FMU state of this FMU")
        guid, model = state["fmu"]
        mine_guid, mine_model = self._state_identity()
        if model != mine_model or (guid and mine_guid and guid != mine_guid):
            raise FmuError(f"the state is one of FMU {model!r} (GUID {guid!r}), "
                           f"not of this FMU {mine_model!r} (GUID {mine_guid!r})")
        values = state.get("values")
        if state.get("phase") not in (INSTANTIATED, INITIALIZING, STEPPING, TERMINATED) \
                or not isinstance(state.get("time"), float) or not math.isfinite(state["time"]):
            raise FmuError("the state has no valid phase or time")
        if state.get("partial") or not isinstance(values, dict) or set(values) != set(self.values):
            n = len(values) if isinstance(values, dict) else 0
            raise FmuError(f"the state holds {n} variables that are not this FMU's {len(self.values)}")

    @classmethod
    def _state_roots(cls) -> frozenset:
        """Top-level packages whose classes a state may hold: the facade's own, those of
        its base classes and the packages shipped in the FMU's resources."""
        roots = {klass.__module__.split(".")[0] for klass in cls.__mro__}
        return frozenset(roots | set(cls.__dict__.get("_resource_roots", ())))

    @classmethod
    def _fmu_state_to_bytes(cls, state: dict) -> bytes:
        guid, model = state.get("fmu", ("", cls.__name__))
        body = {k: v for k, v in state.items() if k != "fmu"}
        return state_format.dumps(body, guid, model, cls._state_roots())

    @classmethod
    def _fmu_state_from_bytes(cls, data: bytes) -> dict:
        try:
            guid, model, body = state_format.loads(bytes(data), cls._state_roots())
        except state_format.StateFormatError as exc:
            raise FmuError(str(exc)) from None
        if type(body) is not dict:
            raise FmuError("the bytes hold no FMU state")
        return {**body, "fmu": (guid, model)}

    def _native_state_from_bytes(self, data: bytes) -> dict:
        state = self._fmu_state_from_bytes(data)
        self._check_state(state)
        return state

    # ------------------------------------------------------------------ environment checks
    def _check_requirements(self, resources: Path) -> None:
        """Import every module listed in resources/requirements.txt.

        Raises ImportError naming the module; pythonfmu then fails
        fmi2Instantiate and logs the message (fmi2Fatal). A line whose comment
        says ``optional`` (e.g. ``numba  # optional: ...``) only logs a warning:
        the code runs without it (more slowly).
        """
        req = resources / "requirements.txt"
        if not req.is_file():
            return
        for raw in req.read_text().splitlines():
            line, _, comment = raw.partition("#")
            line = line.strip()
            if not line or line.startswith("-"):
                continue
            dist = re.split(r"[\s<>=!~;\[@]", line, maxsplit=1)[0]
            module = self.import_names.get(dist, dist.replace("-", "_"))
            try:
                importlib.import_module(module)
            except ImportError as exc:
                if "optional" in comment:
                    if module not in _OPTIONAL_SEEN:  # once per process
                        _OPTIONAL_SEEN.add(module)
                        self.log(f"optional Python module {module!r} cannot be imported in {sys.executable} "
                                 f"({exc}); running without it ({comment.strip()}); pip install {line}",
                                 Fmi2Status.warning)
                    continue
                raise ImportError(
                    f"{type(self).__name__}: required Python module {module!r} "
                    f"(requirements.txt: {line!r}) cannot be imported in {sys.executable}: "
                    f"{exc}. Install the FMU's requirements into the importing Python: "
                    f"pip install -r {req}") from None

    # ------------------------------------------------------------------ the shipped code
    def _adopt_shipped_code(self, resources: Path) -> None:
        """Make the packages this FMU ships resolve to this instance's own copy
        (:func:`fmu_support.native.bootstrap.adopt_shipped`; the native layer has done it before importing the
        facade's script, pythonfmu's binary has not) and warn where a module of a shipped
        name already loaded differs from this FMU's. Data files are found through
        :meth:`shipped_dir`, from this instance's resources, never from module state."""
        for original, name, digest in adopt_shipped(resources, repoint=not self.native_layer):
            first = _LOADED_CODE.setdefault(name, digest)
            if first != digest:  # a hand-edited FMU that kept the name: its code does not run
                self.log(f"module {name!r} ({original}) of this FMU differs from the one of the same name "
                         f"already loaded in this process; that one is used", Fmi2Status.warning)

    def shipped_dir(self, module) -> Optional[Path]:
        """The folder of ``module``'s top-level package in this instance's resources
        (``<resources>/compressor_dynamics_<hash>``); None where the package is not
        shipped there (a facade instantiated outside an FMU, e.g. from the source tree)."""
        if not self.resources:
            return None
        folder = Path(self.resources) / module.__name__.partition(".")[0]
        return folder if folder.is_dir() else None
