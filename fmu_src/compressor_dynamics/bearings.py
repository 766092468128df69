"""Bearing force laws: one interface, one small class per law.

A law maps the journal displacement ``d`` and its rate ``v`` (3-vectors, inertial frame,
journal centre relative to bearing centre) to the force on the journal ``F`` [N] and its
Jacobians. The linear visco-elastic law of the paper (eqs. 24-28) is the first; a
hydrodynamic (short-bearing) law can follow behind the same interface.
"""

from __future__ import annotations

import numpy as np

from .parameters import Bearing


class BearingLaw:
    """Interface of a bearing force law (derivation §4.5)."""

    name: str
    clearance: float

    def force(self, d: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Force on the journal [N] for displacement ``d`` [m] and rate ``v`` [m/s], (3,) or (K, 3)."""
        raise NotImplementedError

    def jacobians(self, d: np.ndarray, v: np.ndarray):
        """(∂F/∂d [N/m], ∂F/∂v [N s/m]), each 3x3."""
        raise NotImplementedError

    @property
    def is_linear(self) -> bool:
        """True when the Jacobians do not depend on (d, v): the stepper may then reuse them."""
        return False


class LinearBearing(BearingLaw):
    """F = -K d - C v with Table 2's full (asymmetric) K and C."""

    def __init__(self, bearing: Bearing):
        self.name = bearing.name
        self.clearance = bearing.clearance
        self.K = np.array(bearing.stiffness)
        self.C = np.array(bearing.damping)
        self._mK = -self.K
        self._mC = -self.C

    def force(self, d, v):
        # Row vectors so that d and v may be (3,) or (K, 3).
        return d @ self._mK.T + v @ self._mC.T

    def jacobians(self, d, v):
        return self._mK, self._mC

    @property
    def is_linear(self) -> bool:
        return True


def linear_laws(params) -> dict:
    """The linear law for every bearing of ``params`` (name -> LinearBearing)."""
    return {n: LinearBearing(b) for n, b in params.bearings.items()}
