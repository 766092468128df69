"""Kinematics of the rigid (pinned) mechanism: the offset slider-crank, vectorised over crank angle.

See ``docs/derivation.md`` §2. Symbols: crank angle φ (from +x about +z), crank radius e,
rod length L, piston offset Δy, rod angle β (rod axis from +x about +z),
λ-free exact formulas (no series expansion).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .parameters import CompressorParams


def cross(a, b):
    """Row-wise cross product of (..., 3) arrays (either may broadcast): plain arithmetic,
    without np.cross's axis handling, which costs more than the products on such small arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(np.shape(a), np.shape(b)))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


@dataclass(frozen=True)
class SliderCrank:
    """Rigid-mechanism kinematics at crank angles ``phi`` (any shape), derivation §2.

    Attributes are arrays of the shape of ``phi``: rod angle ``beta`` and its rates,
    piston-CG position ``x`` along the cylinder axis and its rates (inertial x).
    """

    phi: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    beta_d: np.ndarray
    beta_dd: np.ndarray
    x: np.ndarray
    x_d: np.ndarray
    x_dd: np.ndarray


def slider_crank(p: CompressorParams, phi, omega=None, alpha=0.0) -> SliderCrank:
    """Exact offset slider-crank kinematics (derivation eqs. 2.1-2.4).

    Parameters
    ----------
    phi : crank angle φ [rad]; omega : φ' [rad/s] (default: the nominal speed);
    alpha : φ'' [rad/s²].
    """
    phi = np.asarray(phi, dtype=float)
    omega = p.speed if omega is None else omega
    omega = np.broadcast_to(np.asarray(omega, dtype=float), phi.shape)
    alpha = np.broadcast_to(np.asarray(alpha, dtype=float), phi.shape)
    e, L = p.crank_radius, p.rod.length
    # The pin runs on the line y = Δy + r4p_y (the piston CG is on the cylinder axis).
    y_pin = p.cylinder.offset + p.piston.pin[1]
    c, s = np.cos(phi), np.sin(phi)
    sb = (y_pin - e * s) / L  # (2.1)
    cb = np.sqrt(1.0 - sb * sb)
    beta = np.arctan2(sb, cb)
    beta_d = -e * c * omega / (L * cb)  # (2.2)
    beta_dd = (e * s * omega**2 - e * c * alpha + L * sb * beta_d**2) / (L * cb)  # (2.3)
    x_pin = e * c + L * cb
    x_pin_d = -e * s * omega - L * sb * beta_d
    x_pin_dd = -e * c * omega**2 - e * s * alpha - L * cb * beta_d**2 - L * sb * beta_dd  # (2.4)
    return SliderCrank(phi, omega, alpha, beta, beta_d, beta_dd, x_pin - p.piston.pin[0], x_pin_d, x_pin_dd)


def dead_centres(p: CompressorParams):
    """Crank angles [rad] and piston-CG positions [m] of top and bottom dead centre.

    TDC: crank and rod aligned (φ = asin(Δy'/(L+e))); BDC: folded (φ = π + asin(Δy'/(L-e))),
    where Δy' is the pin line offset.
    """
    e, L = p.crank_radius, p.rod.length
    y_pin = p.cylinder.offset + p.piston.pin[1]
    phi_tdc = np.arcsin(y_pin / (L + e))
    phi_bdc = np.pi + np.arcsin(y_pin / (L - e))
    x_tdc = np.sqrt((L + e) ** 2 - y_pin**2) - p.piston.pin[0]
    x_bdc = np.sqrt((L - e) ** 2 - y_pin**2) - p.piston.pin[0]
    return float(phi_tdc), float(phi_bdc), float(x_tdc), float(x_bdc)


def cylinder_volume(p: CompressorParams, x):
    """Cylinder volume V [m³] for piston-CG position ``x`` [m] (derivation eq. 2.5).

    V = V_c + A (x_TDC - x), with the clearance volume V_c = clearance_fraction · A · stroke.
    """
    _, _, x_tdc, x_bdc = dead_centres(p)
    A = p.cylinder.area
    v_clear = p.cycle.clearance_fraction * A * (x_tdc - x_bdc)
    return v_clear + A * (x_tdc - np.asarray(x, dtype=float))
