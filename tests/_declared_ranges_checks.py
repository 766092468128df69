"""Every declared bound of the four product FMUs, on their facade objects in this process
(no pythonfmu wrapper, no FMU build): run by tests/test_declared_ranges.py in a subprocess (a
test process must not import fmu_support or a facade script, which the FMUs it loads would then
share: tests/test_fmu_compressor.py). Prints one JSON object: per model, the cases checked and
the problems found."""

from __future__ import annotations

import importlib
import json
import math
import sys

H = 1e-4  # the communication step taken at each bound (the audit's: doStep(0, 1e-4))
MODELS = ("CompressorDynamics", "GasCycle", "InductionMotor", "Suspension")
# Inputs that a default run ignores: their bounds are taken where the model uses them.
CONTEXT = {
    "CompressorDynamics": {"pressure": {"pressure_source": "input"}, "pressure_rate": {"pressure_source": "input"},
                           "torque": {"drive": "torque"}, "torque_rate": {"drive": "torque"}},
    "GasCycle": {"cylinder.volume": {"volume_source": "input"}, "cylinder.volume_rate": {"volume_source": "input"}},
}


def _bounds(spec):
    """The declared (inclusive) bounds of a variable, as the modelDescription writes them."""
    out = []
    for which, away in (("min", math.inf), ("max", -math.inf)):
        b = getattr(spec, which)
        if b is None:
            continue
        b = float(b) if spec.is_real else int(b)
        if spec.strict:  # (fmu_support.model_description: the nearest double inside)
            b = math.nextafter(b, away)
        out.append((which, b))
    return out


def _outside(spec, which, b):
    if not spec.is_real:
        return b - 1 if which == "min" else b + 1
    step = max(abs(b), 1.0) * 1e-9  # just outside (a relative nudge: nextafter of 0 is 5e-324)
    return b - step if which == "min" else b + step


def _instance(cls, name, strings, value):
    """A facade past fmi2EnterInitializationMode with ``strings`` and ``name = value`` set: (f, vr)."""
    f = cls(instance_name="ranges", resources=None)
    vr = {v.name: v.value_reference for v in f.vars.values()}
    f.setup_experiment(0.0)
    f.enter_initialization_mode()
    if strings:
        f.set_string([vr[k] for k in strings], list(strings.values()))
    if isinstance(value, float):
        f.set_real([vr[name]], [value])
    else:
        f.set_integer([vr[name]], [value])
    return f, vr


def _errors(f) -> str:
    return " | ".join(m.msg for m in f.log_queue if m.status.name == "error")


RULES = {"CompressorDynamics": "parameters", "InductionMotor": "motor", "Suspension": "suspension"}
"""The library module whose CROSS_RULES (rule, the FMU's parameter names) tie a model's parameters."""


def _rule_partners(model: str) -> dict:
    """name: the other parameters a rule ties it to (the model's ``CROSS_RULES``, RULES)."""
    if model not in RULES:
        return {}
    rules = importlib.import_module(f"compressor_dynamics.{RULES[model]}").CROSS_RULES
    return {n: [m for m in names if m != n] for _, names in rules for n in names}


def check(model: str) -> dict:
    partners = _rule_partners(model)
    mod = importlib.import_module(model)
    cls = getattr(mod, model)
    cls.echo_errors = False
    proto = cls(instance_name="proto", resources=None)
    outputs = [n for n, s in proto.specs.items() if s.causality == "output" and s.is_real]
    problems = [f"{n}: a rule's name, not a parameter of the FMU" for n in partners
                if n not in proto.specs or proto.specs[n].causality != "parameter"]
    cases = [(n, s, which, b) for n, s in proto.specs.items()
             if s.causality in ("parameter", "input") and (s.is_real or type(s.start) is int)
             for which, b in _bounds(s)]
    accepted, by_rule, refused = 0, 0, 0
    for name, spec, which, b in cases:
        strings = CONTEXT.get(model, {}).get(name, {})
        if b != spec.start or strings:  # (a bound equal to the start value is the default run's case)
            f, vr = _instance(cls, name, strings, b)
            try:
                f.exit_initialization_mode()
                if not f.do_step(0.0, H):
                    problems.append(f"{name} = {b!r} ({which}): the step failed: {_errors(f)}")
                else:
                    y = f.get_real([vr[o] for o in outputs])
                    bad = [o for o, v in zip(outputs, y) if not math.isfinite(v)]
                    if bad:
                        problems.append(f"{name} = {b!r} ({which}): outputs not finite: {bad[:3]}")
                    else:
                        accepted += 1
            except Exception as exc:  # (fmu_support's FmuError: the logged refusal)
                # a bound alone may break a rule that ties it to others at their start values:
                # refused at initialisation, the message naming the parameter and a partner
                if name in str(exc) and any(m in str(exc) for m in partners.get(name, ())):
                    by_rule += 1
                else:
                    problems.append(f"{name} = {b!r} ({which}): refused: {exc}")
        x = _outside(spec, which, b)
        f, _ = _instance(cls, name, strings, x)
        try:
            f.exit_initialization_mode()
            problems.append(f"{name} = {x!r} (just outside its {which}) was accepted")
        except Exception as exc:
            if name in str(exc) and ("must be" in str(exc)):
                refused += 1
            else:
                problems.append(f"{name} = {x!r} (just outside its {which}): the message does not name it: {exc}")
    # the default run (every bound equal to a start value stands for itself in it)
    f, vr = cls(instance_name="default", resources=None), None
    f.setup_experiment(0.0)
    f.enter_initialization_mode()
    f.exit_initialization_mode()
    if not f.do_step(0.0, H):
        problems.append(f"the default run's step failed: {_errors(f)}")
    return {"bounds": len(cases), "stepped": accepted, "refused_by_rule": by_rule, "refused_outside": refused,
            "problems": problems}


if __name__ == "__main__":
    print(json.dumps({m: check(m) for m in (sys.argv[1:] or MODELS)}))
