"""A coupled run of the compressor system and its figures, whoever computed it.

The co-simulation master (:mod:`harness.cosim`) and the monolithic reference
(:mod:`harness.monolithic`) both return a :class:`CosimResult` (the outputs of every
component at the communication points), so that the same :func:`summarize` gives the
figures of both and :func:`compare` the relative error of each.

* :func:`summarize` -- the figures of the last revolution (the same keys as
  ``compressor-fmu run`` through ``steady.summarize``, plus speed, ripple, motor, block,
  springs, energy balance, coupling residuals);
* :func:`compare` -- relative error of every figure against a reference's.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from compressor_dynamics import steady
from compressor_dynamics.simulation import OUTPUT_NAMES
from compressor_dynamics.suspension import Suspension

from .fmu import RunError
from .system import System, split, suspension_params


@dataclass
class CosimResult:
    """Every accepted communication point: time, each component's outputs, coupling powers."""

    system: System
    options: Optional[object]  # the master's harness.cosim.CosimOptions (None: a reference solution)
    time: np.ndarray
    outputs: dict  # component -> (N, n_out) array
    output_names: dict  # component -> tuple of names
    power: dict  # pair name -> (N, 2) side powers [W] at each point (a, b)
    residual: dict  # pair name -> (N,) energy residual [J] of the step ending at each point
    energy: dict  # pair name -> (N,) side-a energy of that step [J]
    initial_inputs: dict  # "component.input" -> value used at the first step's start
    complete: bool
    error: Optional[str]
    steps: int
    rejected: int
    wall_time_s: float
    csv_path: Optional[Path] = None
    messages: dict = field(default_factory=dict)
    init_values: dict = field(default_factory=dict)  # "component.input" -> value at FMU initialization
    iterations: dict = field(default_factory=dict)  # coupling iteration counts (_iteration_summary)

    def series(self, var: str) -> np.ndarray:
        comp, name = split(var)
        return self.outputs[comp][:, self.output_names[comp].index(name)]

    def has(self, var: str) -> bool:
        comp, name = split(var)
        return comp in self.output_names and name in self.output_names[comp]


# ---------------------------------------------------------------------- summary
def last_revolution(result: CosimResult, samples: int = 360) -> tuple[np.ndarray, dict]:
    """Uniform-in-time resampling of the last full crank revolution: (times, {component: outputs})."""
    t = result.time
    phi = result.series("compressor.crank.angle")
    if phi[-1] - phi[0] < 2 * math.pi:
        raise RunError("the run is shorter than one revolution: no cycle to summarize")
    t_a = float(np.interp(phi[-1] - 2 * math.pi, phi, t))
    tt = t_a + (t[-1] - t_a) * np.arange(samples) / samples
    out = {}
    for n, y in result.outputs.items():
        out[n] = np.column_stack([np.interp(tt, t, y[:, j]) for j in range(y.shape[1])])
    return tt, out


def first_output(result, *names):
    for n in names:
        if result.has(n):
            return n
    return None


def output_vector(result, prefix):
    """The three components of an output vector, e.g. suspension.displacement.{x,y,z}."""
    comp, name = split(prefix)
    if comp not in result.output_names:
        return None
    cols = [f"{name}.{a}" for a in "xyz"]
    if all(c in result.output_names[comp] for c in cols):
        return [f"{comp}.{c}" for c in cols]
    return None


def summarize(result: CosimResult, samples: int = 360) -> dict:
    """Figures of the last revolution; the keys of ``compressor-fmu run`` plus the system's."""
    tt, cyc = last_revolution(result, samples)
    comp_names = result.output_names["compressor"]
    if tuple(comp_names) != tuple(OUTPUT_NAMES):
        idx = [comp_names.index(n) for n in OUTPUT_NAMES]
        comp_y = cyc["compressor"][:, idx]
    else:
        comp_y = cyc["compressor"]
    s = steady.summarize(comp_y, "flexible")
    period = float(tt[1] - tt[0]) * samples
    dt = period / samples

    def col(var):
        c, n = split(var)
        return cyc[c][:, result.output_names[c].index(n)]

    speed_var = first_output(result, "motor.speed", "compressor.crank.speed")
    w = col(speed_var)
    fig = {
        "rms_load_N": s["rms_load_N"], "max_load_N": s["max_load_N"], "torque_Nm": s["torque_Nm"],
        "orbit_um": s.get("orbit_um"),
        "mean_speed_rad_s": float(w.mean()),
        "mean_speed_rpm": float(w.mean() * 60 / (2 * math.pi)),
        "speed_ripple_rad_s": float(w.max() - w.min()),
        "speed_ripple_rel": float((w.max() - w.min()) / w.mean()),
        "revolution_s": period,
        "warnings": list(s["warnings"]),
    }
    lt = col("compressor.shaft.load_torque")
    fig["load_torque_Nm"] = {"mean": float(lt.mean()), "min": float(lt.min()), "max": float(lt.max())}
    motor = {}
    for name in ("current", "power", "loss", "torque"):
        if result.has(f"motor.{name}"):
            v = col(f"motor.{name}")
            motor[name] = {"mean": float(v.mean()), "rms": float(np.sqrt(np.mean(v ** 2))),
                           "min": float(v.min()), "max": float(v.max())}
    if motor:
        fig["motor"] = motor
    block = {}
    # block amplitude over the last revolution, per axis: half the peak-to-peak ("amplitude"),
    # the largest |value| ("max_abs", from the static equilibrium) and the RMS about the
    # mean; "max_norm": the largest |displacement vector| (or |rotation vector|)
    for prefix in ("suspension.block.displacement", "suspension.block.rotation"):
        vec = output_vector(result, prefix)
        if vec:
            d = np.column_stack([col(v) for v in vec])
            block[prefix.rsplit(".", 1)[1]] = {
                "amplitude": [float(x) for x in (d.max(0) - d.min(0)) / 2],
                "max_abs": [float(x) for x in np.abs(d).max(0)],
                "rms": [float(x) for x in np.sqrt(np.mean((d - d.mean(0)) ** 2, axis=0))],
                "max_norm": float(np.linalg.norm(d, axis=1).max())}
    if block:
        fig["block"] = block
    if "suspension" in result.output_names:
        springs = {}
        for n in result.output_names["suspension"]:
            if "spring" in n:
                v = col(f"suspension.{n}")
                springs[n] = {"rms": float(np.sqrt(np.mean(v ** 2))), "max_abs": float(np.abs(v).max())}
        if springs:
            fig["spring_forces_N"] = springs
    fig["energy_J"] = _energy_balance(result, col, dt, tt)
    fig["coupling"] = coupling_summary(result, tt[0])
    return fig


def _energy_balance(result, col, dt, tt) -> dict:
    """Energy over the last revolution [J] (rectangle rule on the uniform samples:
    periodic signals, spectrally accurate)."""
    e = {}
    w_c = col("compressor.crank.speed")
    e["shaft_work"] = float(np.sum(col("compressor.shaft.load_torque") * w_c) * dt)
    e["shaft_work_with_spin_inertia"] = float(np.sum(col("compressor.shaft.torque") * w_c) * dt)
    e["bearing_dissipation"] = float(np.sum(col("compressor.bearing.dissipation")) * dt)
    p = col("compressor.cylinder.pressure") - float(result.system.component("compressor").parameters.get(
        "shell_pressure", 0.0))
    V = col("compressor.cylinder.volume")
    e["gas_work"] = float(-np.sum(0.5 * (p + np.roll(p, -1)) * (np.roll(V, -1) - V)))
    # shaft work (without the rotor's spin inertia) = gas work + bearing dissipation
    # (+ the change of the rod's and piston's kinetic energy: zero over a periodic cycle)
    e["mechanism_residual"] = e["shaft_work"] - e["gas_work"] - e["bearing_dissipation"]
    if "suspension" in result.output_names:
        # with a moving block the mechanism also works on it: F·v + M·ω (block axes);
        # the stator receives -T_em about z
        v = np.column_stack([col(f"suspension.block.velocity.{a}") for a in "xyz"]
                            + [col(f"suspension.block.angular_velocity.{a}") for a in "xyz"])
        W = np.column_stack([col(f"compressor.block.force.{a}") for a in "xyz"]
                            + [col(f"compressor.block.moment.{a}") for a in "xyz"])
        e["block_work_by_mechanism"] = float(np.sum(W * v) * dt)
        e["mechanism_residual"] -= e["block_work_by_mechanism"]
        sus = Suspension(suspension_params(result.system.component("suspension")))  # the system's, not a preset
        stator = -col("motor.torque") * v[:, 5] if result.has("motor.torque") else 0.0 * v[:, 5]
        e["stator_work"] = float(np.sum(stator) * dt)
        e["suspension_reference_load_work"] = float(-np.sum(v @ sus.q_ref) * dt)
        e["suspension_dissipation"] = float(np.sum(np.einsum("ki,ij,kj->k", v, sus.C, v)) * dt)

        def mech_energy(tq):
            q = np.array([np.interp(tq, result.time, result.series(f"suspension.block.{n}.{a}"))
                          for n in ("displacement", "rotation") for a in "xyz"])
            w = np.array([np.interp(tq, result.time, result.series(f"suspension.block.{n}.{a}"))
                          for n in ("velocity", "angular_velocity") for a in "xyz"])
            return 0.5 * w @ sus.M @ w + 0.5 * q @ sus.K @ q

        e["suspension_energy_change"] = float(mech_energy(tt[0] + dt * len(tt)) - mech_energy(tt[0]))
        # block: work in = energy change + damping
        e["suspension_residual"] = (e["block_work_by_mechanism"] + e["stator_work"]
                                    + e["suspension_reference_load_work"] - e["suspension_dissipation"]
                                    - e["suspension_energy_change"])
    if result.has("motor.power"):
        e["electrical_input"] = float(np.sum(col("motor.power")) * dt)
        J = result.system.component("motor").parameters.get("inertia")
        w = col("motor.speed")
        w_end = float(np.interp(tt[0] + dt * len(tt), result.time, result.series("motor.speed")))
        e["rotor_kinetic_change"] = 0.5 * float(J) * (w_end ** 2 - w[0] ** 2) if J else 0.0
        if result.has("motor.loss"):
            # electrical input = shaft work + motor losses (+ the rotor's kinetic energy change)
            e["motor_losses"] = float(np.sum(col("motor.loss")) * dt)
            e["motor_residual"] = (e["electrical_input"] - e["shaft_work"] - e["motor_losses"]
                                   - e["rotor_kinetic_change"])
    return e


def coupling_summary(result: CosimResult, t_from: float) -> dict:
    """Per power pair: energy through it and the summed residual since ``t_from``, and
    the largest per-step residual over the run."""
    out = {}
    sel = result.time > t_from
    for name, r in result.residual.items():
        E = float(np.sum(result.energy[name][sel]))
        R = float(np.sum(r[sel]))
        out[name] = {"energy_J": E, "residual_J": R,
                     "residual_rel": abs(R) / max(abs(E), 1e-300) if E else None,
                     "residual_abs_sum_J": float(np.sum(np.abs(r[sel]))),
                     "max_step_residual_J": float(np.max(np.abs(r))) if r.size else 0.0}
    return out


def compare(cosim: dict, reference: dict) -> dict:
    """Relative error of every figure of ``cosim`` against ``reference`` (same keys)."""
    out = {}
    for key, ref in reference.items():
        val = cosim.get(key)
        if isinstance(ref, dict) and isinstance(val, dict):
            sub = compare(val, ref)
            if sub:
                out[key] = sub
        elif (isinstance(ref, list) and isinstance(val, list) and len(ref) == len(val)
              and all(isinstance(x, (int, float)) for x in (*ref, *val))):
            out[key] = [abs(a - b) / abs(b) if b else None for a, b in zip(val, ref)]
        elif isinstance(ref, (int, float)) and isinstance(val, (int, float)) and not isinstance(ref, bool):
            out[key] = abs(val - ref) / abs(ref) if ref else None
    return out
