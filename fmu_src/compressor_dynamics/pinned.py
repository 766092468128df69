"""The pinned model (paper §3, first step): rigid bearings, inverse dynamics over a crank-angle grid.

Given φ(t) (crank angle, speed, acceleration) and the gas pressure, solve the Newton-Euler
equations of the three bodies for the driving torque and every reaction. Derivation §3.
Vectorised: every input may be an array over the grid.

Force conventions (inertial frame, N): each bearing force is the force the bearing exerts on
the moving journal -- ``primary``/``secondary`` on the rotor from the housing, ``eccentric``
on the crank pin from the rod, ``piston_skirt``/``piston_top`` on the piston from the
cylinder wall -- and ``pin`` is the force on the rod from the piston.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kinematics import cross, slider_crank
from .parameters import CompressorParams


def _rot_z_apply(angle, v):
    """R_z(angle) @ v for arrays of angles (shape (N,)) and a fixed 3-vector -> (N, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[0] - s * v[1], s * v[0] + c * v[1], np.broadcast_to(v[2], c.shape)], axis=-1)


def _euler_about_z(inertia_body, angle, rate, acc):
    """I_w ω' + ω x I_w ω for a body turning about the inertial z axis (derivation eq. 3.2)."""
    iz = _rot_z_apply(angle, inertia_body[:, 2])  # I_w e_z = R I_b e_z (R e_z = e_z)
    zx = np.stack([-iz[:, 1], iz[:, 0], np.zeros_like(iz[:, 0])], axis=-1)  # e_z x I_w e_z
    return acc[:, None] * iz + (rate**2)[:, None] * zx


def _acc_about_z(rel, rate, acc):
    """Acceleration of a point at ``rel`` from a centre fixed on the z axis: θ'' e_z x r - θ'² r_xy."""
    out = np.empty_like(rel)
    out[:, 0] = -acc * rel[:, 1] - rate**2 * rel[:, 0]
    out[:, 1] = acc * rel[:, 0] - rate**2 * rel[:, 1]
    out[:, 2] = 0.0
    return out


@dataclass(frozen=True)
class PinnedResult:
    """Reactions over the grid; every force array has shape (N, 3) [N], torques (N,) [N m]."""

    crank_angle: np.ndarray
    speed: np.ndarray
    pressure: np.ndarray
    torque: np.ndarray
    primary: np.ndarray
    secondary: np.ndarray
    eccentric: np.ndarray
    piston_skirt: np.ndarray
    piston_top: np.ndarray
    pin: np.ndarray
    pin_moment: np.ndarray
    roll_moment: np.ndarray
    axial: np.ndarray
    piston_position: np.ndarray
    piston_velocity: np.ndarray

    def bearing_forces(self) -> dict:
        return {n: getattr(self, n) for n in ("primary", "secondary", "eccentric", "piston_skirt", "piston_top")}


def solve_pinned(p: CompressorParams, phi, pressure, omega=None, alpha=0.0) -> PinnedResult:
    """Inverse dynamics of the rigid mechanism (derivation §3).

    Parameters
    ----------
    p : parameters; phi : crank angles φ [rad], shape (N,);
    pressure : absolute cylinder pressure at each φ [Pa] (scalar or (N,));
    omega : shaft speed φ' [rad/s] (default p.speed); alpha : φ'' [rad/s²].
    """
    phi = np.atleast_1d(np.asarray(phi, dtype=float))
    n = phi.shape[0]
    kin = slider_crank(p, phi, omega, alpha)
    om, al = kin.omega, kin.alpha
    pressure = np.broadcast_to(np.asarray(pressure, dtype=float), phi.shape)
    g = np.array([0.0, 0.0, -p.gravity])
    rot, rod, pis = p.rotor, p.rod, p.piston
    f_gas = -(pressure - p.shell_pressure) * p.cylinder.area  # (3.1) along +x

    # Positions relative to each CG, inertial frame.
    rho3 = _rot_z_apply(phi, rot.eccentric)  # crank pin from rotor CG
    rho3c = _rot_z_apply(kin.beta, rod.big_end)  # big end from rod CG
    rho4c = _rot_z_apply(kin.beta, rod.pin)  # pin from rod CG

    # Rod CG acceleration: a_P3 - (β'' e_z x ρ3c - β'² ρ3c_xy)            (3.3)
    a_rod = _acc_about_z(rho3, om, al) - _acc_about_z(rho3c, kin.beta_d, kin.beta_dd)
    w = rod.mass * (g - a_rod)  # F3 = F4 + w  (rod translation, 3.4)

    # Piston x: -F4x + F_gas = m_p x''                                   (3.5)
    F4 = np.zeros((n, 3))
    F4[:, 0] = f_gas - pis.mass * kin.x_dd
    F4[:, 2] = -w[:, 2]  # the eccentric bearing carries no z force
    # Rod moment about z: [L u x F4]_z - [ρ3c x w]_z = G_cz               (3.6)
    G_rod = _euler_about_z(rod.inertia, kin.beta, kin.beta_d, kin.beta_dd)
    L = rod.length
    cb, sb = np.cos(kin.beta), np.sin(kin.beta)
    r3w_z = rho3c[:, 0] * w[:, 1] - rho3c[:, 1] * w[:, 0]
    F4[:, 1] = (G_rod[:, 2] + r3w_z + L * sb * F4[:, 0]) / (L * cb)
    F3 = F4 + w
    # Pin moment (x, y) closes the rod's out-of-plane moment equations    (3.7)
    M4 = G_rod - (cross(rho3c, -F3) + cross(rho4c, F4))
    M4[:, 2] = 0.0

    # Piston: F5, F6 (y, z) and the roll constraint moment from 5 equations (3.8)
    r4, r5, r6 = pis.pin, pis.skirt, pis.top
    B = np.array(
        [
            [1.0, 0.0, 1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 1.0, 0.0],
            [-r5[2], r5[1], -r6[2], r6[1], 1.0],
            [0.0, -r5[0], 0.0, -r6[0], 0.0],
            [r5[0], 0.0, r6[0], 0.0, 0.0],
        ]
    )
    m_pist = cross(np.broadcast_to(r4, (n, 3)), -F4) - M4
    rhs = np.empty((n, 5))
    rhs[:, 0] = F4[:, 1] - pis.mass * g[1]  # piston y acceleration is zero
    rhs[:, 1] = F4[:, 2] - pis.mass * g[2]
    rhs[:, 2:5] = -m_pist
    u = np.linalg.solve(B, rhs.T).T
    F5 = np.zeros((n, 3))
    F6 = np.zeros((n, 3))
    F5[:, 1:] = u[:, 0:2]
    F6[:, 1:] = u[:, 2:4]

    # Rotor: F1, F2 (x, y) and τ from forces x, y and moments x, y, z      (3.9)
    rho1 = _rot_z_apply(phi, rot.primary)
    rho2 = _rot_z_apply(phi, rot.secondary)
    G_rot = _euler_about_z(rot.inertia, phi, om, al)
    A = np.zeros((n, 5, 5))
    A[:, 0, 0] = A[:, 0, 2] = 1.0
    A[:, 1, 1] = A[:, 1, 3] = 1.0
    for col, rho in ((0, rho1), (2, rho2)):
        # moment of (Fx, Fy, 0) at ρ: (-ρz Fy, ρz Fx, ρx Fy - ρy Fx)
        A[:, 2, col + 1] = -rho[:, 2]
        A[:, 3, col] = rho[:, 2]
        A[:, 4, col] = -rho[:, 1]
        A[:, 4, col + 1] = rho[:, 0]
    A[:, 4, 4] = 1.0
    b = np.empty((n, 5))
    b[:, 0:2] = -F3[:, 0:2] - rot.mass * g[0:2]
    b[:, 2:5] = G_rot - cross(rho3, F3)
    x = np.linalg.solve(A, b[..., None])[..., 0]
    F1 = np.zeros((n, 3))
    F2 = np.zeros((n, 3))
    F1[:, :2] = x[:, 0:2]
    F2[:, :2] = x[:, 2:4]
    axial = -(F3[:, 2] + rot.mass * g[2])  # the axial bearing takes the weight

    return PinnedResult(
        crank_angle=phi,
        speed=om,
        pressure=np.asarray(pressure),
        torque=x[:, 4],
        primary=F1,
        secondary=F2,
        eccentric=F3,
        piston_skirt=F5,
        piston_top=F6,
        pin=F4,
        pin_moment=M4,
        roll_moment=u[:, 4],
        axial=axial,
        piston_position=kin.x,
        piston_velocity=kin.x_d,
    )


def block_wrench(p: CompressorParams, r: PinnedResult):
    """Force [N] and moment about the block origin [N m] the mechanism exerts on the block.

    The reactions of the housing reversed -- journals, axial bearing, piston supports and
    the piston's roll constraint -- plus the gas force on the cylinder head, which acts
    on the piston axis (derivation eq. 4.17, rigid case); without the motor's reaction.
    Each (N, 3).
    """
    n = r.crank_angle.shape[0]
    on_mech = r.primary + r.secondary + r.piston_skirt + r.piston_top
    on_mech[:, 2] += r.axial
    f_head = (r.pressure - p.shell_pressure) * p.cylinder.area
    F = -on_mech
    F[:, 0] += f_head
    rho1 = _rot_z_apply(r.crank_angle, p.rotor.primary)
    rho2 = _rot_z_apply(r.crank_angle, p.rotor.secondary)
    cg = np.zeros((n, 3))
    cg[:, 0] = r.piston_position
    cg[:, 1] = p.cylinder.offset
    cg[:, 2] = p.cylinder.height
    M = -(cross(rho1, r.primary) + cross(rho2, r.secondary)
          + cross(cg + p.piston.skirt, r.piston_skirt) + cross(cg + p.piston.top, r.piston_top))
    M[:, 0] -= r.roll_moment
    # the head force acts on the line y = Δy, z = Δz: (0, Δz f, -Δy f)
    M[:, 1] += p.cylinder.height * f_head
    M[:, 2] -= p.cylinder.offset * f_head
    return F, M
