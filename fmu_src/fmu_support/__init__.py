"""Shared infrastructure of the project's pythonfmu FMU facades.

Shipped in every FMU's resources by ``compressor_dynamics_harness.fmu_build.build_fmu``
under a content-derived name (``fmu_support_<hash>``, the facade's imports renamed to
match), so that each FMU runs its own copy whatever the process imported before.
"""
from pythonfmu.default_experiment import DefaultExperiment

from .facade import (INITIALIZING, INSTANTIATED, STEPPING, TERMINATED, Facade,
                     FmuError)
from .simulator_facade import SimulatorFacade
from .units import UNITS, register_unit
from .variables import VarSpec, fmi_message

__all__ = ["Facade", "SimulatorFacade", "FmuError", "VarSpec", "fmi_message", "DefaultExperiment", "UNITS", "register_unit",
           "INSTANTIATED", "INITIALIZING", "STEPPING", "TERMINATED"]
