"""SSP 1.0 export of the compressor system (``build/CompressorSystem.ssp``) and runners.

:func:`export_ssp` writes ``SystemStructure.ssd`` (one system, one ssd:Component per
harness/system.py component, its connectors with the FMU's units (ssd:Units defines them
from the modelDescriptions' unit definitions), component-to-component ssd:Connections --
libcosim needs them -- with an ssc:LinearTransformation where the gain is not 1, each
component's parameter values and the start values of its connected inputs (the
consistent initial exchange of :func:`initial_exchange`) inline as ssd:ParameterBindings)
and the FMUs in ``resources/``. :func:`write_system_ssps` (``compressor-fmu build``)
writes the product systems: ``CompressorSystem.ssp`` (motor, gas, compressor,
suspension) and ``MotorCompressor.ssp``.

Runners: :func:`run_libcosim` (libcosimpy, ``CosimExecution.from_ssp_file``; its
fixed-step algorithm is Jacobi with the outputs held) and :func:`run_fmpy`
(``fmpy.ssp.simulation.simulate_ssp``, also Jacobi with outputs held). fmpy 0.3's SSP
simulation has three gaps, which :func:`run_fmpy` bridges without changing the
algorithm: its connectors start at 0 (so the first step would see speed 0 and pressure
0: each connector starts from its FMU's value after initialization instead), it cannot
set String parameters (``model``, ``pressure_source``: setString added), and it reads
but does not apply the LinearTransformation factor (gains -1 and -A of the full system):
the factor is applied where the input is set.

libcosim's start differs from the master's: its initial exchange copies outputs to
inputs *during initialization mode*, when the InductionMotor FMU (and the others) still
report their output start values (motor speed 0: the compressor is initialized at speed
0, load torque 0.3706 instead of 0.3230 N·m, and jumps to the motor's speed at the first
step). Reproduced with fmpy alone (tests/test_cosim.py); see docs/cosim.md.
Both are compared with the harness master run as ``CosimOptions(scheme="jacobi",
order=0)`` in tests/test_cosim.py.
"""
from __future__ import annotations

import contextlib
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from .results import atomic_write
from .system import System, split

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}


def _md(path):
    from fmpy import read_model_description

    return read_model_description(str(path), validate=False)


def _value_xml(var, value) -> str:
    if var.type == "Real":
        return f"<ssv:Real value={quoteattr(repr(float(value)))}/>"
    if var.type == "Integer":
        return f"<ssv:Integer value=\"{int(value)}\"/>"
    if var.type == "Boolean":
        return f"<ssv:Boolean value=\"{'true' if value else 'false'}\"/>"
    return f"<ssv:String value={quoteattr(str(value))}/>"


def _units_xml(mds) -> list:
    """ssd:Units: every unit of the FMUs' unitDefinitions (the first definition of a name)."""
    seen = {}
    for md in mds:
        for u in md.unitDefinitions:
            seen.setdefault(u.name, u)
    lines = []
    for name, u in sorted(seen.items()):
        b = u.baseUnit
        attrs = ""
        if b is not None:
            attrs = "".join(f' {k}="{int(getattr(b, k))}"' for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
                            if getattr(b, k, 0))
            attrs += "".join(f' {k}="{float(getattr(b, k))!r}"' for k, neutral in (("factor", 1.0), ("offset", 0.0))
                             if float(getattr(b, k, neutral)) != neutral)
        lines.append(f"    <ssc:Unit name={quoteattr(name)}><ssc:BaseUnit{attrs}/></ssc:Unit>")
    return ["  <ssd:Units>", *lines, "  </ssd:Units>"] if lines else []


def ssd_text(system: System, fmus: dict, start_values: dict | None = None) -> str:
    """SystemStructure.ssd of ``system`` (FMUs at resources/<file>).

    ``start_values``: extra {component: {variable: value}} (e.g. initial inputs)."""
    start_values = start_values or {}
    mds = {c.name: _md(fmus[c.name]) for c in system.components}
    used = {c.name: set() for c in system.components}
    for k in system.connections:
        used[k.src_component].add(split(k.src)[1])
        used[k.dst_component].add(split(k.dst)[1])
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<ssd:SystemStructureDescription xmlns:ssd="{NS["ssd"]}" xmlns:ssc="{NS["ssc"]}" '
             f'xmlns:ssv="{NS["ssv"]}" version="1.0" name="{system.name}">',
             f'  <ssd:System name="{system.name}" description={quoteattr(system.description)}>',
             "    <ssd:Elements>"]
    for c in system.components:
        md = mds[c.name]
        vars_ = {v.name: v for v in md.modelVariables}
        lines.append(f'      <ssd:Component name="{c.name}" type="application/x-fmu-sharedlibrary" '
                     f'source="resources/{Path(fmus[c.name]).name}">')
        lines.append("        <ssd:Connectors>")
        for v in md.modelVariables:
            if v.name in used[c.name] and v.causality in ("input", "output"):
                unit = f" unit={quoteattr(v.unit)}" if v.unit else ""
                lines.append(f'          <ssd:Connector name="{v.name}" kind="{v.causality}"><ssc:Real{unit}/>'
                             "</ssd:Connector>")
        lines.append("        </ssd:Connectors>")
        values = {**c.parameters, **start_values.get(c.name, {})}
        if values:
            lines += ["        <ssd:ParameterBindings>", "          <ssd:ParameterBinding>",
                      "            <ssd:ParameterValues>",
                      f'              <ssv:ParameterSet version="1.0" name="{c.name}"><ssv:Parameters>']
            for name, value in values.items():
                if name in vars_:
                    lines.append(f"                <ssv:Parameter name={quoteattr(name)}>{_value_xml(vars_[name], value)}"
                                 "</ssv:Parameter>")
            lines += ["              </ssv:Parameters></ssv:ParameterSet>", "            </ssd:ParameterValues>",
                      "          </ssd:ParameterBinding>", "        </ssd:ParameterBindings>"]
        lines.append("      </ssd:Component>")
    lines += ["    </ssd:Elements>", "    <ssd:Connections>"]
    for k in system.connections:
        (sc, sv), (dc, dv) = split(k.src), split(k.dst)
        head = (f'      <ssd:Connection startElement="{sc}" startConnector="{sv}" '
                f'endElement="{dc}" endConnector="{dv}"')
        if k.gain != 1.0:
            lines.append(head + f'><ssc:LinearTransformation factor="{k.gain!r}" offset="0"/></ssd:Connection>')
        else:
            lines.append(head + "/>")
    lines += ["    </ssd:Connections>", "  </ssd:System>", *_units_xml(mds.values()),
              '  <ssd:DefaultExperiment startTime="0"/>', "</ssd:SystemStructureDescription>", ""]
    return "\n".join(lines)


def export_ssp(system: System, fmus: dict, path="build/CompressorSystem.ssp", start_values=None,
               comment: bytes = b"") -> Path:
    """Write the SSP archive (atomically) and return its path (``comment``: the zip comment)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)

    def write(tmp):
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.comment = comment
            z.writestr("SystemStructure.ssd", ssd_text(system, fmus, start_values))
            for c in system.components:
                z.write(fmus[c.name], f"resources/{Path(fmus[c.name]).name}")

    return atomic_write(path, write)


def initial_exchange(system: System, fmus: dict) -> dict:
    """{component: {input: value}}: the connected inputs' start values of the master's
    consistent initial exchange (harness.cosim.instantiate_system: every FMU initialized with its
    sources' initial outputs, iterated), so that a tool that applies the parameter bindings
    starts each FMU where the master does."""
    from .cosim import instantiate_system

    slaves, _, init = instantiate_system(system, fmus)
    for sl in slaves.values():
        sl.close()
    start: dict = {}
    for k, v in init.items():
        c, n = split(k)
        start.setdefault(c, {})[n] = float(v)
    return start


def product_systems() -> dict:
    """The systems ``compressor-fmu build`` writes as SSP: {file stem: System}."""
    import dataclasses

    from .system import compressor_system

    return {"CompressorSystem": compressor_system(),
            "MotorCompressor": dataclasses.replace(compressor_system(gas=False, suspension=False),
                                                   name="MotorCompressor",
                                                   description="hermetic compressor: induction motor, mechanism")}


def write_system_ssps(build_dir="build", force: bool = False, log=None) -> list:
    """<build_dir>/<name>.ssp of every :func:`product_systems` system from the FMUs in
    ``build_dir``; one written from the same FMUs and code (a digest of them, the archive's
    comment) is kept (``force``: rewritten)."""
    import hashlib

    build_dir = Path(build_dir)
    out = []
    for name, system in product_systems().items():
        fmus = {c.name: build_dir / f"{c.fmu}.fmu" for c in system.components}
        missing = [str(f) for f in fmus.values() if not f.is_file()]
        if missing:
            raise RuntimeError(f"{name}.ssp: no FMU {missing[0]} (build the FMUs first)")
        path = build_dir / f"{name}.ssp"
        digest = hashlib.sha256()
        for f in [*sorted(fmus.values()), Path(__file__), Path(__file__).with_name("system.py"),
                  Path(__file__).with_name("cosim.py")]:
            digest.update(f.read_bytes())
        stamp = f"compressor-fmu build {digest.hexdigest()[:32]}".encode()
        if not force and path.is_file() and _comment(path) == stamp:
            if log:
                log(f"up to date: {path}")
        else:
            export_ssp(system, fmus, path, initial_exchange(system, fmus), comment=stamp)
            if log:
                log(f"wrote: {path}")
        out.append(path)
    return out


def _comment(path) -> bytes:
    try:
        with zipfile.ZipFile(path) as z:
            return z.comment
    except (OSError, zipfile.BadZipFile):
        return b""


def extract(path, to) -> Path:
    to = Path(to)
    with zipfile.ZipFile(path) as z:
        z.extractall(to)
    return to


# ---------------------------------------------------------------------- runners
def run_libcosim(ssp_dir, step: float, stop: float, variables) -> dict:
    """Run an extracted SSP with libcosim; ``variables`` ("component.variable") sampled
    after every step: {"time": (N,), var: (N,)} (t = step, 2 step, ...)."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    NSEC = 1_000_000_000
    n = int(round(stop / step))
    ex = CosimExecution.from_ssp_file(str(Path(ssp_dir).resolve()), step_size=int(round(step * NSEC)))
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    refs = {}
    for var in variables:
        comp, name = split(var)
        idx = ex.slave_index_from_instance_name(comp)
        ref = next(v.reference for v in ex.slave_variables(idx) if v.name.decode() == name)
        refs[var] = (idx, ref)
    out = {v: [] for v in variables}
    times = []
    for k in range(n):
        if not ex.step():
            raise RuntimeError(f"libcosim step {k} (t = {k * step:g} s) failed")
        times.append((k + 1) * step)
        for var, (idx, ref) in refs.items():
            out[var].append(obs.last_real_values(idx, [ref])[0])
    res = {v: np.array(x) for v, x in out.items()}
    res["time"] = np.array(times)
    del CosimVariableType
    return res


@contextlib.contextmanager
def _fmpy_bridged(start_values: dict, gains: dict | None = None):
    """fmpy.ssp.simulation with String parameters, connectors that start at the FMU's
    own values, and the connections' gains (LinearTransformation factor, which fmpy reads
    but does not apply: applied here when the input is set; ``gains`` = {(component,
    input): factor}); see the module notes. Restored afterwards."""
    import fmpy.ssp.simulation as sim

    gains = dict(gains or {})
    orig_set, orig_inst = sim.set_value, sim.instantiate_fmu
    instantiating = [False]  # start values (parameter bindings) are the inputs' own values: no gain

    def set_value(component, name, value):
        var = component.variables[name]
        if var.type == "String":
            component.fmu.setString([var.valueReference], [str(value)])
        else:
            g = gains.get((component.name, name)) if var.causality == "input" and not instantiating[0] else None
            orig_set(component, name, value * g if g is not None else value)

    def instantiate_fmu(component, ssp_unzipdir, start_time, stop_time=None, parameter_set=None):
        instantiating[0] = True
        try:
            orig_inst(component, ssp_unzipdir, start_time, stop_time, parameter_set)
        finally:
            instantiating[0] = False
        for connector in component.connectors:
            v = sim.get_value(component, connector.name)
            g = gains.get((component.name, connector.name)) if connector.kind == "input" else None
            connector.value = v / g if g else v  # the connector holds the source's (ungained) value

    sim.set_value, sim.instantiate_fmu = set_value, instantiate_fmu
    try:
        yield sim
    finally:
        sim.set_value, sim.instantiate_fmu = orig_set, orig_inst


class _Param:
    def __init__(self, name, value):
        self.name, self.value = name, value


class _ParamSet:
    def __init__(self, values: dict):
        self.parameters = [_Param(k, v) for k, v in values.items()]


def run_fmpy(ssp_path, system: System, step: float, stop: float, start_values=None) -> np.ndarray:
    """fmpy.ssp.simulation.simulate_ssp of the archive; the structured array it returns
    (row time t holds the values after the step from t)."""
    gains = {tuple(split(k.dst)): k.gain for k in system.connections if k.gain != 1.0}
    values = {}
    for c in system.components:
        for k, v in {**c.parameters, **(start_values or {}).get(c.name, {})}.items():
            values[f"{c.name}.{k}"] = v
    with _fmpy_bridged(values, gains) as sim:
        return sim.simulate_ssp(str(ssp_path), start_time=0.0, stop_time=stop - 0.5 * step, step_size=step,
                                parameter_set=_ParamSet(values))
