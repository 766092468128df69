"""SI unit table used to write ``<UnitDefinitions>``.

Each unit maps to its SI base-unit exponents (FMI 2.0 ``BaseUnit``
attributes: kg, m, s, A, K, mol, cd, rad) plus an optional ``factor`` and
``offset`` (value_SI = factor * value + offset).
"""
from __future__ import annotations

import math

# name -> dict of BaseUnit attributes. Keep names exactly as used in facades.
UNITS: dict[str, dict[str, float]] = {
    "1": {},
    "m": {"m": 1},
    "mm": {"m": 1, "factor": 1e-3},
    "m2": {"m": 2},
    "m3": {"m": 3},
    "kg": {"kg": 1},
    "s": {"s": 1},
    "Hz": {"s": -1},
    "A": {"A": 1},
    "K": {"K": 1},
    "degC": {"K": 1, "offset": 273.15},
    "mol": {"mol": 1},
    "rad": {"rad": 1},
    "deg": {"rad": 1, "factor": math.pi / 180.0},
    "rad/s": {"rad": 1, "s": -1},
    "rpm": {"rad": 1, "s": -1, "factor": 2.0 * math.pi / 60.0},
    "rad/s2": {"rad": 1, "s": -2},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m/s": {"kg": 1, "m": 2, "s": -3},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "kg.m2": {"kg": 1, "m": 2},
    "kg/s": {"kg": 1, "s": -1},
    "kg/m3": {"kg": 1, "m": -3},
    "m3/s": {"m": 3, "s": -1},
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "Pa/s": {"kg": 1, "m": -1, "s": -3},
    "bar": {"kg": 1, "m": -1, "s": -2, "factor": 1e5},
    "Pa.s": {"kg": 1, "m": -1, "s": -1},
    "J": {"kg": 1, "m": 2, "s": -2},
    "J/(kg.K)": {"m": 2, "s": -2, "K": -1},
    "W": {"kg": 1, "m": 2, "s": -3},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "H": {"kg": 1, "m": 2, "s": -2, "A": -2},
    "Wb": {"kg": 1, "m": 2, "s": -2, "A": -1},
    "T": {"kg": 1, "s": -2, "A": -1},
    "C": {"s": 1, "A": 1},
    "F": {"kg": -1, "m": -2, "s": 4, "A": 2},
}


def register_unit(name: str, **base_unit: float) -> None:
    """Add a unit (e.g. ``register_unit("N.m2", kg=1, m=3, s=-2)``)."""
    allowed = {"kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor", "offset"}
    bad = set(base_unit) - allowed
    if bad:
        raise ValueError(f"unknown BaseUnit attributes {sorted(bad)}")
    UNITS[name] = dict(base_unit)


def check_unit(name: str) -> str:
    """Return ``name`` if known, else raise ``KeyError`` listing the table."""
    if name not in UNITS:
        raise KeyError(f"unit {name!r} is not in fmu_support.units.UNITS; "
                       f"known: {', '.join(UNITS)}; add it with register_unit()")
    return name
