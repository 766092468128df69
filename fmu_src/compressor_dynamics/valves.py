"""Cylinder pressure from the cylinder volume: the ideal cycle, or a control volume with reed valves.

Inputs are the cylinder volume V [m³] and its rate dV/dt [m³/s] (CompressorDynamics outputs
``cylinder.volume`` and ``piston.velocity``: dV/dt = -A · piston.velocity, A = πD²/4,
because V = V_c + A (x_TDC - x)). Over a step the volume is extrapolated linearly,
V(t) = V + dV/dt · (t - t_in), from the values at the start of the step. See
``docs/gascycle.md``.

Two models (``GasCycleModel(params, model=...)``):

``"ideal"``
    :func:`ideal_pressure`: the ideal cycle of :class:`gas.IdealCycle` (its polytropic
    constants, so the same formula) as a function of V and of the direction of motion:
    dV/dt > 0 (towards BDC) re-expansion then suction, dV/dt <= 0 compression then
    discharge. No dynamics; the state only integrates the flows and the work.
``"valves"``
    The gas in the cylinder as a control volume (ideal gas R, cp/cv = γ, adiabatic walls):

        dm/dt = ṁ_s - ṁ_d
        m c_v dT/dt = Ḣ_s - Ḣ_d - p dV/dt - c_v T (ṁ_s - ṁ_d),   p = m R T / V

    with Ḣ the enthalpy flows (c_p times the upstream temperature: the plenum's for inflow,
    the cylinder's for outflow, so back-flow is handled). Each valve is an isentropic
    compressible nozzle (subsonic and choked) through the effective area
    C_d · min(π d x, π d²/4), x the lift clipped to [0, x_max]; each reed is a spring-mass
    m ẍ + c ẋ + k x = A_f Δp - F_pre + F_contact, with a stiff spring-damper contact at the
    seat (x < 0) and at the stop (x > x_max) that can only push (no sticking). The contact
    is stiff but damped: the L-stable implicit integrator takes the impacts without
    events and without chattering.

State y of the valve model (11): m [kg], T [K], x_s [m], ẋ_s [m/s], x_d, ẋ_d, then the
accumulators M_s, M_d [kg] (net mass in through suction / out through discharge), H_s,
H_d [J] (enthalpy in / out) and W [J] (work done on the gas, -∫ p dV). The ideal model
keeps only the five accumulators.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import gas, kernels
from .parameters import CompressorParams, check_number, preset
from .stepping import Radau5, StepFailure, SteppedState, StepperState

__all__ = [
    "ValveParams",
    "GasCycleParams",
    "GasCycleInputs",
    "GasCycleState",
    "GasCycleModel",
    "ideal_pressure",
    "nozzle_mass_flow",
    "suction_valve_default",
    "discharge_valve_default",
    "VALVE_PARAMETER_INFO",
    "GAS_PARAMETER_INFO",
    "MODELS",
    "OUTPUT_NAMES",
    "OUTPUT_UNITS",
    "OUTPUT_DESCRIPTIONS",
]

MODELS = ("ideal", "valves")
R134A_GAS_CONSTANT = 81.49  # J/(kg K): 8.314462618 / 0.10203 kg/mol
R134A_GAMMA = 1.12  # cp/cv of R134a vapour near the suction state (the ideal cycle's n, docs/parameters.md)
# Below this pressure drop ratio 1 - p_down/p_up the nozzle law is replaced by its secant
# (linear in Δp): the exact law has an infinite slope at Δp = 0, which the Newton
# iterations of an implicit integrator cannot follow. 1e-3 of 114.8 kPa is 115 Pa.
_LINEAR_BAND = 1e-3


_num = check_number  # one rule for every model's parameters


# ---------------------------------------------------------------------------------- parameters
# Ranges (docs/parameters.md, "Declared ranges"; the GasCycle FMU declares them): the reeds and
# gas of a hermetic refrigeration compressor, generous around the defaults; the one rule between
# parameters (contact_stiffness >= 10 x stiffness) holds at each bound with the other at its
# default. (field, unit, description, min, max), inclusive.
VALVE_PARAMETER_INFO = (
    ("port_diameter", "m", "port diameter d (flow area C_d min(pi d x, pi d^2/4))", 1e-3, 0.03),
    ("max_lift", "m", "lift at the stop", 1e-4, 5e-3),
    ("mass", "kg", "equivalent moving mass of the reed", 1e-5, 1e-2),
    ("stiffness", "N/m", "equivalent reed stiffness", 10.0, 1e5),
    ("damping_ratio", "1", "reed damping ratio", 0.0, 10.0),
    # (1000 N: the pressure force on a 1 cm2 reed at 100 bar; more would keep the valve shut)
    ("preload", "N", "force holding the reed on its seat at zero lift", 0.0, 1000.0),
    ("discharge_coefficient", "1", "discharge coefficient of the flow area", 0.1, 1.0),
    ("force_area", "m2", "effective force area: pressure force = force_area x pressure difference", 5e-6, 1e-3),
    ("contact_stiffness", "N/m", "seat and stop contact stiffness (>= 10 x stiffness)", 1e6, 1e10),
    ("contact_damping_ratio", "1", "seat and stop contact damping ratio", 0.0, 10.0),
)
GAS_PARAMETER_INFO = (  # (GasCycleParams field, unit, description, min, max), inclusive
    ("suction_temperature", "K", "suction plenum temperature", 150.0, 500.0),
    ("discharge_temperature", "K", "discharge plenum temperature (back-flow only)", 150.0, 700.0),
    ("gas_constant", "J/(kg.K)", "specific gas constant R (R134a 81.49; R600a 143, R744 189, R717 488)", 20.0, 2100.0),
    ("gamma", "1", "ratio of specific heats cp/cv (R134a 1.12)", 1.01, 1.7),
)
_VALVE_INFO = {f: (lo, hi) for f, _, _, lo, hi in VALVE_PARAMETER_INFO}
_GAS_INFO = {f: (lo, hi) for f, _, _, lo, hi in GAS_PARAMETER_INFO}


@dataclass(frozen=True)
class ValveParams:
    """A reed valve: port, reed (equivalent spring-mass), stops. SI units.

    Parameters
    ----------
    port_diameter : float
        Port diameter d [m]; the flow area is min(π d x, π d²/4) times ``discharge_coefficient``.
    max_lift : float
        Lift at the stop x_max [m].
    mass : float
        Equivalent moving mass of the reed m [kg].
    stiffness : float
        Equivalent reed stiffness k [N/m].
    damping_ratio : float
        ζ of the reed (c = 2 ζ sqrt(k m)) [1], >= 0.
    preload : float
        Force holding the reed on its seat at zero lift [N], >= 0.
    discharge_coefficient : float
        C_d of the effective flow area [1], in (0, 1].
    force_area : float
        Effective force area A_f [m²]: the pressure force on the reed is A_f Δp.
    contact_stiffness : float
        Stiffness of the seat and stop contacts [N/m] (>> stiffness: penetration stays tiny).
    contact_damping_ratio : float
        ζ of the contact (c_c = 2 ζ_c sqrt(k_c m)) [1]; 0.5 gives a restitution of about 0.16.
    name : str
        ``"suction"`` or ``"discharge"`` (error messages).
    """

    port_diameter: float
    max_lift: float
    mass: float
    stiffness: float
    damping_ratio: float
    preload: float
    discharge_coefficient: float
    force_area: float
    contact_stiffness: float
    contact_damping_ratio: float
    name: str = field(default="valve", compare=False)

    def __post_init__(self):
        n = self.name
        for f, (lo, hi) in _VALVE_INFO.items():
            object.__setattr__(self, f, _num(f"{n}.{f}", getattr(self, f), lo, hi=hi))
        if self.contact_stiffness < 10 * self.stiffness:
            raise ValueError(f"{n}.contact_stiffness must be >= 10 x {n}.stiffness (a stop, not a second spring), "
                             f"got {self.contact_stiffness:g} < {10 * self.stiffness:g}")

    @property
    def port_area(self) -> float:
        """π d²/4 [m²]."""
        return math.pi * self.port_diameter**2 / 4

    @property
    def damping(self) -> float:
        """c = 2 ζ sqrt(k m) [N s/m]."""
        return 2 * self.damping_ratio * math.sqrt(self.stiffness * self.mass)

    @property
    def contact_damping(self) -> float:
        return 2 * self.contact_damping_ratio * math.sqrt(self.contact_stiffness * self.mass)

    @property
    def natural_frequency(self) -> float:
        """sqrt(k/m)/2π [Hz]."""
        return math.sqrt(self.stiffness / self.mass) / (2 * math.pi)


def suction_valve_default() -> ValveParams:
    """Suction reed of a ~11 cm³ R134a hermetic compressor (docs/gascycle.md, 'Defaults')."""
    d = 8.0e-3
    return ValveParams(port_diameter=d, max_lift=1.5e-3, mass=2.5e-4, stiffness=600.0, damping_ratio=0.1,
                       preload=0.0, discharge_coefficient=0.8, force_area=1.2 * math.pi * d * d / 4,
                       contact_stiffness=1e7, contact_damping_ratio=0.5, name="suction")


def discharge_valve_default() -> ValveParams:
    """Discharge reed (docs/gascycle.md, 'Defaults')."""
    d = 6.0e-3
    return ValveParams(port_diameter=d, max_lift=1.0e-3, mass=2.4e-4, stiffness=3400.0, damping_ratio=0.1,
                       preload=0.0, discharge_coefficient=0.8, force_area=1.2 * math.pi * d * d / 4,
                       contact_stiffness=1e7, contact_damping_ratio=0.5, name="discharge")


@dataclass(frozen=True)
class GasCycleParams:
    """Gas, plenums and valves. SI units; pressures absolute.

    Parameters
    ----------
    compressor : CompressorParams
        The mechanism parameters: the ideal model's cycle (``cycle.suction_pressure``,
        ``cycle.discharge_pressure``, ``cycle.polytropic_exponent``, ``cycle.clearance_fraction``)
        and geometry (bore, crank, rod). The plenum pressures of the valve model are the same
        ``cycle.suction_pressure`` p_s and ``cycle.discharge_pressure`` p_d (one source).
        Default: the ``kurka2012`` preset (p_s = 114.8 kPa, p_d = 1469.8 kPa, D = 26.1 mm).
    suction_temperature : float
        Suction plenum temperature T_s [K] (default 305.37 K = 32.2 °C, the ASHRAE LBP return gas).
    discharge_temperature : float
        Discharge plenum temperature T_d [K], used for back-flow only (default 401 K, the
        isentropic discharge temperature T_s (p_d/p_s)^((γ-1)/γ)).
    gas_constant : float
        R [J/(kg K)] (R134a: 81.49).
    gamma : float
        cp/cv [1], in (1, 1.7] (R134a: 1.12).
    suction, discharge : ValveParams
    """

    compressor: CompressorParams = field(default_factory=lambda: preset("kurka2012"))
    suction_temperature: float = 305.37
    discharge_temperature: float = 401.0
    gas_constant: float = R134A_GAS_CONSTANT
    gamma: float = R134A_GAMMA
    suction: ValveParams = field(default_factory=suction_valve_default)
    discharge: ValveParams = field(default_factory=discharge_valve_default)

    def __post_init__(self):
        if not isinstance(self.compressor, CompressorParams):
            raise ValueError("compressor must be a CompressorParams (parameters.preset(...))")
        for f, (lo, hi) in _GAS_INFO.items():
            object.__setattr__(self, f, _num(f, getattr(self, f), lo, hi=hi))
        for f in ("suction", "discharge"):
            if not isinstance(getattr(self, f), ValveParams):
                raise ValueError(f"{f} must be a ValveParams")

    @property
    def suction_pressure(self) -> float:
        return float(self.compressor.cycle.suction_pressure)

    @property
    def discharge_pressure(self) -> float:
        return float(self.compressor.cycle.discharge_pressure)

    @property
    def cv(self) -> float:
        """R/(γ-1) [J/(kg K)]."""
        return self.gas_constant / (self.gamma - 1.0)

    @property
    def cp(self) -> float:
        return self.gamma * self.cv

    def replace(self, **changes) -> "GasCycleParams":
        d = {f: getattr(self, f) for f in self.__dataclass_fields__}
        d.update(changes)
        return GasCycleParams(**d)


# ------------------------------------------------------------------------------ shared laws
def ideal_pressure(cycle: gas.IdealCycle, volume, volume_rate):
    """The ideal cycle's pressure [Pa] at volume V [m³] and direction dV/dt [m³/s].

    The branch rule and the polytropes of :meth:`gas.IdealCycle.pressure` (the same
    constants p_d V_c^n and p_BDC V_max^n): dV/dt > 0 (piston towards BDC) re-expansion
    max(p_d (V_c/V)^n, p_s); otherwise compression min(p_BDC (V_max/V)^n, p_d). Scalars or
    arrays (broadcast).
    """
    n = cycle.n
    # IdealCycle's own polytrope constants (private attributes, read, not re-derived, so
    # that both give the same bits at the same volume).
    c_exp, c_comp = cycle._c_exp, cycle._c_comp
    if np.ndim(volume) == 0 and np.ndim(volume_rate) == 0:
        v = float(volume)
        if volume_rate > 0.0:
            p = c_exp * v**-n
            return p if p > cycle.p_s else cycle.p_s
        p = c_comp * v**-n
        return p if p < cycle.p_d else cycle.p_d
    v = np.asarray(volume, dtype=float)
    expansion = np.maximum(c_exp * v**-n, cycle.p_s)
    compression = np.minimum(c_comp * v**-n, cycle.p_d)
    return np.where(np.asarray(volume_rate) > 0.0, expansion, compression)


def nozzle_mass_flow(area, p_a, t_a, p_b, t_b, gamma, gas_constant):
    """Signed isentropic nozzle mass flow [kg/s] from side a to side b (negative: b to a).

    ṁ = A p_u / sqrt(R T_u) Ψ(r), r = p_down/p_up, Ψ = sqrt(2γ/(γ-1) (r^(2/γ) - r^((γ+1)/γ)))
    for r above the critical ratio (2/(γ+1))^(γ/(γ-1)) and Ψ(r_crit) below it (choked).
    Within 1 - r < 1e-3 Ψ is replaced by its secant through 0 (finite slope at Δp = 0).
    All arguments broadcast; area [m²] is the effective area (C_d included).
    """
    p_a, p_b = np.asarray(p_a, float), np.asarray(p_b, float)
    fwd = p_a >= p_b
    p_u = np.where(fwd, p_a, p_b)
    p_d = np.where(fwd, p_b, p_a)
    t_u = np.where(fwd, t_a, t_b)
    g = gamma
    r_crit = (2.0 / (g + 1.0)) ** (g / (g - 1.0))

    def psi(r):
        return np.sqrt(np.maximum(2 * g / (g - 1) * (r ** (2 / g) - r ** ((g + 1) / g)), 0.0))

    r = np.maximum(p_d / p_u, r_crit)
    s = 1.0 - r
    psi_band = psi(1.0 - _LINEAR_BAND)
    ps = np.where(s < _LINEAR_BAND, psi_band * s / _LINEAR_BAND, psi(r))
    m = area * p_u / np.sqrt(gas_constant * t_u) * ps
    return np.where(fwd, m, -m)


def _effective_area(v: ValveParams, lift):
    x = np.clip(lift, 0.0, v.max_lift)
    return v.discharge_coefficient * np.minimum(math.pi * v.port_diameter * x, v.port_area)


def _reed_acceleration(v: ValveParams, x, xd, dp):
    """ẍ of a reed [m/s²] under the pressure difference dp [Pa] that opens it, with its contacts."""
    kc, cc = v.contact_stiffness, v.contact_damping
    seat = np.maximum(-kc * x - cc * xd, 0.0) * (x < 0.0)
    stop = np.maximum(kc * (x - v.max_lift) + cc * xd, 0.0) * (x > v.max_lift)
    f = v.force_area * dp - v.preload - v.stiffness * x - v.damping * xd + seat - stop
    return f / v.mass


# --------------------------------------------------------------------------------- outputs
def _output_table():
    rows = (
        ("cylinder.pressure", "Pa", "cylinder gas pressure (absolute)"),
        ("gas.temperature", "K", "cylinder gas temperature"),
        ("gas.mass", "kg", "gas mass in the cylinder"),
        ("suction.mass_flow", "kg/s", "mass flow through the suction valve into the cylinder (negative: back-flow)"),
        ("discharge.mass_flow", "kg/s", "mass flow through the discharge valve out of the cylinder (negative: back-flow)"),
        ("suction.lift", "m", "suction reed lift, clipped to [0, max_lift] (0 in the ideal model)"),
        ("discharge.lift", "m", "discharge reed lift, clipped to [0, max_lift] (0 in the ideal model)"),
        ("suction.mass_total", "kg", "net mass into the cylinder through the suction valve since the start"),
        ("discharge.mass_total", "kg", "net mass out of the cylinder through the discharge valve since the start"),
        ("suction.enthalpy_total", "J", "enthalpy into the cylinder through the suction valve since the start"),
        ("discharge.enthalpy_total", "J", "enthalpy out of the cylinder through the discharge valve since the start"),
        ("work_total", "J", "work done on the gas since the start, -∫ p dV (indicated work)"),
    )
    return tuple(r[0] for r in rows), tuple(r[1] for r in rows), tuple(r[2] for r in rows)


OUTPUT_NAMES, OUTPUT_UNITS, OUTPUT_DESCRIPTIONS = _output_table()
OUT = {n: i for i, n in enumerate(OUTPUT_NAMES)}
# Outputs with direct feedthrough from the volume inputs (p = m R T / V; the ideal model's
# everything but the lifts and totals is an algebraic function of V and the sign of dV/dt).
FEEDTHROUGH = OUTPUT_NAMES[:5]


# ---------------------------------------------------------------------------------- inputs
@dataclass
class GasCycleInputs:
    """Cylinder volume V [m³] and its rate dV/dt [m³/s] at the start of a step.

    Over the step V(t) = volume + volume_rate (t - t_in). From CompressorDynamics:
    volume = ``cylinder.volume``, volume_rate = -A ``piston.velocity`` (A = πD²/4).
    """

    volume: float
    volume_rate: float = 0.0

    @classmethod
    def from_piston(cls, params: CompressorParams, volume: float, piston_velocity: float) -> "GasCycleInputs":
        """Inputs from the compressor's ``cylinder.volume`` [m³] and ``piston.velocity`` [m/s]."""
        return cls(float(volume), -params.cylinder.area * float(piston_velocity))


Inputs = GasCycleInputs


@dataclass
class GasCycleState(SteppedState):
    """Integrator state (time, y, solver memory) and t_in, the time the last inputs refer to."""

    stepper: StepperState
    t_in: float = 0.0
    held: tuple = ()
    v_end: float | None = None  # the extrapolated volume at stepper.t, where the next step starts

    def copy(self) -> "GasCycleState":
        # held: a tuple of floats, shared safely
        return GasCycleState(self.stepper.copy(), self.t_in, self.held, self.v_end)

    def __deepcopy__(self, memo):
        return self.copy()


def _gas_kernel_parameters(p: GasCycleParams) -> np.ndarray:
    """The flat parameter array of kernels.gas_valves_derivatives (its GAS_*, VALVE_* order)."""
    gamma = p.gamma
    head = [p.gas_constant, p.cp, p.cv, gamma, p.suction_pressure, p.suction_temperature,
            p.discharge_pressure, p.discharge_temperature, _LINEAR_BAND,
            float(np.sqrt(max(2 * gamma / (gamma - 1) * ((1.0 - _LINEAR_BAND) ** (2 / gamma)
                                                        - (1.0 - _LINEAR_BAND) ** ((gamma + 1) / gamma)), 0.0)))]

    def valve(v: ValveParams):
        return [v.discharge_coefficient, v.port_diameter, v.port_area, v.max_lift, v.contact_stiffness,
                v.contact_damping, v.force_area, v.preload, v.stiffness, v.damping, v.mass]

    return np.array(head + valve(p.suction) + valve(p.discharge), dtype=float)


# ------------------------------------------------------------------------------- the model
I_M, I_T, I_XS, I_VS, I_XD, I_VD = range(6)
N_ACC = 5  # accumulators M_s, M_d, H_s, H_d, W


class GasCycleModel:
    """Cylinder gas: stateless model (parameters); the state is a :class:`GasCycleState`.

    Parameters
    ----------
    params : GasCycleParams
    model : {"ideal", "valves"}
    rtol, atol_scale : float
        Integrator relative tolerance, and absolute tolerance relative to each state's
        natural scale (gas mass at suction, suction temperature, max lift, ...).
    max_step : float
        Largest internal step [s].
    """

    def __init__(self, params: GasCycleParams | None = None, model: str = "valves",
                 rtol: float = 1e-7, atol_scale: float = 1e-6, max_step: float = 1e-3, backend: str = "auto"):
        if model not in MODELS:
            raise ValueError(f"model must be one of {MODELS}, got {model!r}")
        if backend not in ("auto", "numba", "numpy"):
            raise ValueError(f"backend must be 'auto', 'numba' or 'numpy', got {backend!r}")
        self.params = params = GasCycleParams() if params is None else params
        self.model = model
        self.cycle = gas.IdealCycle(params.compressor)
        self.v_min_allowed = 0.01 * self.cycle.v_clearance  # a volume below this is an input error
        p, R = params, params.gas_constant
        m_ref = p.suction_pressure * self.cycle.v_max / (R * p.suction_temperature)
        h_ref = m_ref * p.cp * p.suction_temperature
        w_ref = self.cycle.work_per_cycle()
        if not w_ref > 0.0:  # (a pressure ratio the clearance volume re-expands past V_max: no flow, no work)
            w_ref = p.suction_pressure * self.cycle.v_max
        acc = [m_ref, m_ref, h_ref, h_ref, w_ref]
        if model == "valves":
            s, d = p.suction, p.discharge
            scale = [m_ref, p.suction_temperature, s.max_lift, s.max_lift * 2e3, d.max_lift, d.max_lift * 4e3] + acc
        else:
            scale = acc
        self.scale = np.array(scale)
        self.integrator = Radau5(rtol=rtol, atol=atol_scale * self.scale, max_step=max_step, first_step=1e-6)
        self.n = self.scale.size
        # the valve model's right-hand side compiled (the numpy path stays the reference and the
        # fallback; the gain: docs/performance.md, item 12)
        if backend == "numba" and not kernels.available():
            raise ValueError("backend 'numba' needs numba (pip install numba)")
        self.backend = "numba" if backend != "numpy" and kernels.available() else "numpy"
        self._prm = _gas_kernel_parameters(params) if model == "valves" else None
        # the valve model on numba: the compiled Radau IIA as well (the same method and step
        # control as stepping.Radau5, full LU factors); the numpy Radau5 otherwise
        self._gm = kernels.gas_model_data(self._prm, self.scale) if (
            self.backend == "numba" and model == "valves") else None

    # -- inputs -------------------------------------------------------------------------
    def check_inputs(self, inputs: GasCycleInputs) -> GasCycleInputs:
        """Validate: volume finite and > 1 % of the clearance volume and < 1 m³; rate finite, |rate| < 10 m³/s."""
        v = _num("volume", inputs.volume)
        if not (self.v_min_allowed < v < 1.0):
            raise ValueError(f"volume must be within ({self.v_min_allowed:.4g}, 1) m3 (1 % of the clearance "
                             f"volume to 1 m3), got {v!r}")
        r = _num("volume_rate", inputs.volume_rate)
        if abs(r) >= 10.0:
            raise ValueError(f"volume_rate must be within (-10, 10) m3/s, got {r!r}")
        return inputs

    # -- physics --------------------------------------------------------------------------
    def derivatives(self, y, volume, volume_rate):
        """dy/dt for states ``y`` ((n,) or (K, n)) at volume V [m³] and rate dV/dt [m³/s] (broadcast).

        The building block of a monolithic assembly (V, dV/dt from the mechanism's state).
        """
        Y = np.atleast_2d(np.asarray(y, dtype=float))
        K = Y.shape[0]
        if self.backend == "numba" and self.model == "valves":
            out = np.empty_like(Y)
            kernels.gas_valves_derivatives(np.ascontiguousarray(Y), np.ascontiguousarray(np.broadcast_to(volume, (K,)), dtype=float),
                                   np.ascontiguousarray(np.broadcast_to(volume_rate, (K,)), dtype=float), self._prm, out)
            return out if np.ndim(y) == 2 else out[0]
        V = np.broadcast_to(np.asarray(volume, float), (K,))
        Vd = np.broadcast_to(np.asarray(volume_rate, float), (K,))
        out = np.zeros_like(Y)
        f = self.fluxes(Y, V, Vd)
        if self.model == "valves":
            p = self.params
            m, T = Y[:, I_M], Y[:, I_T]
            ms, md, hs, hd, pr = f["ms"], f["md"], f["hs"], f["hd"], f["p"]
            out[:, I_M] = ms - md
            out[:, I_T] = (hs - hd - pr * Vd - p.cv * T * (ms - md)) / (m * p.cv)
            out[:, I_XS] = Y[:, I_VS]
            out[:, I_VS] = _reed_acceleration(p.suction, Y[:, I_XS], Y[:, I_VS], p.suction_pressure - pr)
            out[:, I_XD] = Y[:, I_VD]
            out[:, I_VD] = _reed_acceleration(p.discharge, Y[:, I_XD], Y[:, I_VD], pr - p.discharge_pressure)
        a = self.n - N_ACC
        out[:, a:] = np.stack([f["ms"], f["md"], f["hs"], f["hd"], -f["p"] * Vd], axis=1)
        return out if np.ndim(y) == 2 else out[0]

    def fluxes(self, Y, V, Vd) -> dict:
        """Pressure, temperature, mass, flows and enthalpy flows at states Y (K, n)."""
        p = self.params
        R, cp = p.gas_constant, p.cp
        if self.model == "valves":
            m, T = Y[:, I_M], Y[:, I_T]
            pr = m * R * T / V
            ms = nozzle_mass_flow(_effective_area(p.suction, Y[:, I_XS]), p.suction_pressure, p.suction_temperature,
                                  pr, T, p.gamma, R)
            md = nozzle_mass_flow(_effective_area(p.discharge, Y[:, I_XD]), pr, T, p.discharge_pressure,
                                  p.discharge_temperature, p.gamma, R)
            hs = cp * ms * np.where(ms > 0.0, p.suction_temperature, T)
            hd = cp * md * np.where(md > 0.0, T, p.discharge_temperature)
            return {"p": pr, "T": T, "m": m, "ms": ms, "md": md, "hs": hs, "hd": hd,
                    "xs": np.clip(Y[:, I_XS], 0.0, p.suction.max_lift), "xd": np.clip(Y[:, I_XD], 0.0, p.discharge.max_lift)}
        cyc = self.cycle
        pr = np.asarray(ideal_pressure(cyc, V, Vd), dtype=float)
        n = cyc.n
        # On the ideal cycle every branch lies on polytropes through the suction state, so
        # T = T_s (p/p_s)^((n-1)/n) and m = p V / (R T).
        T = p.suction_temperature * (pr / cyc.p_s) ** ((n - 1.0) / n)
        suction = (Vd > 0.0) & (pr <= cyc.p_s)
        discharge = (Vd < 0.0) & (pr >= cyc.p_d)
        rho = pr / (R * T)
        ms = np.where(suction, rho * Vd, 0.0)
        md = np.where(discharge, -rho * Vd, 0.0)
        zero = np.zeros_like(pr)
        return {"p": pr, "T": T, "m": rho * V, "ms": ms, "md": md, "hs": cp * ms * T, "hd": cp * md * T,
                "xs": zero, "xd": zero}

    def jacobian(self, y, volume, volume_rate) -> np.ndarray:
        """∂f/∂y (n, n) by forward differences in one vectorised call (steps scaled to each state)."""
        y = np.asarray(y, dtype=float)
        h = 1e-7 * np.maximum(np.abs(y), self.scale)
        Y = np.tile(y, (self.n + 1, 1))
        Y[1:][np.arange(self.n), np.arange(self.n)] += h
        F = self.derivatives(Y, volume, volume_rate)
        return ((F[1:] - F[0]) / h[:, None]).T

    def partials(self, y, volume, volume_rate):
        """(∂f/∂y, ∂f/∂V, ∂f/∂(dV/dt)) by forward differences, for a monolithic Jacobian."""
        J = self.jacobian(y, volume, volume_rate)
        f0 = self.derivatives(y, volume, volume_rate)
        hv = 1e-7 * abs(volume)
        hr = 1e-7 * max(abs(volume_rate), 1e-4)
        return (J, (self.derivatives(y, volume + hv, volume_rate) - f0) / hv,
                (self.derivatives(y, volume, volume_rate + hr) - f0) / hr)

    def rhs(self, inputs: GasCycleInputs, t_in: float = 0.0):
        """(f, jac) with V(t) = volume + volume_rate (t - t_in): the :class:`Radau5` contract."""
        v0, vd = float(inputs.volume), float(inputs.volume_rate)

        def f(t, y):
            return self.derivatives(y, v0 + vd * (np.asarray(t, float) - t_in), vd)

        def jac(t, y):
            return self.jacobian(y, v0 + vd * (t - t_in), vd)

        return f, jac

    def rhs_driven(self, volume, volume_rate):
        """(f, jac) with V = volume(t), dV/dt = volume_rate(t) given as callables (vectorised in t).

        For a prescribed motion (tests, a rigid crank) or a monolithic assembly in which the
        volume is a function of time through the mechanism.
        """

        def f(t, y):
            return self.derivatives(y, volume(t), volume_rate(t))

        def jac(t, y):
            return self.jacobian(y, volume(t), volume_rate(t))

        return f, jac

    # -- state ------------------------------------------------------------------------------
    def initial_state(self, inputs: GasCycleInputs, t0: float = 0.0) -> GasCycleState:
        """The gas on the ideal cycle at the input volume and direction, reeds closed and at rest.

        p from :func:`ideal_pressure`, T = T_s (p/p_s)^((γ-1)/γ), m = p V/(R T);
        accumulators zero.
        """
        self.check_inputs(inputs)
        t0 = _num("t0", t0)
        y = np.zeros(self.n)
        if self.model == "valves":
            p = self.params
            pr = ideal_pressure(self.cycle, inputs.volume, inputs.volume_rate)
            T = p.suction_temperature * (pr / p.suction_pressure) ** ((p.gamma - 1.0) / p.gamma)
            y[I_M] = pr * inputs.volume / (p.gas_constant * T)
            y[I_T] = T
        if self._gm is not None:
            it = self.integrator
            stepper = kernels.CompiledStepperState(t0, y, min(it.first_step, it.max_step), full_lu=True)
        else:
            stepper = self.integrator.start(t0, y)
        return GasCycleState(stepper, t_in=t0, v_end=float(inputs.volume))

    def advance(self, state: GasCycleState, t_end: float, inputs: GasCycleInputs) -> GasCycleState:
        """A new state at ``t_end`` [s] with V extrapolated linearly from the step start; ``state`` untouched.

        Raises ValueError (bad input, end time) or :class:`StepFailure` (integrator).
        """
        self.check_inputs(inputs)
        t_end = float(t_end)
        if not (math.isfinite(t_end) and t_end > state.t):
            raise ValueError(f"end time must be finite and after the current time {state.t:.9g} s, got {t_end!r}")
        new = state.copy()
        st = new.stepper
        # The volume ramp restarts at every step: the solver's memory of f is stale.
        st.forget_history()
        if new.v_end is not None and new.v_end != inputs.volume:
            self.volume_jump(st.y, new.v_end, float(inputs.volume), float(inputs.volume_rate))
        new.t_in = state.t
        new.held = (inputs.volume, inputs.volume_rate)
        if self._gm is not None and not isinstance(st, StepperState):
            self._advance_compiled(st, t_end, inputs, new.t_in)
        else:
            f, jac = self.rhs(inputs, new.t_in)
            self.integrator.advance(st, t_end, f, jac)
        new.v_end = float(inputs.volume) + float(inputs.volume_rate) * (t_end - new.t_in)
        if not np.all(np.isfinite(st.y)):
            raise StepFailure(f"the gas state became non-finite at t = {st.t:.9g} s")
        if self.model == "valves" and not (st.y[I_M] > 0 and st.y[I_T] > 0):
            raise StepFailure(f"the gas mass or temperature became non-positive at t = {st.t:.9g} s")
        return new

    def _advance_compiled(self, st, t_end: float, inputs: GasCycleInputs, t_in: float) -> None:
        gm, it = self._gm, self.integrator
        gm[kernels.GM_V0], gm[kernels.GM_VD], gm[kernels.GM_TIN] = float(inputs.volume), float(inputs.volume_rate), t_in
        code = kernels.radau_advance(t_end, st.sc, st.fl, st.cnt, st.y, st.f, st.jac, st.lu_r, st.piv_r, st.lu_c,
                             st.piv_c, st.y_old, st.Q, gm, it.rtol, it.atol, it.max_step, it.newton_tol, it.jac_rate)
        if code != 0:
            raise StepFailure(kernels.radau_failure(code, st.t))

    def volume_jump(self, y, v_from: float, v_to: float, volume_rate: float) -> None:
        """Take up, in place, the mismatch between the extrapolated volume at the end of the
        last step and the new step's input volume.

        Linear extrapolation leaves a jump of about ½ V'' h² at each communication point;
        left alone, these jumps are volume changes without p dV work and bias the indicated
        work at first order in h (2 % at 400 steps per revolution, measured). The valve model
        treats the jump as the instantaneous adiabatic reversible change it stands for
        (T V^(γ-1) constant, work m c_v ΔT on the gas); the ideal model adds -p̄ ΔV to W.
        """
        a = self.n - N_ACC
        if self.model == "valves":
            t_old = y[I_T]
            y[I_T] = t_old * (v_from / v_to) ** (self.params.gamma - 1.0)
            y[a + 4] += y[I_M] * self.params.cv * (y[I_T] - t_old)
        else:
            p0 = ideal_pressure(self.cycle, v_from, volume_rate)
            p1 = ideal_pressure(self.cycle, v_to, volume_rate)
            y[a + 4] -= 0.5 * (p0 + p1) * (v_to - v_from)

    def outputs(self, state: GasCycleState, inputs: GasCycleInputs, t_in: float | None = None) -> np.ndarray:
        """Outputs (order :data:`OUTPUT_NAMES`) at ``state``, V extrapolated from ``t_in``
        (default: the start of the step that led to ``state``; ``t_in=state.t``: inputs just set).

        If that volume differs from ``state.v_end`` (the volume the state was advanced to)
        the outputs show the state after the adiabatic take-up of the difference, as the next
        :meth:`advance` will start from it. A caller that integrates ``state.stepper``
        itself (e.g. with :meth:`rhs_driven`) must set ``state.v_end`` to the volume at
        ``state.t``.
        """
        t_in = state.t_in if t_in is None else t_in
        V = inputs.volume + inputs.volume_rate * (state.t - t_in)
        y = state.y
        if state.v_end is not None and V != state.v_end:
            # inputs set since the last step: show the state the next step will start from
            y = y.copy()
            self.volume_jump(y, state.v_end, float(V), float(inputs.volume_rate))
        f = self.fluxes(y[None, :], np.array([V]), np.array([float(inputs.volume_rate)]))
        a = self.n - N_ACC
        return np.array([f["p"][0], f["T"][0], f["m"][0], f["ms"][0], f["md"][0], f["xs"][0], f["xd"][0],
                         *y[a:]], dtype=float)

    def internal_energy(self, state: GasCycleState) -> float:
        """U = m c_v T [J] of the cylinder gas (valve model; 0 K reference, h = c_p T)."""
        if self.model != "valves":
            raise ValueError("internal_energy needs the valve model")
        return float(state.y[I_M] * self.params.cv * state.y[I_T])
