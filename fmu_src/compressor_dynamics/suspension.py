"""Suspension of the compressor block: a 6-DOF rigid body on coil springs inside the shell.

The block (cast frame + cylinder + stator) is a rigid body of mass m, centre of mass c and
inertia I_G, carried by N coil springs. The mechanism (``CompressorDynamics`` outputs
``block.force.*``, ``block.moment.*``) and the motor's reaction on the stator load it; the
block's motion is what the moving parts feel as base excitation (``CompressorDynamics``
inputs ``block.acceleration.*``, ``block.angular_velocity.*``, ``block.angular_acceleration.*``).
See ``docs/suspension.md``.

Model (linear, small motions about the static equilibrium)
----------------------------------------------------------
Generalised coordinates q = (u, θ): u [m] the displacement of the block ORIGIN (the rotor
CG, docs/conventions.md) from its static position, θ [rad] the small rotation vector of the
block (rotation R = I + [θ]× to first order). Spring i, attached to the block at r_i (block
axes, from the origin), is displaced by δ_i = u + θ × r_i = B_i q with B_i = [I, -[r_i]×],
and pushes on the block with f_i = -K_s δ_i - C_s δ̇_i, K_s = diag(k_lat, k_lat, k_ax)
(the spring axes are vertical, z). With the kinetic energy of the body about its origin

    M = [[m I, -m [c]×], [m [c]×, I_G + m (|c|² I - c cᵀ)]],
    K = Σ B_iᵀ K_s B_i,  C = Σ B_iᵀ C_s B_i,

    M q̈ + C q̇ + K q = Q(t) - Q_ref,   Q = (F + 0, M_O + τ_stator e_z),

with F, M_O the force and moment (about the block origin) the mechanism exerts on the block
and τ_stator the motor's reaction torque on the stator about the shaft axis z.
Gravity on the block and the constant reference load Q_ref (by default the weight of the
moving parts at the origin, which ``block.force.z`` contains) define the static
equilibrium K q_s = Q_g + Q_ref; q is the deviation from it, so a compressor at rest on
its springs reads q = 0.

Because the motions are small (µm, mrad) the block axes and the inertial axes coincide to
first order, and the gyroscopic and gravity-tilt terms are second order: they are
neglected, which makes the equations linear with constant coefficients. The time step
is then done EXACTLY (matrix exponential, Van Loan's block form, with the inputs held or
ramped linearly over the step): no integrator error, energy conserved to round-off
without damping.

Sign of the motor torque input: ``motor_torque`` is the torque the motor's stator
receives about +z, i.e. minus the electromagnetic torque the motor applies to the
rotor (for a speed-driven CompressorDynamics: -shaft.torque).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import eigh, expm, lu_factor, lu_solve

from .parameters import check_array, check_number

__all__ = [
    "SuspensionParams",
    "SuspensionInputs",
    "Inputs",
    "SuspensionState",
    "Suspension",
    "suspension_preset",
    "natural_frequencies",
    "output_names",
    "OUTPUT_NAMES",
    "OUTPUT_UNITS",
    "PRESETS",
    "PARAMETER_RANGES",
    "CROSS_RULES",
    "INERTIA_ENTRIES",
]

_AXES = "xyz"
_MOVING_MASS_KURKA2012 = 0.945 + 0.029 + 0.045  # rotor + rod + piston [kg], docs/parameters.md Table 1


def _skew(v) -> np.ndarray:
    """Matrix S with S @ w = v × w."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


_arr = check_array  # the rule of every model's parameters


_num = check_number  # one rule for every model's parameters

# Ranges (docs/parameters.md, "Declared ranges"; the Suspension FMU declares them), inclusive, by
# the FMU's flat name (a vector's components share one range): a compressor block on coil springs,
# from a 0.5 kg miniature to a 50 kg machine about 0.3 m across. The inertia's entries keep the
# body's physical range, not the neighbourhood of "hermetic": a rule ties all six (CROSS_RULES), so
# one bound set alone, the others at "hermetic", may break it (refused, the message naming them).
# Moments 1e-4..5 kg m2: 0.5 kg at a radius of gyration of 14 mm up to 50 kg at 0.32 m; products
# within ±2.5 kg m2, since |I_xy| = |∫ x y dm| <= ∫ (x² + y²) / 2 dm = I_zz / 2 <= 2.5.
PARAMETER_RANGES = {
    "mass": (0.5, 50.0), "cg": (-0.1, 0.1),
    **{f"inertia.{k}": (1e-4, 5.0) for k in ("xx", "yy", "zz")},
    **{f"inertia.{k}": (-2.5, 2.5) for k in ("xy", "xz", "yz")},
    "springs": (-0.3, 0.3),
    "axial_stiffness": (100.0, 5e5), "lateral_stiffness": (50.0, 2.5e5),
    "axial_damping": (0.0, 500.0), "lateral_damping": (0.0, 500.0),
    "gravity": (0.0, 100.0), "reference_force": (-1e3, 1e3), "reference_moment": (-100.0, 100.0),
}
INERTIA_ENTRIES = (("xx", 0, 0), ("yy", 1, 1), ("zz", 2, 2), ("xy", 0, 1), ("xz", 0, 2), ("yz", 1, 2))
"""(FMU name's suffix, row, column) of the inertia tensor's six independent entries."""
CROSS_RULES = (
    ("the block inertia tensor positive definite, its principal moments obeying the triangle inequality",
     tuple(f"inertia.{k}" for k, _, _ in INERTIA_ENTRIES)),
)
"""The rules that tie parameters together beyond their ranges, (rule, FMU parameter names), as
``parameters.CROSS_RULES``: a combination that breaks one is refused naming every parameter in it;
docs/fmu_interface.md lists them. (The springs must hold the block in all six directions, their
attachment points not collinear: a rule that every bound of the FMU's four points, set alone, keeps.)"""


def _in_range(name: str, values, key: str) -> None:
    """Each component of ``values`` within PARAMETER_RANGES[key], else a ValueError naming it."""
    lo, hi = PARAMETER_RANGES[key]
    flat = np.ravel(values)
    for k, v in enumerate(flat):
        if not lo <= v <= hi:
            part = name if flat.size == 1 else (f"{name}.{'xyz'[k]}" if flat.size == 3 else f"{name}[{k // 3}].{'xyz'[k % 3]}")
            raise ValueError(f"{part} must be within [{lo:g}, {hi:g}], got {v:g}")


# ---------------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class SuspensionParams:
    """Block and springs. SI units; vectors in block axes from the block origin (rotor CG).

    Parameters
    ----------
    mass : float
        Block mass m [kg] (frame, cylinder, stator: everything except the moving parts).
    cg : (3,) array
        Block centre of mass c from the block origin [m].
    inertia : (3, 3) array
        Block inertia about its centre of mass, block axes [kg m²] (symmetric positive
        definite, principal moments obeying the triangle inequality).
    springs : (N, 3) array
        Attachment points r_i of the springs on the block [m], N >= 3; the spring axes are
        parallel to z (vertical).
    axial_stiffness, lateral_stiffness : float
        Per-spring stiffness along its axis (z) and across it (x, y) [N/m], > 0.
    axial_damping, lateral_damping : float
        Per-spring viscous damping along / across its axis [N s/m], >= 0.
    gravity : float
        g [m/s²] along -z (only sets the static deflection and the spring preloads).
    reference_force, reference_moment : (3,) arrays
        The constant part Q_ref of the mechanism load [N], [N m] (about the origin) that is
        included in the static equilibrium: by default the weight of the moving parts
        (rotor, rod, piston of kurka2012, 1.019 kg) at the origin, which
        ``CompressorDynamics``' ``block.force.z`` carries at rest.

    Raises
    ------
    ValueError
        Naming the parameter and the rule it breaks (also when the springs cannot hold
        the block in all six directions: the stiffness matrix must be positive definite).
    """

    mass: float
    cg: np.ndarray
    inertia: np.ndarray
    springs: np.ndarray
    axial_stiffness: float
    lateral_stiffness: float
    axial_damping: float
    lateral_damping: float
    gravity: float = 9.81
    reference_force: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -_MOVING_MASS_KURKA2012 * 9.81]))
    reference_moment: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        s = object.__setattr__
        R = PARAMETER_RANGES
        s(self, "mass", _num("mass", self.mass, R["mass"][0], hi=R["mass"][1]))
        s(self, "cg", _arr("cg", self.cg, (3,)))
        _in_range("cg", self.cg, "cg")
        inertia = _arr("inertia", self.inertia, (3, 3))
        for k, i, j in INERTIA_ENTRIES:  # (the upper triangle; the symmetry is checked next)
            _in_range(f"inertia.{k}", inertia[i, j], f"inertia.{k}")
        if not np.allclose(inertia, inertia.T, rtol=0, atol=1e-12 * max(1.0, np.abs(inertia).max())):
            raise ValueError("inertia must be symmetric positive definite (it is not symmetric)")
        jointly = ", ".join(CROSS_RULES[0][1])
        eig = np.linalg.eigvalsh(inertia)
        if eig[0] <= 0:
            raise ValueError(f"inertia must be symmetric positive definite (smallest eigenvalue {eig[0]:.3g}; "
                             f"{jointly} jointly)")
        if eig[0] + eig[1] < eig[2] * (1 - 1e-9):
            raise ValueError(f"inertia must satisfy the triangle inequality of principal moments (the largest at "
                             f"most the sum of the other two; {jointly} jointly), got {eig.tolist()}")
        s(self, "inertia", inertia)
        try:
            n = np.shape(np.asarray(self.springs, dtype=float))[0]
        except (TypeError, ValueError, IndexError):
            raise ValueError(f"springs must be an (N, 3) array of attachment points, got {self.springs!r}") from None
        s(self, "springs", _arr("springs", self.springs, (n, 3)))
        if n < 3:
            raise ValueError(f"springs must have at least 3 rows (attachment points), got {n}")
        _in_range("springs", self.springs, "springs")
        for f in ("axial_stiffness", "lateral_stiffness", "axial_damping", "lateral_damping", "gravity"):
            s(self, f, _num(f, getattr(self, f), R[f][0], hi=R[f][1]))
        for f in ("reference_force", "reference_moment"):
            s(self, f, _arr(f, getattr(self, f), (3,)))
            _in_range(f, getattr(self, f), f)
        K = stiffness_matrix(self)
        if np.linalg.eigvalsh(K)[0] <= 1e-9 * np.abs(K).max():
            raise ValueError("springs must hold the block in all six directions (the stiffness matrix is singular: "
                             "are the attachment points collinear?)")

    @property
    def n_springs(self) -> int:
        return int(self.springs.shape[0])

    def replace(self, **changes) -> "SuspensionParams":
        """A validated copy with some fields changed (``p.replace(mass=4.0)``)."""
        d = {f: getattr(self, f) for f in self.__dataclass_fields__}
        d.update(changes)
        return SuspensionParams(**d)


def composite_inertia(parts):
    """Mass [kg], CG [m] and inertia about the CG [kg m²] of rigid parts.

    Parameters
    ----------
    parts : iterable of (mass, centre (3,), inertia about own CG (3, 3))

    Returns
    -------
    (float, ndarray (3,), ndarray (3, 3))
    """
    parts = [(float(m), np.asarray(c, float), np.asarray(i, float)) for m, c, i in parts]
    m = sum(p[0] for p in parts)
    cg = sum(p[0] * p[1] for p in parts) / m
    inertia = np.zeros((3, 3))
    for mi, ci, ii in parts:
        d = ci - cg  # parallel-axis theorem
        inertia += ii + mi * (d @ d * np.eye(3) - np.outer(d, d))
    return m, cg, inertia


def _hermetic() -> SuspensionParams:
    """The default block of a small hermetic compressor (docs/suspension.md, 'Defaults').

    Two simple solids, positioned on the kurka2012 mechanism (rotor CG = origin, cylinder
    axis at z = 0.0636 m, x towards the head):

    * stator (laminations + windings): 2.0 kg hollow cylinder, outer radius 55 mm, bore
      28.5 mm, height 40 mm, centred on the rotor CG;
    * cast-iron frame with the cylinder and the bearing housings: 3.0 kg solid box
      120 (x) × 100 (y) × 40 (z) mm centred at (15, 0, 55) mm, above the stator and
      towards the cylinder.
    """
    ro, ri, h = 0.055, 0.0285, 0.040
    m_s = 2.0
    i_s = np.diag([m_s * (3 * (ro**2 + ri**2) + h**2) / 12] * 2 + [m_s * (ro**2 + ri**2) / 2])
    m_b, (a, b, c) = 3.0, (0.120, 0.100, 0.040)
    i_b = m_b / 12 * np.diag([b**2 + c**2, a**2 + c**2, a**2 + b**2])
    m, cg, inertia = composite_inertia([(m_s, (0, 0, 0), i_s), (m_b, (0.015, 0, 0.055), i_b)])
    # Four springs under the stator's lower lugs, 100 mm apart, centred under the CG so that
    # the vertical mode is uncoupled (what suspension designers aim for).
    xs, ys, zs = cg[0], 0.0, -0.030
    springs = [(xs + sx * 0.050, ys + sy * 0.050, zs) for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
    return SuspensionParams(
        mass=m, cg=cg, inertia=inertia, springs=springs,
        axial_stiffness=5000.0, lateral_stiffness=2500.0,
        axial_damping=5.0, lateral_damping=2.0,
    )


PRESETS = {"hermetic": _hermetic}


def suspension_preset(name: str = "hermetic") -> SuspensionParams:
    """A named parameter set. ``"hermetic"``: 5 kg block on 4 coil springs (docs/suspension.md)."""
    try:
        return PRESETS[name]()
    except KeyError:
        raise ValueError(f"unknown suspension preset {name!r}; known: {', '.join(PRESETS)}") from None


# ------------------------------------------------------------------------------ matrices
def _spring_maps(p: SuspensionParams) -> np.ndarray:
    """B_i (N, 3, 6): spring i's attachment displacement δ_i = B_i q."""
    B = np.zeros((p.n_springs, 3, 6))
    B[:, :, :3] = np.eye(3)
    for i, r in enumerate(p.springs):
        B[i, :, 3:] = -_skew(r)
    return B


def mass_matrix(p: SuspensionParams) -> np.ndarray:
    """6×6 mass matrix about the block origin, coordinates (u, θ) [kg, kg m, kg m²]."""
    m, c = p.mass, p.cg
    M = np.zeros((6, 6))
    M[:3, :3] = m * np.eye(3)
    M[:3, 3:] = -m * _skew(c)
    M[3:, :3] = m * _skew(c)
    M[3:, 3:] = p.inertia + m * (c @ c * np.eye(3) - np.outer(c, c))
    return M


def stiffness_matrix(p: SuspensionParams) -> np.ndarray:
    """6×6 stiffness matrix Σ B_iᵀ K_s B_i [N/m, N, N m/rad]."""
    Ks = np.diag([p.lateral_stiffness, p.lateral_stiffness, p.axial_stiffness])
    B = _spring_maps(p)
    return np.einsum("kia,ij,kjb->ab", B, Ks, B)


def damping_matrix(p: SuspensionParams) -> np.ndarray:
    """6×6 damping matrix Σ B_iᵀ C_s B_i."""
    Cs = np.diag([p.lateral_damping, p.lateral_damping, p.axial_damping])
    B = _spring_maps(p)
    return np.einsum("kia,ij,kjb->ab", B, Cs, B)


def natural_frequencies(params: SuspensionParams) -> np.ndarray:
    """The six undamped natural frequencies [Hz], ascending: eigenvalues of K φ = ω² M φ."""
    w2 = eigh(stiffness_matrix(params), mass_matrix(params), eigvals_only=True)
    return np.sqrt(w2) / (2 * math.pi)


def modes(params: SuspensionParams):
    """(frequencies [Hz] (6,), mode shapes (6, 6), columns M-normalised, coordinates (u, θ))."""
    w2, phi = eigh(stiffness_matrix(params), mass_matrix(params))
    return np.sqrt(w2) / (2 * math.pi), phi


# ------------------------------------------------------------------------------- outputs
def output_names(n_springs: int = 4) -> tuple:
    """Output names in order (FMU names): block motion, then spring forces on the shell."""
    names = []
    for grp in ("displacement", "rotation", "velocity", "acceleration", "angular_velocity", "angular_acceleration"):
        names += [f"block.{grp}.{a}" for a in _AXES]
    for i in range(1, n_springs + 1):
        names += [f"spring{i}.force.{a}" for a in _AXES]
    return tuple(names)


def output_units(n_springs: int = 4) -> tuple:
    return ("m",) * 3 + ("rad",) * 3 + ("m/s",) * 3 + ("m/s2",) * 3 + ("rad/s",) * 3 + ("rad/s2",) * 3 + ("N",) * (3 * n_springs)


def output_descriptions(n_springs: int = 4) -> tuple:
    d = []
    for a in _AXES:
        d.append(f"displacement of the block origin (rotor CG) from its static equilibrium, {a}")
    for a in _AXES:
        d.append(f"small rotation of the block from its static equilibrium about {a} (rotation vector)")
    for a in _AXES:
        d.append(f"velocity of the block origin, {a} (block axes = inertial axes to first order)")
    for a in _AXES:
        d.append(f"acceleration of the block origin, {a}, without gravity (input block.acceleration.{a} of CompressorDynamics)")
    for a in _AXES:
        d.append(f"angular velocity of the block, {a} (input block.angular_velocity.{a} of CompressorDynamics)")
    for a in _AXES:
        d.append(f"angular acceleration of the block, {a} (input block.angular_acceleration.{a} of CompressorDynamics)")
    for i in range(1, n_springs + 1):
        for a in _AXES:
            d.append(f"total force spring {i} exerts on the shell (static preload included), {a}")
    return tuple(d)


OUTPUT_NAMES = output_names(4)
"""Output names of the default (4-spring) suspension."""
OUTPUT_UNITS = output_units(4)


# --------------------------------------------------------------------------------- inputs
@dataclass
class SuspensionInputs:
    """Loads on the block, held (or ramped linearly) over a step from its start.

    force : (3,) [N] and moment : (3,) [N m] about the block origin -- what the mechanism
    exerts on the block (CompressorDynamics ``block.force.*``, ``block.moment.*``);
    motor_torque : [N m] the motor's reaction torque on the stator about +z
    (= -electromagnetic torque on the rotor; speed-driven CompressorDynamics: -shaft.torque).
    ``*_rate`` fields: their time derivatives over the step (first-order hold; 0 = held).
    """

    force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    moment: np.ndarray = field(default_factory=lambda: np.zeros(3))
    motor_torque: float = 0.0
    force_rate: np.ndarray = field(default_factory=lambda: np.zeros(3))
    moment_rate: np.ndarray = field(default_factory=lambda: np.zeros(3))
    motor_torque_rate: float = 0.0

    def wrench(self) -> tuple:
        """(Q0, Q1): generalised load (6,) at the reference time and its rate (6,)."""
        q0 = np.concatenate([np.asarray(self.force, float), np.asarray(self.moment, float)])
        q1 = np.concatenate([np.asarray(self.force_rate, float), np.asarray(self.moment_rate, float)])
        q0[5] += float(self.motor_torque)
        q1[5] += float(self.motor_torque_rate)
        return q0, q1


Inputs = SuspensionInputs

_INPUT_LIMITS = (("force", 1e5), ("moment", 1e4), ("motor_torque", 1e4),
                 ("force_rate", 1e10), ("moment_rate", 1e9), ("motor_torque_rate", 1e9))


@dataclass
class SuspensionState:
    """Time t [s], y = (q, q̇) (12,) deviation from the static equilibrium, and t_in [s],
    the time the inputs of the last step refer to (the start of that step)."""

    t: float
    y: np.ndarray
    t_in: float = 0.0

    def copy(self) -> "SuspensionState":
        return SuspensionState(float(self.t), self.y.copy(), float(self.t_in))

    def __deepcopy__(self, memo):
        return self.copy()


# ------------------------------------------------------------------------------ the model
class Suspension:
    """The suspended block: stateless (parameters and matrices); the state is a :class:`SuspensionState`.

    Parameters
    ----------
    params : SuspensionParams

    Attributes
    ----------
    M, K, C : (6, 6) arrays
        Mass, stiffness and damping matrices in (u, θ) about the block origin.
    static_deflection : (6,) array
        q_s [m, rad]: the equilibrium under gravity and the reference load, from the
        unloaded springs (the outputs are deviations from it).
    spring_preload : (N, 3) array
        Force [N] each spring exerts on the shell at the static equilibrium.
    output_names : tuple of str
    """

    def __init__(self, params: SuspensionParams):
        self.params = params
        self.n_springs = params.n_springs
        self.M = mass_matrix(params)
        self.K = stiffness_matrix(params)
        self.C = damping_matrix(params)
        self._B = _spring_maps(params)
        self._Ks = np.diag([params.lateral_stiffness, params.lateral_stiffness, params.axial_stiffness])
        self._Cs = np.diag([params.lateral_damping, params.lateral_damping, params.axial_damping])
        self._M_lu = lu_factor(self.M)
        gvec = np.array([0.0, 0.0, -params.gravity]) * params.mass
        q_g = np.concatenate([gvec, np.cross(params.cg, gvec)])
        self.q_ref = np.concatenate([params.reference_force, params.reference_moment])
        self.static_deflection = np.linalg.solve(self.K, q_g + self.q_ref)
        # Force on the shell = -(force on the block) = K_s δ_s (the spring is massless).
        self.spring_preload = np.einsum("ij,kjb,b->ki", self._Ks, self._B, self.static_deflection)
        self.output_names = output_names(self.n_springs)
        self.output_units = output_units(self.n_springs)
        self.output_descriptions = output_descriptions(self.n_springs)
        n = 6
        A = np.zeros((12, 12))
        A[:n, n:] = np.eye(n)
        A[n:, :n] = -lu_solve(self._M_lu, self.K)
        A[n:, n:] = -lu_solve(self._M_lu, self.C)
        self.A = A  # dy/dt = A y + [0; M⁻¹ (Q - Q_ref)]
        self._propagators: dict = {}

    # -- inputs --------------------------------------------------------------------------
    @staticmethod
    def check_inputs(inputs: SuspensionInputs) -> SuspensionInputs:
        """Validate: finite, |force| <= 1e5 N, |moment|, |motor_torque| <= 1e4 N m, rates bounded.

        Raises ValueError naming the input (e.g. ``force.y``) and the rule.
        """
        for name, lim in _INPUT_LIMITS:
            v = np.asarray(getattr(inputs, name), dtype=float)
            comps = [("", float(v))] if v.ndim == 0 else [(f".{a}", float(x)) for a, x in zip(_AXES, v)]
            if v.ndim not in (0, 1) or (v.ndim == 1 and v.shape != (3,)):
                raise ValueError(f"{name} must be {'a number' if name.endswith('torque') else 'a 3-vector'}, got {v.tolist()}")
            for suffix, x in comps:
                if not math.isfinite(x):
                    raise ValueError(f"{name}{suffix} must be finite, got {x!r}")
                if abs(x) > lim:
                    raise ValueError(f"{name}{suffix} must be within [-{lim:g}, {lim:g}], got {x:g}")
        return inputs

    def _load(self, inputs: SuspensionInputs):
        q0, q1 = inputs.wrench()
        return q0 - self.q_ref, q1

    # -- state ----------------------------------------------------------------------------
    def initial_state(self, t0: float = 0.0, displacement=(0, 0, 0), rotation=(0, 0, 0),
                      velocity=(0, 0, 0), angular_velocity=(0, 0, 0)) -> SuspensionState:
        """A state at ``t0`` [s]; positions are deviations from the static equilibrium.

        displacement [m], rotation [rad], velocity [m/s], angular_velocity [rad/s] (3 each).
        The default is the block at rest in its static equilibrium.
        """
        t0 = _num("t0", t0)
        y = np.concatenate([_arr(n, v, (3,)) for n, v in (("displacement", displacement), ("rotation", rotation),
                                                           ("velocity", velocity), ("angular_velocity", angular_velocity))])
        return SuspensionState(t=t0, y=y.copy(), t_in=t0)

    def _propagator(self, h: float):
        """(Φ, Γ0, Γ1) with y(h) = Φ y0 + Γ0 g0 + Γ1 g1 for y' = A y + g0 + g1 τ (Van Loan)."""
        P = self._propagators.get(h)
        if P is None:
            n = 12
            E = np.zeros((3 * n, 3 * n))
            E[:n, :n] = self.A
            E[:n, n:2 * n] = np.eye(n)
            E[n:2 * n, 2 * n:] = np.eye(n)
            X = expm(E * h)
            P = (X[:n, :n].copy(), X[:n, n:2 * n].copy(), X[:n, 2 * n:].copy())
            if len(self._propagators) > 64:  # a co-simulation uses one or two step sizes
                self._propagators.clear()
            self._propagators[h] = P
        return P

    def advance(self, state: SuspensionState, t_end: float, inputs: SuspensionInputs) -> SuspensionState:
        """A new state at ``t_end`` [s] (inputs held/ramped from ``state.t``); ``state`` untouched.

        Exact for inputs constant or linear in time over the step. Raises ValueError for
        bad inputs or an end time not after ``state.t``.
        """
        self.check_inputs(inputs)
        t_end = float(t_end)
        if not (math.isfinite(t_end) and t_end > state.t):
            raise ValueError(f"end time must be finite and after the current time {state.t:.9g} s, got {t_end!r}")
        h = t_end - state.t
        phi, g0m, g1m = self._propagator(h)
        q0, q1 = self._load(inputs)
        g0 = np.concatenate([np.zeros(6), lu_solve(self._M_lu, q0)])
        g1 = np.concatenate([np.zeros(6), lu_solve(self._M_lu, q1)])
        y = phi @ state.y + g0m @ g0 + g1m @ g1
        return SuspensionState(t=t_end, y=y, t_in=state.t)

    # -- equations for a monolithic assembly ---------------------------------------------------
    def rhs(self, inputs: SuspensionInputs, t_in: float = 0.0):
        """(f, jac): dy/dt = f(t, y) with the inputs held (ramped) from ``t_in``; jac constant.

        ``f`` is vectorised over a leading axis of ``y`` (the :class:`~stepping.Radau5` contract).
        """
        q0, q1 = self._load(inputs)
        A = self.A

        def f(t, y):
            y = np.asarray(y, dtype=float)
            tt = np.asarray(t, dtype=float)
            Q = q0 + q1 * (tt[..., None] - t_in) if tt.ndim else q0 + q1 * (float(t) - t_in)
            acc = lu_solve(self._M_lu, np.atleast_2d(Q).T).T
            out = y @ A.T
            out[..., 6:] += acc if y.ndim == 2 else acc[0]
            return out

        def jac(t, y):
            return A.copy()

        return f, jac

    def accelerations(self, state: SuspensionState, inputs: SuspensionInputs, t_in: float | None = None) -> np.ndarray:
        """q̈ (6,) at ``state`` with the inputs evaluated at state.t (ramps from ``t_in``)."""
        t_in = state.t_in if t_in is None else t_in
        q0, q1 = self._load(inputs)
        Q = q0 + q1 * (state.t - t_in)
        q, v = state.y[:6], state.y[6:]
        return lu_solve(self._M_lu, Q - self.C @ v - self.K @ q)

    def outputs(self, state: SuspensionState, inputs: SuspensionInputs, t_in: float | None = None) -> np.ndarray:
        """Outputs in the order of ``self.output_names`` (SI).

        Displacement and rotation are deviations from the static equilibrium; acceleration
        and angular acceleration depend directly on the inputs (direct feedthrough); the
        spring forces on the shell include the static preload.
        """
        a = self.accelerations(state, inputs, t_in)
        q, v = state.y[:6], state.y[6:]
        delta = np.einsum("kjb,b->kj", self._B, q + self.static_deflection)
        delta_d = np.einsum("kjb,b->kj", self._B, v)
        f_shell = delta @ self._Ks.T + delta_d @ self._Cs.T
        return np.concatenate([q, v[:3], a[:3], v[3:], a[3:], f_shell.ravel()])

    def energy(self, state: SuspensionState) -> float:
        """Mechanical energy of the deviation [J]: ½ q̇ᵀ M q̇ + ½ qᵀ K q (conserved without damping and loads)."""
        q, v = state.y[:6], state.y[6:]
        return float(0.5 * v @ self.M @ v + 0.5 * q @ self.K @ q)

    def steady_harmonic(self, load_amplitude, frequency: float) -> np.ndarray:
        """Complex amplitude (6,) of q for a load Re(Q̂ e^{iωt}) [N, N m], ω = 2π frequency [Hz]."""
        w = 2 * math.pi * frequency
        return np.linalg.solve(self.K - w * w * self.M + 1j * w * self.C, np.asarray(load_amplitude, dtype=complex))

    def periodic_response(self, loads, period: float, harmonics: int | None = None) -> np.ndarray:
        """The periodic state (q, q̇) (N, 12) under a periodic load, at the load's sample times.

        Harmonic balance: ``loads`` (N, 6) are the total generalised load Q = (F, M_O +
        τ_stator e_z) [N, N m] sampled uniformly over one period [s] (sample j at
        t0 + j·period/N, the period's end excluded), as the :class:`SuspensionInputs` give
        it (Q_ref included: it is subtracted here). Its discrete Fourier series,
        Q(t) = Σ_k Q̂_k e^{i k Ω (t - t0)}, Ω = 2π/period, |k| ≤ ``harmonics`` (default
        all below the Nyquist index N/2), is answered harmonic by harmonic:
        q̂_k = (K − (kΩ)² M + i kΩ C)⁻¹ Q̂_k (k = 0: K⁻¹ (Q̂_0 − Q_ref)), q̇̂_k = i kΩ q̂_k.
        Exact (the unique periodic solution) for the trigonometric interpolant of the
        samples; a start from row 0 excites no free vibration for that load.
        """
        Q = np.asarray(loads, dtype=float)
        if Q.ndim != 2 or Q.shape[1] != 6 or Q.shape[0] < 2 or not np.all(np.isfinite(Q)):
            raise ValueError(f"loads must be a finite (N, 6) array with N >= 2, got shape {Q.shape}")
        period = _num("period", period, 0.0, strict=True)
        n = Q.shape[0]
        kmax = (n - 1) // 2 if harmonics is None else int(harmonics)
        if not 0 <= kmax <= (n - 1) // 2:
            raise ValueError(f"harmonics must be within [0, {(n - 1) // 2}] for {n} samples, got {harmonics!r}")
        c = np.fft.rfft(Q, axis=0) / n  # Q_j = Σ_k c_k e^{2πi jk/N} (two-sided, c_-k = conj c_k)
        w = 2 * math.pi / period
        tau = np.arange(n) / n * period
        q = np.tile(np.linalg.solve(self.K, c[0].real - self.q_ref), (n, 1))
        v = np.zeros((n, 6))
        for k in range(1, kmax + 1):
            wk = k * w
            qk = np.linalg.solve(self.K - wk * wk * self.M + 1j * wk * self.C, c[k])
            e = np.exp(1j * wk * tau)[:, None]
            q += 2.0 * (qk[None, :] * e).real
            v += 2.0 * (1j * wk * qk[None, :] * e).real
        return np.hstack([q, v])

    def periodic_state(self, loads, period: float, t0: float = 0.0, harmonics: int | None = None) -> SuspensionState:
        """The state at ``t0`` on the periodic response to ``loads`` (row 0 at t0): see
        :meth:`periodic_response`. Started from it, the block has no start transient."""
        y = self.periodic_response(loads, period, harmonics)[0]
        return self.initial_state(t0, y[0:3], y[3:6], y[6:9], y[9:12])
