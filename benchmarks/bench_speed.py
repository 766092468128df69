"""Speed of the flexible model: the issue-6 figures in one run.

    python benchmarks/bench_speed.py            # everything (~3 min)
    python benchmarks/bench_speed.py --quick    # skips the 100 s memory run and RK45

Prints, on this machine:
  * library (compiled and numpy backends): wall time per simulated second, flexible,
    speed-driven, 1e-3 s communication steps, with the summary error against a tight run;
  * the periodic solver (library: trajectory() and advance() loops, both starts; the FMU
    at 1e-3 s steps), the orbit's own cost, and its cost against simulated time;
  * the FMU through fmpy: internal cycle at 1e-3 s steps, pressure through the input port
    (with its rate) at 1e-4 s steps; instantiation time; per-step overhead above the library;
  * the pinned model: one cycle on a 1-degree grid;
  * baselines: the same right-hand side (compiled) integrated by scipy's RK45, Radau, BDF;
  * cost against simulated time (0.5, 1, 2 s) and peak memory of a streamed 10 s vs 100 s run.
"""

from __future__ import annotations

import argparse
import gc
import math
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "fmu_src")]

from compressor_dynamics import gas, kernels, parameters, pinned, steady  # noqa: E402
from compressor_dynamics.simulation import OUTPUT_NAMES, Inputs, Simulator  # noqa: E402

P = parameters.preset()
OMEGA = P.speed
T_REV = 2 * math.pi / OMEGA
CYCLE = gas.IdealCycle(P)


def last_cycle_summary(rows, h):
    n = int(round(T_REV / h))
    return steady.summarize(np.array(rows[-n:]), "flexible")


def max_rel(a, b):
    keys = [("rms_load_N", k) for k in parameters.BEARINGS] + [("max_load_N", k) for k in parameters.BEARINGS]
    return max(abs(a[g][k] / b[g][k] - 1) for g, k in keys)


def library_run(seconds, h, backend="numba", rtol=1e-6, atol=1e-4, outputs=True, solver="radau", start="quasi-static",
                trajectory=False, warm=True):
    """Wall time of ``seconds`` simulated in steps of ``h`` (outputs after each step).

    ``warm``: compile/load the kernels (and, for the periodic solver, nothing else: the
    simulator is fresh, so the periodic orbit is computed inside the timing)."""
    if warm:
        w = Simulator(P, "flexible", "speed", CYCLE, backend=backend, rtol=rtol, atol=atol, solver=solver)
        wi = Inputs(speed=OMEGA)
        w.trajectory(w.initial_state(wi, start=start), [h, 2 * h], wi)
    inp = Inputs(speed=OMEGA)
    n = int(round(seconds / h))
    rows = []
    t0 = time.perf_counter()
    sim = Simulator(P, "flexible", "speed", CYCLE, backend=backend, rtol=rtol, atol=atol, solver=solver)
    st = sim.initial_state(inp, start=start)
    if trajectory:
        st, out = sim.trajectory(st, h * np.arange(1, n + 1), inp)
        rows = list(out)
    else:
        for k in range(1, n + 1):
            st = sim.advance(st, k * h, inp)
            if outputs:
                rows.append(sim.outputs(st, inp))
    return time.perf_counter() - t0, rows, st


def fmu_instance(fmu, **start):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    t0 = time.perf_counter()
    where = extract(str(fmu))  # (fmpy leaves its extractions: removed after freeInstance)
    inst = FMU2Slave(guid=md.guid, unzipDirectory=where, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    inst.extracted = where
    inst.instantiate()
    inst.setupExperiment(startTime=0.0)
    inst.enterInitializationMode()
    for name, value in start.items():
        (inst.setString if isinstance(value, str) else inst.setInteger if isinstance(value, int) else inst.setReal)([vr[name]], [value])
    inst.exitInitializationMode()
    return inst, vr, time.perf_counter() - t0


def fmu_run(fmu, seconds, h, port, io="arrays", pressure_scale=1.0, **start):
    """Wall time of ``seconds`` through the FMU in fmpy: fmi2SetReal(pressure, rate) (``port``)
    + fmi2DoStep + fmi2GetReal(all outputs) per step of ``h``. ``io``: ``arrays`` through
    preallocated ctypes arrays (harness.fmu.RealIO), the outputs read into the rows of one
    array (a lean master's storage: a list of 48 floats kept per step costs ~2 us, most of
    it allocating them), ``fmpy`` through fmpy's setReal/getReal (which build the arrays on
    every call; the lists kept). The input values are computed before the timing (the
    source's cost is not the FMU's); ``pressure_scale`` multiplies them (an input off the
    linear response's reference cycle)."""
    from compressor_dynamics_harness.fmu import RealIO

    n = int(round(seconds / h))
    phi = OMEGA * h * np.arange(n + 1)  # (constant speed)
    pr = pressure_scale * CYCLE.pressure(phi)
    if port:  # the input's value at the start time, as a master sets it before exitInitializationMode
        start = {"pressure": float(pr[0]), **start}
    inst, vr, t_init = fmu_instance(fmu, pressure_source="input" if port else "cycle", speed=OMEGA, **start)
    out_vrs = [vr[n] for n in OUTPUT_NAMES]
    in_vrs = [vr["pressure"], vr["pressure_rate"]]
    feed = np.stack([pr[:-1], np.diff(pr) / h], axis=1).tolist()
    if io == "arrays":  # a lean master: the outputs straight into its array (fmi2GetReal into a row)
        out_io, in_io = RealIO(inst, out_vrs), RealIO(inst, in_vrs)
        put = in_io.set
        store = np.empty((n, len(out_vrs)))
        views = out_io.row_views(store)
        rows = store

        def get_row(k):
            out_io.get_into(views[k])
    else:  # fmpy's wrappers: a list of floats per step, kept
        rows = []

        def get_row(k):
            rows.append(inst.getReal(out_vrs))

        def put(values):
            inst.setReal(in_vrs, values)
    # the heap collected before the timing: the 10^4 input lists built above made the collector
    # walk the whole process during the run (a full collection: 35-50 ms here), work of this
    # benchmark's own preparation; the FMU's step leaves no objects behind (tests/_lane_facade_checks.py)
    gc.collect()
    t0 = time.perf_counter()
    for k in range(n):
        if k == n // 2:
            t_half = time.perf_counter()
        if port:
            put(feed[k])
        inst.doStep(k * h, h)
        get_row(k)
    t1 = time.perf_counter()
    inst.terminate()
    inst.freeInstance()
    shutil.rmtree(inst.extracted, ignore_errors=True)
    fmu_run.second_half_per_step = (t1 - t_half) / (n - n // 2)  # the steady cost, once-only costs excluded
    return t1 - t0, rows, t_init


def simulate_fmu_run(fmu, seconds, h):
    """Wall time of fmpy.simulate_fmu over ``seconds`` with the pressure input from a signal
    table (every input of the table set at every step, fmpy's way) at output_interval ``h``
    (its communication step), the periodic solver."""
    from fmpy import simulate_fmu

    n = int(round(seconds / h))
    t = h * np.arange(n + 1)
    pr = CYCLE.pressure(OMEGA * t)
    sig = np.zeros(n + 1, dtype=[("time", float), ("speed", float), ("pressure", float), ("pressure_rate", float)])
    sig["time"], sig["speed"], sig["pressure"] = t, OMEGA, pr
    sig["pressure_rate"][:-1] = np.diff(pr) / h
    import contextlib
    import io

    t0 = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()):  # (fmpy prints a warning per input not in the table)
        simulate_fmu(str(fmu), start_time=0.0, stop_time=seconds, output_interval=h, input=sig,
                     start_values={"pressure_source": "input", "solver.method": "periodic"},
                     output=["bearing.primary.force.x", "shaft.torque"])
    return time.perf_counter() - t0


def scipy_baseline(method, seconds):
    """The compiled right-hand side, integrated by scipy.integrate.solve_ivp."""
    from scipy.integrate import solve_ivp

    sim = Simulator(P, "flexible", "speed", CYCLE, backend="numba")
    inp = Inputs(speed=OMEGA)
    st = sim.advance(sim.initial_state(inp), 1e-4, inp)
    md = sim._model_data(inp, 0.0)
    out = np.empty(22)

    def f(t, y):
        kernels.flex_rhs(t, y, md, out)
        return out.copy()

    J = np.empty((22, 22))

    def jac(t, y):
        f0 = f(t, y)
        kernels.hybrid_jacobian(t, y, f0, md, sim.integrator.atol, J)
        return J.copy()

    kw = dict(rtol=1e-6, atol=sim.integrator.atol)
    if method != "RK45":
        kw["jac"] = jac
    t0 = time.perf_counter()
    sol = solve_ivp(f, (0.0, seconds), st.y.copy(), method=method, **kw)
    return time.perf_counter() - t0, sol


def memory_run(seconds, solver="radau"):
    """Peak RSS [MB] of a child process that runs `seconds` and streams outputs to disk."""
    code = f"""
import sys, resource, tempfile, csv
sys.path[:0] = [{str(REPO)!r}, {str(REPO / 'fmu_src')!r}]
from compressor_dynamics import gas, parameters
from compressor_dynamics.simulation import Inputs, Simulator
p = parameters.preset(); sim = Simulator(p, 'flexible', 'speed', gas.IdealCycle(p), solver={solver!r}); inp = Inputs(speed=p.speed)
st = sim.initial_state(inp)
with tempfile.TemporaryFile('w') as fh:
    w = csv.writer(fh)
    for k in range(1, int(round({seconds} / 1e-3)) + 1):
        st = sim.advance(st, k * 1e-3, inp)
        w.writerow(sim.outputs(st, inp).tolist())
try:  # the peak RSS of this process's own memory (VmHWM starts afresh at exec; ru_maxrss
    # carries the forking parent's peak over, which made a large benchmark process look like
    # a large child)
    print(next(int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM')) / 1024)
except (OSError, StopIteration):
    print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
"""
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(r.stdout.strip()), time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the 100 s memory run and RK45")
    args = ap.parse_args(argv)
    print(f"flexible model, speed-driven, {OMEGA * 60 / 2 / math.pi:.0f} rpm, ideal cycle; 1 s simulated = {1 / T_REV:.1f} revolutions")

    # Reference summaries: tight tolerances, the same sampling.
    _, ref_rows, _ = library_run(1.0, 1e-3 / 4, rtol=1e-8, atol=1e-6)
    ref = last_cycle_summary(ref_rows[3::4], 1e-3)  # the same sample times as the 1e-3 s runs

    wall, rows, st = library_run(1.0, 1e-3)
    c = st.stepper.counters
    err = max_rel(last_cycle_summary(rows, 1e-3), ref)
    print(f"library, numba,  1e-3 s steps + outputs: {wall:7.3f} s per simulated s "
          f"(target <= 0.02); summaries vs tight run {err * 100:.3f} %; {c.nstep} steps, {c.nfev} rhs, {c.njev} Jacobians")
    wall_np, _, _ = library_run(0.05, 1e-3, backend="numpy", outputs=False)
    print(f"library, numpy,  1e-3 s steps:           {wall_np / 0.05:7.3f} s per simulated s (the reference path)")
    for loose in ((1e-5, 1e-3),):
        wall_l, rows_l, st_l = library_run(1.0, 1e-3, rtol=loose[0], atol=loose[1])
        err_l = max_rel(last_cycle_summary(rows_l, 1e-3), ref)
        print(f"library, numba, rtol {loose[0]:g} atol {loose[1]:g}: {wall_l:7.3f} s per simulated s; summaries vs tight run {err_l * 100:.3f} %")
    for secs in (0.5, 2.0):
        w, _, _ = library_run(secs, 1e-3, outputs=False)
        print(f"  cost for {secs:g} s simulated: {w:6.3f} s  ({w / secs:.3f} s per simulated s)")

    print("periodic solver (solver='periodic', n_grid 48): fresh simulator each run, the orbit's computation included; "
          "best of 3 (these runs are short enough for other load on the machine to dominate a single one)")
    for start in ("quasi-static", "periodic"):
        for traj in (True, False):
            w, rows_s, st_s = min((library_run(1.0, 1e-3, solver="periodic", start=start, trajectory=traj)
                                   for _ in range(3)), key=lambda r: r[0])
            err_s = max_rel(last_cycle_summary(rows_s, 1e-3), ref)
            c = st_s.stepper.counters
            how = "trajectory()        " if traj else "advance() + outputs()"
            print(f"  library, {start:12s} start, {how}: {w:7.4f} s per simulated s (target <= 0.02); "
                  f"summaries vs tight run {err_s * 100:.4f} %; {c['grid_steps']} grid steps, {c['newton_steps']} Newton steps, {c['rhs_calls']} rhs")
    sim_o = Simulator(P, "flexible", "speed", CYCLE, solver="periodic")
    t0 = time.perf_counter()
    orb = sim_o.orbit(OMEGA)
    print(f"  the periodic orbit alone: {(time.perf_counter() - t0) * 1e3:.1f} ms ({orb.n} grid steps, {orb.iterations} Newton iterations)")
    for secs in (0.5, 2.0, 10.0, 20.0):
        w, _, _ = library_run(secs, 1e-3, solver="periodic", trajectory=True)
        print(f"  cost for {secs:g} s simulated (trajectory, quasi-static start): {w:6.3f} s  ({w / secs:.4f} s per simulated s)")

    from compressor_dynamics_harness.build import build_one

    fmu = build_one("CompressorDynamics", tempfile.mkdtemp(prefix="bench_speed_"))
    print("FMU through fmpy: getReal/setReal through preallocated ctypes arrays (harness.fmu.RealIO) unless "
          "marked 'fmpy wrappers' (fmpy's getReal/setReal build the arrays on every call)")
    wall_f, rows_f, t_init = fmu_run(fmu, 1.0, 1e-3, port=False, **{"solver.method": "radau"})  # (the default is auto)
    err_f = max_rel(last_cycle_summary(rows_f, 1e-3), ref)
    print(f"FMU, internal cycle, 1e-3 s steps, adaptive Radau: {wall_f:7.3f} s per simulated s (target <= 0.05); "
          f"summaries vs tight run {err_f * 100:.3f} %")
    for start in ("quasi-static", "periodic"):
        for io in ("arrays", "fmpy"):
            wall_g, rows_g, init_g = min((fmu_run(fmu, 1.0, 1e-3, port=False, io=io, **{"solver.method": "periodic",
                                                                                      "initial_state": start})
                                          for _ in range(3)), key=lambda r: r[0])
            err_g = max_rel(last_cycle_summary(rows_g, 1e-3), ref)
            print(f"FMU, internal cycle, 1e-3 s steps, periodic solver, {start} start{', fmpy wrappers' if io == 'fmpy' else ''}: "
                  f"{wall_g:7.4f} s per simulated s (target <= 0.05; {wall_g + init_g:.4f} s with instantiation + "
                  f"initialisation); summaries vs tight run {err_g * 100:.4f} %")
    w_lib3 = min(library_run(1.0, 1e-3, solver="periodic", start="periodic")[0] for _ in range(3))
    w_fmu3 = min(fmu_run(fmu, 1.0, 1e-3, port=False, **{"solver.method": "periodic", "initial_state": "periodic"})[0]
                 for _ in range(3))
    print(f"  per-step cost of the FMU above the library (periodic solver, 1e-3 s, doStep + getReal): "
          f"{(w_fmu3 - w_lib3) / 1000 * 1e6:.1f} us")
    wall_p, rows_p, _ = fmu_run(fmu, 1.0, 1e-4, port=True, **{"solver.method": "radau"})
    _, rl4, _ = library_run(1.0, 1e-4)
    ref4 = last_cycle_summary(rl4, 1e-4)
    err_p = max_rel(last_cycle_summary(rows_p, 1e-4), ref4)
    print(f"FMU, pressure input + rate, 1e-4 s, adaptive Radau: {wall_p:7.3f} s per simulated s (target <= 0.2); "
          f"vs the library with the internal cycle {err_p * 100:.3f} % (the input's first-order hold of the cycle's kinks)")
    ref_p = last_cycle_summary(rows_p, 1e-4)
    for io in ("arrays", "fmpy"):
        runs = []
        for _ in range(3):
            runs.append(fmu_run(fmu, 1.0, 1e-4, port=True, io=io, **{"solver.method": "periodic"}) +
                        (fmu_run.second_half_per_step,))
        wall_q, rows_q, _, half_q = min(runs, key=lambda r: r[0])
        err_q = max_rel(last_cycle_summary(rows_q, 1e-4), ref_p)
        print(f"FMU, pressure input + rate, 1e-4 s, periodic solver (linear response around the ideal cycle's "
              f"orbit, checked){', fmpy wrappers' if io == 'fmpy' else ''}: "
              f"{wall_q:7.3f} s per simulated s (target <= 0.2; the second half {half_q * 1e6:.1f} us per step, "
              f"the once-only costs excluded); summaries vs the adaptive Radau fed the same input {err_q * 100:.4f} %")
    # an input 20 % above the reference cycle: more checks fail, those steps are exact
    _, rl12, _ = fmu_run(fmu, 1.0, 1e-4, port=True, pressure_scale=1.2, **{"solver.method": "radau"})
    wall_12, rows_12, _ = min((fmu_run(fmu, 1.0, 1e-4, port=True, pressure_scale=1.2, **{"solver.method": "periodic"})
                               for _ in range(3)), key=lambda r: r[0])
    err_12 = max_rel(last_cycle_summary(rows_12, 1e-4), last_cycle_summary(rl12, 1e-4))
    print(f"FMU, pressure input 1.2 x the ideal cycle, 1e-4 s, periodic solver: {wall_12:7.3f} s per simulated s; "
          f"summaries vs the adaptive Radau fed the same input {err_12 * 100:.4f} %")
    wall_s = min(simulate_fmu_run(fmu, 1.0, 1e-4) for _ in range(3))
    print(f"the same through fmpy's simulate_fmu (an input signal table: speed, pressure, rate; two outputs "
          f"recorded; instantiation included): {wall_s:7.3f} s per simulated s")
    print(f"FMU instantiation + initialisation: {t_init:.3f} s (target <= 0.5); per-step overhead: "
          f"benchmarks/bench_fmu_overhead.py")

    phi = np.radians(np.arange(360.0))
    pr = CYCLE.pressure(phi)
    pinned.solve_pinned(P, phi, pr)
    t0 = time.perf_counter()
    for _ in range(200):
        pinned.solve_pinned(P, phi, pr)
    print(f"pinned model, one cycle on a 1-degree grid: {(time.perf_counter() - t0) / 200 * 1e3:.3f} ms (target <= 1)")

    seconds = 0.02
    own, _, _ = library_run(seconds, seconds, outputs=False)
    print(f"baselines over {seconds} s simulated (same compiled rhs; solve_ivp rtol 1e-6): this stepper {own:.3f} s")
    for method in (("Radau", "BDF") if args.quick else ("Radau", "BDF", "RK45")):
        w, sol = scipy_baseline(method, seconds)
        print(f"  scipy {method:5s}: {w:7.3f} s, {sol.t.size - 1} steps ({(sol.t.size - 1) * T_REV / seconds:.0f} per revolution), "
              f"{w / own:.1f}x this stepper, status {sol.status}")
    memory_run(0.01, "periodic")  # a child that compiles whatever kernel is not cached yet (~300 MB while compiling)
    for secs in (10.0, 100.0):
        mb, w = memory_run(secs, "periodic")
        print(f"streamed run of {secs:g} s simulated, periodic solver: peak RSS {mb:.0f} MB, {w:.1f} s wall (process included)")
    if not args.quick:
        for secs in (10.0, 100.0):
            mb, w = memory_run(secs)
            print(f"streamed run of {secs:g} s simulated: peak RSS {mb:.0f} MB, {w:.1f} s wall")
    return 0


if __name__ == "__main__":
    sys.exit(main())
