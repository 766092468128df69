"""The SSP files ``compressor-fmu build`` writes (issue 16 item 6): build/CompressorSystem.ssp
(motor, gas, compressor, suspension) and build/MotorCompressor.ssp, run with the stock tools.

* libcosim (libcosimpy, ``CosimExecution.from_ssp_file``) as shipped applies the parameter
  bindings (String parameters and the inputs' start values included) and the linear
  transformations: it gives the harness master's Jacobi run (outputs held) to 1e-6.
* fmpy's ``simulate_ssp`` (0.3.x) as shipped applies no parameter binding of the SSD, starts
  every connector at 0 and ignores the LinearTransformation factor. These remaining
  limitations are pinned down here (docs/cosim.md, "The SSP files"): the test fails, and
  says so, when a new fmpy lifts one of them.
"""
from __future__ import annotations

import contextlib
import io
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
for _p in (str(REPO), str(REPO / "fmu_src")):
    if _p not in sys.path:
        sys.path.insert(0, _p)
from compressor_dynamics_harness import ssp  # noqa: E402
from compressor_dynamics_harness.cosim import CosimOptions, run_cosim  # noqa: E402

H, T = 1e-4, 0.01
NS = {k: v for k, v in ssp.NS.items()}


BUILD = Path("build")  # the FMU folder of the tests (set by ``built``)


@pytest.fixture(scope="module")
def built(build_dir):
    """``compressor-fmu build -o`` the session's FMU folder (tests/conftest.py: the FMUs are
    there and up to date, so the command writes the SSP files)."""
    from compressor_dynamics_harness.cli import main

    global BUILD
    BUILD = build_dir
    assert main(["build", "-o", str(BUILD)]) == 0
    return {name: (system, BUILD / f"{name}.ssp") for name, system in ssp.product_systems().items()}


def _fmus(system):
    return {c.name: BUILD / f"{c.fmu}.fmu" for c in system.components}


def _master(system):
    return run_cosim(system, _fmus(system), CosimOptions(step=H, stop=T, scheme="jacobi", order=0))


def _stock_fmpy(path, stop=T):
    from fmpy.ssp.simulation import simulate_ssp

    with contextlib.redirect_stdout(io.StringIO()):
        return simulate_ssp(str(path), start_time=0.0, stop_time=stop - 0.5 * H, step_size=H)


def test_build_writes_the_systems_with_units_and_start_values(built):
    """Every connector carries its FMU variable's unit, defined in ssd:Units from the FMUs'
    unit definitions; the parameter bindings hold the String parameters the coupling needs
    and the connected inputs' start values of the master's consistent initial exchange; the
    SSD is valid against the SSP 1.0 schema (fmpy's read_ssd validates)."""
    from fmpy import read_model_description
    from fmpy.ssp.ssd import read_ssd

    assert set(built) == {"CompressorSystem", "MotorCompressor"}
    for name, (system, path) in built.items():
        read_ssd(str(path))  # (validates)
        with zipfile.ZipFile(path) as z:
            root = ET.fromstring(z.read("SystemStructure.ssd"))
            assert sorted(n for n in z.namelist() if n.startswith("resources/")) == sorted(
                f"resources/{c.fmu}.fmu" for c in system.components)
        units = {u.get("name") for u in root.findall("ssd:Units/ssc:Unit", NS)}
        bindings = {}
        for comp in root.findall("ssd:System/ssd:Elements/ssd:Component", NS):
            md = read_model_description(str(BUILD / Path(comp.get("source")).name))
            var = {v.name: v for v in md.modelVariables}
            for con in comp.findall("ssd:Connectors/ssd:Connector", NS):
                unit = con.find("ssc:Real", NS).get("unit")
                assert unit == var[con.get("name")].unit and unit in units, (name, comp.get("name"), con.get("name"))
            for p in comp.findall(".//ssv:Parameter", NS):
                (value,) = list(p)
                bindings[f"{comp.get('name')}.{p.get('name')}"] = value.get("value")
        n_connectors = len(root.findall(".//ssd:Connector", NS))
        assert n_connectors == len({k.src for k in system.connections} | {k.dst for k in system.connections})
        init = ssp.initial_exchange(system, _fmus(system))
        for comp, values in init.items():
            for k, v in values.items():
                assert float(bindings[f"{comp}.{k}"]) == v, (name, comp, k)
        assert float(bindings["compressor.speed"]) > 300.0  # the motor's initial speed, not 0
        if name == "CompressorSystem":
            assert bindings["compressor.pressure_source"] == "input" and bindings["gas.volume_source"] == "input"
            assert 1e5 < float(bindings["compressor.pressure"]) < 2e6  # the gas model's initial pressure
        else:
            assert bindings["compressor.pressure_source"] == "cycle"


@pytest.mark.parametrize("name", ["MotorCompressor", "CompressorSystem"])
def test_libcosim_as_shipped_runs_the_built_ssp_as_the_master_does(built, name, tmp_path):
    system, path = built[name]
    master = _master(system)
    variables = ["motor.speed", "compressor.shaft.load_torque"]
    if name == "CompressorSystem":
        variables += ["gas.cylinder.pressure", "suspension.block.acceleration.x"]
    lc = ssp.run_libcosim(ssp.extract(path, tmp_path / "ssp"), H, T, variables)
    for v in variables:
        got = np.asarray(lc[v])
        np.testing.assert_allclose(got, master.series(v)[1:], rtol=1e-6, atol=1e-6 * np.abs(got).max(), err_msg=v)


def test_stock_fmpy_runs_the_motor_compressor_one_step_late(built):
    """fmpy's simulate_ssp as shipped on MotorCompressor.ssp (every parameter binding is the
    FMUs' default: nothing lost there): its connectors start at 0, so the compressor's first
    step is at speed 0 and the motor's at no load; from then on the compressor is the
    master's Jacobi run one step late. Measured over 0.01 s, relative to each signal's range:
    load torque 1.5 % one step late (24 % on time), motor speed 0.8 % one step late (the
    no-load first step leaves the motor 0.08 rad/s fast; 1.7 % on time)."""
    system, path = built["MotorCompressor"]
    fm = _stock_fmpy(path)
    master = _master(system)
    for v, late, on_time in (("compressor.shaft.load_torque", 3e-2, 0.1), ("motor.speed", 2e-2, None)):
        got, ref = fm[v], master.series(v)[1:]
        span = ref.max() - ref.min()
        assert np.max(np.abs(got[1:] - ref[:-1])) < late * span, v  # one step late
        if on_time is not None:  # not on time: the limitation is still there
            assert np.max(np.abs(got - ref)) > on_time * span, v


def test_stock_fmpy_stops_at_the_zero_start_of_the_full_system(built, capfd):
    """fmpy's simulate_ssp as shipped on CompressorSystem.ssp: it applies none of the SSD's
    parameter bindings (and could not set the String ones: its set_value takes Real, Integer,
    Boolean only), ignores the LinearTransformation factor, and starts every connector at 0: the
    compressor's first step gets pressure = 0 Pa, outside the input's declared range [1, 1e8] Pa,
    and is refused naming it (fmi2Discard: fmpy raises). Use libcosim, or the harness's bridged
    runner ``harness.ssp.run_fmpy``, for this file."""
    from fmpy.fmi1 import FMICallException

    _, path = built["CompressorSystem"]
    with pytest.raises(FMICallException, match="fmi2DoStep"):
        _stock_fmpy(path, 0.005)
    assert "pressure must be >= 1, got 0" in capfd.readouterr().err
