"""Run one FMU under libcosim (libcosimpy) and return its output time series.

libcosim works in integer nanoseconds; a pythonfmu FMU runs inside this
Python process (libcosim loads the FMU's shared library, which attaches to
the already running interpreter).
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Optional, Union

import numpy as np
from libcosimpy.CosimEnums import CosimVariableCausality, CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimManipulator import CosimManipulator
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave

NS = 1_000_000_000
Input = Union[float, Callable[[float], float]]


def run_with_libcosim(fmu_path: Path, step: float, stop: float, start_values: dict,
                      inputs: Optional[dict[str, Input]] = None) -> dict[str, np.ndarray]:
    """Simulate ``fmu_path`` alone from t=0 to ``stop`` with a fixed step.

    Parameters
    ----------
    fmu_path : Path
        FMU file.
    step, stop : float
        Communication step and stop time [s].
    start_values : dict
        Parameter/input start values by variable name: Real, or String (str values).
    inputs : dict, optional
        Real inputs by name: a constant, or a function of time applied at the
        start of each communication step (held over the step).

    Returns
    -------
    dict
        ``"time"`` [s] and one array per output variable, sampled after each
        step (libcosim's time-series observer does not record t=0).
    """
    n_steps = int(round(stop / step))
    execution = CosimExecution.from_step_size(step_size=int(round(step * NS)))
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmu_path), instance_name="model"))
    if index < 0:
        raise RuntimeError(f"libcosim could not load {fmu_path}")
    variables = {v.name.decode(): v for v in execution.slave_variables(index)}

    def ref(name: str, kind=CosimVariableType.REAL) -> int:
        v = variables[name]
        if CosimVariableType(v.type) != kind:
            raise TypeError(f"{name} is not a {kind.name.capitalize()} variable")
        return v.reference

    for name, value in start_values.items():
        if isinstance(value, str):
            ok = execution.string_initial_value(index, ref(name, CosimVariableType.STRING), value)
        else:
            ok = execution.real_initial_value(index, ref(name), float(value))
        if not ok:
            raise RuntimeError(f"libcosim rejected the initial value {name}={value!r}")

    inputs = dict(inputs or {})
    for name, value in list(inputs.items()):
        if not callable(value):  # a constant input is just an initial value
            execution.real_initial_value(index, ref(name), float(value))
            del inputs[name]
    manipulator = None
    if inputs:
        manipulator = CosimManipulator.create_override()
        execution.add_manipulator(manipulator)

    outputs = [name for name, v in variables.items()
               if CosimVariableCausality(v.causality) == CosimVariableCausality.OUTPUT]
    observer = CosimObserver.create_time_series()
    execution.add_observer(observer)
    for name in outputs:
        observer.start_time_series(index, ref(name), CosimVariableType.REAL)

    for k in range(n_steps):
        if manipulator is not None:
            t = k * step
            names = list(inputs)
            manipulator.slave_real_values(index, [ref(n) for n in names],
                                          [float(inputs[n](t)) for n in names])
        if not execution.step():
            raise RuntimeError(f"libcosim step {k} (t={k * step:g}) failed; status "
                               f"{execution.status()}")

    result: dict[str, np.ndarray] = {}
    for name in outputs:
        times, _, values = observer.time_series_real_samples(
            index, ref(name), from_step=1, sample_count=n_steps)
        result.setdefault("time", np.asarray(times, dtype=float) / NS)
        result[name] = np.asarray(values, dtype=float)
    return result
