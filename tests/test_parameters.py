"""Parameters: the presets against docs/parameters.md, files, validation, immutability.

The expected values are typed here from docs/parameters.md (Tables 1 and 2 as decoded, and
"The kurka2012 preset"), in the form printed there.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re

import numpy as np
import pytest

from compressor_dynamics import parameters as P
from compressor_dynamics.parameters import from_flat, load, preset, save


def eq(actual, expected):
    """Equal to docs/parameters.md's value (to the last bit of the product it is written as)."""
    np.testing.assert_allclose(np.asarray(actual, dtype=float), np.asarray(expected, dtype=float), rtol=1e-15, atol=0)


def journal(m):
    out = np.zeros((3, 3))
    out[:2, :2] = m
    return out


DYNAMIC = {  # Table 2, dynamic set: K [N/m], C [N s/m]
    "primary": (1e7 * np.array([[1.1, 5.0], [-4.1, 2.1]]), 1e5 * np.array([[1.5, 0.3], [0.3, 1.1]])),
    "secondary": (1e7 * np.array([[0.4, 2.3], [-1.5, 0.7]]), 1e4 * np.array([[7.6, 0.8], [0.8, 5.7]])),
    "eccentric": (1e7 * np.array([[0.6, 3.6], [-2.3, 1.2]]), 1e5 * np.array([[1.0, 0.1], [0.1, 0.8]])),
}
STATIC = {  # Table 2, static (literature) set
    "primary": (1e8 * np.array([[0.8, 3.8], [-3.1, 1.6]]), 1e6 * np.array([[2.4, 0.4], [0.4, 1.8]])),
    "secondary": (1e8 * np.array([[0.8, 4.8], [-3.1, 1.6]]), 1e6 * np.array([[4.0, 0.4], [0.4, 3.0]])),
    "eccentric": (1e8 * np.array([[0.8, 4.8], [-3.1, 1.6]]), 1e6 * np.array([[4.0, 0.4], [0.4, 3.0]])),
}
CLEARANCE = {"primary": 12e-6, "secondary": 12e-6, "eccentric": 12.5e-6, "piston_skirt": 4e-6, "piston_top": 4e-6}


@pytest.mark.parametrize("name", ["kurka2012", "kurka2012-as-printed", "kurka2012-static"])
def test_preset_table1_and_conditions(name):
    p = preset(name)
    eq(p.rotor.mass, 0.945)
    eq(p.rod.mass, 0.029)
    eq(p.piston.mass, 0.045)
    eq(p.rotor.inertia, 1e-3 * np.array([[0.99, 0, -0.01], [0, 0.99, 0], [-0.01, 0, 0.39]]))
    eq(p.rod.inertia, 1e-5 * np.diag([0.10, 0.80, 0.85]))
    eq(p.piston.inertia, 1e-5 * np.diag([0.46, 0.39, 0.33]))
    eq(p.rotor.primary, [0, 0, 0.0382])
    eq(p.rotor.secondary, [0, 0, -0.020 if name == "kurka2012-as-printed" else -0.0020])
    eq(p.rotor.eccentric, [0.0105, 0, 0.0636])
    eq(p.rod.big_end, [-0.0131, 0, 0.0004])
    eq(p.rod.pin, [0.0253, 0, 0.0004])
    eq(p.piston.pin, [0.0006, 0, 0])
    eq(p.piston.skirt, [-0.0042, 0, 0])
    eq(p.piston.top, [0.0058, 0, 0])
    eq(p.cylinder.bore, 0.0261)
    eq(p.cylinder.offset, 0.0018)
    eq(p.cylinder.height, 0.0636)
    eq(p.speed, 3261 * 2 * math.pi / 60)
    eq(p.cycle.suction_pressure, 114.8e3)
    eq(p.cycle.discharge_pressure, 1469.8e3)
    eq(p.cycle.polytropic_exponent, 1.12)
    eq(p.cycle.clearance_fraction, 0.025)
    assert p.shell_pressure == p.cycle.suction_pressure
    eq(p.gravity, 9.81)
    for b, c in CLEARANCE.items():
        eq(p.bearings[b].clearance, c)
    # derived figures of docs/parameters.md
    assert p.crank_radius == pytest.approx(0.0105)
    assert p.rod.length == pytest.approx(0.0384)
    assert p.cylinder.area == pytest.approx(math.pi * 0.0261**2 / 4)


@pytest.mark.parametrize("name", ["kurka2012", "kurka2012-as-printed", "kurka2012-static"])
def test_preset_bearings(name):
    p = preset(name)
    journals = STATIC if name == "kurka2012-static" else DYNAMIC
    for b, (k, c) in journals.items():
        eq(p.bearings[b].stiffness, journal(k))
        eq(p.bearings[b].damping, journal(c))
    for b in ("piston_skirt", "piston_top"):  # the same in both sets
        eq(p.bearings[b].stiffness, 1e7 * np.diag([0, 1, 1]))
        eq(p.bearings[b].damping, 1e3 * np.diag([0, 6, 6]))


def test_default_preset_and_flat_names():
    assert P.DEFAULT_PRESET == "kurka2012"
    flat = preset().to_flat()
    assert list(flat) == list(P.PARAMETER_NAMES)
    assert len(set(P.PARAMETER_NAMES)) == len(P.PARAMETER_NAMES)
    assert flat["bearing.primary.stiffness.yx"] == pytest.approx(-4.1e7)
    assert flat["rotor.inertia.xz"] == pytest.approx(-1e-5)
    for info in P.PARAMETER_INFO:
        assert (info.unit or info.is_string) and info.description
        v = flat[info.name]
        assert info.min is None or v >= info.min, info.name
        assert info.max is None or v <= info.max, info.name


def flat_equal(a, b):
    return a.to_flat() == b.to_flat()


@pytest.mark.parametrize("name", ["kurka2012", "kurka2012-as-printed", "kurka2012-static"])
def test_from_flat_round_trip(name):
    p = preset(name)
    assert flat_equal(from_flat(p.to_flat()), p)


@pytest.mark.parametrize("ext", ["json", "toml", "JSON"])
@pytest.mark.parametrize("name", ["kurka2012", "kurka2012-static"])
def test_save_load_round_trip(tmp_path, ext, name):
    p = preset(name).replace(**{"rotor.mass": 1.0 / 3.0, "cylinder.offset": -1.234567890123e-3})
    f = tmp_path / f"params.{ext}"
    save(p, f)
    assert flat_equal(load(f, base=None), p)  # complete file, bit-exact values
    assert flat_equal(load(f), p)
    assert sorted(x.name for x in tmp_path.iterdir()) == [f.name]  # no temp file left


def test_partial_files_on_top_of_a_preset(tmp_path):
    f = tmp_path / "part.toml"
    f.write_text('"cylinder.bore" = 0.025\n[rotor]\nmass = 0.9\n[bearing.primary.stiffness]\nxx = 2e7\n')
    q = load(f)
    assert q.rotor.mass == 0.9 and q.bearings["primary"].stiffness[0, 0] == 2e7 and q.cylinder.bore == 0.025
    want = preset().replace(**{"rotor.mass": 0.9, "bearing.primary.stiffness.xx": 2e7, "cylinder.bore": 0.025})
    assert flat_equal(q, want)
    g = tmp_path / "part.json"
    g.write_text(json.dumps({"preset": "kurka2012-static", "speed": 300.0}))
    r = load(g)
    assert r.speed == 300.0
    eq(r.bearings["primary"].stiffness, journal(STATIC["primary"][0]))
    h = tmp_path / "onbase.json"
    h.write_text('{"speed": 300.0}')
    eq(load(h, base="kurka2012-as-printed").rotor.secondary, [0, 0, -0.020])
    with pytest.raises(ValueError, match=r"onbase\.json: missing parameter"):
        load(h, base=None)


# ------------------------------------------------------------------------------------------
# Validation: ValueError naming the parameter and the rule


@pytest.mark.parametrize(
    "name,value,rule",
    [
        ("rotor.mass", -1.0, r">= 0\.01"),
        ("piston.mass", 0.0, ">="),
        ("rotor.mass", float("nan"), "finite"),
        ("rod.inertia.yy", float("inf"), "finite"),
        ("speed", float("-inf"), "finite"),
        ("bearing.primary.clearance", 0.0, ">="),
        ("bearing.eccentric.clearance", -1e-6, ">="),
        ("cycle.clearance_fraction", 0.0, ">="),
        ("bearing.primary.damping.xx", -1.0, ">= 0"),
        ("cycle.polytropic_exponent", 2.0, "<= 1.7"),
        ("rotor.mass", "heavy", "must be a number"),
        ("rotor.mass", True, "must be a number"),
    ],
)
def test_flat_value_rules(name, value, rule):
    with pytest.raises(ValueError, match=rf"^{re.escape(name)} .*{rule}"):
        preset().replace(**{name: value})


def test_negative_mass_direct():
    r = preset().rotor
    with pytest.raises(ValueError, match=r"rotor\.mass must be > 0"):
        dataclasses.replace(r, mass=-0.1)


def test_inertia_not_symmetric():
    r = preset().rotor
    bad = np.array(r.inertia)
    bad[0, 1] = 1e-5
    with pytest.raises(ValueError, match=r"rotor\.inertia must be symmetric positive definite \(it is not symmetric\)"):
        dataclasses.replace(r, inertia=bad)


# each value within its declared range, the pair not (the ranges are per variable, the rule is not)
@pytest.mark.parametrize("changes", [{"rotor.inertia.zz": 1e-5, "rotor.inertia.xz": 3.5e-4},
                                     {"rod.inertia.xx": 6e-7, "rod.inertia.xy": 2.3e-6},
                                     {"piston.inertia.yy": 1.4e-6, "piston.inertia.yz": 2.2e-6}])
def test_inertia_not_positive_definite(changes):
    body = next(iter(changes)).split(".")[0]
    with pytest.raises(ValueError, match=rf"{body}\.inertia must be symmetric positive definite") as info:
        preset().replace(**changes)
    assert all(n in str(info.value) for n in changes)  # the message names both


def test_inertia_triangle_inequality():
    changes = {"rod.inertia.xx": 1.6e-5, "rod.inertia.zz": 7.1e-6}  # xx > yy + zz
    with pytest.raises(ValueError, match=r"rod\.inertia must satisfy the triangle inequality") as info:
        preset().replace(**changes)
    assert all(n in str(info.value) for n in changes)


def test_zero_clearance_direct():
    b = preset().bearings["primary"]
    with pytest.raises(ValueError, match=r"bearing\.primary\.clearance must be > 0"):
        dataclasses.replace(b, clearance=0.0)


def test_damping_that_would_create_energy():
    # symmetric part [[1.5e5, 6.5e5], [6.5e5, 1.1e5]] is indefinite: some velocities gain energy
    with pytest.raises(ValueError, match=r"bearing\.primary\.damping .*positive semidefinite.*create energy"):
        preset().replace(**{"bearing.primary.damping.xy": 1e6})
    # a skew-symmetric part alone does no work and is accepted
    q = preset().replace(**{"bearing.primary.damping.xy": 0.3e5 + 1e4, "bearing.primary.damping.yx": 0.3e5 - 1e4})
    assert q.bearings["primary"].damping[0, 1] == 4e4


def test_other_structural_rules():
    p = preset()
    # each value within its declared range, the set not
    with pytest.raises(ValueError, match=r"cycle\.discharge_pressure must be > cycle\.suction_pressure"):
        p.replace(**{"cycle.discharge_pressure": 3e5, "cycle.suction_pressure": 5e5})
    with pytest.raises(ValueError, match=r"cylinder\.offset must satisfy \|cylinder\.offset \+ piston\.pin\.y\| "
                                         r"\+ rotor\.eccentric\.x < 0\.95 \(rod\.pin\.x - rod\.big_end\.x\)"):
        p.replace(**{"cylinder.offset": 0.02, "piston.pin.y": 0.01})
    with pytest.raises(ValueError, match=r"rotor\.primary\.z and rotor\.secondary\.z must differ"):
        p.replace(**{"rotor.primary.z": 0.01, "rotor.secondary.z": 0.01})
    # the mechanism's closure ties cylinder.height to the points (parameters.CROSS_RULES)
    with pytest.raises(ValueError, match=r"cylinder\.height must close the mechanism: rotor\.eccentric\.z - "
                                         r"rod\.big_end\.z \+ rod\.pin\.z - piston\.pin\.z"):
        p.replace(**{"cylinder.height": 0.07})
    with pytest.raises(ValueError, match=r"cylinder\.height must close the mechanism"):
        dataclasses.replace(p, cylinder=P.Cylinder(p.cylinder.bore, p.cylinder.offset, 0.07))


def test_unknown_names_suggest():
    with pytest.raises(ValueError, match=r"unknown parameter 'rotor\.mas' \(did you mean 'rotor\.mass'\?\)"):
        preset().replace(**{"rotor.mas": 1.0})
    flat = preset().to_flat()
    flat["bearing.primary.stifness.xx"] = flat.pop("bearing.primary.stiffness.xx")
    with pytest.raises(ValueError, match=r"did you mean 'bearing\.primary\.stiffness\.xx'"):
        from_flat(flat)
    with pytest.raises(ValueError, match=r"unknown preset 'kurka2013' \(did you mean 'kurka2012'\?\)"):
        preset("kurka2013")


def test_file_errors(tmp_path):
    def bad(name, text, pattern, **kw):
        f = tmp_path / name
        f.write_text(text)
        with pytest.raises(ValueError, match=pattern):
            load(f, **kw)

    bad("a.json", '{"rotor.mass": 0.9,', r"a\.json: not valid JSON")
    bad("b.toml", "[rotor\nmass = 0.9\n", r"b\.toml: not valid TOML")
    bad("c.yaml", "rotor.mass: 0.9\n", r"c\.yaml: parameter files must end in \.json or \.toml")
    bad("d.json", "[1, 2]", r"d\.json: the top level must be a table")
    bad("e.json", '{"rotor": {"mas": 0.9}}', r"e\.json: unknown parameter 'rotor\.mas' \(did you mean 'rotor\.mass'\?\)")
    bad("f.json", '{"rotor.mass": "0.9"}', r"f\.json: rotor\.mass must be a number")
    bad("g.json", '{"rotor.mass": NaN}', r"g\.json: rotor\.mass must be finite")
    bad("h.toml", '"bearing.top.clearance" = 1e-6\n', r"h\.toml: unknown parameter")
    bad("i.json", '{"rotor.mass": -2}', r"i\.json: rotor\.mass must be >= 0\.01")
    bad("j.json", '{"preset": "nope"}', r"j\.json: unknown preset 'nope'")
    bad("k.json", '{"preset": ["kurka2012"]}', r"k\.json: preset must be a preset name")
    bad("l.json", '{"rotor.mass": 0.9, "rotor": {"mass": 0.8}}', r"l\.json: parameter 'rotor\.mass' is given twice")
    with pytest.raises(ValueError, match=r"missing\.json: cannot read parameter file"):
        load(tmp_path / "missing.json")
    with pytest.raises(ValueError, match=r"out\.ini: parameter files must end in \.json or \.toml"):
        save(preset(), tmp_path / "out.ini")


# ------------------------------------------------------------------------------------------
# Immutability


def test_immutable():
    p = preset()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.speed = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.rotor.mass = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.bearings["primary"].clearance = 1.0
    with pytest.raises(ValueError, match="read-only"):
        p.rotor.inertia[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        p.bearings["eccentric"].stiffness[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        p.rotor.eccentric[0] = 1.0
    with pytest.raises(TypeError, match="immutable"):
        p.bearings["primary"] = p.bearings["secondary"]
    with pytest.raises(TypeError, match="immutable"):
        del p.bearings["primary"]
    # replace() gives a new object and leaves the original alone
    q = p.replace(**{"rotor.mass": 2.0})
    assert q.rotor.mass == 2.0 and p.rotor.mass == 0.945


def test_inputs_are_copied():
    m = np.diag([1e-3, 1e-3, 1e-3])
    b = P.Bearing(m, m, 1e-5, name="t")
    m[0, 0] = -5.0  # the caller's array changes; the bearing's does not
    assert b.stiffness[0, 0] == 1e-3


def test_presets_are_fresh_objects():
    a, b = preset(), preset()
    assert a is not b and flat_equal(a, b)


@pytest.mark.xfail(strict=True, reason="dataclass __eq__/__hash__ on numpy-array fields is ambiguous (known, reported)")
def test_value_equality():
    assert preset() == preset()
