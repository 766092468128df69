"""Immutable, validated parameters of the compressor mechanism.

Symbols follow Kurka, Izuka & Paulino (2012) and ``docs/derivation.md``.
Every quantity is SI. Vectors are 3-vectors in the body frame named by their
owner (rotor, rod, piston) unless said otherwise; matrices are 3x3.

A parameter set can be flattened to a ``{name: float}`` mapping with
structured names (``rotor.mass``, ``rotor.inertia.xz``, ``bearing.primary.stiffness.xy``)
-- the same names the FMU exposes as parameters and the parameter files use.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._files import atomic_write_text

try:  # Python >= 3.11
    import tomllib as _toml
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as _toml  # type: ignore[no-redef]

BEARINGS = ("primary", "secondary", "eccentric", "piston_skirt", "piston_top")
"""Bearing names in the paper's order (1, 2, 3, 5, 6; 4 is the rigid piston pin)."""

JOURNALS = ("primary", "secondary", "eccentric")
PISTON_SUPPORTS = ("piston_skirt", "piston_top")

BEARING_LAWS = ("linear", "short", "finite")
"""Journal-bearing laws (``bearing.<journal>.law``): the paper's K/C, the short (Ocvirk) film,
the finite-length Reynolds film (docs/bearings.md). The piston supports are linear."""
FINITE_L_OVER_D = (0.05, 2.0)
"""L/D range of the finite law's impedance tables (reynolds.L_OVER_D_RANGE, repeated here so that
the parameters need not import the solver; a test keeps them equal)."""

_AXES = "xyz"


def check_array(name: str, value, shape) -> np.ndarray:
    """``value`` as a read-only finite float array of ``shape``, else a ValueError naming ``name``."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric with shape {shape}, got {value!r}") from None
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def _positive(name: str, value, *, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    if v < 0 or (v == 0 and not allow_zero):
        rule = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be {rule}, got {v}")
    return v


def _finite(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    return v


def check_number(name: str, value, lo=None, strict: bool = False, hi=None) -> float:
    """``value`` as a finite float within [lo, hi] (``strict``: lo excluded), else a ValueError
    naming ``name`` and the rule. Shared by the models' parameter classes."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v!r}")
    if lo is not None and (v <= lo if strict else v < lo):
        raise ValueError(f"{name} must be {'>' if strict else '>='} {lo:g}, got {v!r}")
    if hi is not None and v > hi:
        raise ValueError(f"{name} must be <= {hi:g}, got {v!r}")
    return v


def _set_body(body, prefix: str, points) -> None:
    """Validate a body's mass, inertia and point vectors in place (frozen dataclass)."""
    object.__setattr__(body, "mass", _positive(f"{prefix}.mass", body.mass))
    object.__setattr__(body, "inertia", _inertia(f"{prefix}.inertia", body.inertia))
    for n in points:
        object.__setattr__(body, n, check_array(f"{prefix}.{n}", getattr(body, n), (3,)))


def _inertia(name: str, value) -> np.ndarray:
    arr = check_array(name, value, (3, 3))
    if not np.allclose(arr, arr.T, rtol=0, atol=1e-12 * max(1.0, np.abs(arr).max())):
        raise ValueError(f"{name} must be symmetric positive definite (it is not symmetric)")
    # the rules below tie the six flat parameters together: the message names them all
    jointly = ", ".join(f"{name}.{k}" for k in ("xx", "yy", "zz", "xy", "xz", "yz"))
    eig = np.linalg.eigvalsh(arr)
    if eig.min() <= 0:
        raise ValueError(f"{name} must be symmetric positive definite (smallest eigenvalue {eig.min():.3g}; "
                         f"{jointly} jointly)")
    # A rigid body's principal moments obey the triangle inequality.
    if eig[0] + eig[1] < eig[2] * (1 - 1e-9):
        raise ValueError(f"{name} must satisfy the triangle inequality of principal moments (the largest at most "
                         f"the sum of the other two; {jointly} jointly), got {eig.tolist()}")
    return arr


@dataclass(frozen=True)
class Rotor:
    """Rotor and crankshaft (paper: body r).

    mass : m_r [kg]; inertia : I_r about the CG, rotor axes [kg m^2];
    primary, secondary : r1r, r2r, journal centres in the rotor frame [m];
    eccentric : r3r, crank-pin centre in the rotor frame [m] (x = crank radius e).
    """

    mass: float
    inertia: np.ndarray
    primary: np.ndarray
    secondary: np.ndarray
    eccentric: np.ndarray

    def __post_init__(self):
        _set_body(self, "rotor", ("primary", "secondary", "eccentric"))
        if self.eccentric[0] <= 0:
            raise ValueError(f"rotor.eccentric.x (crank radius) must be > 0, got {self.eccentric[0]}")
        if abs(self.eccentric[1]) > 0:
            raise ValueError("rotor.eccentric.y must be 0 (the crank angle is measured from the rotor x axis)")
        if self.primary[2] == self.secondary[2]:
            raise ValueError("rotor.primary.z and rotor.secondary.z must differ (the shaft needs two journals)")


@dataclass(frozen=True)
class Rod:
    """Connecting rod (paper: body c); local x from the big end towards the pin.

    big_end : r3c, big-end (eccentric bearing) centre in the rod frame [m];
    pin : r4c, piston-pin centre in the rod frame [m].
    """

    mass: float
    inertia: np.ndarray
    big_end: np.ndarray
    pin: np.ndarray

    def __post_init__(self):
        _set_body(self, "rod", ("big_end", "pin"))
        d = self.pin - self.big_end
        if d[0] <= 0 or abs(d[1]) > 0 or abs(d[2]) > 0:
            raise ValueError(
                "rod.pin - rod.big_end must lie along the rod's +x axis: rod.pin.x > rod.big_end.x, "
                f"rod.pin.y = rod.big_end.y, rod.pin.z = rod.big_end.z (got {d.tolist()}); the rod frame's x axis "
                "is the rod axis"
            )

    @property
    def length(self) -> float:
        """Big-end centre to pin centre, L [m]."""
        return float(self.pin[0] - self.big_end[0])


@dataclass(frozen=True)
class Piston:
    """Piston (paper: body p); local x along the cylinder axis towards the head.

    pin : r4p; skirt : r5p; top : r6p -- points in the piston frame [m].
    """

    mass: float
    inertia: np.ndarray
    pin: np.ndarray
    skirt: np.ndarray
    top: np.ndarray

    def __post_init__(self):
        _set_body(self, "piston", ("pin", "skirt", "top"))
        if self.skirt[0] == self.top[0]:
            raise ValueError("piston.skirt.x and piston.top.x must differ (two supports carry the tilt)")


@dataclass(frozen=True)
class Bearing:
    """A bearing: its law and the data of each law.

    law : 'linear' -- the visco-elastic law F = -K d - C d' (paper eqs. 24-28, Table 2) --, or for
    the journals 'short' / 'finite', a hydrodynamic film (derivation §4.9, docs/bearings.md);
    stiffness : K [N/m]; damping : C [N s/m] (3x3, inertial frame; the linear law's);
    clearance : radial clearance c [m], the scale of the eccentricity ratio |d|/c;
    diameter D [m], length L [m], viscosity μ [Pa s]: the film's (unused by the linear law;
    the paper gives no diameters: 18 mm and L/D = 0.5 are our assumption).
    """

    stiffness: np.ndarray
    damping: np.ndarray
    clearance: float
    name: str = field(default="bearing", compare=False)
    law: str = "linear"
    diameter: float = 18e-3
    length: float = 9e-3
    viscosity: float = 2.85e-3

    def __post_init__(self):
        p = f"bearing.{self.name}"
        if not isinstance(self.law, str) or self.law not in BEARING_LAWS:
            raise ValueError(f"{p}.law must be one of {', '.join(map(repr, BEARING_LAWS))}, got {self.law!r}{_suggest(str(self.law), BEARING_LAWS)}")
        if self.law != "linear" and self.name not in JOURNALS:
            raise ValueError(f"{p}.law must be 'linear' (the piston supports are sliding films; only the journals "
                             f"{', '.join(JOURNALS)} take the hydrodynamic laws), got {self.law!r}")
        object.__setattr__(self, "diameter", _positive(f"{p}.diameter", self.diameter))
        object.__setattr__(self, "length", _positive(f"{p}.length", self.length))
        object.__setattr__(self, "viscosity", _positive(f"{p}.viscosity", self.viscosity))
        if self.law == "finite":
            lo, hi = FINITE_L_OVER_D
            ld = self.length / self.diameter
            if not lo <= ld <= hi:
                raise ValueError(f"{p}.length / {p}.diameter (L/D) must be within [{lo:g}, {hi:g}] for the finite law "
                                 f"(its impedance tables' range), got {ld:.4g}")
        object.__setattr__(self, "stiffness", check_array(f"{p}.stiffness", self.stiffness, (3, 3)))
        object.__setattr__(self, "damping", check_array(f"{p}.damping", self.damping, (3, 3)))
        object.__setattr__(self, "clearance", _positive(f"{p}.clearance", self.clearance))
        # Energy can only be dissipated: the symmetric part of C must be positive semidefinite.
        cs = 0.5 * (self.damping + self.damping.T)
        if np.linalg.eigvalsh(cs).min() < -1e-9 * max(1.0, np.abs(cs).max()):
            loaded = [a for a in range(3) if np.any(cs[a] != 0)]  # (the axes the bearing carries)
            terms = ", ".join(f"{p}.damping.{_AXES[a]}{_AXES[b]}" for a in loaded for b in loaded)
            raise ValueError(f"{p}.damping must have a positive semidefinite symmetric part (it would create "
                             f"energy): {terms} jointly, e.g. C_xx C_yy >= ((C_xy + C_yx)/2)^2")
        # A journal bearing carries no axial (z) load; a piston support none along the bore (x).
        free = {"primary": 2, "secondary": 2, "eccentric": 2, "piston_skirt": 0, "piston_top": 0}.get(self.name)
        if free is not None:
            for kind, m in (("stiffness", self.stiffness), ("damping", self.damping)):
                if np.any(m[free, :] != 0) or np.any(m[:, free] != 0):
                    raise ValueError(
                        f"{p}.{kind} must have a zero {_AXES[free]} row and column "
                        f"(the bearing carries no {_AXES[free]} load)"
                    )
        ks = 0.5 * (self.stiffness + self.stiffness.T)
        if np.any(np.diag(ks) < 0):
            raise ValueError(f"{p}.stiffness must have non-negative direct terms, got diagonal {np.diag(self.stiffness).tolist()}")


@dataclass(frozen=True)
class Cylinder:
    """Cylinder geometry: bore D [m]; piston axis is the line y = offset (Δy), z = height (Δz)."""

    bore: float
    offset: float
    height: float

    def __post_init__(self):
        object.__setattr__(self, "bore", _positive("cylinder.bore", self.bore))
        object.__setattr__(self, "offset", _finite("cylinder.offset", self.offset))
        object.__setattr__(self, "height", _finite("cylinder.height", self.height))

    @property
    def area(self) -> float:
        """Piston area A = π D²/4 [m²]."""
        return math.pi * self.bore**2 / 4


@dataclass(frozen=True)
class GasCycle:
    """Ideal refrigeration cycle (docs/parameters.md): re-expansion, suction, polytropic compression, discharge.

    suction_pressure p_s [Pa], discharge_pressure p_d [Pa] (absolute),
    polytropic_exponent n [1], clearance_fraction: clearance volume / swept volume [1].
    """

    suction_pressure: float
    discharge_pressure: float
    polytropic_exponent: float
    clearance_fraction: float

    def __post_init__(self):
        object.__setattr__(self, "suction_pressure", _positive("cycle.suction_pressure", self.suction_pressure))
        object.__setattr__(self, "discharge_pressure", _positive("cycle.discharge_pressure", self.discharge_pressure))
        n = _positive("cycle.polytropic_exponent", self.polytropic_exponent)
        if not 1.0 <= n <= 1.7:
            raise ValueError(f"cycle.polytropic_exponent must be within [1, 1.7], got {n}")
        object.__setattr__(self, "polytropic_exponent", n)
        object.__setattr__(self, "clearance_fraction", _positive("cycle.clearance_fraction", self.clearance_fraction))
        if self.discharge_pressure <= self.suction_pressure:
            raise ValueError(
                f"cycle.discharge_pressure must be > cycle.suction_pressure, got "
                f"{self.discharge_pressure} <= {self.suction_pressure}"
            )


@dataclass(frozen=True)
class CompressorParams:
    """Everything the mechanism model needs. Build with :func:`preset` or :func:`from_flat`.

    speed : nominal shaft speed Ω [rad/s]; shell_pressure : p_shell behind the piston [Pa];
    gravity : g [m/s²] along -z.
    """

    rotor: Rotor
    rod: Rod
    piston: Piston
    bearings: dict
    cylinder: Cylinder
    cycle: GasCycle
    speed: float
    shell_pressure: float
    gravity: float = 9.81

    def __post_init__(self):
        if set(self.bearings) != set(BEARINGS):
            raise ValueError(f"bearings must name exactly {BEARINGS}, got {tuple(self.bearings)}")
        for name, b in self.bearings.items():
            if not isinstance(b, Bearing):
                raise ValueError(f"bearing.{name} must be a Bearing")
        object.__setattr__(self, "bearings", _FrozenDict({n: self.bearings[n] for n in BEARINGS}))
        object.__setattr__(self, "speed", _positive("speed", self.speed))
        object.__setattr__(self, "shell_pressure", _positive("shell_pressure", self.shell_pressure, allow_zero=True))
        object.__setattr__(self, "gravity", _finite("gravity", self.gravity))
        e, L = self.crank_radius, self.rod.length
        # The crank must be able to turn: |Δy'| + e < L for the pin line Δy' = Δy + r4p_y
        # (kinematics.slider_crank), with margin so the rod angle stays < 90°.
        y_pin = self.cylinder.offset + self.piston.pin[1]
        if abs(y_pin) + e >= 0.95 * L:
            raise ValueError(
                f"cylinder.offset must satisfy |cylinder.offset + piston.pin.y| + rotor.eccentric.x < "
                f"0.95 (rod.pin.x - rod.big_end.x) for the crank to turn "
                f"(|Δy + r4p_y|={abs(y_pin):.4g} m, e={e:.4g} m, L={L:.4g} m)"
            )
        dz = self.rotor.eccentric[2] - self.rod.big_end[2] + self.rod.pin[2] - self.piston.pin[2]
        if abs(dz - self.cylinder.height) > 1e-6:
            raise ValueError(
                f"cylinder.height must close the mechanism: rotor.eccentric.z - rod.big_end.z + rod.pin.z "
                f"- piston.pin.z = {dz:.6g} m, got {self.cylinder.height:.6g} m"
            )

    @property
    def crank_radius(self) -> float:
        """Crank eccentricity e = r3r_x [m]."""
        return float(self.rotor.eccentric[0])

    def replace(self, **flat) -> "CompressorParams":
        """A copy with some flat-named values changed, e.g. ``p.replace(**{"rotor.mass": 1.0})``."""
        d = self.to_flat()
        for k, v in flat.items():
            if k not in d:
                raise ValueError(f"unknown parameter {k!r}{_suggest(k, d)}")
            d[k] = v
        return from_flat(d)

    def to_flat(self) -> dict:
        """Flat ``{structured_name: value}`` mapping: floats, and strings for the string parameters
        (the bearing laws; see :data:`PARAMETER_INFO` for units)."""
        out = {}
        for info in PARAMETER_INFO:
            v = info.get(self)
            out[info.name] = v if info.is_string else float(v)
        return out

    def scaled_bearings(self, stiffness: float = 1.0, damping: float = 1.0) -> "CompressorParams":
        """Every bearing's K multiplied by ``stiffness`` and C by ``damping``."""
        b = {
            n: dataclasses.replace(v, stiffness=v.stiffness * stiffness, damping=v.damping * damping)
            for n, v in self.bearings.items()
        }
        return dataclasses.replace(self, bearings=b)


class _FrozenDict(dict):
    def _ro(self, *a, **k):
        raise TypeError("CompressorParams.bearings is immutable; use CompressorParams.replace")

    __setitem__ = __delitem__ = clear = pop = popitem = setdefault = update = _ro

    def __hash__(self):
        return id(self)


# --------------------------------------------------------------------------------------------
# Flat names, units and ranges: one table used by files, the FMU and the CLI.


@dataclass(frozen=True)
class ParamInfo:
    name: str
    unit: str
    description: str
    path: tuple  # attribute path, then optional index tuple
    min: float | None = None
    max: float | None = None
    choices: tuple = ()  # a string parameter's values (empty: a real parameter)
    fixed: str = ""  # why a rule fixes it (min = max); "" if free

    @property
    def is_string(self) -> bool:
        return bool(self.choices)

    def get(self, p: CompressorParams):
        obj = p
        for part in self.path[:-1]:
            obj = obj[part] if isinstance(obj, dict) else getattr(obj, part)
        last = self.path[-1]
        if isinstance(last, (tuple, int)):
            return obj[last]
        return obj[last] if isinstance(obj, dict) else getattr(obj, last)


# Declared ranges (docs/parameters.md, "Declared ranges"): physically meaningful for a hermetic
# refrigeration compressor, generous (about a factor 10-100 around kurka2012). A parameter that a
# rule fixes alone (a journal on the shaft axis, the crank pin's y) is declared at that value
# (min = max; ``ParamInfo.fixed`` says why). Where a rule ties several parameters (CROSS_RULES:
# the inertia tensors, the dampers, the rod axis, the closed mechanism) each keeps its physical
# range, so that any consistent set -- another compressor's -- is accepted; a bound set alone,
# the others at their kurka2012 values, may break the rule and is then refused with a message
# naming the parameters involved. Where a per-variable range can keep such a rule at both bounds
# without excluding real compressors (the crank's turning, the journals apart) it does.
_FIXED = {  # name: why a rule fixes it at 0 (tests/test_declared_ranges.py: the preset's value)
    **{f"rotor.{j}.{a}": "the journals lie on the shaft axis" for j in ("primary", "secondary") for a in "xy"},
    "rotor.eccentric.y": "the crank angle is measured from the rotor x axis",
}
_RANGES = {
    "rotor.mass": (0.01, 100.0), "rod.mass": (1e-3, 1.0), "piston.mass": (1e-3, 1.0),
    # inertia tensors [kg m2]: positive definite, principal moments obeying the triangle inequality
    # (a rule ties each body's six entries, CROSS_RULES: the ranges are the body's, not the entry's)
    **{f"rotor.inertia.{k}": (1e-6, 0.1) for k in ("xx", "yy", "zz")},
    **{f"rotor.inertia.{k}": (-0.05, 0.05) for k in ("xy", "xz", "yz")},
    **{f"{b}.inertia.{k}": (1e-9, 1e-3) for b in ("rod", "piston") for k in ("xx", "yy", "zz")},
    **{f"{b}.inertia.{k}": (-5e-4, 5e-4) for b in ("rod", "piston") for k in ("xy", "xz", "yz")},
    # points [m]: the journals apart (primary above secondary), the crank turning
    # (|cylinder.offset + piston.pin.y| + rotor.eccentric.x < 0.95 (rod.pin.x - rod.big_end.x)),
    # the piston supports apart (skirt below top)
    "rotor.primary.z": (0.0, 0.3), "rotor.secondary.z": (-0.3, 0.03),
    "rotor.eccentric.x": (1e-3, 0.03), "rotor.eccentric.z": (-0.3, 0.3),
    "rod.big_end.x": (-0.3, 0.01), "rod.pin.x": (1e-3, 0.3),
    **{f"rod.{pt}.{a}": (-0.02, 0.02) for pt in ("big_end", "pin") for a in "yz"},
    "piston.pin.x": (-0.02, 0.02), "piston.pin.y": (-0.02, 0.02), "piston.pin.z": (-0.02, 0.02),
    "piston.skirt.x": (-0.05, 5e-3), "piston.skirt.y": (-0.02, 0.02), "piston.skirt.z": (-0.02, 0.02),
    "piston.top.x": (-4e-3, 0.05), "piston.top.y": (-0.02, 0.02), "piston.top.z": (-0.02, 0.02),
    "cylinder.bore": (5e-3, 0.2), "cylinder.offset": (-0.02, 0.02), "cylinder.height": (-0.3, 0.3),
    # cycle [Pa]: suction below discharge
    "cycle.suction_pressure": (1e4, 1e6), "cycle.discharge_pressure": (2e5, 2e7),
    "cycle.polytropic_exponent": (1.0, 1.7), "cycle.clearance_fraction": (2e-3, 1.0),
    "speed": (10.0, 2e3), "shell_pressure": (0.0, 1e7), "gravity": (0.0, 100.0),
}
_C_CROSS = 1e7  # cross damping terms [N s/m] (kurka2012-static: 4e5 with its larger direct terms)
_K_MAX, _K_CROSS, _C_MAX = 1e10, 1e9, 1e8  # [N/m], [N/m], [N s/m]: ~10-100 x the static set of Table 2
_PISTON_C_MAX, _PISTON_C_CROSS = 1e6, 1e4  # piston supports [N s/m] (kurka2012: 6e3 direct, 0 cross)
_FILM = {"diameter": (2e-3, 0.2), "length": (1e-3, 0.2), "viscosity": (1e-4, 1.0)}
_CLEARANCE = (1e-7, 1e-3)


def _bearing_range(b: str, kind: str, i: int, j: int) -> tuple:
    free = 2 if b in JOURNALS else 0  # the axis the bearing carries no load along
    if free in (i, j):
        return 0.0, 0.0
    if kind == "stiffness":
        return (0.0, _K_MAX) if i == j else (-_K_CROSS, _K_CROSS)
    if b in JOURNALS:
        return (0.0, _C_MAX) if i == j else (-_C_CROSS, _C_CROSS)
    return (0.0, _PISTON_C_MAX) if i == j else (-_PISTON_C_CROSS, _PISTON_C_CROSS)


def _bearing_fixed_why(b: str) -> str:
    return f"the {b} bearing carries no {'z' if b in JOURNALS else 'x'} load"


def _build_info() -> tuple:
    info = []
    bodies = {
        "rotor": ("rotor/crankshaft", ("primary", "secondary", "eccentric")),
        "rod": ("connecting rod", ("big_end", "pin")),
        "piston": ("piston", ("pin", "skirt", "top")),
    }
    points = {
        "rotor.primary": "primary journal centre r1r, rotor frame",
        "rotor.secondary": "secondary journal centre r2r, rotor frame",
        "rotor.eccentric": "crank-pin centre r3r, rotor frame (x = crank radius)",
        "rod.big_end": "big-end centre r3c, rod frame",
        "rod.pin": "piston-pin centre r4c, rod frame",
        "piston.pin": "piston-pin centre r4p, piston frame",
        "piston.skirt": "skirt support r5p, piston frame",
        "piston.top": "top support r6p, piston frame",
    }

    def real(name, unit, desc, path):
        fixed = _FIXED.get(name, "")
        lo, hi = (0.0, 0.0) if fixed else _RANGES[name]
        info.append(ParamInfo(name, unit, desc, path, lo, hi, fixed=fixed))

    for body, (label, pts) in bodies.items():
        real(f"{body}.mass", "kg", f"mass of the {label}", (body, "mass"))
        for i in range(3):
            for j in range(i, 3):
                k = _AXES[i] + _AXES[j]
                real(f"{body}.inertia.{k}", "kg.m2",
                     f"inertia tensor I_{k} of the {label} about its CG, body axes"
                     + ("" if i == j else " (product of inertia; symmetric)"), (body, "inertia", (i, j)))
        for pt in pts:
            for i in range(3):
                name = f"{body}.{pt}.{_AXES[i]}"
                real(name, "m", f"{points[body + '.' + pt]}, {_AXES[i]} component", (body, pt, i))
    for b in BEARINGS:
        for kind, unit, sym in (("stiffness", "N/m", "K"), ("damping", "N.s/m", "C")):
            for i in range(3):
                for j in range(3):
                    k = _AXES[i] + _AXES[j]
                    lo, hi = _bearing_range(b, kind, i, j)
                    info.append(ParamInfo(
                        f"bearing.{b}.{kind}.{k}", unit,
                        f"{b} bearing {kind} {sym}_{k} (force {_AXES[i]} per "
                        f"{'displacement' if sym == 'K' else 'velocity'} {_AXES[j]})",
                        ("bearings", b, kind, (i, j)), lo, hi, fixed=_bearing_fixed_why(b) if lo == hi else ""))
        info.append(ParamInfo(f"bearing.{b}.clearance", "m", f"{b} bearing radial clearance",
                              ("bearings", b, "clearance"), *_CLEARANCE))
        if b in JOURNALS:
            info += [
                ParamInfo(f"bearing.{b}.law", "", f"{b} journal-bearing law: 'linear' (the K/C matrices), 'short' "
                          "(short-bearing film, Guembel cavitation) or 'finite' (finite-length Reynolds film, "
                          "impedance tables)", ("bearings", b, "law"), choices=BEARING_LAWS),
                ParamInfo(f"bearing.{b}.diameter", "m", f"{b} journal diameter D (film laws)",
                          ("bearings", b, "diameter"), *_FILM["diameter"]),
                ParamInfo(f"bearing.{b}.length", "m", f"{b} bearing length L (film laws; finite: L/D within "
                          f"[{FINITE_L_OVER_D[0]:g}, {FINITE_L_OVER_D[1]:g}])", ("bearings", b, "length"),
                          *_FILM["length"]),
                ParamInfo(f"bearing.{b}.viscosity", "Pa.s", f"{b} oil dynamic viscosity mu (film laws)",
                          ("bearings", b, "viscosity"), *_FILM["viscosity"]),
            ]
    real("cylinder.bore", "m", "cylinder bore D", ("cylinder", "bore"))
    real("cylinder.offset", "m", "piston axis offset Δy from the shaft axis", ("cylinder", "offset"))
    real("cylinder.height", "m", "piston axis height Δz", ("cylinder", "height"))
    real("cycle.suction_pressure", "Pa", "ideal cycle suction pressure p_s (absolute)", ("cycle", "suction_pressure"))
    real("cycle.discharge_pressure", "Pa", "ideal cycle discharge pressure p_d (absolute)", ("cycle", "discharge_pressure"))
    real("cycle.polytropic_exponent", "1", "ideal cycle polytropic exponent n", ("cycle", "polytropic_exponent"))
    real("cycle.clearance_fraction", "1", "clearance volume / swept volume", ("cycle", "clearance_fraction"))
    real("speed", "rad/s", "nominal shaft speed Ω", ("speed",))
    real("shell_pressure", "Pa", "shell pressure behind the piston p_shell (absolute)", ("shell_pressure",))
    real("gravity", "m/s2", "gravitational acceleration g, along -z", ("gravity",))
    return tuple(info)


PARAMETER_INFO = _build_info()
"""Every flat parameter: name, unit, description, physical range (min/max may be None)."""

PARAMETER_NAMES = tuple(i.name for i in PARAMETER_INFO)

CROSS_RULES = (
    *((f"the {b} inertia tensor positive definite, its principal moments obeying the triangle inequality",
       tuple(f"{b}.inertia.{k}" for k in ("xx", "yy", "zz", "xy", "xz", "yz"))) for b in ("rotor", "rod", "piston")),
    *((f"bearing.{b}.damping's symmetric part positive semidefinite (a damper creates no energy)",
       tuple(f"bearing.{b}.damping.{k}" for k in (("xx", "yy", "xy", "yx") if b in JOURNALS else ("yy", "zz", "yz", "zy"))))
      for b in BEARINGS),
    ("the rod axis is the rod frame's x axis: rod.pin.y = rod.big_end.y, rod.pin.z = rod.big_end.z",
     ("rod.big_end.y", "rod.pin.y", "rod.big_end.z", "rod.pin.z")),
    ("the mechanism closes: cylinder.height = rotor.eccentric.z - rod.big_end.z + rod.pin.z - piston.pin.z",
     ("cylinder.height", "rotor.eccentric.z", "rod.big_end.z", "rod.pin.z", "piston.pin.z")),
)
"""The rules that tie parameters together beyond their ranges, (rule, names): each name keeps its
physical range, so a bound set alone with the others at their kurka2012 values may break the rule
(refused, the message naming the parameters involved); docs/fmu_interface.md lists them."""
_INFO_BY_NAME = {i.name: i for i in PARAMETER_INFO}


def _suggest(name: str, names) -> str:
    import difflib

    close = difflib.get_close_matches(name, list(names), n=1, cutoff=0.5)
    return f" (did you mean {close[0]!r}?)" if close else ""


def from_flat(flat: dict) -> CompressorParams:
    """Build and validate parameters from a complete flat mapping (see :data:`PARAMETER_INFO`)."""
    unknown = [k for k in flat if k not in _INFO_BY_NAME]
    if unknown:
        raise ValueError(f"unknown parameter {unknown[0]!r}{_suggest(unknown[0], _INFO_BY_NAME)}")
    missing = [n for n in PARAMETER_NAMES if n not in flat]
    if missing:
        raise ValueError(f"missing parameter {missing[0]!r} ({len(missing)} missing in all)")
    vals = {}
    for n in PARAMETER_NAMES:
        v = flat[n]
        info = _INFO_BY_NAME[n]
        if info.is_string:
            if not isinstance(v, str) or v not in info.choices:
                raise ValueError(f"{n} must be one of {', '.join(map(repr, info.choices))}, got {v!r}"
                                 f"{_suggest(str(v), info.choices)}")
            vals[n] = v
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
            raise ValueError(f"{n} must be a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise ValueError(f"{n} must be finite, got {v}")
        if info.fixed and v != info.min:
            raise ValueError(f"{n} must be {info.min:g} {info.unit} ({info.fixed}), got {v:g}")
        if info.min is not None and v < info.min:
            raise ValueError(f"{n} must be >= {info.min:g} {info.unit}, got {v:g}")
        if info.max is not None and v > info.max:
            raise ValueError(f"{n} must be <= {info.max:g} {info.unit}, got {v:g}")
        vals[n] = v

    def vec(prefix):
        return [vals[f"{prefix}.{a}"] for a in _AXES]

    def sym(prefix):
        m = np.empty((3, 3))
        for i in range(3):
            for j in range(i, 3):
                m[i, j] = m[j, i] = vals[f"{prefix}.{_AXES[i]}{_AXES[j]}"]
        return m

    def full(prefix):
        return [[vals[f"{prefix}.{_AXES[i]}{_AXES[j]}"] for j in range(3)] for i in range(3)]

    return CompressorParams(
        rotor=Rotor(vals["rotor.mass"], sym("rotor.inertia"), vec("rotor.primary"), vec("rotor.secondary"), vec("rotor.eccentric")),
        rod=Rod(vals["rod.mass"], sym("rod.inertia"), vec("rod.big_end"), vec("rod.pin")),
        piston=Piston(vals["piston.mass"], sym("piston.inertia"), vec("piston.pin"), vec("piston.skirt"), vec("piston.top")),
        bearings={
            b: Bearing(full(f"bearing.{b}.stiffness"), full(f"bearing.{b}.damping"), vals[f"bearing.{b}.clearance"], name=b,
                       **({k: vals[f"bearing.{b}.{k}"] for k in ("law", "diameter", "length", "viscosity")}
                          if b in JOURNALS else {}))
            for b in BEARINGS
        },
        cylinder=Cylinder(vals["cylinder.bore"], vals["cylinder.offset"], vals["cylinder.height"]),
        cycle=GasCycle(
            vals["cycle.suction_pressure"], vals["cycle.discharge_pressure"], vals["cycle.polytropic_exponent"], vals["cycle.clearance_fraction"]
        ),
        speed=vals["speed"],
        shell_pressure=vals["shell_pressure"],
        gravity=vals["gravity"],
    )


# --------------------------------------------------------------------------------------------
# Presets (docs/parameters.md, "The kurka2012 preset").


def _journal(k, c, clearance, name):
    K = np.zeros((3, 3))
    C = np.zeros((3, 3))
    K[:2, :2] = k
    C[:2, :2] = c
    return Bearing(K, C, clearance, name=name)


def _kurka2012(secondary_z: float) -> CompressorParams:
    rpm = 3261.0
    p_s = 114.8e3
    piston_K = np.diag([0.0, 1e7, 1e7])
    piston_C = np.diag([0.0, 6e3, 6e3])
    return CompressorParams(
        rotor=Rotor(
            mass=0.945,
            inertia=1e-3 * np.array([[0.99, 0, -0.01], [0, 0.99, 0], [-0.01, 0, 0.39]]),
            primary=[0, 0, 0.0382],
            secondary=[0, 0, secondary_z],
            eccentric=[0.0105, 0, 0.0636],
        ),
        rod=Rod(mass=0.029, inertia=1e-5 * np.diag([0.10, 0.80, 0.85]), big_end=[-0.0131, 0, 0.0004], pin=[0.0253, 0, 0.0004]),
        piston=Piston(
            mass=0.045, inertia=1e-5 * np.diag([0.46, 0.39, 0.33]), pin=[0.0006, 0, 0], skirt=[-0.0042, 0, 0], top=[0.0058, 0, 0]
        ),
        bearings={
            "primary": _journal(1e7 * np.array([[1.1, 5.0], [-4.1, 2.1]]), 1e5 * np.array([[1.5, 0.3], [0.3, 1.1]]), 12e-6, "primary"),
            "secondary": _journal(1e7 * np.array([[0.4, 2.3], [-1.5, 0.7]]), 1e4 * np.array([[7.6, 0.8], [0.8, 5.7]]), 12e-6, "secondary"),
            "eccentric": _journal(1e7 * np.array([[0.6, 3.6], [-2.3, 1.2]]), 1e5 * np.array([[1.0, 0.1], [0.1, 0.8]]), 12.5e-6, "eccentric"),
            "piston_skirt": Bearing(piston_K, piston_C, 4e-6, name="piston_skirt"),
            "piston_top": Bearing(piston_K, piston_C, 4e-6, name="piston_top"),
        },
        cylinder=Cylinder(bore=0.0261, offset=0.0018, height=0.0636),
        cycle=GasCycle(suction_pressure=p_s, discharge_pressure=1469.8e3, polytropic_exponent=1.12, clearance_fraction=0.025),
        speed=rpm * 2 * math.pi / 60,
        shell_pressure=p_s,
        gravity=9.81,
    )


def _static_set(p: CompressorParams) -> CompressorParams:
    """The literature (static) set of Table 2, for comparison runs."""
    st = {
        "primary": (1e8 * np.array([[0.8, 3.8], [-3.1, 1.6]]), 1e6 * np.array([[2.4, 0.4], [0.4, 1.8]])),
        "secondary": (1e8 * np.array([[0.8, 4.8], [-3.1, 1.6]]), 1e6 * np.array([[4.0, 0.4], [0.4, 3.0]])),
        "eccentric": (1e8 * np.array([[0.8, 4.8], [-3.1, 1.6]]), 1e6 * np.array([[4.0, 0.4], [0.4, 3.0]])),
    }
    b = dict(p.bearings)
    for n, (k, c) in st.items():
        b[n] = _journal(k, c, p.bearings[n].clearance, n)
    return dataclasses.replace(p, bearings=b)


PRESETS = {
    "kurka2012": lambda: _kurka2012(-0.0020),
    "kurka2012-as-printed": lambda: _kurka2012(-0.020),
    "kurka2012-static": lambda: _static_set(_kurka2012(-0.0020)),
}
"""Named parameter sets. ``kurka2012`` is the project's default (docs/parameters.md)."""

DEFAULT_PRESET = "kurka2012"


def preset(name: str = DEFAULT_PRESET) -> CompressorParams:
    """A named preset (see :data:`PRESETS`)."""
    try:
        return PRESETS[name]()
    except KeyError:
        raise ValueError(f"unknown preset {name!r}{_suggest(name, PRESETS)}; known: {', '.join(PRESETS)}") from None


# --------------------------------------------------------------------------------------------
# Parameter files: JSON or TOML, flat names, optionally partial on top of a base preset.


def load(path, base: str | None = DEFAULT_PRESET) -> CompressorParams:
    """Load parameters from a ``.json`` or ``.toml`` file of flat names.

    Nested tables are flattened with dots (``[rotor] mass = 0.9`` is ``rotor.mass``). A file
    may set only some values: the rest come from preset ``base`` (or the file's own
    ``preset = "name"`` key). With ``base=None`` the file must be complete.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read parameter file ({exc.strerror or exc})") from None
    try:
        if path.suffix.lower() == ".toml":
            data = _toml.loads(text)
        elif path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            raise ValueError(f"{path}: parameter files must end in .json or .toml")
    except (json.JSONDecodeError, _toml.TOMLDecodeError) as exc:
        raise ValueError(f"{path}: not valid {path.suffix[1:].upper()}: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: the top level must be a table of parameters")
    data = dict(data)
    base = data.pop("preset", base)
    try:
        if base is not None and not isinstance(base, str):
            raise ValueError(f"preset must be a preset name (a string), got {base!r}")
        flat = _flatten(data)
        merged = preset(base).to_flat() if base is not None else {}
        for k in flat:
            if k not in _INFO_BY_NAME:
                raise ValueError(f"unknown parameter {k!r}{_suggest(k, _INFO_BY_NAME)}")
        merged.update(flat)
        return from_flat(merged)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        items = _flatten(v, key + ".") if isinstance(v, dict) else {key: v}
        for kk, vv in items.items():
            if kk in out:  # e.g. "rotor.mass" and [rotor] mass: which one was meant?
                raise ValueError(f"parameter {kk!r} is given twice")
            out[kk] = vv
    return out


def save(params: CompressorParams, path) -> None:
    """Write a complete parameter file (``.json`` or ``.toml``), atomically."""
    path = Path(path)
    flat = params.to_flat()
    if path.suffix.lower() == ".json":
        text = json.dumps(flat, indent=2) + "\n"
    elif path.suffix.lower() == ".toml":
        text = "".join(f'"{k}" = {json.dumps(v) if isinstance(v, str) else repr(v)}\n' for k, v in flat.items())
    else:
        raise ValueError(f"{path}: parameter files must end in .json or .toml")
    atomic_write_text(path, text)
