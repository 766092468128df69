"""Every declared min/max of the four product FMUs is a value the FMU accepts.

FMI importers (Dymola, Simulink, OMSimulator, libcosim) offer a variable's declared range; each
bound of each parameter and input, set alone (the others at their start values), must pass
fmi2ExitInitializationMode and one fmi2DoStep(0, 1e-4) with finite outputs -- or, for a parameter
a rule ties to others (each library's CROSS_RULES: an inertia tensor, a damper, the rod axis, the
closed mechanism, the Suspension's block inertia, the motor's pull-out torque at the 'steady'
start; their ranges are physical so that another machine's consistent set is accepted), be
refused at initialisation with a message naming it and a partner; a value just outside a bound
must be refused with a message naming the variable. Inputs a default run
ignores are taken where the model uses them (the pressure input with pressure_source = input,
the torque with drive = torque, the gas model's volume with volume_source = input). The cases
run on the facade objects in a subprocess (tests/_declared_ranges_checks.py): the stepping is
the FMUs' own, without building and loading an FMU per bound."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from compressor_dynamics import motor, parameters, suspension, valves

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def results() -> dict:
    run = subprocess.run([sys.executable, str(ROOT / "tests" / "_declared_ranges_checks.py")], cwd=ROOT,
                         env={**os.environ, "PYTHONPATH": f"{ROOT / 'fmu_src'}:{ROOT}"},
                         capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("model", ["CompressorDynamics", "GasCycle", "InductionMotor", "Suspension"])
def test_every_declared_bound_is_accepted_and_just_outside_refused(results, model):
    r = results[model]
    assert r["problems"] == []
    assert r["refused_outside"] == r["bounds"]  # every bound: just outside is refused, naming the variable
    assert r["stepped"] >= {"CompressorDynamics": 190, "GasCycle": 60, "InductionMotor": 20,
                            "Suspension": 54}[model]  # (the others equal a start value: the default run)
    # (the bounds a rule refuses alone, measured: 67 of CompressorDynamics' 376; 12 of Suspension's 66,
    # the inertia's; 9 of InductionMotor's 32, the pull-out torque's; none of GasCycle's)
    assert r["refused_by_rule"] <= {"CompressorDynamics": 70, "GasCycle": 0, "InductionMotor": 9,
                                    "Suspension": 12}[model]


def test_every_preset_lies_in_the_library_ranges():
    """The library's ranges hold every shipped preset (from_flat validates them)."""
    for name in parameters.PRESETS:
        flat = parameters.preset(name).to_flat()
        assert parameters.from_flat(flat).to_flat() == flat
    for info in parameters.PARAMETER_INFO:
        if info.fixed:
            assert info.min == info.max == parameters.preset().to_flat()[info.name], info.name
    tied = {n for _, names in parameters.CROSS_RULES for n in names}
    assert tied <= set(parameters.PARAMETER_NAMES) and not any(i.fixed for i in parameters.PARAMETER_INFO if i.name in tied)
    p = motor.motor_preset()
    for info in motor.MOTOR_PARAMETER_INFO:
        assert info.min <= getattr(p, info.name) <= info.max, info.name
    valves.GasCycleParams()  # (validates the defaults against VALVE_ / GAS_PARAMETER_INFO)
    suspension.suspension_preset()


def test_cross_rules_name_every_parameter_they_tie():
    """Each value within its declared range, the combination not: the library's rule refuses it and
    its message names the parameters involved (docs/fmu_interface.md, "Rules between parameters")."""
    p = parameters.preset()
    cases = [
        ({"bearing.primary.damping.xx": 1e4, "bearing.primary.damping.xy": 2e5},
         ["bearing.primary.damping.xx", "bearing.primary.damping.xy", "bearing.primary.damping.yx"]),
        ({"rotor.inertia.zz": 1e-5, "rotor.inertia.xz": 3.5e-4}, ["rotor.inertia.zz", "rotor.inertia.xz"]),
        ({"cylinder.offset": 0.02, "piston.pin.y": 0.01, "rotor.eccentric.x": 0.01},
         ["cylinder.offset", "piston.pin.y", "rotor.eccentric.x", "rod.pin.x", "rod.big_end.x"]),
        ({"cycle.suction_pressure": 9e5, "cycle.discharge_pressure": 5e5},
         ["cycle.suction_pressure", "cycle.discharge_pressure"]),
        ({"piston.skirt.x": 0.0, "piston.top.x": 0.0}, ["piston.skirt.x", "piston.top.x"]),
    ]
    for changes, names in cases:
        for n, v in changes.items():
            info = next(i for i in parameters.PARAMETER_INFO if i.name == n)
            assert info.min <= v <= info.max, n
        with pytest.raises(ValueError) as err:
            p.replace(**changes)
        assert all(n in str(err.value) for n in names), str(err.value)
    slow = motor.motor_preset(rotor_resistance=100.0)  # within its range; 0.9 N m within start_load_torque's
    with pytest.raises(ValueError, match="exceeds the motor's pull-out torque") as err:
        motor.steady_state_speed(slow, 0.9)
    # (the library's load_torque is the FMU's start_load_torque, the rule's first name)
    assert all(n in str(err.value) for n in motor.CROSS_RULES[0][1][1:]), str(err.value)
    s = suspension.suspension_preset()
    skew = s.inertia.copy()
    skew[0, 1] = skew[1, 0] = 0.05  # within inertia.xy's range; the tensor no longer positive definite
    assert suspension.PARAMETER_RANGES["inertia.xy"][0] <= 0.05 <= suspension.PARAMETER_RANGES["inertia.xy"][1]
    with pytest.raises(ValueError, match="positive definite") as err:
        s.replace(inertia=skew)
    assert all(n in str(err.value) for n in suspension.CROSS_RULES[0][1]), str(err.value)


def test_another_compressors_consistent_set_is_taken():
    """The ranges of the parameters a rule ties are physical, not the preset's neighbourhood: a rod
    ten times heavier in every inertia entry, a crank pin moved along the shaft with the cylinder,
    a rod axis through the rod's centre of gravity, and kurka2012-static's dampers all pass the
    library's validation (files, the FMU's parameters) within the declared ranges."""
    p = parameters.preset()
    flat = p.to_flat()
    info = {i.name: i for i in parameters.PARAMETER_INFO}
    sets = [
        {f"rod.inertia.{k}": 10 * flat[f"rod.inertia.{k}"] for k in ("xx", "yy", "zz", "xy", "xz", "yz")},
        {"rotor.eccentric.z": flat["rotor.eccentric.z"] + 0.01, "cylinder.height": flat["cylinder.height"] + 0.01},
        {"rod.big_end.z": 0.0, "rod.pin.z": 0.0, "cylinder.height": flat["rotor.eccentric.z"] - flat["piston.pin.z"]},
        {k: v for k, v in parameters.preset("kurka2012-static").to_flat().items() if ".damping." in k},
    ]
    for changes in sets:
        for n, v in changes.items():
            assert info[n].min <= v <= info[n].max, n
        q = parameters.from_flat({**flat, **changes})
        assert all(q.to_flat()[n] == v for n, v in changes.items())
