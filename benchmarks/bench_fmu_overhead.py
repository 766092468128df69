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

Then the FMI layer alone (``--layers`` only runs this part): the same calls on a no-physics
pythonfmu slave (do_step returns True; 2 inputs, 48 outputs) with our native binary (fmu_support/native) and with pythonfmu 0.7's stock binary put
back into a copy of the same FMU (fmu_support.native.build.install_stock), interleaved,
best of --repeat: the native layer must not cost more than 1 us per step above the stock one.

    PYTHONPATH=fmu_src:. python benchmarks/bench_fmu_overhead.py [--steps N] [--model periodic|pinned|flexible]
                                                                  [--layers]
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


_NULL_SLAVE = '''
from pythonfmu import Fmi2Slave, Fmi2Causality, Real


class NullSlave(Fmi2Slave):
    """No physics: 2 Real inputs, 48 Real outputs, do_step returns True (the FMI layer's floor)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name in ("F", "G"):
            setattr(self, name, 0.0)
            self.register_variable(Real(name, causality=Fmi2Causality.input))
        for k in range(48):
            setattr(self, f"y{k}", float(k))
            self.register_variable(Real(f"y{k}", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        return True
'''


def plain_fmu(source: str, name: str, native: bool = True) -> Path:
    """A plain pythonfmu FMU of the slave ``source`` (class ``name``), with the native layer."""
    import subprocess

    sys.path.insert(0, str(REPO / "fmu_src" / "fmu_support" / "native"))
    import build as native_build

    folder = Path(tempfile.mkdtemp(prefix=f"plain_{name}_"))
    (folder / f"{name}.py").write_text(source)
    code = "import sys\nfrom pythonfmu.builder import FmuBuilder\nprint(FmuBuilder.build_FMU(sys.argv[1], dest=sys.argv[2]))"
    run = subprocess.run([sys.executable, "-c", code, str(folder / f"{name}.py"), str(folder)],
                         capture_output=True, text=True, cwd=folder, check=True)
    fmu = Path(run.stdout.strip().splitlines()[-1])
    if native:
        native_build.install_native(fmu)
    return fmu


def _null_fmu() -> Path:
    return plain_fmu(_NULL_SLAVE, "NullSlave")


def bench_layer_calls(fmu, n, h, what):
    """us per step on the no-physics FMU: "step" = fmi2SetReal(2) + fmi2DoStep + fmi2GetReal(48)
    with preallocated arrays, "doStep" = fmi2DoStep alone."""
    inst, vr = _instance(fmu, "layer")
    inst.exitInitializationMode()
    put, get = _io(inst, [vr["F"], vr["G"]], [vr[f"y{k}"] for k in range(48)], "arrays")
    do_step, c = inst.fmi2DoStep, inst.component
    t = 0.0
    start = time.perf_counter()
    if what == "doStep":
        for k in range(n):
            do_step(c, t, h, 1)
            t += h
    else:
        for k in range(n):
            put([0.0, 0.0])
            do_step(c, t, h, 1)
            get()
            t += h
    elapsed = (time.perf_counter() - start) / n * 1e6
    inst.terminate()
    inst.freeInstance()
    return elapsed


def bench_layers(n, h, repeat) -> dict:
    """Native vs stock binary on the same no-physics FMU: {what: (native, stock)} in us/step."""
    import shutil

    sys.path.insert(0, str(REPO / "fmu_src" / "fmu_support" / "native"))
    import build as native_build

    native = _null_fmu()
    if not native_build.has_native(native):
        raise SystemExit("the FMU was built without the native layer (no C compiler?)")
    stock = native.with_name("NullSlave_stock.fmu")
    shutil.copy(native, stock)
    native_build.install_stock(stock)
    out = {}
    for what in ("step", "doStep"):
        best = {"native": math.inf, "stock": math.inf}
        for _ in range(repeat):
            for label, fmu in (("native", native), ("stock", stock)):
                best[label] = min(best[label], bench_layer_calls(fmu, n, h, what))
        out[what] = (best["native"], best["stock"])
    return out


def print_layers(n, h, repeat) -> None:
    res = bench_layers(n, h, repeat)
    print(f"FMI layer alone: a no-physics pythonfmu slave through fmpy (preallocated arrays), {n} steps, "
          f"best of {repeat}:")
    for what, (nat, stock) in res.items():
        call = "setReal(2) + doStep + getReal(48)" if what == "step" else "doStep alone"
        print(f"  {call:36s} native {nat:6.2f} us, pythonfmu stock {stock:6.2f} us: "
              f"native - stock = {nat - stock:+6.2f} us/step (target <= +1)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=5, help="runs of each measurement; the best is reported")
    ap.add_argument("--model", default="periodic", choices=("periodic", "pinned", "flexible"))
    ap.add_argument("--out-dir", type=Path, default=None, help="FMU build folder (default: a temp dir)")
    ap.add_argument("--layers", action="store_true", help="only the native vs stock FMI layer comparison")
    args = ap.parse_args(argv)
    h, omega = 1e-4, 3261 * 2 * math.pi / 60
    if args.layers:
        print_layers(args.steps, h, args.repeat)
        return 0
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
    print_layers(args.steps, h, args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
