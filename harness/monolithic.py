"""Monolithic reference of the compressor system: one ODE, solved tightly.

The same equations as the co-simulation, assembled from the library modules directly
(no FMUs, no communication step):

* the compressor mechanism (compressor_dynamics flexible model) in the TORQUE-driven
  mode, τ = the motor's electromagnetic torque (less its viscous friction): the rotor's
  polar inertia lives in the mechanism's mass matrix and is counted once (the motor's
  own ω' equation is dropped; ω is the crank speed φ');
* the induction motor (compressor_dynamics.motor.InductionMotor): its electrical states
  (dq flux linkages) with ω = φ'; T_em = J ω'_motor of the motor's right-hand side at
  zero load (so the motor's equations are used as written, not re-derived);
* the cylinder pressure of the compressor component's pressure source (``cycle``);
* suspension and gas model: when those components are in the system, their library
  modules are needed here too; the block-motion <-> block-force loop is algebraic (the
  block accelerations depend on the mechanism's forces, which depend on them) and is
  solved by fixed-point iteration inside the right-hand side (see docs/cosim.md).
  Not assembled yet: :func:`solve` raises for a system that has them.

Solved with stepping.Radau5 (rtol 1e-9 by default) from the co-simulation's own initial
state (the motor's steady start, the compressor's quasi-static start at the motor's
initial speed) and sampled at the co-simulation's communication points, so that
:func:`harness.cosim.summarize` computes the same figures from it.
"""
from __future__ import annotations

import math
import time as _time

import numpy as np

from compressor_dynamics import _compiled, gas, motor, simulation
from compressor_dynamics.flexible import NQ, I_PHI
from compressor_dynamics.simulation import OUTPUT_NAMES, Inputs, Simulator
from compressor_dynamics.stepping import Radau5

from .cosim import CosimOptions, CosimResult, summarize
from .run import RunError, library_params
from .system import System


def _motor_of(system: System):
    comp = system.component("motor")
    fields = {i.name for i in motor.MOTOR_PARAMETER_INFO}
    changes = {k: float(v) for k, v in comp.parameters.items() if k in fields}
    params = motor.motor_preset(**changes) if changes else motor.motor_preset()
    model = comp.parameters.get("model", "dq")
    start_load = float(comp.parameters.get("start_load_torque", motor.COMPRESSOR_MEAN_LOAD))
    return motor.InductionMotor(params, model=model), start_load


def solve(system: System, times, rtol: float = 1e-8, atol: float = 1e-6, max_step: float = 1e-4) -> CosimResult:
    """The monolithic solution sampled at ``times`` [s] (times[0] = start), as a
    :class:`~harness.cosim.CosimResult` with the components "compressor" and "motor"."""
    names = {c.name for c in system.components}
    extra = names - {"compressor", "motor"}
    if extra:
        raise RunError(f"monolithic reference: components {sorted(extra)} are not assembled yet "
                       "(motor + compressor only)")
    t_wall = _time.perf_counter()
    cvals = dict(system.component("compressor").parameters)
    if cvals.get("pressure_source") != "cycle":
        raise RunError("monolithic reference: needs the compressor's pressure_source = cycle without a gas model")
    params = library_params(cvals)
    source = gas.IdealCycle(params)
    crank0 = float(cvals.get("initial_crank_angle", 0.0))
    sim_t = Simulator(params, model="flexible", drive="torque", pressure=source, backend="numba",
                      rtol=1e-6, atol=1e-4)
    sim_s = Simulator(params, model="flexible", drive="speed", pressure=source, backend="numba")
    mot, start_load = _motor_of(system)
    m_state = mot.initial_state(start_load)
    ym0 = m_state.y.copy()
    w0 = float(ym0[-1])
    c_state = sim_s.initial_state(Inputs(speed=w0), crank_angle=crank0)
    yc0 = c_state.y.copy()
    n_c = yc0.size
    n_e = ym0.size - 1  # electrical states (the motor's ω is the crank speed)
    J = mot.params.total_inertia
    B = mot.params.friction
    fun_m, _ = mot.rhs(0.0)
    ws = np.empty(n_c)

    def tau_em(ye, w):
        """Drive torque on the shaft, T_em - B ω (= J ω' of the motor at zero load)."""
        return J * float(fun_m(0.0, np.concatenate([ye, [w]]))[-1])

    def md_at(t, tau):
        return sim_t._model_data(Inputs(torque=float(tau)), t)

    def f1(t, y):
        yc, ye = y[:n_c], y[n_c:]
        w = yc[NQ + I_PHI]
        tau = tau_em(ye, w)
        _compiled.flex_rhs(t, yc, md_at(t, tau), ws)
        out = np.empty_like(y)
        out[:n_c] = ws
        if n_e:
            out[n_c:] = fun_m(t, np.concatenate([ye, [w]]))[:n_e]
        return out

    def f(t, y):
        if np.ndim(y) == 1:
            return f1(float(t), y)
        tt = np.broadcast_to(t, (y.shape[0],))
        return np.array([f1(float(tt[k]), y[k]) for k in range(y.shape[0])])

    # absolute tolerances on the simulators' natural scales (µm bearings, Wb fluxes)
    atol_v = np.concatenate([sim_s._atol(atol), np.abs(ym0[:n_e]).max(initial=1.0) * atol * np.ones(n_e)])

    def jac(t, y):
        f0 = f1(t, y)
        n = y.size
        Jm = np.empty((n, n))
        for j in range(n):
            h = max(abs(y[j]) * 1e-8, atol_v[j] * 1e-2 + 1e-14)
            yy = y.copy()
            yy[j] += h
            Jm[:, j] = (f1(t, yy) - f0) / (yy[j] - y[j])
        return Jm

    integ = Radau5(rtol=rtol, atol=atol_v, max_step=max_step, first_step=1e-6)
    st = integ.start(float(times[0]), np.concatenate([yc0, ym0[:n_e]]))
    Y = [st.y.copy()]
    for t in times[1:]:
        integ.advance(st, float(t), f, jac)
        Y.append(st.y.copy())
    Y = np.array(Y)
    # outputs at the samples
    comp_out = np.empty((len(times), len(OUTPUT_NAMES)))
    vol = sim_t._vol
    clear = sim_t._clear
    for k, (t, y) in enumerate(zip(times, Y)):
        yc, ye = y[:n_c], y[n_c:]
        w = yc[NQ + I_PHI]
        out = np.empty(len(OUTPUT_NAMES))
        _compiled.flex_outputs(float(t), yc, md_at(float(t), tau_em(ye, w)), vol, clear, out)
        comp_out[k] = out
    ym = np.column_stack([Y[:, n_c:], Y[:, NQ + I_PHI]])
    mot_out = mot.outputs_batch(ym)
    return CosimResult(
        system=system, options=CosimOptions(step=float(times[1] - times[0]), stop=float(times[-1])),
        time=np.asarray(times, dtype=float),
        outputs={"compressor": comp_out, "motor": mot_out},
        output_names={"compressor": tuple(OUTPUT_NAMES), "motor": tuple(motor.OUTPUT_NAMES)},
        power={}, residual={}, energy={}, initial_inputs={}, complete=True, error=None,
        steps=len(times) - 1, rejected=0, wall_time_s=_time.perf_counter() - t_wall,
        messages={"counters": vars(st.counters) if hasattr(st.counters, "__dict__") else {}})


def reference_figures(system: System, result: CosimResult, **kw) -> dict:
    """summarize() of the monolithic solution over the co-simulation's time points."""
    ref = solve(system, result.time, **kw)
    s = summarize(ref)
    s.pop("coupling", None)
    s["wall_time_s"] = ref.wall_time_s
    return s


def trajectory_error(cosim: CosimResult, reference: CosimResult, var: str = "motor.speed") -> float:
    """max |cosim - reference| of one output over the common time points, relative to the
    reference's range (a trajectory error for convergence orders)."""
    a = cosim.series(var)
    t = cosim.time
    b = np.interp(t, reference.time, reference.series(var))
    return float(np.max(np.abs(a - b)))
