"""The flexible 11-DOF model (paper §2.7): Newton-Euler with visco-elastic bearings.

Generalised coordinates q (derivation §4.1, indices ``I_*`` below):

====  ==================  ==========================================================
 i    name                meaning
====  ==================  ==========================================================
 0    rotor.x             rotor CG x [m]
 1    rotor.y             rotor CG y [m]
 2    rotor.tilt_x        rotor tilt a about inertial x [rad]
 3    rotor.tilt_y        rotor tilt b about the once-tilted y [rad]
 4    crank_angle         spin φ [rad];  A_r = R_x(a) R_y(b) R_z(φ)
 5    rod.angle           rod angle ψ_c about the pin axis [rad]; A_c = R_y(θ) R_z(ψ_c)
 6-8  piston.x, .y, .z    piston CG [m]
 9    piston.pitch        θ about y [rad], shared by rod and piston (pin axis = R_y(θ) e_z)
 10   piston.yaw          ψ_p about the pin axis [rad]; A_p = R_y(θ) R_z(ψ_p)
====  ==================  ==========================================================

The equations M(q) q'' = h(q, q', p, frame) + τ s(q) are assembled with Kane's method from
each body's velocity Jacobians (derivation §4.2); the bearing forces enter as
G_iᵀ F_i with G_i = ∂d_i/∂q (§4.3). Rotor z and the piston's roll are held by the axial
bearing and the bore; the pin is a revolute joint; those reactions never appear.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .bearings import linear_laws
from .kinematics import slider_crank
from .parameters import BEARINGS, CompressorParams

Q_NAMES = (
    "rotor.x",
    "rotor.y",
    "rotor.tilt_x",
    "rotor.tilt_y",
    "crank_angle",
    "rod.angle",
    "piston.x",
    "piston.y",
    "piston.z",
    "piston.pitch",
    "piston.yaw",
)
NQ = 11
I_X, I_Y, I_A, I_B, I_PHI, I_PSIC, I_XP, I_YP, I_ZP, I_TH, I_PSIP = range(NQ)
FREE = np.array([i for i in range(NQ) if i != I_PHI])
"""Coordinates integrated in the speed-driven mode (all but φ)."""

_EX = np.array([1.0, 0.0, 0.0])
_EY = np.array([0.0, 1.0, 0.0])
_EZ = np.array([0.0, 0.0, 1.0])


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _skew(r):
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@dataclass(frozen=True)
class Frame:
    """Motion of the compressor block (the housing) the bearings are fixed to, block axes.

    acceleration : linear acceleration of the block origin [m/s²]; omega : angular
    velocity [rad/s]; alpha : angular acceleration [rad/s²]. Zero: a fixed housing.
    """

    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(3))
    omega: np.ndarray = field(default_factory=lambda: np.zeros(3))
    alpha: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def is_fixed(self) -> bool:
        return not (np.any(self.acceleration) or np.any(self.omega) or np.any(self.alpha))


FIXED = Frame()


@dataclass
class _Point:
    """A material point: position, velocity Jacobian J (3 x NQ) and bias acceleration J' q'."""

    r: np.ndarray
    J: np.ndarray
    a: np.ndarray


@dataclass
class _Body:
    mass: float
    inertia: np.ndarray  # world axes
    cg: _Point
    Jw: np.ndarray  # angular-velocity Jacobian, 3 x NQ
    aw: np.ndarray  # angular bias acceleration Jw' q'
    omega: np.ndarray  # angular velocity relative to the block


def _attached(base: _Point, body_Jw, body_aw, omega, rho) -> _Point:
    """Point at ``rho`` (world axes) from ``base`` on a body (derivation eq. 4.4)."""
    J = base.J - _skew(rho) @ body_Jw
    a = base.a + _cross(body_aw, rho) + _cross(omega, _cross(omega, rho))
    return _Point(base.r + rho, J, a)


@dataclass
class Evaluation:
    """Everything the model computes at one (q, q', p, frame); see :meth:`FlexibleModel.evaluate`."""

    q: np.ndarray
    v: np.ndarray
    M: np.ndarray  # mass matrix, NQ x NQ
    h: np.ndarray  # generalised forces without the drive torque
    s: np.ndarray  # generalised direction of the drive torque
    bodies: dict
    d: dict  # bearing name -> displacement d_i (3,)
    d_rate: dict  # bearing name -> d_i' (3,)
    G: dict  # bearing name -> ∂d_i/∂q (3 x NQ)
    force: dict  # bearing name -> force on the journal F_i (3,)
    gas_force: float
    frame: Frame


class FlexibleModel:
    """The 11-DOF model with one bearing law per bearing (default: the linear K/C law)."""

    def __init__(self, params: CompressorParams, laws: dict | None = None):
        self.params = params
        self.laws = laws if laws is not None else linear_laws(params)
        if set(self.laws) != set(BEARINGS):
            raise ValueError(f"laws must name exactly {BEARINGS}")
        p = params
        for n in ("primary", "secondary"):
            r = getattr(p.rotor, n)
            if r[0] != 0 or r[1] != 0:
                raise ValueError(f"rotor.{n}.x and rotor.{n}.y must be 0 (journals lie on the shaft axis)")
        self.g = np.array([0.0, 0.0, -p.gravity])
        self.area = p.cylinder.area
        # Nominal positions of the piston supports on the bore axis (y, z), derivation eq. 4.9.
        self.support_nominal = {
            "piston_skirt": np.array([0.0, p.cylinder.offset + p.piston.skirt[1], p.cylinder.height + p.piston.skirt[2]]),
            "piston_top": np.array([0.0, p.cylinder.offset + p.piston.top[1], p.cylinder.height + p.piston.top[2]]),
        }

    # ------------------------------------------------------------------------------------
    def evaluate(self, q, v, pressure: float, frame: Frame = FIXED) -> Evaluation:
        """Assemble M, h, s and the bearing quantities at (q, q') (derivation §4)."""
        p = self.params
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        zero3 = np.zeros(3)

        # Rotor (4.2): A_r = Rx(a) Ry(b) Rz(φ); ω = a' e_x + b' Rx e_y + φ' Rx Ry e_z
        Rx, Ry = _rx(q[I_A]), _ry(q[I_B])
        RxRy = Rx @ Ry
        A_r = RxRy @ _rz(q[I_PHI])
        c_b, c_phi = Rx[:, 1], RxRy[:, 2]
        Jw_r = np.zeros((3, NQ))
        Jw_r[:, I_A], Jw_r[:, I_B], Jw_r[:, I_PHI] = _EX, c_b, c_phi
        w_r = Jw_r @ v
        aw_r = v[I_A] * v[I_B] * _cross(_EX, c_b) + v[I_PHI] * _cross(v[I_A] * _EX + v[I_B] * c_b, c_phi)
        Jv_r = np.zeros((3, NQ))
        Jv_r[0, I_X] = Jv_r[1, I_Y] = 1.0
        cg_r = _Point(np.array([q[I_X], q[I_Y], 0.0]), Jv_r, zero3)

        # Piston (4.3): A_p = Ry(θ) Rz(ψ_p); ω = θ' e_y + ψ_p' Ry e_z
        Ryp = _ry(q[I_TH])
        ez_p = Ryp[:, 2]
        A_p = Ryp @ _rz(q[I_PSIP])
        Jw_p = np.zeros((3, NQ))
        Jw_p[:, I_TH], Jw_p[:, I_PSIP] = _EY, ez_p
        w_p = Jw_p @ v
        aw_p = v[I_TH] * v[I_PSIP] * _cross(_EY, ez_p)
        Jv_p = np.zeros((3, NQ))
        Jv_p[0, I_XP] = Jv_p[1, I_YP] = Jv_p[2, I_ZP] = 1.0
        cg_p = _Point(q[I_XP : I_ZP + 1].copy(), Jv_p, zero3)

        # Rod (4.3): A_c = Ry(θ) Rz(ψ_c); its CG hangs from the pin: r_c = P4 - A_c r4c
        A_c = Ryp @ _rz(q[I_PSIC])
        Jw_c = np.zeros((3, NQ))
        Jw_c[:, I_TH], Jw_c[:, I_PSIC] = _EY, ez_p
        w_c = Jw_c @ v
        aw_c = v[I_TH] * v[I_PSIC] * _cross(_EY, ez_p)
        pin = _attached(cg_p, Jw_p, aw_p, w_p, A_p @ p.piston.pin)
        cg_c = _attached(pin, Jw_c, aw_c, w_c, -(A_c @ p.rod.pin))

        bodies = {
            "rotor": _Body(p.rotor.mass, A_r @ p.rotor.inertia @ A_r.T, cg_r, Jw_r, aw_r, w_r),
            "rod": _Body(p.rod.mass, A_c @ p.rod.inertia @ A_c.T, cg_c, Jw_c, aw_c, w_c),
            "piston": _Body(p.piston.mass, A_p @ p.piston.inertia @ A_p.T, cg_p, Jw_p, aw_p, w_p),
        }

        # Bearing displacements d_i and G_i = ∂d_i/∂q (4.6-4.9)
        P1 = _attached(cg_r, Jw_r, aw_r, w_r, A_r @ p.rotor.primary)
        P2 = _attached(cg_r, Jw_r, aw_r, w_r, A_r @ p.rotor.secondary)
        P3r = _attached(cg_r, Jw_r, aw_r, w_r, A_r @ p.rotor.eccentric)
        P3c = _attached(cg_c, Jw_c, aw_c, w_c, A_c @ p.rod.big_end)
        P5 = _attached(cg_p, Jw_p, aw_p, w_p, A_p @ p.piston.skirt)
        P6 = _attached(cg_p, Jw_p, aw_p, w_p, A_p @ p.piston.top)
        d = {
            "primary": P1.r - p.rotor.primary,
            "secondary": P2.r - p.rotor.secondary,
            "eccentric": P3r.r - P3c.r,
        }
        G = {"primary": P1.J, "secondary": P2.J, "eccentric": P3r.J - P3c.J}
        for name, P in (("piston_skirt", P5), ("piston_top", P6)):
            dd = P.r - self.support_nominal[name]
            dd[0] = 0.0  # the support slides along the bore
            Gs = P.J.copy()
            Gs[0, :] = 0.0
            d[name], G[name] = dd, Gs

        # Generalised forces: bearings, gravity, gas, inertia bias (4.10-4.12)
        h = np.zeros(NQ)
        force, d_rate = {}, {}
        for name in BEARINGS:
            dr = G[name] @ v
            F = self.laws[name].force(d[name], dr)
            d_rate[name], force[name] = dr, F
            h += G[name].T @ F
        gas = -(pressure - p.shell_pressure) * self.area
        h += gas * Jv_p[0]
        M = np.zeros((NQ, NQ))
        fixed = frame.is_fixed
        for b in bodies.values():
            a_bias = b.cg.a
            Om, al_bias = b.omega, b.aw
            if not fixed:
                a_bias = a_bias + self._frame_acc(frame, b.cg.r, b.cg.J @ v)
                Om = b.omega + frame.omega
                al_bias = al_bias + frame.alpha + _cross(frame.omega, b.omega)
            IJ = b.inertia @ b.Jw
            M += b.mass * (b.cg.J.T @ b.cg.J) + b.Jw.T @ IJ
            h += b.cg.J.T @ (b.mass * (self.g - a_bias))
            h -= b.Jw.T @ (b.inertia @ al_bias + _cross(Om, b.inertia @ Om))
        s = Jw_r.T @ c_phi  # τ acts about the rotor's spin axis (4.13)
        return Evaluation(q, v, M, h, s, bodies, d, d_rate, G, force, gas, frame)

    @staticmethod
    def _frame_acc(frame: Frame, r, vel):
        """Transport and Coriolis acceleration in a moving block frame (derivation eq. 4.14)."""
        w = frame.omega
        return frame.acceleration + _cross(frame.alpha, r) + _cross(w, _cross(w, r)) + 2.0 * _cross(w, vel)

    # ------------------------------------------------------------------------------------
    @staticmethod
    def accelerations_torque(ev: Evaluation, torque: float) -> np.ndarray:
        """q'' for a given drive torque τ [N m] (torque-driven mode)."""
        return np.linalg.solve(ev.M, ev.h + torque * ev.s)

    @staticmethod
    def accelerations_speed(ev: Evaluation, alpha: float = 0.0):
        """(q'', τ) with φ'' = ``alpha`` prescribed (speed-driven mode, derivation eq. 4.15).

        The column of M for φ is replaced by -s so that one solve gives the free
        accelerations and the drive torque together.
        """
        Ms = ev.M.copy()
        Ms[:, I_PHI] = -ev.s
        u = np.linalg.solve(Ms, ev.h - ev.M[:, I_PHI] * alpha)
        tau = u[I_PHI]
        u[I_PHI] = alpha
        return u, tau

    # ------------------------------------------------------------------------------------
    def rigid_state(self, phi: float, omega: float, alpha: float = 0.0):
        """(q, q', q'') of the rigid mechanism at crank angle φ (bearing displacements zero)."""
        p = self.params
        k = slider_crank(p, np.array([phi]), omega, alpha)
        q = np.zeros(NQ)
        v = np.zeros(NQ)
        a = np.zeros(NQ)
        q[I_PHI], v[I_PHI], a[I_PHI] = phi, omega, alpha
        q[I_PSIC], v[I_PSIC], a[I_PSIC] = k.beta[0], k.beta_d[0], k.beta_dd[0]
        q[I_XP], v[I_XP], a[I_XP] = k.x[0], k.x_d[0], k.x_dd[0]
        q[I_YP], q[I_ZP] = p.cylinder.offset, p.cylinder.height
        return q, v, a

    def pin_force(self, ev: Evaluation, qdd: np.ndarray) -> np.ndarray:
        """Force on the rod from the piston through the pin [N] (rod translation, eq. 4.16)."""
        rod = ev.bodies["rod"]
        a = rod.cg.J @ qdd + rod.cg.a
        if not ev.frame.is_fixed:
            a = a + self._frame_acc(ev.frame, rod.cg.r, rod.cg.J @ ev.v)
        return rod.mass * (a - self.g) + ev.force["eccentric"]

    def block_wrench(self, ev: Evaluation, qdd: np.ndarray, torque: float):
        """Force [N] and moment about the block origin [N m] the mechanism exerts on the block.

        Momentum balance of the moving parts (derivation eq. 4.17), without the motor's
        reaction on the stator (the motor model applies that).
        """
        F = np.zeros(3)
        Mo = np.zeros(3)
        fr = ev.frame
        for b in ev.bodies.values():
            a = b.cg.J @ qdd + b.cg.a
            al = b.Jw @ qdd + b.aw
            Om = b.omega
            if not fr.is_fixed:
                a = a + self._frame_acc(fr, b.cg.r, b.cg.J @ ev.v)
                al = al + fr.alpha + _cross(fr.omega, b.omega)
                Om = b.omega + fr.omega
            f_net = b.mass * (self.g - a)  # = -(m a - m g)
            F += f_net
            Mo += _cross(b.cg.r, f_net) - (b.inertia @ al + _cross(Om, b.inertia @ Om))
        p = self.params
        r_p = ev.bodies["piston"].cg.r
        lever = np.array([0.0, r_p[1] - p.cylinder.offset, r_p[2] - p.cylinder.height])
        Mo += torque * ev.bodies["rotor"].Jw[:, I_PHI] + _cross(lever, np.array([ev.gas_force, 0.0, 0.0]))
        return F, Mo
