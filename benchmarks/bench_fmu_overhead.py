"""Per-step cost of the CompressorDynamics FMU above the physics.

Measures one communication step as an importer does it -- fmi2SetReal(speed, pressure)
+ fmi2DoStep + fmi2GetReal(all outputs) through fmpy -- against calling
Simulator.advance + Simulator.outputs directly, and prints microseconds per step (best of
--repeat runs: the machine's speed varies with other load). Two ways through fmpy: its
setReal/getReal wrappers (which build the ctypes arrays on every call) and fmpy's FMI
functions with preallocated arrays (harness.run.RealIO, what the harness does and what a
compiled importer pays); and the same for a trivial FMU (the importer's floor). Models: ``periodic`` (default:
the flexible model with the periodic solver, ~14 us of physics per step, the steadiest
reference), ``pinned`` (the pressure through the input port; its numpy physics costs
~400 us per step and varies by +-100 us, which buries the overhead), ``flexible`` (Radau).

    PYTHONPATH=fmu_src:. python benchmarks/bench_fmu_overhead.py [--steps N] [--model periodic|pinned|flexible]
"""
from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "fmu_src")]

from compressor_dynamics import gas, parameters, simulation  # noqa: E402
from compressor_dynamics_harness.build import build_one  # noqa: E402


def _setup(model, omega, cycle):
    """(Simulator keywords, initial_state keywords, FMU start values, inputs per step(t))."""
    if model == "periodic":
        sim_kw = dict(model="flexible", pressure=cycle, solver="periodic")
        return sim_kw, {"start": "periodic"}, {"pressure_source": "cycle", "solver.method": "periodic",
                                                "initial_state": "periodic"}, None
    return dict(model=model, pressure=None), {}, {"model": model}, cycle.pressure


def bench_direct(model, n, h, omega, cycle):
    sim_kw, start_kw, _, pressure = _setup(model, omega, cycle)
    sim = simulation.Simulator(parameters.preset("kurka2012"), **sim_kw)
    inputs = simulation.Inputs(speed=omega, pressure=None if pressure is None else pressure(0.0))
    state = sim.initial_state(inputs, **start_kw)
    t = 0.0
    start = time.perf_counter()
    for k in range(n):
        if pressure is not None:
            inputs = simulation.Inputs(speed=omega, pressure=pressure(omega * t))
        state = sim.advance(state, t + h, inputs)
        out = sim.outputs(state, inputs)
        t += h
    return (time.perf_counter() - start) / n * 1e6, out


def _instance(fmu, name):
    """An fmpy FMU2Slave of ``fmu`` in initialization mode, and its value references by name."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    inst = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                     modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    inst.instantiate()
    inst.setupExperiment(startTime=0.0)
    inst.enterInitializationMode()
    return inst, vr


def _io(inst, in_vrs, out_vrs, io):
    """(set(values), get()) of fmi2SetReal/fmi2GetReal: fmpy's wrappers or preallocated arrays."""
    if io == "arrays":
        from compressor_dynamics_harness.run import RealIO

        i, o = RealIO(inst, in_vrs), RealIO(inst, out_vrs)
        return i.set, o.get
    return (lambda values: inst.setReal(in_vrs, values)), (lambda: inst.getReal(out_vrs))


def bench_fmpy(fmu, model, n, h, omega, cycle, io):
    _, _, start, pressure = _setup(model, omega, cycle)
    inst, vr = _instance(fmu, "bench")
    inst.setString([vr[k] for k in start], list(start.values()))
    inst.setReal([vr["speed"]], [omega])
    if pressure is not None:
        inst.setReal([vr["pressure"]], [pressure(0.0)])
    inst.exitInitializationMode()
    in_vrs = [vr["speed"], vr["pressure"]] if pressure is not None else [vr["speed"]]
    put, get = _io(inst, in_vrs, [vr[n] for n in simulation.OUTPUT_NAMES], io)
    feed = [[omega, pressure(omega * k * h)] if pressure is not None else [omega] for k in range(n)]
    t = 0.0
    start_t = time.perf_counter()
    for k in range(n):
        put(feed[k])
        inst.doStep(t, h)
        out = get()
        t += h
    elapsed = (time.perf_counter() - start_t) / n * 1e6
    inst.terminate()
    inst.freeInstance()
    return elapsed, out


def bench_floor(n, h, io):
    """The importer's floor: the trivial ToyOscillator FMU (same facade base) driven the same
    way, fmi2SetReal(2 inputs) + fmi2DoStep + fmi2GetReal(48 values) -- what fmpy, pythonfmu
    and the facade cost with no physics to speak of."""
    from compressor_dynamics_harness.fmu_build import build_fmu

    fmu = build_fmu(REPO / "fmu_src" / "ToyOscillator.py", Path(tempfile.mkdtemp(prefix="bench_toy_")), [], ["numpy"])
    inst, vr = _instance(fmu, "toy")
    inst.exitInitializationMode()
    put, get = _io(inst, [vr["F"], vr["F"]], [vr["x"], vr["v"]] * 24, io)
    t = 0.0
    start = time.perf_counter()
    for k in range(n):
        put([0.0, 0.0])
        inst.doStep(t, h)
        get()
        t += h
    elapsed = (time.perf_counter() - start) / n * 1e6
    inst.terminate()
    inst.freeInstance()
    return elapsed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=5, help="runs of each measurement; the best is reported")
    ap.add_argument("--model", default="periodic", choices=("periodic", "pinned", "flexible"))
    ap.add_argument("--out-dir", type=Path, default=None, help="FMU build folder (default: a temp dir)")
    args = ap.parse_args(argv)
    h, omega = 1e-4, 3261 * 2 * math.pi / 60
    cycle = gas.IdealCycle(parameters.preset("kurka2012"))
    out_dir = args.out_dir or Path(tempfile.mkdtemp(prefix="bench_fmu_"))
    fmu = build_one("CompressorDynamics", out_dir)
    bench_direct(args.model, 20, h, omega, cycle)  # load the kernels
    direct, ref = min(bench_direct(args.model, args.steps, h, omega, cycle) for _ in range(args.repeat))
    print(f"model {args.model}, {args.steps} steps of {h:g} s, {len(simulation.OUTPUT_NAMES)} outputs, best of {args.repeat}")
    print(f"direct Simulator.advance + outputs:          {direct:9.1f} us/step")
    for io, how in (("arrays", "preallocated arrays"), ("fmpy", "fmpy's wrappers")):
        via_fmu, got = min(bench_fmpy(fmu, args.model, args.steps, h, omega, cycle, io) for _ in range(args.repeat))
        same = max(abs(a - b) for a, b in zip(ref, got)) <= 1e-9 * max(1.0, max(abs(a) for a in ref))
        floor = min(bench_floor(args.steps, h, io) for _ in range(args.repeat))
        print(f"{how}: setReal + doStep + getReal (all outputs): {via_fmu:7.1f} us/step; above the library "
              f"{via_fmu - direct:6.1f} us/step (target <= 20); same final outputs: {same}; "
              f"trivial ToyOscillator FMU, same calls: {floor:6.1f} us/step")
    return 0


if __name__ == "__main__":
    sys.exit(main())
