"""PNG plots of a ``compressor-fmu run`` (matplotlib, Agg): counterparts of the paper's figures.

Every plot is drawn from the last revolution of each model (:class:`harness.run.ModelRun`)
and has a fixed pixel size (:data:`PLOT_SIZES`, width x height); engineering units at the
edge only (kPa, cm³, µm, mrad, degrees).

=====================  =================================================================
file                   content (paper figure)
=====================  =================================================================
pressure.png           cylinder pressure vs crank angle, and the p-V diagram (Fig. 6a-b)
torque.png             driving torque vs crank angle, pinned and flexible (Fig. 6c)
polar_pinned.png       force locus of each bearing, x-y plane (Fig. 7)
polar_flexible.png     force locus: journals x-y, piston supports y-z (Fig. 8)
orbits.png             journal-centre orbits with the clearance circle, µm (Figs. 9-10)
piston_motion.png      piston secondary motion: lateral y displacement and tilt (Fig. 9)
films.png              journals' minimum film thickness and friction power vs crank angle
=====================  =================================================================
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from compressor_dynamics.parameters import BEARINGS, JOURNALS
from compressor_dynamics.simulation import OUT

from .results import atomic_write

DPI = 100
PLOT_SIZES = {
    "pressure.png": (1200, 500),
    "torque.png": (1000, 550),
    "polar_pinned.png": (1350, 900),
    "polar_flexible.png": (1350, 900),
    "orbits.png": (1350, 900),
    "piston_motion.png": (1000, 750),
    "films.png": (1100, 750),
}
JOURNAL_COLORS = {"primary": "tab:blue", "secondary": "tab:green", "eccentric": "tab:purple"}
COLORS = {"pinned": "tab:blue", "flexible": "tab:red"}
TITLES = {"primary": "Primary bearing", "secondary": "Secondary bearing", "eccentric": "Eccentric bearing",
          "piston_skirt": "Piston skirt", "piston_top": "Piston top"}


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 11, "axes.titlesize": 12, "axes.grid": True,
                         "grid.alpha": 0.35, "legend.fontsize": 10})
    return plt


def _figure(plt, name, **kw):
    w, h = PLOT_SIZES[name]
    return plt.figure(figsize=(w / DPI, h / DPI), dpi=DPI, layout="constrained", **kw)


def _save(fig, out_dir: Path, name: str) -> Path:
    path = atomic_write(Path(out_dir) / name, lambda tmp: fig.savefig(tmp, dpi=DPI, format="png"))
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def _cycle(run):
    """(crank angle [deg] in [0, 360), outputs) of the last cycle, sorted by angle."""
    y = run.last_outputs
    deg = np.degrees(y[:, OUT["crank.angle"]]) % 360.0
    order = np.argsort(deg, kind="stable")
    return deg[order], y[order]


def _closed(a):
    return np.concatenate([a, a[:1]])


def _deg_axis(ax):
    ax.set_xlim(0, 360)
    ax.set_xticks(range(0, 361, 60))
    ax.set_xlabel("crank angle φ [deg] from the cylinder axis (≈ top dead centre; offset piston: TDC at asin(Δy/(L+e)))")


def plot_pressure(out_dir, runs) -> Path:
    plt = _plt()
    run = runs.get("flexible") or runs.get("pinned")
    deg, y = _cycle(run)
    p = y[:, OUT["cylinder.pressure"]] / 1e3
    V = y[:, OUT["cylinder.volume"]] * 1e6
    fig = _figure(plt, "pressure.png")
    a1, a2 = fig.subplots(1, 2)
    a1.plot(deg, p, color="k")
    _deg_axis(a1)
    a1.set_ylabel("cylinder pressure p [kPa, absolute]")
    a1.set_title("Gas pressure vs crank angle")
    a2.plot(_closed(V), _closed(p), color="k")
    a2.set_xlabel("cylinder volume V [cm³]")
    a2.set_ylabel("cylinder pressure p [kPa, absolute]")
    a2.set_title("p–V diagram")
    fig.suptitle(f"Cylinder gas pressure at {run.rpm:.0f} rpm")
    return _save(fig, out_dir, "pressure.png")


def plot_torque(out_dir, runs) -> Path:
    plt = _plt()
    fig = _figure(plt, "torque.png")
    ax = fig.subplots()
    for m, run in runs.items():
        deg, y = _cycle(run)
        tau = y[:, OUT["shaft.torque"]]
        ls = "-" if m == "pinned" else "--"
        ax.plot(deg, tau, ls, color=COLORS[m], label=f"{m} (mean {tau.mean():.3f} N·m)")
    ax.axhline(0.0, color="0.4", lw=0.8)
    _deg_axis(ax)
    ax.set_ylabel("driving torque τ [N·m]")
    rpm = next(iter(runs.values())).rpm
    ax.set_title(f"Torque for constant speed, {rpm:.0f} rpm ({next(iter(runs.values())).drive} drive)")
    ax.legend(loc="upper left")
    return _save(fig, out_dir, "torque.png")


def _five_axes(fig):
    axes = fig.subplots(2, 3)
    axes = list(axes.ravel())
    return axes[:5], axes[5]


ANGLE_MARKS = ((0, "^", "φ = 0° (≈ TDC)"), (90, "s", "φ = 90°"), (180, "o", "φ = 180° (≈ BDC)"), (270, "D", "φ = 270°"))


def _mark_angles(ax, deg, u, v):
    """Markers (no text: they would overlap) at 0, 90, 180, 270 deg of crank angle."""
    for target, marker, label in ANGLE_MARKS:
        i = int(np.argmin(np.abs((deg - target + 180) % 360 - 180)))
        ax.plot(u[i], v[i], marker, ms=6, color="k", mfc="w" if target in (90, 270) else "k",
                zorder=5, label=label)


def _angle_legend(spare, handles_from):
    handles, labels = handles_from.get_legend_handles_labels()
    keep = [(h, lab) for h, lab in zip(handles, labels) if lab.startswith(("φ", "orbit", "clearance", "minimum"))]
    spare.legend([h for h, _ in keep], [lab for _, lab in keep], loc="lower left", fontsize=10,
                 frameon=False)


def plot_polar(out_dir, run) -> Path:
    """Force vector locus of each bearing (the force of the bearing on its journal)."""
    plt = _plt()
    name = f"polar_{run.model}.png"
    fig = _figure(plt, name)
    axes, spare = _five_axes(fig)
    deg, y = _cycle(run)
    for ax, b in zip(axes, BEARINGS):
        i = OUT[f"bearing.{b}.force.x"]
        if b in JOURNALS or run.model == "pinned":
            u, v, lu, lv = y[:, i], y[:, i + 1], "Fx", "Fy"
        else:
            u, v, lu, lv = y[:, i + 1], y[:, i + 2], "Fy", "Fz"
        ax.plot(_closed(u), _closed(v), color=COLORS[run.model], lw=1.5, label="force locus")
        _mark_angles(ax, deg, u, v)
        ax.plot(0, 0, "+", color="k", ms=10)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(f"{lu} [N]")
        ax.set_ylabel(f"{lv} [N]")
        rms = run.summary["rms_load_N"][b]
        ax.set_title(f"{TITLES[b]} (RMS {rms:.1f} N)")
        ax.locator_params(nbins=5)
    spare.axis("off")
    plane = ("x–y plane; the piston supports\ncarry no x force" if run.model == "pinned"
             else "journals x–y, piston supports y–z")
    spare.text(0.02, 0.95,
               f"{run.model.capitalize()} model, {run.rpm:.0f} rpm\n"
               f"Locus of the force of each bearing\non its journal over one revolution\n({plane});\n"
               "+: origin (zero force).\nRMS as Table 3: |F| in x–y for\njournals, |Fy| for piston supports.",
               va="top", fontsize=11, transform=spare.transAxes)
    _angle_legend(spare, axes[0])
    fig.suptitle(f"Bearing loads, {run.model} model (paper Fig. {7 if run.model == 'pinned' else 8})")
    return _save(fig, out_dir, name)


def plot_orbits(out_dir, run, params: dict) -> Path:
    plt = _plt()
    fig = _figure(plt, "orbits.png")
    axes, spare = _five_axes(fig)
    deg, y = _cycle(run)
    for ax, b in zip(axes, BEARINGS):
        a = "x" if b in JOURNALS else "y"
        i = OUT[f"bearing.{b}.orbit.{a}"]
        u, v = y[:, i] * 1e6, y[:, i + 1] * 1e6
        c = params.get(f"bearing.{b}.clearance")
        if c:
            th = np.linspace(0, 2 * np.pi, 241)
            ax.plot(c * 1e6 * np.cos(th), c * 1e6 * np.sin(th), "--", color="0.45", lw=1.0,
                    label="clearance circle")
            ax.text(0.02, 0.98, f"clearance {c * 1e6:.1f} µm", transform=ax.transAxes, va="top", fontsize=9)
        ax.plot(_closed(u), _closed(v), color=COLORS["flexible"], lw=1.5, label="orbit")
        _mark_angles(ax, deg, u, v)
        if b in JOURNALS:  # the minimum film: where the journal comes closest to its wall
            h = y[:, OUT[f"bearing.{b}.min_film"]]
            k = int(np.argmin(h))
            ax.plot(u[k], v[k], "*", ms=13, color="gold", mec="k", zorder=6, label="minimum film")
            ax.text(0.02, 0.90, f"h_min {h[k] * 1e6:.2f} µm at φ = {deg[k]:.0f}°", transform=ax.transAxes,
                    va="top", fontsize=9)
        ax.plot(0, 0, "+", color="k", ms=10)
        ax.set_aspect("equal", adjustable="datalim")
        lu, lv = ("x", "y") if b in JOURNALS else ("y", "z")
        ax.set_xlabel(f"{lu} [µm]")
        ax.set_ylabel(f"{lv} [µm]")
        e = run.summary["orbit_um"][b]["max_eccentricity_ratio"]
        ax.set_title(f"{TITLES[b]} (max ε = {e:.2f})")
    spare.axis("off")
    laws = _laws(run, params)
    spare.text(0.02, 0.95,
               f"Flexible model, {run.rpm:.0f} rpm\njournal laws: {laws}\nJournal-centre displacement from the\n"
               "bearing centre over one revolution;\ndashed: radial clearance; ★ minimum film;\n"
               "ε = |orbit| / clearance (ε > 1: the\nlinear bearing law passed the wall).",
               va="top", fontsize=11, transform=spare.transAxes)
    _angle_legend(spare, axes[0])
    fig.suptitle("Bearing orbits, flexible model (paper Figs. 9–10)")
    return _save(fig, out_dir, "orbits.png")


def _laws(run, params) -> str:
    laws = run.summary.get("bearing_law") or {b: params.get(f"bearing.{b}.law", "linear") for b in JOURNALS}
    names = set(laws.values())
    return names.pop() if len(names) == 1 else ", ".join(f"{b} {laws[b]}" for b in JOURNALS)


def plot_films(out_dir, run, params: dict) -> Path:
    """The journals' minimum film thickness h_min and friction power over one revolution."""
    plt = _plt()
    fig = _figure(plt, "films.png")
    a1, a2 = fig.subplots(2, 1, sharex=True)
    deg, y = _cycle(run)
    for b in JOURNALS:
        h = y[:, OUT[f"bearing.{b}.min_film"]] * 1e6
        P = y[:, OUT[f"bearing.{b}.friction_power"]]
        col = JOURNAL_COLORS[b]
        a1.plot(deg, h, color=col, label=f"{b} (min {h.min():.2f} µm)")
        a2.plot(deg, P, color=col, label=f"{b} (mean {P.mean():.2f} W)")
        c = params.get(f"bearing.{b}.clearance")
        if c:
            a1.axhline(c * 1e6, color=col, ls=":", lw=1)
    a1.axhline(0.0, color="0.3", lw=1.0)
    a1.set_ylabel("minimum film thickness h_min [µm]")
    a1.set_title(f"Journal films, flexible model, {run.rpm:.0f} rpm, {_laws(run, params)} law "
                 "(dotted: radial clearance; below 0: the linear law passed the wall)")
    a1.legend(loc="lower right", fontsize=9, ncols=3)
    a2.set_ylabel("friction power −(t_j ω_j + t_s ω_s) [W]")
    a2.legend(loc="upper right", fontsize=9, ncols=3)
    _deg_axis(a2)
    return _save(fig, out_dir, "films.png")


def plot_piston(out_dir, run, params: dict) -> Path:
    """Lateral (y) displacement of the piston supports and CG, and the tilt about z."""
    plt = _plt()
    fig = _figure(plt, "piston_motion.png")
    a1, a2 = fig.subplots(2, 1, sharex=True)
    deg, y = _cycle(run)
    ys = y[:, OUT["bearing.piston_skirt.orbit.y"]]
    yt = y[:, OUT["bearing.piston_top.orbit.y"]]
    xs = params.get("piston.skirt.x", -0.0042)
    xt = params.get("piston.top.x", 0.0058)
    tilt = (yt - ys) / (xt - xs)  # small rotation about +z: +x offset -> +y displacement
    ycg = ys + (0.0 - xs) * tilt
    a1.plot(deg, ys * 1e6, color="tab:green", label="skirt support")
    a1.plot(deg, yt * 1e6, color="tab:purple", label="top support")
    a1.plot(deg, ycg * 1e6, "--", color="k", label="piston CG (interpolated)")
    c = params.get("bearing.piston_skirt.clearance")
    if c:
        for s in (1, -1):
            a1.axhline(s * c * 1e6, color="0.45", ls=":", lw=1)
    a1.set_ylabel("lateral displacement y [µm]")
    a1.set_title("Piston secondary motion, flexible model (dotted: radial clearance)")
    a1.legend(loc="lower left", bbox_to_anchor=(0.0, 0.1), ncols=3, fontsize=9)
    a2.plot(deg, tilt * 1e6, color="tab:orange")
    a2.axhline(0.0, color="0.4", lw=0.8)
    a2.set_ylabel("tilt about z [µrad]")
    _deg_axis(a2)
    return _save(fig, out_dir, "piston_motion.png")


def make_plots(out_dir, runs: dict, params: dict) -> list[Path]:
    """Every plot that applies to ``runs`` ({model: ModelRun}); returns their paths.

    ``params``: FMU start values (clearances and piston support positions are read)."""
    out = [plot_pressure(out_dir, runs), plot_torque(out_dir, runs)]
    for m in ("pinned", "flexible"):
        if m in runs:
            out.append(plot_polar(out_dir, runs[m]))
    if "flexible" in runs:
        out.append(plot_orbits(out_dir, runs["flexible"], params))
        out.append(plot_piston(out_dir, runs["flexible"], params))
        out.append(plot_films(out_dir, runs["flexible"], params))
    return out
