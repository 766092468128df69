"""The compressor's drive: a two-axis induction motor with electrical transients.

A hermetic compressor motor is a 2-pole single-phase permanent-split-capacitor (PSC)
machine. It is modelled here as its **balanced two-phase equivalent** (see
``docs/motor.md``): at the design point the run capacitor makes the main and auxiliary
windings' MMFs equal and in quadrature, the backward field vanishes and the machine is a
symmetric two-phase machine with both phases referred to the main winding. The
double-frequency torque pulsation of the real single-phase motor (the backward field
away from the design point, the winding asymmetry) is **neglected**.

Two models behind one Simulator-like interface (:class:`InductionMotor`):

``"dq"``
    Space-vector model in the **synchronous frame** (rotating with the supply at
    ω_e = 2π f): states ψ_ds, ψ_qs, ψ_dr, ψ_qr [Wb] (stator and rotor flux linkages,
    peak-value space vector x = x_a + j x_b of the two phases) and ω [rad/s] (rotor
    mechanical speed)::

        dψ_s/dt = v_s - R_s i_s - j ω_e ψ_s
        dψ_r/dt =     - R_r i_r - j (ω_e - p ω) ψ_r
        [ψ_s, ψ_r] = [[L_s, L_m], [L_m, L_r]] [i_s, i_r],  L_s = L_ls + L_m, L_r = L_lr + L_m
        T_em = p Im(ψ_s* i_s) = p L_m / D (ψ_qs ψ_dr - ψ_ds ψ_qr),  D = L_s L_r - L_m²
        J dω/dt = T_em - T_load - B ω

    with v_s = √2 V (real: the frame's d axis is the supply voltage vector) and p the
    pole pairs. The synchronous frame makes the electrical steady state an equilibrium
    (a periodic orbit in the stationary frame): the implicit integrator takes long steps
    there and the steady state is exact.

``"steady"``
    Only the mechanical state ω; the electrical quantities are the per-phase equivalent
    circuit's steady state at the current slip (electrical transients neglected)::

        J dω/dt = T_ec(s) - T_load - B ω,   s = (ω_e / p - ω) / (ω_e / p)

Sign conventions: ``load_torque`` > 0 opposes the rotation (a compressor's
``shaft.load_torque``); T_em > 0 motoring. Power [W] is the total electrical input of
both phases, ``Re(v_s i_s*)``; current [A] is the RMS stator current of one phase of the
two-phase equivalent (|i_s| / √2), referred to the main winding.

The rotor's polar inertia J is carried by the motor (``MotorParams.inertia``, default
the compressor rotor's ``rotor.inertia[2, 2]``): the compressor model, run speed-driven,
must hand over its load torque without the rotor's own spin-inertia term
(CompressorDynamics ``shaft.load_torque``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from . import parameters as _parameters
from .stepping import Radau5, StepFailure, SteppedState, StepperState

MODELS = ("dq", "steady")
STARTS = ("steady", "standstill")

# The load-torque bound beyond which an input is a mistake, not a motor (the compressor's
# instantaneous load peaks at ~4 N m; a 1/5 hp motor's breakdown torque is ~1.2 N m). The supply's
# bounds are its parameters' (MOTOR_PARAMETER_INFO: voltage, frequency).
LOAD_TORQUE_LIMIT = 100.0  # N m


# --------------------------------------------------------------------------------------------
# Parameters


@dataclass(frozen=True)
class MotorInfo:
    """Name, unit, description and bounds of one :class:`MotorParams` field (FMU table).

    ``min`` is exclusive when ``strict_min`` (e.g. resistances > 0), ``max`` inclusive."""

    name: str
    unit: str
    description: str
    min: float | None
    max: float | None
    strict_min: bool = False


# Ranges (docs/parameters.md, "Declared ranges"): physical, for an induction motor of a hermetic
# compressor from a 1/20 hp 230 V winding to a ~50 kW semi-hermetic machine, mains or inverter fed
# (not the neighbourhood of hermetic-60Hz). The 'steady' start ties the supply and the machine to
# start_load_torque (CROSS_RULES: the pull-out torque must carry it), so one bound set alone, the
# others at hermetic-60Hz, may break that rule (refused, the message naming them all). Voltage up to
# the IEC low-voltage limit 1000 V, down to the 1.9 V of a V/f-constant inverter at 1 Hz; frequency
# 1 Hz (an inverter's start) to 300 Hz (above the ~150-250 Hz of variable-speed compressors; the
# 2-pole synchronous speed 1885 rad/s stays within CompressorDynamics' speed range); resistances
# 0.01 Ohm (tens of kW) to 200 Ohm (a small 230 V winding); leakage inductances 0.1 mH to 1 H and
# magnetizing 1 mH to 20 H (reactances at 50 Hz from 0.03 Ohm to 6 kOhm).
MOTOR_PARAMETER_INFO = (
    MotorInfo("voltage", "V", "supply voltage, RMS, of one phase of the two-phase equivalent (the main winding's)", 1.0, 1000.0),
    MotorInfo("frequency", "Hz", "supply frequency", 1.0, 300.0),
    MotorInfo("poles", "1", "number of poles (even; 2 for a hermetic compressor motor)", 2.0, 8.0),
    MotorInfo("stator_resistance", "Ohm", "stator (main winding) resistance per phase R_s", 0.01, 200.0),
    MotorInfo("rotor_resistance", "Ohm", "rotor resistance per phase referred to the stator R_r'", 0.01, 200.0),
    MotorInfo("stator_leakage_inductance", "H", "stator leakage inductance per phase L_ls", 1e-4, 1.0),
    MotorInfo("rotor_leakage_inductance", "H", "rotor leakage inductance per phase referred to the stator L_lr'", 1e-4, 1.0),
    MotorInfo("magnetizing_inductance", "H", "magnetizing (mutual) inductance per phase L_m", 1e-3, 20.0),
    MotorInfo("inertia", "kg.m2", "polar moment of inertia of the rotor and crankshaft (the motor carries it; default: the compressor's rotor.inertia.zz)", 1e-5, 0.1),
    MotorInfo("extra_inertia", "kg.m2", "additional inertia on the shaft (e.g. a test-rig coupling)", 0.0, 0.1),
    MotorInfo("friction", "N.m.s/rad", "viscous friction coefficient B of the motor's own bearings/windage (loss B ω²)", 0.0, 3e-3),
)
START_LOAD_TORQUE_RANGE = (-LOAD_TORQUE_LIMIT, LOAD_TORQUE_LIMIT)
"""N m: the 'steady' start's load, the load_torque input's range; what the motor can carry is the
pull-out rule's (CROSS_RULES), not this range's."""
CROSS_RULES = (
    ("the 'steady' start: start_load_torque between the generating and the motoring (pull-out) breakdown "
     "torques net of friction, which the supply and the machine set together",
     ("start_load_torque", "voltage", "frequency", "poles", "stator_resistance", "rotor_resistance",
      "stator_leakage_inductance", "rotor_leakage_inductance", "magnetizing_inductance", "friction")),
)
"""The rules that tie the InductionMotor FMU's parameters together beyond their ranges, (rule, FMU
parameter names), as ``parameters.CROSS_RULES`` (the library's ``load_torque`` argument of the
'steady' start is the FMU's start_load_torque); docs/fmu_interface.md lists them."""
MOTOR_INFO = {i.name: i for i in MOTOR_PARAMETER_INFO}


@dataclass(frozen=True)
class MotorParams:
    """Validated, immutable motor parameters (SI; per phase of the two-phase equivalent).

    Parameters
    ----------
    voltage : float
        Supply voltage [V RMS] per phase.
    frequency : float
        Supply frequency [Hz].
    poles : float
        Number of poles [-] (an even integer).
    stator_resistance, rotor_resistance : float
        R_s, R_r' [Ohm] (rotor referred to the stator).
    stator_leakage_inductance, rotor_leakage_inductance, magnetizing_inductance : float
        L_ls, L_lr', L_m [H]. Inductances rather than reactances so that the supply
        frequency can change without changing the machine.
    inertia : float
        Rotor + crankshaft polar inertia [kg m²].
    extra_inertia : float
        Additional shaft inertia [kg m²] (default 0).
    friction : float
        Viscous friction B [N m s/rad] (default 0).

    Raises
    ------
    ValueError
        Naming the parameter and the rule it breaks.
    """

    voltage: float
    frequency: float
    poles: float
    stator_resistance: float
    rotor_resistance: float
    stator_leakage_inductance: float
    rotor_leakage_inductance: float
    magnetizing_inductance: float
    inertia: float
    extra_inertia: float = 0.0
    friction: float = 0.0

    def __post_init__(self):
        for info in MOTOR_PARAMETER_INFO:
            object.__setattr__(self, info.name, _check(info, getattr(self, info.name)))
        if self.poles != round(self.poles) or round(self.poles) % 2:
            raise ValueError(f"poles must be an even integer, got {self.poles:g}")

    # ---------------------------------------------------------------- derived quantities
    @property
    def pole_pairs(self) -> int:
        """p [-]."""
        return int(round(self.poles)) // 2

    @property
    def total_inertia(self) -> float:
        """J = inertia + extra_inertia [kg m²]."""
        return self.inertia + self.extra_inertia

    def synchronous_speed(self, frequency: float | None = None) -> float:
        """Mechanical synchronous speed 2π f / p [rad/s]."""
        f = self.frequency if frequency is None else frequency
        return 2.0 * math.pi * f / self.pole_pairs

    def reactances(self, frequency: float | None = None) -> dict:
        """X_ls, X_lr, X_m [Ohm] at ``frequency`` [Hz] (default: the supply's)."""
        we = 2.0 * math.pi * (self.frequency if frequency is None else frequency)
        return {"stator_leakage": we * self.stator_leakage_inductance,
                "rotor_leakage": we * self.rotor_leakage_inductance,
                "magnetizing": we * self.magnetizing_inductance}

    def replace(self, **changes) -> "MotorParams":
        """A copy with fields changed (validated); unknown names raise ValueError."""
        bad = set(changes) - set(MOTOR_INFO)
        if bad:
            raise ValueError(f"unknown motor parameter(s) {sorted(bad)}; known: {', '.join(MOTOR_INFO)}")
        return dataclasses.replace(self, **changes)

    def to_flat(self) -> dict:
        """``{field name: float}`` (the FMU's parameter names)."""
        return {i.name: float(getattr(self, i.name)) for i in MOTOR_PARAMETER_INFO}

    @classmethod
    def from_flat(cls, values: dict) -> "MotorParams":
        """From ``{field name: float}``; every field required, unknown names rejected."""
        bad = set(values) - set(MOTOR_INFO)
        if bad:
            raise ValueError(f"unknown motor parameter(s) {sorted(bad)}")
        missing = set(MOTOR_INFO) - set(values)
        if missing:
            raise ValueError(f"missing motor parameter(s) {sorted(missing)}")
        return cls(**values)


def _check(info: MotorInfo, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{info.name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{info.name} must be finite, got {v}")
    if info.min is not None and (v <= info.min if info.strict_min else v < info.min):
        raise ValueError(f"{info.name} must be {'>' if info.strict_min else '>='} {info.min:g} {info.unit}, got {v:g}")
    if info.max is not None and v > info.max:
        raise ValueError(f"{info.name} must be <= {info.max:g} {info.unit}, got {v:g}")
    return v


_W60 = 2.0 * math.pi * 60.0
# The compressor's mean shaft load at the paper's conditions (docs/parameters.md, flexible model,
# 3261 rpm) and the speed the motor must reach under it.
COMPRESSOR_MEAN_LOAD = 0.4721  # N m
DESIGN_SPEED_RPM = 3261.0

PRESETS = {
    # ~1/5 hp, 115 V, 60 Hz, 2-pole PSC hermetic-compressor motor (docs/motor.md):
    # reactances at 60 Hz are typical per-unit values of fractional-hp motors on a base
    # of 115 V / ~1.1 A (~105 Ohm): X_l ≈ 0.10 pu each, X_m ≈ 1.7 pu, R_s ≈ 0.05 pu;
    # R_r' was tuned (bisection on the equivalent circuit) so that the steady speed at the
    # compressor's mean load 0.4721 N m is 3261 rpm (slip 9.42 %), then rounded to 11.20 Ohm.
    "hermetic-60Hz": dict(
        voltage=115.0,
        frequency=60.0,
        poles=2.0,
        stator_resistance=5.0,
        rotor_resistance=11.20,
        stator_leakage_inductance=11.0 / _W60,
        rotor_leakage_inductance=11.0 / _W60,
        magnetizing_inductance=180.0 / _W60,
        inertia=None,  # the compressor rotor's polar inertia, filled in motor_preset
        extra_inertia=0.0,
        friction=0.0,
    ),
}


def motor_preset(name: str = "hermetic-60Hz", **changes) -> MotorParams:
    """A named parameter set, optionally with fields changed.

    ``"hermetic-60Hz"``: ~1/5 hp 115 V 60 Hz 2-pole motor, 3261 rpm at 0.4721 N m; its
    inertia is the compressor rotor's ``parameters.preset().rotor.inertia[2, 2]``.
    """
    if name not in PRESETS:
        raise ValueError(f"unknown motor preset {name!r}; known: {', '.join(PRESETS)}")
    values = dict(PRESETS[name])
    if values["inertia"] is None:
        values["inertia"] = float(_parameters.preset().rotor.inertia[2, 2])
    return MotorParams(**values).replace(**changes) if changes else MotorParams(**values)


# --------------------------------------------------------------------------------------------
# Equivalent circuit (steady state)


def _supply(params: MotorParams, voltage=None, frequency=None):
    v = params.voltage if voltage is None else float(voltage)
    f = params.frequency if frequency is None else float(frequency)
    return v, f


def slip(params: MotorParams, speed, frequency=None):
    """s = (ω_sync - ω) / ω_sync [-] at mechanical speed ``speed`` [rad/s]."""
    ws = params.synchronous_speed(frequency)
    return (ws - np.asarray(speed, dtype=float)) / ws


def equivalent_circuit(params: MotorParams, speed, voltage=None, frequency=None) -> dict:
    """Per-phase equivalent circuit (T-circuit) steady state at mechanical ``speed``.

    Parameters
    ----------
    params : MotorParams
    speed : float or array
        Rotor speed [rad/s].
    voltage, frequency : float, optional
        Supply [V RMS], [Hz]; default the parameters'.

    Returns
    -------
    dict of arrays
        ``slip`` [-]; ``I_s``, ``I_r`` complex RMS phasors [A] (stator, rotor referred,
        the supply voltage real); ``torque`` [N m]; ``power`` (electrical input of both
        phases) [W]; ``reactive_power`` [var]; ``current`` (RMS per phase) [A];
        ``stator_copper``, ``rotor_copper`` [W]; ``friction`` (B ω²) [W]; ``loss`` [W].
    """
    V, f = _supply(params, voltage, frequency)
    p = params
    we = 2.0 * math.pi * f
    ws = we / p.pole_pairs
    w = np.asarray(speed, dtype=float)
    s = (ws - w) / ws
    # Rotor branch as an admittance: s / (R_r + j s X_lr) stays finite at s = 0.
    Y_r = s / (p.rotor_resistance + 1j * s * we * p.rotor_leakage_inductance)
    Y_m = 1.0 / (1j * we * p.magnetizing_inductance)
    Z_in = p.stator_resistance + 1j * we * p.stator_leakage_inductance + 1.0 / (Y_m + Y_r)
    I_s = V / Z_in
    E = V - I_s * (p.stator_resistance + 1j * we * p.stator_leakage_inductance)  # air-gap voltage
    I_r = E * Y_r
    m = 2.0  # phases of the two-phase equivalent
    S = m * V * np.conj(I_s)
    # Air-gap power m |I_r|² R_r / s = m Re(E I_r*) (finite at s = 0); T = P_ag / ω_sync.
    P_ag = m * np.real(E * np.conj(I_r))
    torque = P_ag / ws
    stator_cu = m * p.stator_resistance * np.abs(I_s) ** 2
    rotor_cu = m * p.rotor_resistance * np.abs(I_r) ** 2
    friction = p.friction * w**2
    return {"slip": s, "I_s": I_s, "I_r": I_r, "torque": torque, "power": np.real(S),
            "reactive_power": np.imag(S), "current": np.abs(I_s), "stator_copper": stator_cu,
            "rotor_copper": rotor_cu, "friction": friction, "loss": stator_cu + rotor_cu + friction}


def equivalent_circuit_torque(params: MotorParams, speed, voltage=None, frequency=None):
    """Electromagnetic torque [N m] of the equivalent circuit at ``speed`` [rad/s]."""
    return equivalent_circuit(params, speed, voltage, frequency)["torque"]


def thevenin(params: MotorParams, voltage=None, frequency=None) -> dict:
    """The Kloss constants of the equivalent circuit (Thevenin seen by the rotor branch).

    Returns
    -------
    dict
        ``V_th`` [V RMS], ``R_th``, ``X_th`` [Ohm]; ``breakdown_slip`` s_m [-]
        (= R_r / sqrt(R_th² + (X_th + X_lr)²)), ``breakdown_torque`` T_max [N m]
        (motoring), ``epsilon`` = R_th / sqrt(R_th² + (X_th + X_lr)²) [-].
    """
    V, f = _supply(params, voltage, frequency)
    p = params
    we = 2.0 * math.pi * f
    ws = we / p.pole_pairs
    Zs = p.stator_resistance + 1j * we * p.stator_leakage_inductance
    Zm = 1j * we * p.magnetizing_inductance
    Vth = V * Zm / (Zs + Zm)
    Zth = Zs * Zm / (Zs + Zm)
    R_th, X = Zth.real, Zth.imag + we * p.rotor_leakage_inductance
    Z = math.hypot(R_th, X)
    T_max = 2.0 * abs(Vth) ** 2 / (2.0 * ws * (R_th + Z))
    return {"V_th": abs(Vth), "R_th": R_th, "X_th": Zth.imag, "breakdown_slip": p.rotor_resistance / Z,
            "breakdown_torque": T_max, "epsilon": R_th / Z}


def kloss_torque(s, breakdown_torque: float, breakdown_slip: float, epsilon: float = 0.0):
    """Kloss torque-slip law T(s) [N m].

    ``T = 2 T_max (1 + ε) / (s/s_m + s_m/s + 2 ε)``; with ε = R_th / sqrt(R_th² + X²)
    (:func:`thevenin`) this is the equivalent circuit's torque exactly; ε = 0 is the
    classic Kloss formula (stator resistance neglected). T(0) = 0.
    """
    s = np.asarray(s, dtype=float)
    sm = breakdown_slip
    # s / (s² + s_m² + 2 ε s_m s) × s_m: the same fraction, finite at s = 0
    return 2.0 * breakdown_torque * (1.0 + epsilon) * sm * s / (s * s + sm * sm + 2.0 * epsilon * sm * s)


_PULL_OUT = (f"(the breakdown torques follow from {', '.join(CROSS_RULES[0][1][1:-1])} and "
             f"{CROSS_RULES[0][1][-1]} together)")


def steady_state_speed(params: MotorParams, load_torque: float, voltage=None, frequency=None) -> float:
    """The stable steady speed [rad/s] under ``load_torque`` [N m]: T_ec(ω) = T_load + B ω.

    Solved on the stable branch of the torque-speed curve, between the motoring and
    generating breakdown slips (±s_m), where T_ec - B ω decreases monotonically.

    Raises
    ------
    ValueError
        If the load exceeds what the motor can carry (no stable steady state).
    """
    _check_input("load_torque", load_torque, LOAD_TORQUE_LIMIT)
    V, f = _supply(params, voltage, frequency)
    if not V > 0.0:
        raise ValueError(f"voltage must be > 0 V for a steady state, got {V:g}")
    ws = params.synchronous_speed(f)
    sm = thevenin(params, V, f)["breakdown_slip"]
    sm = min(sm, 1.0)  # beyond standstill the motor does not start: the branch ends at ω = 0

    def g(w):
        return float(equivalent_circuit_torque(params, w, V, f)) - load_torque - params.friction * w

    w_lo, w_hi = ws * (1.0 - sm), ws * (1.0 + thevenin(params, V, f)["breakdown_slip"])
    g_lo, g_hi = g(w_lo), g(w_hi)
    if g_lo < 0.0:
        raise ValueError(f"load_torque {load_torque:g} N.m exceeds the motor's pull-out torque "
                         f"{g_lo + load_torque:.4g} N.m (net of friction): no stable steady state {_PULL_OUT}")
    if g_hi > 0.0:
        raise ValueError(f"load_torque {load_torque:g} N.m exceeds the motor's generating breakdown "
                         f"torque: no stable steady state {_PULL_OUT}")
    if g_lo == 0.0:
        return w_lo
    return brentq(g, w_lo, w_hi, xtol=1e-13, rtol=4 * np.finfo(float).eps, maxiter=200)


def _check_input(name, v, limit):
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {v!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    if not -limit <= v <= limit:
        raise ValueError(f"{name} must be within [{-limit:g}, {limit:g}], got {v:g}")
    return v


# --------------------------------------------------------------------------------------------
# Time-domain models


OUTPUT_TABLE = (
    ("speed", "rad/s", "rotor mechanical speed ω (the compressor's speed input)"),
    ("torque", "N.m", "electromagnetic torque T_em on the rotor (> 0 motoring)"),
    ("power", "W", "electrical input power of the motor (both phases of the two-phase equivalent)"),
    ("current", "A", "stator current, RMS, of one phase of the two-phase equivalent (main winding referred)"),
    ("loss", "W", "stator + rotor copper loss + friction loss B ω² (power = load_torque ω + loss in steady state)"),
    ("slip", "1", "slip (ω_sync - ω) / ω_sync"),
    ("reactive_power", "var", "reactive input power of both phases (> 0 inductive)"),
)
OUTPUT_NAMES = tuple(o[0] for o in OUTPUT_TABLE)
OUTPUT_UNITS = tuple(o[1] for o in OUTPUT_TABLE)
OUTPUT_DESCRIPTIONS = tuple(o[2] for o in OUTPUT_TABLE)
OUT = {n: i for i, n in enumerate(OUTPUT_NAMES)}

STATE_NAMES = {"dq": ("psi_ds", "psi_qs", "psi_dr", "psi_qr", "speed"), "steady": ("speed",)}


@dataclass
class MotorState(SteppedState):
    """All mutable state: the integrator's (time, y, memory) and the inputs its memory
    was built for. ``y`` = ``STATE_NAMES[model]`` (fluxes [Wb] in the synchronous frame,
    speed [rad/s]). Copyable (``copy()``) and picklable."""

    stepper: StepperState
    held: tuple = ()

    @property
    def speed(self) -> float:
        return float(self.stepper.y[-1])

    def copy(self) -> "MotorState":
        return MotorState(self.stepper.copy(), self.held)  # held: a tuple of floats, shared safely

    def __deepcopy__(self, memo):
        return self.copy()


class InductionMotor:
    """Stateless simulator of the induction motor (``model="dq"`` or ``"steady"``).

    Parameters
    ----------
    params : MotorParams
    model : str
        ``"dq"``: flux-linkage transients (synchronous frame); ``"steady"``: the
        equivalent circuit's torque at the current speed.
    rtol : float
        Integrator relative tolerance.
    atol : float
        Absolute tolerance relative to each state's natural scale (fluxes: √2 V / ω_e;
        speed: the synchronous speed).
    max_step : float
        Largest internal step [s].

    Notes
    -----
    ``voltage`` and ``frequency`` arguments of :meth:`advance`, :meth:`outputs` and
    :meth:`rhs` override the parameters' supply (held over a call). The synchronous
    frame turns with the supply's phase, so a frequency change keeps the supply voltage
    continuous.
    """

    def __init__(self, params: MotorParams, model: str = "dq", rtol: float = 1e-6, atol: float = 1e-6,
                 max_step: float = 1e-2):
        if not isinstance(params, MotorParams):
            raise ValueError(f"params must be a MotorParams, got {type(params).__name__}")
        if model not in MODELS:
            raise ValueError(f"model must be one of {MODELS}, got {model!r}")
        if not (0 < rtol < 1):
            raise ValueError(f"rtol must be within (0, 1), got {rtol}")
        if not (atol > 0 and math.isfinite(atol)):
            raise ValueError(f"atol must be > 0, got {atol}")
        if not max_step > 0:
            raise ValueError(f"max_step must be > 0, got {max_step}")
        self.params = params
        self.model = model
        p = params
        self.L_s = p.stator_leakage_inductance + p.magnetizing_inductance
        self.L_r = p.rotor_leakage_inductance + p.magnetizing_inductance
        self.L_m = p.magnetizing_inductance
        self.D = self.L_s * self.L_r - self.L_m**2
        psi = math.sqrt(2.0) * max(p.voltage, 1.0) / (2.0 * math.pi * p.frequency)
        ws = p.synchronous_speed()
        scale = np.array([psi] * 4 + [ws]) if model == "dq" else np.array([ws])
        self.integrator = Radau5(rtol=rtol, atol=atol * scale, max_step=max_step, first_step=1e-5)

    # ---------------------------------------------------------------- inputs
    def check_inputs(self, load_torque, voltage=None, frequency=None) -> tuple:
        """Validated (load_torque, voltage, frequency); ValueError naming the bad one."""
        T = _check_input("load_torque", load_torque, LOAD_TORQUE_LIMIT)
        V, f = _supply(self.params, voltage, frequency)
        _check(MOTOR_INFO["voltage"], V)
        _check(MOTOR_INFO["frequency"], f)
        return T, V, f

    # ---------------------------------------------------------------- states
    def initial_state(self, load_torque: float, t0: float = 0.0, start: str = "steady",
                      voltage=None, frequency=None) -> MotorState:
        """A consistent start at ``t0`` [s].

        ``start="steady"``: the electrical and mechanical steady state under
        ``load_torque`` [N m] (:func:`steady_state_speed`, fluxes from the circuit);
        ``"standstill"``: at rest, de-energised (zero fluxes), the supply switched on at
        ``t0`` with its voltage vector on the d axis.
        """
        T, V, f = self.check_inputs(load_torque, voltage, frequency)
        if not math.isfinite(t0):
            raise ValueError(f"t0 must be finite, got {t0!r}")
        if start == "steady":
            w = steady_state_speed(self.params, T, V, f)
            y = self.steady_fluxes(w, V, f) if self.model == "dq" else np.array([w])
        elif start == "standstill":
            y = np.zeros(5 if self.model == "dq" else 1)
        else:
            raise ValueError(f"start must be one of {STARTS}, got {start!r}")
        return MotorState(self.integrator.start(t0, y), held=(T, V, f))

    def steady_fluxes(self, speed: float, voltage=None, frequency=None) -> np.ndarray:
        """dq state [ψ_ds, ψ_qs, ψ_dr, ψ_qr, ω] of the electrical steady state at ``speed``.

        The equilibrium of the flux equations (synchronous frame) at that speed: the
        circuit's phasors as peak space vectors, ψ = L i.
        """
        ec = equivalent_circuit(self.params, speed, voltage, frequency)
        i_s = math.sqrt(2.0) * complex(ec["I_s"])
        i_r = math.sqrt(2.0) * complex(ec["I_r"])
        # circuit I_r flows into the rotor branch; the machine's rotor current is its negative
        ps = self.L_s * i_s - self.L_m * i_r
        pr = self.L_m * i_s - self.L_r * i_r
        return np.array([ps.real, ps.imag, pr.real, pr.imag, float(speed)])

    # ---------------------------------------------------------------- right-hand side
    def rhs(self, load_torque: float, voltage=None, frequency=None):
        """(f, jac) of the model with the inputs held.

        ``f(t, y)`` vectorised over a leading axis (y (n,) or (K, n)), ``jac(t, y)`` the
        dense n x n Jacobian, for :class:`~compressor_dynamics.stepping.Radau5` or for a
        monolithic motor + compressor ODE. The dq Jacobian is analytic.
        """
        T_L, V, f = self.check_inputs(load_torque, voltage, frequency)
        p = self.params
        J, B = p.total_inertia, p.friction
        pp = p.pole_pairs
        we = 2.0 * math.pi * f
        if self.model == "steady":
            def fun(t, y):
                w = np.asarray(y, dtype=float)[..., 0]
                acc = (equivalent_circuit_torque(p, w, V, f) - T_L - B * w) / J
                return acc[..., None]

            def jac(t, y):
                w = float(np.asarray(y)[0])
                h = 1e-7 * max(abs(w), p.synchronous_speed(f))
                d = (equivalent_circuit_torque(p, w + h, V, f) - equivalent_circuit_torque(p, w - h, V, f)) / (2 * h)
                return np.array([[(float(d) - B) / J]])

            return fun, jac

        vs = math.sqrt(2.0) * V
        Ls, Lr, Lm, D = self.L_s, self.L_r, self.L_m, self.D
        Rs, Rr = p.stator_resistance, p.rotor_resistance
        kT = pp * Lm / D
        # currents i = L^-1 ψ, constant coefficients
        a_ss, a_sr = Lr / D, -Lm / D  # i_s = a_ss ψ_s + a_sr ψ_r
        a_rr, a_rs = Ls / D, -Lm / D  # i_r = a_rr ψ_r + a_rs ψ_s

        def fun(t, y):
            Y = np.asarray(y, dtype=float)
            ds, qs, dr, qr, w = Y[..., 0], Y[..., 1], Y[..., 2], Y[..., 3], Y[..., 4]
            wsl = we - pp * w
            out = np.empty_like(Y)
            out[..., 0] = vs - Rs * (a_ss * ds + a_sr * dr) + we * qs
            out[..., 1] = -Rs * (a_ss * qs + a_sr * qr) - we * ds
            out[..., 2] = -Rr * (a_rr * dr + a_rs * ds) + wsl * qr
            out[..., 3] = -Rr * (a_rr * qr + a_rs * qs) - wsl * dr
            out[..., 4] = (kT * (qs * dr - ds * qr) - T_L - B * w) / J
            return out

        def jac(t, y):
            ds, qs, dr, qr, w = (float(v) for v in y)
            wsl = we - pp * w
            return np.array([
                [-Rs * a_ss, we, -Rs * a_sr, 0.0, 0.0],
                [-we, -Rs * a_ss, 0.0, -Rs * a_sr, 0.0],
                [-Rr * a_rs, 0.0, -Rr * a_rr, wsl, -pp * qr],
                [0.0, -Rr * a_rs, -wsl, -Rr * a_rr, pp * dr],
                [-kT * qr / J, kT * dr / J, kT * qs / J, -kT * ds / J, -B / J],
            ])

        return fun, jac

    # ---------------------------------------------------------------- stepping
    def advance(self, state: MotorState, t_end: float, load_torque: float, voltage=None,
                frequency=None) -> MotorState:
        """A new state at ``t_end`` [s] with the inputs held; ``state`` is left untouched.

        Raises ValueError for bad inputs or a non-increasing end time and
        :class:`~compressor_dynamics.stepping.StepFailure` when the integrator fails.
        """
        held = self.check_inputs(load_torque, voltage, frequency)
        t_end = float(t_end)
        if not (math.isfinite(t_end) and t_end > state.t):
            raise ValueError(f"end time must be finite and after the current time {state.t:.9g} s, got {t_end!r}")
        new = state.copy()
        if held != new.held:  # the solver's memory (f, Newton start) belongs to the old inputs
            new.stepper.forget_history()
            new.held = held
        f, jac = self.rhs(*held)
        self.integrator.advance(new.stepper, t_end, f, jac)
        if not np.all(np.isfinite(new.stepper.y)):
            raise StepFailure(f"the motor state became non-finite at t = {new.t:.9g} s")
        return new

    def outputs(self, state: MotorState, load_torque: float = 0.0, voltage=None, frequency=None) -> np.ndarray:
        """Outputs (order :data:`OUTPUT_NAMES`, SI) at ``state``.

        None depends on ``load_torque`` (no direct feedthrough: the argument is accepted
        for symmetry with :meth:`advance` and validated).
        """
        _, V, f = self.check_inputs(load_torque, voltage, frequency)
        return self.outputs_batch(state.y[None, :], V, f)[0]

    def outputs_dict(self, state: MotorState, load_torque: float = 0.0, voltage=None, frequency=None) -> dict:
        """:meth:`outputs` as ``{name: float}``."""
        return dict(zip(OUTPUT_NAMES, self.outputs(state, load_torque, voltage, frequency).tolist()))

    def outputs_batch(self, Y, voltage=None, frequency=None) -> np.ndarray:
        """Outputs (K, len(OUTPUT_NAMES)) at K states ``Y`` (K, n)."""
        V, f = _supply(self.params, voltage, frequency)
        p = self.params
        Y = np.atleast_2d(np.asarray(Y, dtype=float))
        w = Y[:, -1]
        out = np.empty((Y.shape[0], len(OUTPUT_NAMES)))
        out[:, OUT["speed"]] = w
        out[:, OUT["slip"]] = slip(p, w, f)
        if self.model == "steady":
            ec = equivalent_circuit(p, w, V, f)
            for n in ("torque", "power", "current", "loss", "reactive_power"):
                out[:, OUT[n]] = ec[n]
            return out
        ps = Y[:, 0] + 1j * Y[:, 1]
        pr = Y[:, 2] + 1j * Y[:, 3]
        i_s = (self.L_r * ps - self.L_m * pr) / self.D
        i_r = (self.L_s * pr - self.L_m * ps) / self.D
        S = math.sqrt(2.0) * V * np.conj(i_s)  # v_s i_s*: both phases (peak space vectors)
        out[:, OUT["torque"]] = p.pole_pairs * np.imag(np.conj(ps) * i_s)
        out[:, OUT["power"]] = S.real
        out[:, OUT["reactive_power"]] = S.imag
        out[:, OUT["current"]] = np.abs(i_s) / math.sqrt(2.0)
        out[:, OUT["loss"]] = (p.stator_resistance * np.abs(i_s) ** 2 + p.rotor_resistance * np.abs(i_r) ** 2
                               + p.friction * w**2)
        return out

    def stored_energy(self, state_or_y) -> float:
        """Kinetic ½ J ω² plus magnetic ½ Re(ψ_s i_s* + ψ_r i_r*) energy [J] (dq model;
        the steady model: kinetic only) -- for energy balances over transients."""
        y = state_or_y.y if isinstance(state_or_y, MotorState) else np.asarray(state_or_y, dtype=float)
        e = 0.5 * self.params.total_inertia * y[-1] ** 2
        if self.model == "dq":
            ps, pr = y[0] + 1j * y[1], y[2] + 1j * y[3]
            i_s = (self.L_r * ps - self.L_m * pr) / self.D
            i_r = (self.L_s * pr - self.L_m * ps) / self.D
            e += 0.5 * float(np.real(ps * np.conj(i_s) + pr * np.conj(i_r)))
        return float(e)
