"""Shared infrastructure of the project's pythonfmu FMU facades.

Ship this package in every FMU's resources (``harness.fmu_build.build_fmu``
does it); pythonfmu puts ``<fmu>/resources`` first on ``sys.path`` at
instantiation, so ``import fmu_support`` resolves there unless the process
already imported a copy.
"""
from pythonfmu.default_experiment import DefaultExperiment

from .facade import (INITIALIZING, INSTANTIATED, STEPPING, TERMINATED, Facade,
                     FmuError)
from .simulator_facade import SimulatorFacade
from .units import UNITS, register_unit
from .variables import VarSpec

__all__ = ["Facade", "SimulatorFacade", "FmuError", "VarSpec", "DefaultExperiment", "UNITS", "register_unit",
           "INSTANTIATED", "INITIALIZING", "STEPPING", "TERMINATED"]
