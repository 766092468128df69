"""Fixtures shared by the test files: every FMU is built once per test session.

Building an FMU runs pythonfmu in a child process and validates the result with fmpy, a
few seconds each; the test files take their FMUs from here instead of building their own
copies. The product FMUs go to one session folder (``build_dir``), each on its first use, so
that a run of one test file builds only the FMUs it uses.

The ``slow`` marker tags the coupled references (co-simulations compared with the monolithic
reference, several runs each). They are part of the suite (``python -m pytest -q`` runs
them); ``-m "not slow"`` leaves them out for a quick check while editing.
"""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
for _p in (str(REPO), str(REPO / "fmu_src")):  # this tree's harness and library, not an installed copy
    if _p not in sys.path:
        sys.path.insert(0, _p)


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "slow: a coupled reference (co-simulation against the monolithic solution); "
                   "in the default run, deselect with -m 'not slow'")


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """The session's FMU folder (empty until a product FMU is asked for)."""
    return tmp_path_factory.mktemp("fmus")


@pytest.fixture(scope="session")
def product_fmu(fmu_dir):
    """``product_fmu(name)``: the product FMU ``name`` (its model identifier), built on first use."""
    from compressor_dynamics_harness.build import build_one

    built = {}

    def get(name: str) -> Path:
        if name not in built:
            built[name] = build_one(name, fmu_dir)
        return built[name]

    return get


@pytest.fixture(scope="session")
def build_dir(fmu_dir, product_fmu) -> Path:
    """The session's FMU folder with every product FMU in it (for the commands' ``--build-dir``)."""
    from compressor_dynamics_harness.build import PRODUCT_FMUS

    for p in PRODUCT_FMUS:
        product_fmu(p.script.stem)
    return fmu_dir


def _product_fixture(name: str):
    def fixture(product_fmu) -> Path:
        return product_fmu(name)

    fixture.__doc__ = f"The {name} FMU, built once per session."
    return pytest.fixture(scope="session")(fixture)


compressor_fmu = _product_fixture("CompressorDynamics")
motor_fmu = _product_fixture("InductionMotor")
gascycle_fmu = _product_fixture("GasCycle")
suspension_fmu = _product_fixture("Suspension")


@pytest.fixture(scope="session")
def toy_fmu(tmp_path_factory) -> Path:
    """The ToyOscillator test FMU (fmu_src/ToyOscillator.py: numpy only, no shipped packages)."""
    from compressor_dynamics_harness.fmu_build import build_fmu

    return build_fmu(REPO / "fmu_src" / "ToyOscillator.py", tmp_path_factory.mktemp("toy"), [], ["numpy"])
