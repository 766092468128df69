"""Shared fmpy driver of the FMU tests: one FMU2Slave instance with a recording logger.

pythonfmu FMUs run inside the test process: this module never imports fmu_support
or a facade script (the FMU would use that copy).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from compressor_dynamics_harness.fmu import fmi2_callbacks

NON_OK = (2, 3, 4)  # discard, error, fatal: every non-ok status pythonfmu can return


class Instance:
    """An fmpy FMU2Slave of ``fmu`` with a message-recording logger and its own clock ``t``.

    ``messages`` holds (status, category, message) per log call, or only the message
    text when the class attribute ``text_messages`` is True. ``output_names``: the
    outputs :meth:`outputs` returns (those of them the FMU has; all of them or none).
    """

    _extracted: dict = {}  # one extraction per FMU file and session
    output_names: tuple = ()
    text_messages = False
    h = 1e-4  # default communication step [s]
    default_name = "inst"

    def __init__(self, fmu: Path, name: str | None = None, logging_on: bool = True, messages=None):
        name = self.default_name if name is None else name
        self.md = read_model_description(str(fmu))
        if fmu not in self._extracted:
            self._extracted[fmu] = extract(str(fmu))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.out_vrs = [self.vr[n] for n in self.output_names] if all(
            n in self.vr for n in self.output_names) else []
        self.messages: list = [] if messages is None else messages
        self._cb = fmi2_callbacks(self._log)  # must outlive the instance (formatted messages)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self._extracted[fmu],
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(loggingOn=logging_on, callbacks=self._cb)
        self.t = 0.0

    def _log(self, env, instance, status, category, message):
        text = message.decode()
        self.messages.append(text if self.text_messages else (status, (category or b"").decode(), text))

    def enter(self, **values):
        """setupExperiment(0), enterInitializationMode, then set ``values``."""
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.set(**values)
        return self

    def init(self, **values):
        self.enter(**values)
        self.fmu.exitInitializationMode()
        return self

    def set(self, **values):
        """Set variables by name: str values with setString, Integer variables with setInteger,
        the others with setReal."""
        integer = {v.name for v in self.md.modelVariables if v.type == "Integer"}
        ints = {k: v for k, v in values.items() if k in integer}
        reals = {k: v for k, v in values.items() if not isinstance(v, str) and k not in integer}
        strings = {k: v for k, v in values.items() if isinstance(v, str)}
        if reals:
            self.fmu.setReal([self.vr[k] for k in reals], [float(v) for v in reals.values()])
        if ints:
            self.fmu.setInteger([self.vr[k] for k in ints], list(ints.values()))
        if strings:
            self.fmu.setString([self.vr[k] for k in strings], list(strings.values()))

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def outputs(self) -> np.ndarray:
        return np.array(self.fmu.getReal(self.out_vrs))

    def step(self, h=None):
        h = self.h if h is None else h
        self.fmu.doStep(self.t, h)
        self.t += h

    def errors(self):
        return [m for m in self.messages if m[0] >= 3]

    def error_text(self) -> str:
        return "\n".join(m[2] for m in self.errors())

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def expect_failure(call, *args) -> int:
    """``call(*args)`` must fail with a non-ok FMI status; returns the status."""
    with pytest.raises(FMICallException) as info:
        call(*args)
    assert info.value.status in NON_OK
    return info.value.status
