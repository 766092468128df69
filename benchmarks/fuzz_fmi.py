"""Fuzz the FMI 2.0 layer of the project's FMUs: random call sequences, one process each.

    python benchmarks/fuzz_fmi.py FMU... [--sequences N] [--seed S] [--calls K] [--jobs J]
                                  [--timeout T] [--replay-dir DIR] [--json OUT]
    python benchmarks/fuzz_fmi.py --replay FILE

Each sequence is generated from (FMU, seed) alone -- before it runs, so it can be
replayed -- and runs in a child process forked from a per-FMU "zygote" that has loaded
the FMU once (fork: ~10 ms per sequence instead of an interpreter start). The calls go
through fmpy's low-level API: instantiate (also with a wrong GUID, ModelExchange, a
NULL/empty/missing resource location, a non-UTF-8 name), setupExperiment (NaN, inf,
stop < start, tolerance <= 0), the mode changes in any order, get/set of every type
with good values, NaN/inf, values outside min/max, unknown references, wrong types,
NULL arrays, strings with printf directives or invalid UTF-8, doStep with good and bad
times and sizes, FMU states (get, set, free, freed or foreign pointers, serialize,
deserialize of garbage, truncated, corrupted or another FMU's bytes), status inquiries,
debug logging, reset, free and re-instantiate, calls on a freed instance.

The child checks the contract while it runs (an oracle of the phase it tracks):
* a call that must be refused (bad value, wrong reference/type/phase, bad bytes) returns
  fmi2Error or fmi2Discard -- never fmi2OK ("bad input accepted"), never fmi2Fatal;
* after every refused call all Real variables and fmi2LastSuccessfulTime read as before;
* a value outside min/max may be taken by fmi2Set* but then no fmi2ExitInitializationMode
  or fmi2DoStep may return fmi2OK until it is replaced or a state restored;
* instantiate with bad arguments returns NULL.
The parent classifies each sequence: ok, violation (with the oracle's message), crash
(killed by a signal / exit without a result), hang (over --timeout; killed). A crash or
hang is written as a replay file (JSON: FMU, seed, calls). The summary (counts per class
and per FMU, seeds, sequences per second) is printed and, with --json, written.
"""
from __future__ import annotations

import argparse
import ctypes
import json
import math
import os
import random
import select
import signal
import sys
import time
from ctypes import byref, c_char, c_double, c_int, c_size_t, c_uint, c_void_p, create_string_buffer
from pathlib import Path

NOT_OK = (2, 3)  # fmi2Discard, fmi2Error: a refusal
FATAL = 4

# ---------------------------------------------------------------------- generation


def _variables(fmu: str):
    from fmpy import read_model_description

    md = read_model_description(fmu)
    out = []
    for v in md.modelVariables:
        out.append({"name": v.name, "vr": v.valueReference, "type": v.type, "causality": v.causality,
                    "variability": v.variability,
                    "min": None if v.min is None else float(v.min), "max": None if v.max is None else float(v.max),
                    "start": v.start})
    de = md.defaultExperiment
    return md, out, float(de.stepSize if de and de.stepSize else 1e-3)


def generate(variables: list, seed: int, n_calls: int) -> list:
    """The call list of one sequence (plain JSON data)."""
    rng = random.Random(seed)
    settable = [v for v in variables if v["causality"] in ("parameter", "input")]
    others = [v for v in variables if v["causality"] not in ("parameter", "input")]
    calls = []
    # instantiation: mostly good, sometimes one of the arguments bad (expect NULL), then good
    if rng.random() < 0.25:
        calls.append(["instantiate", rng.choice(["guid", "me", "null_res", "empty_res", "missing_res",
                                                  "name", "relative_res", "http_res"])])
    calls.append(["instantiate", "good", rng.random() < 0.5])
    kinds = ["setup", "enter", "exit", "step", "step", "step", "set", "set", "set", "get", "get",
             "state_get", "state_set", "state_free", "serialize", "deserialize", "status", "terminate",
             "reset", "logging", "null", "reinstantiate", "stale", "unsupported"]
    weights = [6, 6, 6, 10, 10, 10, 8, 8, 8, 4, 4, 3, 3, 2, 3, 3, 3, 1, 1, 1, 2, 0.5, 1, 1]
    # a good start first often enough to reach step mode
    if rng.random() < 0.7:
        calls += [["setup", "good"], ["enter"]]
        for v in rng.sample(settable, min(len(settable), rng.randint(0, 4))):
            calls.append(["set", v["vr"], v["type"], _value(rng, v, good=True)])
        calls.append(["exit"])
    for _ in range(n_calls):
        kind = rng.choices(kinds, weights)[0]
        if kind == "setup":
            calls.append(["setup", rng.choice(["good", "good", "nan", "inf", "stop_lt", "tol0", "tolneg",
                                               "stop_nan"])])
        elif kind == "step":
            calls.append(["step", rng.choice(["good", "good", "good", "good", "zero", "neg", "nan", "inf",
                                              "huge", "wrong_t", "nan_t"])])
        elif kind == "set":
            if rng.random() < 0.1:  # unknown reference, a non-settable variable or a wrong type
                how = rng.choice(["unknown", "other", "type"])
                if how == "unknown":
                    calls.append(["set", rng.choice([10**6, 2**31 - 1, 2**32 - 1]), "Real", 1.0])
                elif how == "other" and others:
                    v = rng.choice(others)
                    calls.append(["set", v["vr"], v["type"], _value(rng, v, good=True)])
                else:
                    v = rng.choice(settable)
                    wrong = rng.choice([t for t in ("Real", "Integer", "Boolean", "String") if t != v["type"]])
                    calls.append(["set", v["vr"], wrong, _value(rng, {**v, "type": wrong}, good=True)])
            else:
                v = rng.choice(settable)
                good = rng.random() < 0.6
                calls.append(["set", v["vr"], v["type"], _value(rng, v, good=good)])
        elif kind == "get":
            v = rng.choice(variables)
            typ = v["type"] if rng.random() < 0.85 else rng.choice(["Real", "Integer", "Boolean", "String"])
            vr = v["vr"] if rng.random() < 0.9 else 10**6
            calls.append(["get", vr, typ])
        elif kind in ("state_get", "state_set", "state_free"):
            calls.append([kind, rng.randrange(3)])
        elif kind == "serialize":
            calls.append(["serialize", rng.randrange(3), rng.choice(["exact", "exact", "short"])])
        elif kind == "deserialize":
            calls.append(["deserialize", rng.randrange(3),
                          rng.choice(["blob", "blob", "garbage", "truncated", "flipped", "version", "foreign",
                                      "empty", "pickle"])])
        elif kind == "status":
            calls.append(["status", rng.choice(["real_last", "bool_term", "real_other", "status", "int", "str",
                                                "null"])])
        elif kind == "logging":
            calls.append(["logging", rng.random() < 0.5, rng.choice(["none", "known", "unknown"])])
        elif kind == "null":
            calls.append(["null", rng.choice(["setReal", "getReal", "setString", "getString", "state",
                                              "serialize", "deserialize", "status", "size"])])
        else:
            calls.append([kind])
    if rng.random() < 0.8:
        calls.append(["terminate"])
    calls.append(["free"])
    return calls


def _value(rng: random.Random, v: dict, good: bool):
    typ, lo, hi = v["type"], v["min"], v["max"]
    if typ == "Real":
        if good:
            if lo is not None and hi is not None:
                return rng.choice([lo, hi, lo + (hi - lo) * rng.random(), _start(v, 0.0)])
            return _start(v, 0.0) * rng.choice([1.0, 1.0, 1.01, 0.99])
        cands = [["nan"], ["inf"], ["-inf"]]
        if lo is not None:
            cands.append(lo - 1.0 - abs(lo))
        if hi is not None:
            cands.append(hi + 1.0 + abs(hi))
        cands.append(rng.choice([1e300, -1e300, 1e30, -1e30]))  # unbounded: must still end
        return rng.choice(cands)
    if typ in ("Integer", "Enumeration"):
        if good:
            return int(float(_start(v, 0)))
        return rng.choice([-(2**31), 2**31 - 1, -1, 10**6] + ([int(lo) - 1] if lo is not None else [])
                          + ([int(hi) + 1] if hi is not None else []))
    if typ == "Boolean":
        return bool(_start(v, False) in (True, "true", "1")) if good else rng.choice([2, -1])
    if good:
        return str(v["start"] or "")
    return rng.choice(["%s%n%s%n%x", "bogus", "", "a" * 5000, ["bytes", "ff fe 25 6e"], "/nonexistent/x%n.csv"])


def _start(v, default):
    s = v["start"]
    if s is None:
        return default
    try:
        return float(s)
    except (TypeError, ValueError):
        return default


# ---------------------------------------------------------------------- running one sequence


class Violation(Exception):
    pass


class Runner:
    """Runs one call list on an FMU (fmpy low-level API), checking the contract."""

    def __init__(self, fmu: str, unzip: str, md, variables: list, h: float, foreign_blob: bytes | None):
        from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
        from fmpy import calloc, free
        from fmpy.logging import addLoggerProxy

        self.md, self.vars, self.h, self.foreign = md, variables, h, foreign_blob
        self.by_vr = {}
        for v in variables:
            self.by_vr.setdefault(v["vr"], []).append(v)
        self.reals = [v["vr"] for v in variables if v["type"] == "Real"]
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName="fuzz")
        self.cb = fmi2CallbackFunctions()
        self.cb.logger = fmi2CallbackLoggerTYPE(self._log)
        self.cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(self.cb))
        self.unzip = unzip
        self.c = None
        self.stale = None
        self.log_count = 0
        self.counts = {"calls": 0, "refused": 0, "ok": 0}
        self.reset_model()

    def _log(self, env, name, status, category, message):
        self.log_count += 1
        if status == FATAL:
            self.fatal_logged = message

    def reset_model(self):
        self.phase = "instantiated"
        self.time = 0.0
        self.pending = {}  # vr -> bad value taken by fmi2Set* (must not be stepped with)
        self.accepted = 0  # how many values fmi2Set* took
        self.last_discard = None  # (t, h, accepted) of the step discarded last, until another state
        self.states = [None, None, None]  # (pointer, phase, time, pending)
        self.blobs = [None, None, None]  # (bytes, phase, time, pending)
        self.fatal_logged = None

    # -- low-level helpers
    def call(self, name, *args):
        from fmpy.fmi1 import FMICallException

        self.counts["calls"] += 1
        try:
            getattr(self.fmu, name)(*args)
            return 0
        except FMICallException as exc:
            return exc.status

    def snapshot(self):
        if self.c is None:
            return None
        n = len(self.reals)
        vr = (c_uint * n)(*self.reals)
        out = (c_double * n)()
        if self.call("fmi2GetReal", self.c, vr, n, out) != 0:
            return None
        t = c_double()
        if self.call("fmi2GetRealStatus", self.c, 2, byref(t)) != 0:
            return None
        return [*out, t.value]

    @staticmethod
    def same(a, b) -> bool:
        return len(a) == len(b) and all(x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(a, b))

    def expect(self, status, must_refuse: bool, what: str, before):
        if status == FATAL:
            raise Violation(f"{what}: fmi2Fatal ({self.fatal_logged})")
        if status not in (0, 1, *NOT_OK):
            raise Violation(f"{what}: status {status}")
        if must_refuse and status in (0, 1):
            raise Violation(f"{what}: bad input accepted")
        if status in NOT_OK:
            self.counts["refused"] += 1
            if before is not None:
                after = self.snapshot()
                if after is not None and not self.same(before, after):
                    changed = [self.reals[k] if k < len(self.reals) else "time"
                               for k, (x, y) in enumerate(zip(before, after)) if not (x == y or x != x and y != y)]
                    raise Violation(f"{what}: refused but the state changed (value references {changed[:5]})")
        else:
            self.counts["ok"] += 1
        return status

    # -- instantiate
    def instantiate(self, how: str, logging_on=False):
        name, guid, res, typ = b"fuzz", self.md.guid.encode(), Path(self.unzip, "resources").as_uri().encode(), 1
        if how == "guid":
            guid = b"{00000000-0000-0000-0000-000000000000}"
        elif how == "me":
            typ = 0
        elif how == "null_res":
            res = None
        elif how == "empty_res":
            res = b""
        elif how == "missing_res":
            res = b"file:///nonexistent/resources"
        elif how == "name":
            name = b"fuzz\xff\xfe%n%s"
        elif how == "relative_res":
            res = b"resources"
        elif how == "http_res":
            res = b"http://example.com/resources"
        self.counts["calls"] += 1
        c = self.fmu.fmi2Instantiate(name, typ, guid, res, byref(self.cb), 0, 1 if logging_on else 0)
        if how != "good":
            if c:
                raise Violation(f"instantiate({how}) returned an instance")
            self.counts["refused"] += 1
            return
        if not c:
            raise Violation("instantiate(good) returned NULL")
        self.c = c
        self.reset_model()

    def run(self, calls):
        for k, call in enumerate(calls):
            try:
                self.one(call)
            except Violation as exc:
                raise Violation(f"call {k} {call!r}: {exc}") from None

    def one(self, call):
        kind = call[0]
        if kind == "instantiate":
            if self.c is not None and call[1] == "good":
                return
            return self.instantiate(call[1], *(call[2:] or [False]))
        if kind == "free":
            if self.c is not None:
                self.fmu.fmi2FreeInstance(self.c)
                self.stale, self.c = self.c, None
            return
        if kind == "stale":
            if self.stale is not None:
                st = self.call("fmi2DoStep", self.stale, 0.0, self.h, 1)
                if st in (0, 1):
                    raise Violation("doStep on a freed instance returned OK")
            return
        if kind == "reinstantiate":
            if self.c is not None:
                self.fmu.fmi2FreeInstance(self.c)
                self.stale, self.c = self.c, None
            return self.instantiate("good")
        if self.c is None:
            return
        getattr(self, "do_" + kind)(*call[1:])

    # -- the calls
    def do_setup(self, how):
        start, stop, tol = 0.0, 1.0, 1e-6
        tol_def, stop_def = 1, 1
        bad = how != "good"
        if how == "nan":
            start = float("nan")
        elif how == "inf":
            start = float("inf")
        elif how == "stop_lt":
            start, stop = 1.0, 0.5
        elif how == "tol0":
            tol = 0.0
        elif how == "tolneg":
            tol = -1.0
        elif how == "stop_nan":
            stop = float("nan")
        before = self.snapshot()
        st = self.call("fmi2SetupExperiment", self.c, tol_def, tol, start, stop_def, stop)
        self.expect(st, bad or self.phase != "instantiated", f"setupExperiment({how})", before)
        if st == 0:
            self.time = start

    def do_enter(self):
        before = self.snapshot()
        st = self.call("fmi2EnterInitializationMode", self.c)
        self.expect(st, self.phase != "instantiated", "enterInitializationMode", before)
        if st == 0:
            self.phase = "init"

    def do_exit(self):
        before = self.snapshot()
        st = self.call("fmi2ExitInitializationMode", self.c)
        self.expect(st, self.phase != "init" or bool(self.pending),
                    f"exitInitializationMode (pending bad {sorted(self.pending)[:3]})", before)
        if st == 0:
            self.phase = "step"

    def do_terminate(self):
        before = self.snapshot()
        st = self.call("fmi2Terminate", self.c)
        self.expect(st, self.phase == "terminated", "terminate", before)
        if st == 0:
            self.phase = "terminated"

    def do_reset(self):
        st = self.call("fmi2Reset", self.c)
        self.expect(st, False, "reset", None)
        if st == 0:
            states, blobs = self.states, self.blobs
            self.reset_model()
            self.states, self.blobs = states, blobs

    def do_step(self, how):
        t, h = self.time, self.h
        bad = how != "good"
        if how == "zero":
            h = 0.0
        elif how == "neg":
            h = -self.h
        elif how == "nan":
            h = float("nan")
        elif how == "inf":
            h = float("inf")
        elif how == "huge":
            h = 1e9
        elif how == "wrong_t":
            t = self.time + 10.0
        elif how == "nan_t":
            t = float("nan")
        before = self.snapshot()
        key = (t, h, self.accepted)
        st = self.call("fmi2DoStep", self.c, t, h, 1)
        self.expect(st, bad or self.phase != "step" or bool(self.pending),
                    f"doStep({how}, pending bad {sorted(self.pending)[:3]})", before)
        if st == 0:
            self.time = t + h
            self.last_discard = None
            # after a successful step the reported time must be t + h
            got = c_double()
            if self.call("fmi2GetRealStatus", self.c, 2, byref(got)) != 0 or got.value != t + h:
                raise Violation(f"lastSuccessfulTime {got.value!r} after a step to {t + h!r}")
        elif st in NOT_OK:
            # fmi2Terminated (docs/native.md): true for a Discard with a non-finite time or size
            # (it can never succeed) and for one that repeats the step discarded last with the
            # same time, size and values (it would fail alike); where a value was set in between
            # it may have been set to the value it had: either answer then; false otherwise
            same_step = st == 2 and key[:2] == (self.last_discard or ())[:2]
            must = st == 2 and not (math.isfinite(t) and math.isfinite(h)) or same_step and key == self.last_discard
            term = c_int(1)
            either = same_step and not must
            if self.call("fmi2GetBooleanStatus", self.c, 3, byref(term)) == 0 and (
                    bool(term.value) != must and not either):
                raise Violation(f"fmi2Terminated reads {bool(term.value)} after a refused step"
                                f"{' repeated unchanged' if must else ''}")
            if st == 2:
                self.last_discard = key

    def do_set(self, vr, typ, value):
        specs = self.by_vr.get(vr, [])
        spec = next((s for s in specs if s["type"] == typ), None)
        before = self.snapshot()
        arr_vr = (c_uint * 1)(vr)
        must, pending_bad = spec is None, False
        if typ == "Real":
            x = float(value[0]) if isinstance(value, list) else float(value)
            must |= not math.isfinite(x)
            if spec is not None and math.isfinite(x):
                pending_bad = (spec["min"] is not None and x < spec["min"]) or (
                    spec["max"] is not None and x > spec["max"])
            st = self.call("fmi2SetReal", self.c, arr_vr, 1, (c_double * 1)(x))
        elif typ in ("Integer", "Enumeration"):
            x = int(value)
            if spec is not None:
                pending_bad = (spec["min"] is not None and x < spec["min"]) or (
                    spec["max"] is not None and x > spec["max"])
            st = self.call("fmi2SetInteger", self.c, arr_vr, 1, (c_int * 1)(x))
        elif typ == "Boolean":
            st = self.call("fmi2SetBoolean", self.c, arr_vr, 1, (c_int * 1)(int(value)))
        else:
            if isinstance(value, list):
                raw = bytes.fromhex(value[1])
                must = True  # not UTF-8
            else:
                raw = value.encode()
            st = self.call("fmi2SetString", self.c, arr_vr, 1, (ctypes.c_char_p * 1)(raw))
        if spec is not None:
            settable = self.phase in ("instantiated", "init") or (
                self.phase == "step" and (spec["causality"] == "input" or spec["variability"] == "tunable"))
            must |= spec["causality"] not in ("parameter", "input") or not settable
        self.expect(st, must, f"set{typ}({vr}, {value!r})", before)
        if st == 0 and spec is not None:
            self.accepted += 1
            if pending_bad:
                self.pending[vr] = value
            else:
                self.pending.pop(vr, None)

    def do_get(self, vr, typ):
        specs = self.by_vr.get(vr, [])
        spec = next((s for s in specs if s["type"] == typ), None)
        arr = (c_uint * 1)(vr)
        before = self.snapshot()
        if typ == "Real":
            st = self.call("fmi2GetReal", self.c, arr, 1, (c_double * 1)())
        elif typ in ("Integer", "Enumeration"):
            st = self.call("fmi2GetInteger", self.c, arr, 1, (c_int * 1)())
        elif typ == "Boolean":
            st = self.call("fmi2GetBoolean", self.c, arr, 1, (c_int * 1)())
        else:
            st = self.call("fmi2GetString", self.c, arr, 1, (ctypes.c_char_p * 1)())
        self.expect(st, spec is None, f"get{typ}({vr})", before)

    def do_state_get(self, slot):
        ptr = self.states[slot][0] if self.states[slot] else c_void_p()
        st = self.call("fmi2GetFMUstate", self.c, byref(ptr))
        self.expect(st, False, "getFMUstate", None)
        if st == 0:
            self.states[slot] = (ptr, self.phase, self.time, dict(self.pending))

    def do_state_set(self, slot):
        before = self.snapshot()
        entry = self.states[slot]
        ptr = entry[0] if entry else c_void_p(0xDEADBEEF0 + slot * 16)  # (never a state)
        st = self.call("fmi2SetFMUstate", self.c, ptr)
        self.expect(st, entry is None, f"setFMUstate(slot {slot}{'' if entry else ', bad pointer'})", before)
        if st == 0:
            _, self.phase, self.time, pending = entry
            self.pending, self.last_discard = dict(pending), None

    def do_state_free(self, slot):
        entry = self.states[slot]
        if entry is None:
            ptr = c_void_p(0xDEADBEEF0 + slot * 16)
            st = self.call("fmi2FreeFMUstate", self.c, byref(ptr))
            self.expect(st, True, "freeFMUstate(bad pointer)", None)
            return
        freed = c_void_p(entry[0].value)
        st = self.call("fmi2FreeFMUstate", self.c, byref(entry[0]))
        self.expect(st, False, "freeFMUstate", None)
        self.states[slot] = None
        if st == 0:  # a use after free must be refused
            before = self.snapshot()
            st = self.call("fmi2SetFMUstate", self.c, freed)
            self.expect(st, True, "setFMUstate(freed state)", before)

    def do_serialize(self, slot, how):
        entry = self.states[slot]
        if entry is None:
            return
        size = c_size_t()
        st = self.call("fmi2SerializedFMUstateSize", self.c, entry[0], byref(size))
        self.expect(st, False, "serializedFMUstateSize", None)
        if st != 0:
            return
        n = size.value - (1 if how == "short" else 0)
        buf = create_string_buffer(max(n, 1))
        st = self.call("fmi2SerializeFMUstate", self.c, entry[0], buf, n)
        self.expect(st, how == "short", f"serializeFMUstate({how})", None)
        if st == 0:
            self.blobs[slot] = (buf.raw[:n], *entry[1:])

    def do_deserialize(self, slot, how):
        blob_entry = self.blobs[slot]
        if how == "blob" and blob_entry is None:
            return
        rng = random.Random(slot * 7919 + len(how))
        if how == "blob":
            data = blob_entry[0]
        elif how == "garbage":
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 400)))
        elif how == "truncated":
            data = blob_entry[0][: len(blob_entry[0]) // 2] if blob_entry else b"FMUSTATE\x01"
        elif how == "flipped":
            if blob_entry is None:
                return
            b = bytearray(blob_entry[0])
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
            data = bytes(b)
        elif how == "version":
            data = (blob_entry[0][:8] + b"\x63\x00" + blob_entry[0][10:]) if blob_entry else b"FMUSTATE\x63\x00"
        elif how == "foreign":
            if not self.foreign:
                return
            data = self.foreign
        elif how == "pickle":
            import pickle

            data = pickle.dumps({"values": {}, "state": None})
        else:
            data = b""
        ptr = c_void_p()
        buf = (c_char * max(len(data), 1)).from_buffer_copy(data or b"\0")
        before = self.snapshot()
        st = self.call("fmi2DeSerializeFMUstate", self.c, buf, len(data), byref(ptr))
        self.expect(st, how != "blob", f"deSerializeFMUstate({how}, {len(data)} bytes)", before)
        if st == 0:
            old = self.states[slot]
            if old is not None:
                self.call("fmi2FreeFMUstate", self.c, byref(old[0]))
            self.states[slot] = (ptr, *blob_entry[1:])

    def do_status(self, how):
        before = self.snapshot()
        if how == "real_last":
            v = c_double()
            st = self.call("fmi2GetRealStatus", self.c, 2, byref(v))
            self.expect(st, False, "getRealStatus(lastSuccessfulTime)", None)
            if st == 0 and not (v.value == self.time):
                raise Violation(f"lastSuccessfulTime {v.value!r}, expected {self.time!r}")
        elif how == "bool_term":
            v = c_int()
            st = self.call("fmi2GetBooleanStatus", self.c, 3, byref(v))
            self.expect(st, False, "getBooleanStatus(terminated)", None)
        elif how == "real_other":
            st = self.call("fmi2GetRealStatus", self.c, 0, byref(c_double()))
            self.expect(st, True, "getRealStatus(doStepStatus)", before)
        elif how == "status":
            st = self.call("fmi2GetStatus", self.c, 1, byref(c_int()))
            self.expect(st, True, "getStatus(pending)", before)
        elif how == "int":
            st = self.call("fmi2GetIntegerStatus", self.c, 0, byref(c_int()))
            self.expect(st, True, "getIntegerStatus", before)
        elif how == "str":
            st = self.call("fmi2GetStringStatus", self.c, 0, byref(ctypes.c_char_p()))
            self.expect(st, True, "getStringStatus", before)
        else:
            st = self.call("fmi2GetRealStatus", self.c, 2, None)
            self.expect(st, True, "getRealStatus(NULL)", before)

    def do_logging(self, on, cats):
        if cats == "none":
            st = self.call("fmi2SetDebugLogging", self.c, int(on), 0, None)
            self.expect(st, False, "setDebugLogging", None)
        else:
            names = [b"logStatusError", b"logAll"] if cats == "known" else [b"nonsense%n"]
            arr = (ctypes.c_char_p * len(names))(*names)
            st = self.call("fmi2SetDebugLogging", self.c, int(on), len(names), arr)
            self.expect(st, cats == "unknown", f"setDebugLogging({cats})", None)

    def do_null(self, what):
        before = self.snapshot()
        if what == "setReal":
            st = self.call("fmi2SetReal", self.c, None, 3, None)
        elif what == "getReal":
            st = self.call("fmi2GetReal", self.c, None, 3, None)
        elif what == "setString":
            vr = next((v["vr"] for v in self.vars if v["type"] == "String"), self.reals[0])
            st = self.call("fmi2SetString", self.c, (c_uint * 1)(vr), 1, (ctypes.c_char_p * 1)(None))
        elif what == "getString":
            st = self.call("fmi2GetString", self.c, None, 2, None)
        elif what == "state":
            st = self.call("fmi2GetFMUstate", self.c, None)
        elif what == "serialize":
            st = self.call("fmi2SerializedFMUstateSize", self.c, None, byref(c_size_t()))
        elif what == "deserialize":
            st = self.call("fmi2DeSerializeFMUstate", self.c, None, 10, byref(c_void_p()))
        elif what == "size":
            st = self.call("fmi2GetReal", self.c, (c_uint * 1)(self.reals[0]), 2**40, (c_double * 1)())
        else:
            st = self.call("fmi2GetBooleanStatus", self.c, 3, None)
        self.expect(st, True, f"null({what})", before)

    def do_unsupported(self):
        before = self.snapshot()
        st = self.call("fmi2CancelStep", self.c)
        self.expect(st, True, "cancelStep", before)


# ---------------------------------------------------------------------- processes


def _zygote(fmu: str, jobs_r, results_w, calls_per_seq: int, foreign: str | None):
    """Child of the parent for one FMU: loads it once, then forks one process per sequence."""
    from fmpy import extract

    md, variables, h = _variables(fmu)
    unzip = extract(fmu)
    foreign_blob = _foreign_blob(foreign) if foreign else None
    # warm up (imports, compiled kernels) in the zygote so that each fork is cheap
    warm = Runner(fmu, unzip, md, variables, h, None)
    try:
        warm.run([["instantiate", "good"], ["setup", "good"], ["enter"], ["exit"], ["step", "good"], ["free"]])
    except Violation:
        pass
    os.write(results_w, b'{"ready": true}\n')
    rfile = os.fdopen(jobs_r, "r")
    for line in rfile:
        job = json.loads(line)
        if job is None:
            break
        seed, timeout = job["seed"], job["timeout"]
        calls = generate(variables, seed, calls_per_seq)
        r, w = os.pipe()
        t0 = time.monotonic()
        pid = os.fork()
        if pid == 0:  # the sequence's own process
            os.close(r)
            if not os.environ.get("FUZZ_VERBOSE"):  # (the facades echo every error on stderr)
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, 2)
            result = {"class": "ok"}
            try:
                runner = Runner(fmu, unzip, md, variables, h, foreign_blob)
                runner.run(calls)
                result["counts"] = runner.counts
            except Violation as exc:
                result = {"class": "violation", "message": str(exc)}
            except BaseException as exc:  # a harness error, reported as such
                result = {"class": "violation", "message": f"fuzzer: {type(exc).__name__}: {exc}"}
            os.write(w, json.dumps(result).encode() + b"\n")
            os.close(w)
            os._exit(0)
        os.close(w)
        data, deadline = b"", t0 + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            ready, _, _ = select.select([r], [], [], left)
            if not ready:
                break
            chunk = os.read(r, 65536)
            if not chunk:
                break
            data += chunk
        os.close(r)
        hung = time.monotonic() >= deadline and not data.endswith(b"\n")
        if hung:
            os.kill(pid, signal.SIGKILL)
        _, status = os.waitpid(pid, 0)
        if hung:
            result = {"class": "hang", "message": f"no result within {timeout} s"}
        elif os.WIFSIGNALED(status) or (os.WIFEXITED(status) and os.WEXITSTATUS(status) != 0) or not data:
            how = (f"signal {os.WTERMSIG(status)}" if os.WIFSIGNALED(status)
                   else f"exit status {os.WEXITSTATUS(status) if os.WIFEXITED(status) else '?'}")
            result = {"class": "crash", "message": how}
        else:
            result = json.loads(data.decode().splitlines()[-1])
        result.update(fmu=fmu, seed=seed, seconds=round(time.monotonic() - t0, 3))
        if result["class"] in ("crash", "hang"):
            result["calls"] = calls
        os.write(results_w, (json.dumps(result) + "\n").encode())
    os._exit(0)


def _foreign_blob(fmu: str) -> bytes | None:
    """A serialized state of another FMU (fmpy, in this process)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(fmu)
    inst = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu), modelIdentifier=md.coSimulation.modelIdentifier,
                     instanceName="foreign")
    inst.instantiate()
    inst.setupExperiment(startTime=0.0)
    inst.enterInitializationMode()
    inst.exitInitializationMode()
    blob = bytes(inst.serializeFMUstate(inst.getFMUstate()))
    inst.terminate()
    inst.freeInstance()
    return blob


def fuzz(fmus: list, sequences: int, seed: int = 0, calls: int = 30, jobs: int = 2, timeout: float = 60.0,
         replay_dir: Path | None = None, log=print, progress: int = 500) -> dict:
    """Run ``sequences`` sequences per FMU (seeds seed, seed+1, ...); returns the summary."""
    fmus = [str(Path(f).resolve()) for f in fmus]
    t0 = time.monotonic()
    pending = [(f, seed + k) for k in range(sequences) for f in fmus]
    # one zygote per (FMU, job slot): the FMUs' own Pythons stay apart (one FMU per process)
    workers = []
    for f in fmus:
        foreign = next((g for g in fmus if g != f), None)
        for _ in range(max(1, jobs // len(fmus)) if jobs >= len(fmus) else 1):
            jr, jw = os.pipe()
            rr, rw = os.pipe()
            pid = os.fork()
            if pid == 0:
                os.close(jw)
                os.close(rr)
                try:
                    _zygote(f, jr, rw, calls, foreign)
                except BaseException:
                    import traceback

                    traceback.print_exc()
                finally:
                    os._exit(1)
            os.close(jr)
            os.close(rw)
            workers.append({"fmu": f, "pid": pid, "jobs": os.fdopen(jw, "w"), "results": rr, "busy": False,
                            "buf": b""})
    for w in workers:  # the zygotes load and warm up their FMU (numba may compile: no deadline)
        while b"\n" not in w["buf"]:
            chunk = os.read(w["results"], 4096)
            if not chunk:
                raise RuntimeError(f"fuzzer: the worker of {w['fmu']} died while loading it")
            w["buf"] += chunk
        line, w["buf"] = w["buf"].split(b"\n", 1)
        assert json.loads(line) == {"ready": True}, line
    t0 = time.monotonic()
    results, active = [], {}
    limit = max(1, jobs)
    queue = list(pending)
    while queue or active:
        for w in workers:
            if not queue or len(active) >= limit or w["busy"]:
                continue
            job = next((j for j in queue if j[0] == w["fmu"]), None)
            if job is None:
                continue
            queue.remove(job)
            w["jobs"].write(json.dumps({"seed": job[1], "timeout": timeout}) + "\n")
            w["jobs"].flush()
            w["busy"] = True
            active[w["results"]] = w
        if not active:
            break
        ready, _, _ = select.select(list(active), [], [], timeout + 300)
        if not ready:  # a zygote itself is stuck
            raise RuntimeError("fuzzer: no result from any worker")
        for fd in ready:
            w = active[fd]
            chunk = os.read(fd, 1 << 20)
            if not chunk:
                raise RuntimeError(f"fuzzer: the worker of {w['fmu']} died")
            w["buf"] += chunk
            while b"\n" in w["buf"]:
                line, w["buf"] = w["buf"].split(b"\n", 1)
                res = json.loads(line)
                results.append(res)
                if len(results) % progress == 0:
                    log(f"{len(results)} sequences, {time.monotonic() - t0:.0f} s, "
                        f"{sum(r['class'] != 'ok' for r in results)} not ok")
                w["busy"] = False
                del active[fd]
                if res["class"] != "ok":
                    log(f"{res['class']}: {Path(res['fmu']).name} seed {res['seed']}: {res.get('message')}")
                    if res["class"] in ("crash", "hang") and replay_dir is not None:
                        replay_dir.mkdir(parents=True, exist_ok=True)
                        path = replay_dir / f"{Path(res['fmu']).stem}-{res['seed']}.json"
                        path.write_text(json.dumps({"fmu": res["fmu"], "seed": res["seed"],
                                                    "calls": res["calls"]}, indent=0))
                        res["replay"] = str(path)
    for w in workers:
        w["jobs"].write("null\n")
        w["jobs"].close()
        os.waitpid(w["pid"], 0)
    elapsed = time.monotonic() - t0
    summary = {"sequences": len(results), "seconds": round(elapsed, 1),
               "per_second": round(len(results) / elapsed, 2) if elapsed else None,
               "seeds": [seed, seed + sequences - 1], "calls_per_sequence": calls}
    for cls in ("ok", "violation", "crash", "hang"):
        summary[cls] = sum(r["class"] == cls for r in results)
    summary["by_fmu"] = {Path(f).stem: {cls: sum(r["class"] == cls and r["fmu"] == f for r in results)
                                        for cls in ("ok", "violation", "crash", "hang")} for f in fmus}
    summary["calls"] = sum(r.get("counts", {}).get("calls", 0) for r in results)
    summary["refused_calls"] = sum(r.get("counts", {}).get("refused", 0) for r in results)
    summary["failures"] = [{k: r[k] for k in ("fmu", "seed", "class", "message", "replay") if k in r}
                           for r in results if r["class"] != "ok"]
    return summary


def replay(path: Path) -> None:
    """Run a replay file's calls in this process (a crash takes it down: that is the point)."""
    from fmpy import extract

    spec = json.loads(Path(path).read_text())
    md, variables, h = _variables(spec["fmu"])
    runner = Runner(spec["fmu"], extract(spec["fmu"]), md, variables, h, None)
    for k, call in enumerate(spec["calls"]):
        print(k, call, flush=True)
        runner.one(call)
    print("replay finished without a crash")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("fmus", nargs="*")
    ap.add_argument("--sequences", type=int, default=100, help="sequences per FMU")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--calls", type=int, default=30, help="random calls per sequence")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds before a sequence counts as hung")
    ap.add_argument("--replay-dir", type=Path, default=Path("fuzz_replay"))
    ap.add_argument("--json", type=Path)
    ap.add_argument("--replay", type=Path)
    args = ap.parse_args(argv)
    if args.replay:
        replay(args.replay)
        return 0
    summary = fuzz(args.fmus, args.sequences, args.seed, args.calls, args.jobs, args.timeout, args.replay_dir)
    text = json.dumps(summary, indent=1)
    print(text)
    if args.json:
        args.json.write_text(text)
    return 0 if summary["ok"] == summary["sequences"] else 1


if __name__ == "__main__":
    sys.exit(main())
