"""Variable specifications: one :class:`VarSpec` per FMI scalar variable."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional, Sequence

from pythonfmu.enums import Fmi2Causality, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real, ScalarVariable, String

from .units import check_unit

_DEFAULT_VARIABILITY = {
    "parameter": "fixed",
    "calculatedParameter": "fixed",
    "input": "continuous",
    "output": "continuous",
    "local": "continuous",
}


@dataclass
class VarSpec:
    """Metadata of one variable, as declared by a facade.

    Attributes
    ----------
    name : str
        Structured FMI name, e.g. ``bearing.primary.force.x``.
    causality, variability : str
        FMI 2.0 causality / variability names.
    start : float | int | bool | str
        Start value; its Python type selects the FMI type (float -> Real).
    unit : str or None
        Unit from :data:`fmu_support.units.UNITS` (Real only, mandatory there).
    description : str
        Mandatory, written to modelDescription.xml.
    min, max : float or None
        Physical bounds (Real and Integer variables); written as FMI min/max (inclusive).
    strict : bool
        If True the bounds are exclusive when checked ("mass must be > 0").
    depends_on : sequence of str or None
        Outputs only: inputs with direct feedthrough. ``None`` = unknown (all),
        ``()`` = none.
    initial_depends_on : sequence of str or None
        Outputs only: knowns (parameters/inputs) the initial value depends on.
    """

    name: str
    causality: str
    start: Any
    unit: Optional[str]
    description: str
    variability: Optional[str] = None
    min: Optional[float] = None
    max: Optional[float] = None
    strict: bool = False
    depends_on: Optional[Sequence[str]] = None
    initial_depends_on: Optional[Sequence[str]] = None

    def __post_init__(self) -> None:
        if not self.description:
            raise ValueError(f"{self.name}: a description is required")
        if self.causality not in _DEFAULT_VARIABILITY:
            raise ValueError(f"{self.name}: bad causality {self.causality!r}")
        if self.variability is None:
            self.variability = _DEFAULT_VARIABILITY[self.causality]
            if not self.is_real and self.variability == "continuous":
                self.variability = "discrete"
        if self.is_real:
            if self.unit is None:
                raise ValueError(f"{self.name}: Real variables need a unit ('1' if dimensionless)")
            check_unit(self.unit)
            self.start = float(self.start)
        elif self.unit is not None:
            raise ValueError(f"{self.name}: unit given for a non-Real variable "
                             f"(start={self.start!r}; write a float start for a Real)")
        if self.causality not in ("output",) and (self.depends_on or self.initial_depends_on):
            raise ValueError(f"{self.name}: dependencies can only be declared on outputs")

    @property
    def is_real(self) -> bool:
        return isinstance(self.start, float) or (
            isinstance(self.start, int) and not isinstance(self.start, bool) and self.unit is not None)

    @property
    def bounded(self) -> bool:
        return self.min is not None or self.max is not None

    def pythonfmu_variable(self, getter, setter) -> ScalarVariable:
        """Build the pythonfmu variable object bound to ``getter``/``setter``."""
        if self.is_real:
            cls = Real
        elif isinstance(self.start, bool):
            cls = Boolean
        elif isinstance(self.start, int):
            cls = Integer
        else:
            cls = String
        return cls(self.name, causality=Fmi2Causality[self.causality],
                   variability=Fmi2Variability[self.variability],
                   description=self.description, getter=getter, setter=setter)

    @property
    def inclusive_bounds(self) -> tuple:
        """(min, max) as FMI declares them, inclusive: an exclusive (strict) bound as the nearest
        double inside; None where there is none."""
        lo, hi = self.min, self.max
        if self.strict:
            lo = None if lo is None else math.nextafter(float(lo), math.inf)
            hi = None if hi is None else math.nextafter(float(hi), -math.inf)
        return lo, hi

    def check_value(self, value: Any) -> Optional[str]:
        """Return an error message if ``value`` breaks a rule, else None."""
        if not self.is_real:
            if not self.bounded or isinstance(self.start, (bool, str)):
                return None  # (bounds: Real and Integer variables only)
        elif not math.isfinite(value):
            return f"{self.name} must be finite, got {value!r}"
        lo_op, hi_op = (">", "<") if self.strict else (">=", "<=")
        if self.min is not None and not (value > self.min if self.strict else value >= self.min):
            return f"{self.name} must be {lo_op} {self.min:g}, got {value:g}"
        if self.max is not None and not (value < self.max if self.strict else value <= self.max):
            return f"{self.name} must be {hi_op} {self.max:g}, got {value:g}"
        return None


def fmi_message(exc: Exception, names: dict) -> str:
    """The library's error message ``exc`` with the FMI variable's name in place of the
    library's where the message starts with one of ``names`` (library name: FMI name)."""
    msg = str(exc)
    for lib, fmi in names.items():
        if msg.startswith(lib + " "):
            return fmi + msg[len(lib):]
    return msg
