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
each body's velocity Jacobians (derivation §4.2-4.4, §4.6); the bearing forces enter as
G_iᵀ F_i with G_i = ∂d_i/∂q (§4.5). Rotor z and the piston's roll are held by the axial
bearing and the bore; the pin is a revolute joint; those reactions never appear.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .bearings import FilmBearing, laws_of
from .kinematics import cross as _cross
from .kinematics import slider_crank
from .parameters import BEARINGS, JOURNALS, CompressorParams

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

# Everything below is batched: a leading axis K runs over evaluation points (the Radau
# stages, the columns of a finite-difference Jacobian, the samples of a time series), so
# that one numpy call serves them all.


def _rot(axis: int, a):
    """Rotation matrices about ``axis`` by angles ``a`` (K,) -> (K, 3, 3)."""
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def _skew(r):
    """(K, 3) -> (K, 3, 3) with S @ w = r x w."""
    S = np.zeros(r.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -r[..., 2], r[..., 1]
    S[..., 1, 0], S[..., 1, 2] = r[..., 2], -r[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -r[..., 1], r[..., 0]
    return S


def _mv(A, x):
    """Batched matrix-vector product (K, m, n) @ (K, n) -> (K, m)."""
    return np.einsum("kij,kj->ki", A, x)


def _tv(A, x):
    """Batched transpose product Aᵀ x: (K, m, n), (K, m) -> (K, n)."""
    return np.einsum("kij,ki->kj", A, x)


@dataclass(frozen=True)
class Frame:
    """Motion of the compressor block (the housing) the bearings are fixed to, block axes.

    acceleration : linear acceleration of the block origin [m/s²]; omega : angular
    velocity [rad/s]; alpha : angular acceleration [rad/s²]. Zero: a fixed housing.
    Each field is (3,), or (K, 3) for K evaluation points (a ramped frame at K times,
    :meth:`ramped`). The same layout carries the frame's rates (``simulation.Inputs.frame_rate``).
    """

    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(3))
    omega: np.ndarray = field(default_factory=lambda: np.zeros(3))
    alpha: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        for n in ("acceleration", "omega", "alpha"):
            a = np.array(getattr(self, n), dtype=float)
            a = a.reshape(3) if a.ndim <= 1 else a
            a.setflags(write=False)  # immutable: one Frame (e.g. FIXED) may be shared
            object.__setattr__(self, n, a)
        object.__setattr__(self, "is_fixed", not (self.acceleration.any() or self.omega.any() or self.alpha.any()))
        # rows acceleration, omega, alpha: the layout the compiled kernels take
        m = np.array([self.acceleration, self.omega, self.alpha])
        m.setflags(write=False)
        object.__setattr__(self, "matrix", m)

    def ramped(self, rate: "Frame", tau) -> "Frame":
        """This frame ``tau`` [s] later along the ramp ``rate`` (each field + its rate × τ);
        ``tau`` scalar, or (K,) for a (K, 3) frame."""
        tau = np.asarray(tau, dtype=float)
        if tau.ndim:
            tau = tau.reshape(-1, 1)
        return Frame(self.acceleration + rate.acceleration * tau, self.omega + rate.omega * tau,
                     self.alpha + rate.alpha * tau)


FIXED = Frame()


@dataclass
class _Point:
    """Material points: positions (K, 3), velocity Jacobians J (K, 3, NQ), bias accelerations J' q' (K, 3)."""

    r: np.ndarray
    J: np.ndarray
    a: np.ndarray


@dataclass
class _Body:
    mass: float
    inertia: np.ndarray  # world axes, (K, 3, 3)
    cg: _Point
    Jw: np.ndarray  # angular-velocity Jacobian, (K, 3, NQ)
    aw: np.ndarray  # angular bias acceleration Jw' q', (K, 3)
    omega: np.ndarray  # angular velocity relative to the block, (K, 3)


def _attached(base: _Point, body_Jw, body_aw, omega, rho) -> _Point:
    """Points at ``rho`` (world axes) from ``base`` on a body (derivation eq. 4.4)."""
    J = base.J - _skew(rho) @ body_Jw
    a = base.a + _cross(body_aw, rho) + _cross(omega, _cross(omega, rho))
    return _Point(base.r + rho, J, a)


@dataclass
class Evaluation:
    """Everything the model computes at K points (q, q', p, frame); see :meth:`FlexibleModel.evaluate`.

    Arrays carry the leading axis K; dictionaries are keyed by bearing name.
    """

    q: np.ndarray  # (K, NQ)
    v: np.ndarray  # (K, NQ)
    M: np.ndarray  # mass matrix, (K, NQ, NQ)
    h: np.ndarray  # generalised forces without the drive torque, (K, NQ)
    s: np.ndarray  # generalised direction of the drive torque, (K, NQ)
    bodies: dict
    d: dict  # bearing -> displacement d_i, (K, 3)
    d_rate: dict  # bearing -> d_i', (K, 3)
    G: dict  # bearing -> ∂d_i/∂q, (K, 3, NQ)
    force: dict  # bearing -> force on the journal F_i, (K, 3)
    gas_force: np.ndarray  # (K,)
    frame: Frame
    # journal -> bearings.LawResult of its law (friction torques, minimum film, peak pressure),
    # and the angular velocities (ω_j, ω_s) about the bearing axis it was evaluated with (§4.9)
    film: dict = field(default_factory=dict)
    spin: dict = field(default_factory=dict)


class FlexibleModel:
    """The 11-DOF model with one bearing law per bearing (default: the linear K/C law)."""

    def __init__(self, params: CompressorParams, laws: dict | None = None):
        self.params = params
        self.laws = laws if laws is not None else laws_of(params)
        if set(self.laws) != set(BEARINGS):
            raise ValueError(f"laws must name exactly {BEARINGS}")
        # the film laws, evaluated point by point with the journal's and sleeve's spin (§4.9); the
        # linear K/C law (and any law of force(d, d') alone) as before, the paper's arithmetic
        self._film = tuple(n for n in JOURNALS if isinstance(self.laws[n], FilmBearing))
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
    def evaluate(self, q, v, pressure, frame: Frame = FIXED) -> Evaluation:
        """Assemble M, h, s and the bearing quantities at K points (derivation §4).

        ``q``, ``v``: (K, NQ) or (NQ,); ``pressure`` [Pa]: scalar or (K,).
        """
        p = self.params
        q = np.atleast_2d(np.asarray(q, dtype=float))
        v = np.atleast_2d(np.asarray(v, dtype=float))
        K = q.shape[0]
        zero3 = np.zeros((K, 3))
        vA, vB, vPhi = v[:, I_A, None], v[:, I_B, None], v[:, I_PHI, None]
        vTh, vPc, vPp = v[:, I_TH, None], v[:, I_PSIC, None], v[:, I_PSIP, None]
        ex = np.broadcast_to(_EX, (K, 3))
        ey = np.broadcast_to(_EY, (K, 3))

        # Rotor (4.2): A_r = Rx(a) Ry(b) Rz(φ); ω = a' e_x + b' Rx e_y + φ' Rx Ry e_z
        Rx = _rot(0, q[:, I_A])
        RxRy = Rx @ _rot(1, q[:, I_B])
        A_r = RxRy @ _rot(2, q[:, I_PHI])
        c_b, c_phi = Rx[:, :, 1], RxRy[:, :, 2]
        Jw_r = np.zeros((K, 3, NQ))
        Jw_r[:, 0, I_A] = 1.0
        Jw_r[:, :, I_B], Jw_r[:, :, I_PHI] = c_b, c_phi
        w_r = vA * ex + vB * c_b + vPhi * c_phi
        aw_r = vA * vB * _cross(ex, c_b) + vPhi * _cross(vA * ex + vB * c_b, c_phi)
        Jv_r = np.zeros((K, 3, NQ))
        Jv_r[:, 0, I_X] = Jv_r[:, 1, I_Y] = 1.0
        r_r = np.zeros((K, 3))
        r_r[:, :2] = q[:, I_X : I_Y + 1]
        cg_r = _Point(r_r, Jv_r, zero3)

        # Piston (4.3): A_p = Ry(θ) Rz(ψ_p); ω = θ' e_y + ψ_p' Ry e_z
        Ryp = _rot(1, q[:, I_TH])
        ez_p = Ryp[:, :, 2]
        A_p = Ryp @ _rot(2, q[:, I_PSIP])
        Jw_p = np.zeros((K, 3, NQ))
        Jw_p[:, 1, I_TH] = 1.0
        Jw_p[:, :, I_PSIP] = ez_p
        w_p = vTh * ey + vPp * ez_p
        ey_x_ezp = _cross(ey, ez_p)
        aw_p = vTh * vPp * ey_x_ezp
        Jv_p = np.zeros((K, 3, NQ))
        Jv_p[:, 0, I_XP] = Jv_p[:, 1, I_YP] = Jv_p[:, 2, I_ZP] = 1.0
        cg_p = _Point(q[:, I_XP : I_ZP + 1].copy(), Jv_p, zero3)

        # Rod (4.3): A_c = Ry(θ) Rz(ψ_c); its CG hangs from the pin: r_c = P4 - A_c r4c
        A_c = Ryp @ _rot(2, q[:, I_PSIC])
        Jw_c = np.zeros((K, 3, NQ))
        Jw_c[:, 1, I_TH] = 1.0
        Jw_c[:, :, I_PSIC] = ez_p
        w_c = vTh * ey + vPc * ez_p
        aw_c = vTh * vPc * ey_x_ezp
        pin = _attached(cg_p, Jw_p, aw_p, w_p, A_p @ p.piston.pin)
        cg_c = _attached(pin, Jw_c, aw_c, w_c, -(A_c @ p.rod.pin))

        bodies = {
            "rotor": _Body(p.rotor.mass, A_r @ p.rotor.inertia @ A_r.transpose(0, 2, 1), cg_r, Jw_r, aw_r, w_r),
            "rod": _Body(p.rod.mass, A_c @ p.rod.inertia @ A_c.transpose(0, 2, 1), cg_c, Jw_c, aw_c, w_c),
            "piston": _Body(p.piston.mass, A_p @ p.piston.inertia @ A_p.transpose(0, 2, 1), cg_p, Jw_p, aw_p, w_p),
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
            dd[:, 0] = 0.0  # the support slides along the bore
            Gs = P.J.copy()
            Gs[:, 0, :] = 0.0
            d[name], G[name] = dd, Gs

        # Generalised forces: bearings, gravity, gas, inertia bias (4.10-4.12)
        h = np.zeros((K, NQ))
        force, d_rate, film, spin = {}, {}, {}, {}
        for name in BEARINGS:
            dr = _mv(G[name], v)
            if name in self._film:
                # ω about the bearing axis (block z) of journal and sleeve (§4.9): the rotor's;
                # the block's (0) for the main journals, the rod's for the crank pin
                wj = w_r[:, 2]
                ws = w_c[:, 2] if name == "eccentric" else np.zeros(K)
                res = self.laws[name].evaluate(d[name], dr, wj, ws)
                F = res.force
                film[name], spin[name] = res, (wj, ws)
                # the friction torques: t_j e_z on the rotor, t_s e_z on the rod (eq. 4.20)
                h += Jw_r[:, 2, :] * res.tj[:, None]
                if name == "eccentric":
                    h += Jw_c[:, 2, :] * res.ts[:, None]
            else:
                F = self.laws[name].force(d[name], dr)
            d_rate[name], force[name] = dr, F
            h += _tv(G[name], F)
        gas = -(np.broadcast_to(np.asarray(pressure, dtype=float), (K,)) - p.shell_pressure) * self.area
        h[:, I_XP] += gas
        M = np.zeros((K, NQ, NQ))
        fixed = frame.is_fixed
        for b in bodies.values():
            a_bias = b.cg.a
            Om, al_bias = b.omega, b.aw
            if not fixed:
                a_bias = a_bias + self._frame_acc(frame, b.cg.r, _mv(b.cg.J, v))
                Om = b.omega + frame.omega
                al_bias = al_bias + frame.alpha + _cross(frame.omega, b.omega)
            JT = b.cg.J.transpose(0, 2, 1)
            JwT = b.Jw.transpose(0, 2, 1)
            M += b.mass * (JT @ b.cg.J) + JwT @ (b.inertia @ b.Jw)
            h += _mv(JT, b.mass * (self.g - a_bias))
            h -= _mv(JwT, _mv(b.inertia, al_bias) + _cross(Om, _mv(b.inertia, Om)))
        s = _tv(Jw_r, c_phi)  # τ acts about the rotor's spin axis (4.13)
        return Evaluation(q, v, M, h, s, bodies, d, d_rate, G, force, gas, frame, film, spin)

    @staticmethod
    def _frame_acc(frame: Frame, r, vel):
        """Transport and Coriolis acceleration in a moving block frame (derivation eq. 4.14)."""
        w = np.broadcast_to(frame.omega, r.shape)
        return frame.acceleration + _cross(np.broadcast_to(frame.alpha, r.shape), r) + _cross(w, _cross(w, r)) + 2.0 * _cross(w, vel)

    # ------------------------------------------------------------------------------------
    @staticmethod
    def accelerations_torque(ev: Evaluation, torque) -> np.ndarray:
        """q'' (K, NQ) for a given drive torque τ [N m] (torque-driven mode)."""
        rhs = ev.h + np.asarray(torque, dtype=float).reshape(-1, 1) * ev.s
        return np.linalg.solve(ev.M, rhs[..., None])[..., 0]

    @staticmethod
    def accelerations_speed(ev: Evaluation, alpha=0.0):
        """(q'' (K, NQ), τ (K,)) with φ'' = ``alpha`` prescribed (speed-driven, eq. 4.15).

        The column of M for φ is replaced by -s so that one solve gives the free
        accelerations and the drive torque together.
        """
        alpha = np.asarray(alpha, dtype=float).reshape(-1, 1)
        Ms = ev.M.copy()
        Ms[:, :, I_PHI] = -ev.s
        u = np.linalg.solve(Ms, (ev.h - ev.M[:, :, I_PHI] * alpha)[..., None])[..., 0]
        tau = u[:, I_PHI].copy()
        u[:, I_PHI] = alpha[:, 0]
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

    def pin_force(self, ev: Evaluation, qdd) -> np.ndarray:
        """Force on the rod from the piston through the pin [N], (K, 3) (rod translation, eq. 4.16)."""
        rod = ev.bodies["rod"]
        a = _mv(rod.cg.J, np.atleast_2d(qdd)) + rod.cg.a
        if not ev.frame.is_fixed:
            a = a + self._frame_acc(ev.frame, rod.cg.r, _mv(rod.cg.J, ev.v))
        return rod.mass * (a - self.g) + ev.force["eccentric"]

    def block_wrench(self, ev: Evaluation, qdd, torque):
        """Force [N] and moment about the block origin [N m] the mechanism exerts on the block.

        Momentum balance of the moving parts (derivation eq. 4.17), without the motor's
        reaction on the stator (the motor model applies that). Each (K, 3).
        """
        qdd = np.atleast_2d(qdd)
        K = qdd.shape[0]
        F = np.zeros((K, 3))
        Mo = np.zeros((K, 3))
        fr = ev.frame
        for b in ev.bodies.values():
            a = _mv(b.cg.J, qdd) + b.cg.a
            al = _mv(b.Jw, qdd) + b.aw
            Om = b.omega
            if not fr.is_fixed:
                a = a + self._frame_acc(fr, b.cg.r, _mv(b.cg.J, ev.v))
                al = al + fr.alpha + _cross(np.broadcast_to(fr.omega, Om.shape), b.omega)
                Om = b.omega + fr.omega
            f_net = b.mass * (self.g - a)  # = -(m a - m g)
            F += f_net
            Mo += _cross(b.cg.r, f_net) - (_mv(b.inertia, al) + _cross(Om, _mv(b.inertia, Om)))
        p = self.params
        r_p = ev.bodies["piston"].cg.r
        lever = np.zeros((K, 3))
        lever[:, 1] = r_p[:, 1] - p.cylinder.offset
        lever[:, 2] = r_p[:, 2] - p.cylinder.height
        f_gas = np.zeros((K, 3))
        f_gas[:, 0] = ev.gas_force
        Mo += np.asarray(torque, dtype=float).reshape(-1, 1) * ev.bodies["rotor"].Jw[:, :, I_PHI] + _cross(lever, f_gas)
        return F, Mo
