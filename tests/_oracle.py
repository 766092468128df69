"""Independent kinematics and Newton-Euler bookkeeping for tests/test_independent_checks.py.

Nothing here imports the library's kinematics or model code: rotation matrices, body
positions, bearing displacements and the rigid slider-crank are written out again from
the conventions of docs/parameters.md and the coordinate table of flexible.py's docstring:

    q = [x, y, a, b, φ, ψc, xp, yp, zp, θ, ψp]
    A_r = Rx(a) Ry(b) Rz(φ);  A_c = Ry(θ) Rz(ψc);  A_p = Ry(θ) Rz(ψp)
    rotor CG (x, y, 0); piston CG (xp, yp, zp); rod CG = P4 - A_c r4c, P4 = r_p + A_p r4p.

Only parameter values (numbers) are read from a CompressorParams object.
"""

from __future__ import annotations

import numpy as np

# Index names (repeated here on purpose, from the docstring table).
X, Y, A, B, PHI, PSIC, XP, YP, ZP, TH, PSIP = range(11)
S_MIRROR = np.diag([1.0, -1.0, 1.0])
Q_MIRROR = np.array([1, -1, -1, 1, -1, -1, 1, -1, 1, 1, -1], dtype=float)
"""Sign of each coordinate under the reflection y -> -y (derivation in the test file)."""


def Rx(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=float)


def Ry(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=float)


def Rz(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=float)


def vee(W):
    """Axial vector of the skew part of W."""
    return 0.5 * np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])


def hat(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]], dtype=float)


# ----------------------------------------------------------------------------------------
# Finite-difference stencils (fourth order) of a function of one scalar


def d1(f, h):
    return (-f(2 * h) + 8 * f(h) - 8 * f(-h) + f(-2 * h)) / (12 * h)


def d2(f, h):
    return (-f(2 * h) + 16 * f(h) - 30 * f(0.0) + 16 * f(-h) - f(-2 * h)) / (12 * h * h)


# ----------------------------------------------------------------------------------------
# Configuration of the three bodies


class Geometry:
    def __init__(self, p):
        self.p = p
        r = p.rotor
        self.r1, self.r2, self.r3 = (np.array(r.primary), np.array(r.secondary), np.array(r.eccentric))
        self.r3c, self.r4c = np.array(p.rod.big_end), np.array(p.rod.pin)
        self.r4p, self.r5p, self.r6p = np.array(p.piston.pin), np.array(p.piston.skirt), np.array(p.piston.top)
        self.m = {"rotor": p.rotor.mass, "rod": p.rod.mass, "piston": p.piston.mass}
        self.Ib = {"rotor": np.array(p.rotor.inertia), "rod": np.array(p.rod.inertia), "piston": np.array(p.piston.inertia)}
        self.dy, self.dz = p.cylinder.offset, p.cylinder.height
        self.e = self.r3[0]
        self.L = self.r4c[0] - self.r3c[0]
        self.g = np.array([0.0, 0.0, -p.gravity])
        self.area = np.pi * p.cylinder.bore**2 / 4
        self.K = {n: np.array(b.stiffness) for n, b in p.bearings.items()}
        self.C = {n: np.array(b.damping) for n, b in p.bearings.items()}

    # bodies: name -> (CG position, rotation matrix)
    def bodies(self, q):
        Ar = Rx(q[A]) @ Ry(q[B]) @ Rz(q[PHI])
        Ap = Ry(q[TH]) @ Rz(q[PSIP])
        Ac = Ry(q[TH]) @ Rz(q[PSIC])
        rr = np.array([q[X], q[Y], 0.0])
        rp = np.array([q[XP], q[YP], q[ZP]])
        rc = rp + Ap @ self.r4p - Ac @ self.r4c
        return {"rotor": (rr, Ar), "rod": (rc, Ac), "piston": (rp, Ap)}

    def points(self, q):
        """Material points where forces act (inertial positions)."""
        b = self.bodies(q)
        rr, Ar = b["rotor"]
        rc, Ac = b["rod"]
        rp, Ap = b["piston"]
        return {
            "P1": rr + Ar @ self.r1,
            "P2": rr + Ar @ self.r2,
            "P3r": rr + Ar @ self.r3,
            "P3c": rc + Ac @ self.r3c,
            "P4c": rc + Ac @ self.r4c,
            "P4p": rp + Ap @ self.r4p,
            "P5": rp + Ap @ self.r5p,
            "P6": rp + Ap @ self.r6p,
        }

    def displacements(self, q):
        P = self.points(q)
        d5 = P["P5"] - np.array([0.0, self.dy + self.r5p[1], self.dz + self.r5p[2]])
        d6 = P["P6"] - np.array([0.0, self.dy + self.r6p[1], self.dz + self.r6p[2]])
        d5[0] = d6[0] = 0.0
        return {
            "primary": P["P1"] - self.r1,
            "secondary": P["P2"] - self.r2,
            "eccentric": P["P3r"] - P["P3c"],
            "piston_skirt": d5,
            "piston_top": d6,
        }

    # ------------------------------------------------------------------------------------
    def rigid_closed_form(self, phi):
        """(β, x_cg) of the rigid offset slider-crank at crank angle φ (closed form)."""
        yp = self.dy + self.r4p[1]
        sb = (yp - self.e * np.sin(phi)) / self.L
        x_pin = self.e * np.cos(phi) + np.sqrt(self.L**2 - (yp - self.e * np.sin(phi)) ** 2)
        return np.arcsin(sb), x_pin - self.r4p[0]

    def rigid_q(self, phi):
        q = np.zeros(11)
        beta, x = self.rigid_closed_form(phi)
        q[PHI], q[PSIC], q[XP], q[YP], q[ZP] = phi, beta, x, self.dy, self.dz
        return q

    def rigid_tangent(self, phi, h=3e-3):
        """dq/dφ and d²q/dφ² of the rigid motion (fourth-order differences of the closed form)."""
        t1, t2 = d1(lambda s: self.rigid_q(phi + s), h), d2(lambda s: self.rigid_q(phi + s), h)
        t1[PHI], t2[PHI] = 1.0, 0.0  # exact (the differences of φ + s carry round-off only)
        return t1, t2


def motion_derivatives(geo: Geometry, q, v, a, h, h2=None):
    """Positions, velocities, accelerations of every CG and every force point, and the
    angular velocity / acceleration of every body, by fourth-order central differences in
    t (step h) of the configuration: rates along q + v t, accelerations along
    q(t) = q + v t + a t²/2 (the rates do not depend on a; keeping the large a of a stiff
    state out of the first differences keeps their truncation error small)."""
    h2 = h if h2 is None else h2  # step of the second differences
    ql = lambda t: q + v * t
    qt = lambda t: q + v * t + 0.5 * a * t * t
    out = {}
    for name in ("rotor", "rod", "piston"):
        r = lambda t, n=name, path=qt: geo.bodies(path(t))[n][0]
        R = lambda t, n=name, path=qt: geo.bodies(path(t))[n][1]
        R0, Rd, Rdd = R(0.0), d1(R, h2), d2(R, h2)
        # d/dt (Ṙ Rᵀ) = R̈ Rᵀ + Ṙ Ṙᵀ; the second term is symmetric.
        al = vee(Rdd @ R0.T + Rd @ Rd.T)
        Rl = lambda t, n=name: geo.bodies(ql(t))[n][1]
        Rdl = d1(Rl, h)
        rl = lambda t, n=name: geo.bodies(ql(t))[n][0]
        out[name] = {"r": r(0.0), "v": d1(rl, h), "acc": d2(r, h2), "R": R0, "Rd": Rdl, "w": vee(Rdl @ R0.T), "alpha": al}
    pts = {}
    for k in geo.points(q):
        f = lambda t, k=k: geo.points(ql(t))[k]
        pts[k] = {"r": f(0.0), "v": d1(f, h)}
    dd = {}
    for k in geo.displacements(q):
        f = lambda t, k=k: geo.displacements(ql(t))[k]
        dd[k] = {"d": f(0.0), "rate": d1(f, h)}
    return out, pts, dd


def virtual_velocities(geo: Geometry, q, dq, eps):
    """δv of CGs and points and δω of bodies for the virtual velocity dq (differences in ε)."""
    qe = lambda e: q + dq * e
    dv, dw, dp = {}, {}, {}
    for name in ("rotor", "rod", "piston"):
        R0 = geo.bodies(q)[name][1]
        dv[name] = d1(lambda e, n=name: geo.bodies(qe(e))[n][0], eps)
        dw[name] = vee(d1(lambda e, n=name: geo.bodies(qe(e))[n][1], eps) @ R0.T)
    for k in geo.points(q):
        dp[k] = d1(lambda e, k=k: geo.points(qe(e))[k], eps)
    return dv, dw, dp
