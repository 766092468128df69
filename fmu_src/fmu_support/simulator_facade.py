"""Facade over a library simulator: the machinery the product FMUs share.

A :class:`SimulatorFacade` subclass declares its variables in ``__init__`` (as for
:class:`~fmu_support.facade.Facade`) and provides a few hooks; the base class does
the rest:

* the communication-point checks of ``fmi2DoStep`` (``max_communication_step``,
  ``time_tolerance``),
* (re)building the library simulator ``self.sim`` whenever the parameter values it
  is built from changed (initialization, FMU-state restore),
* the inputs object of the current input values, rebuilt only when one changed,
* ``initialize`` / ``step`` through the library contract, mapping the library's
  errors (``library_errors``) to :class:`FmuError`,
* direct feedthrough: after fmi2SetReal of an input, fmi2GetReal and
  fmi2GetFMUstate see outputs evaluated with it (when an output depends on an input),
* fmi2SetFMUstate of a state from another (deserialized) instance.

Library contract (default hooks; override them where the library differs):
``sim.initial_state(inputs, t0=...)``, ``sim.advance(state, t_end, inputs)`` returning
a new state with a ``t`` attribute, ``sim.outputs(state, inputs, t_in=None)`` returning
a numpy array in the order of ``output_names`` and ``sim.check_inputs(inputs)``
returning the validated inputs.
"""
from __future__ import annotations

import math
from abc import abstractmethod
from typing import Any, Callable, NamedTuple, Sequence

from .facade import INITIALIZING, STEPPING, Facade, FmuError, values_getter
from .variables import VarSpec


def _inclusive(spec: VarSpec) -> tuple:
    """A variable's declared bounds as an inclusive (lo, hi) pair (infinite where not declared)."""
    lo, hi = spec.inclusive_bounds
    return -math.inf if lo is None else float(lo), math.inf if hi is None else float(hi)


class _Published(NamedTuple):
    """do_step's rollback snapshot of the published outputs (SimulatorFacade._values_snapshot)."""

    out: list
    key: Any


class SimulatorFacade(Facade):
    """An FMU whose physics is one library simulator object (``self.sim``).

    Class attributes
    ----------------
    input_names : tuple of str
        FMI inputs, in the order of the key given to :meth:`build_inputs`.
    output_names : sequence of str
        FMI outputs, in the order of the array the simulator's ``outputs`` returns.
    call_parameters : tuple of str
        Parameters passed to every simulator call (e.g. tunable ones) instead of
        being built into the simulator: changing them does not rebuild it.
    library_errors : tuple of exception types
        The library's errors for bad parameters, inputs or a failed step; their
        message is what the importer sees (other exceptions are reported as bugs).
    max_communication_step, time_tolerance : float
        A longer doStep is discarded [s]; tolerance of currentCommunicationPoint
        against the FMU's time [s], relative to max(1, |t|).
    """

    input_names: Sequence[str] = ()
    output_names: Sequence[str] = ()
    call_parameters: Sequence[str] = ()
    library_errors: tuple = (ValueError,)
    max_communication_step = 1.0
    time_tolerance = 1e-9
    copy_state_on_step = False  # the simulator's advance returns a new state; step() only rebinds

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.sim = None
        self._sim_key = None  # values of the parameters self.sim was built from
        self._inputs_key = None  # input values self._inputs was built from
        self._inputs = None
        self._outputs_key = None  # input values the published outputs were computed with

    # ------------------------------------------------------------------ subclass hooks
    @abstractmethod
    def build_simulator(self) -> Any:
        """The library simulator of the current parameter values ``self.values``.

        May raise one of ``library_errors`` (reported as the importer's error message).
        """

    def build_inputs(self, key: tuple) -> Any:
        """The library's inputs object of the input values ``key`` (order ``input_names``)."""
        return key

    def initial_state(self, inputs: Any) -> Any:
        return self.sim.initial_state(inputs, t0=self.time)

    def advance(self, state: Any, t_end: float, inputs: Any) -> Any:
        return self.sim.advance(state, t_end, inputs)

    def outputs(self, state: Any, inputs: Any, t_in: float | None = None) -> Any:
        return self.sim.outputs(state, inputs, t_in=t_in)

    def check_inputs(self, inputs: Any) -> Any:
        return self.sim.check_inputs(inputs)

    def lane_advance(self) -> tuple[Callable[..., Any], Sequence[str]] | None:
        """The library's steady step with this simulator and the inputs it takes as plain
        values, ``(step, names)``, or None where it can never take one (asked again when the
        simulator is rebuilt). ``step(state, t_end, *values)`` advances ``state`` in place to
        ``t_end`` with the inputs of the step that led to it but ``names``, whose values are
        ``values`` (that order), and returns the outputs array (finite: the library guarantees
        it, the lane does not check), or None with ``state`` untouched where :meth:`advance`
        must take the step. A step after which only ``names`` were set (or other inputs to the
        values of the last step) then skips the inputs object and the rollback snapshot.
        Default: None."""
        return None

    def initialized(self) -> None:
        """After the initial state: set calculated parameters (``self.sim`` and ``self.state`` are set)."""

    # ------------------------------------------------------------------ simulator and inputs
    def _sync_simulator(self) -> None:
        names = self.__dict__.get("_sim_param_names")
        if names is None:
            names = self._sim_param_names = tuple(
                n for n, s in self.specs.items() if s.causality == "parameter" and n not in self.call_parameters)
        key = tuple(self.values[n] for n in names)
        if key != self._sim_key:
            try:
                self.sim = self.build_simulator()
            except self.library_errors as exc:
                raise FmuError(str(exc)) from None
            self._sim_key = key
            self._inputs_key = None  # the inputs object may depend on the simulator's configuration
            self.__dict__.pop("_lane_names", None)  # (so may the lane: lane_advance asked again)

    def _input_key(self) -> tuple:
        # the values change only through fmi2Set* and a state restore, which bump _version
        cache = self.__dict__.get("_key_cache")
        version = self._version
        if cache is not None and cache[0] == version:
            return cache[1]
        reader = self.__dict__.get("_input_reader")
        if reader is None:
            reader = self._input_reader = values_getter(self.input_names)
        key = reader(self.values)
        self._key_cache = (version, key)
        return key

    def _current_inputs(self, key: tuple) -> Any:
        if key != self._inputs_key:  # rebuilt only when an input changed
            self._inputs = self.build_inputs(key)
            self._inputs_key = key
        return self._inputs

    # ------------------------------------------------------------------ published outputs
    # A step's outputs are kept as the list ``_out`` (order ``output_names``) and written into
    # ``values`` only when something reads them there (_flush_outputs): fmi2GetReal of outputs
    # reads the list, do_step's rollback keeps a reference to it (48 dict writes per step saved).
    def _publish(self, out, key: tuple) -> None:
        vals = self._set_published(out, key)
        self._published_finite = math.isfinite(sum(vals))  # (see _check_outputs)

    def _set_published(self, out, key: tuple) -> list:
        vals = out.tolist()
        self._out, self._out_pending = vals, True
        self._outputs_key, self._outputs_version = key, self._version
        return vals

    def _flush_outputs(self) -> None:
        if self.__dict__.get("_out_pending"):
            self.values.update(zip(self.output_names, self._out))
            self._out_pending = False

    def _values_snapshot(self, outputs_only: bool):
        out = self.__dict__.get("_out")
        if outputs_only and out is not None:
            return _Published(out, self._outputs_key)  # (the list is never written in place)
        self._flush_outputs()
        return super()._values_snapshot(outputs_only)

    def _restore_values(self, values, partial: bool) -> None:
        if isinstance(values, _Published):
            self._out, self._outputs_key, self._out_pending = values.out, values.key, True
            self._outputs_version = None  # (compared by their key from now)
            return
        super()._restore_values(values, partial)
        self._out, self._out_pending = None, False  # the values hold the outputs

    def _check_values(self, causalities) -> None:
        self._flush_outputs()
        super()._check_values(causalities)

    def _output_getter(self, vrs):
        """For fmi2GetReal of ``vrs``: a reader of the published list (returning a new list), or
        None if one of them is not a published output (the last list of references kept:
        importers repeat it)."""
        last = self.__dict__.get("_out_getter")
        if last is None or last[0] != vrs:
            index = self.__dict__.get("_out_index")
            if index is None:
                pos = {n: i for i, n in enumerate(self.output_names)}
                index = self._out_index = {vr: pos[n] for vr, n in self._real_names.items() if n in pos}
            idx = [index.get(vr) for vr in vrs]
            reader = None
            if idx == list(range(len(self.output_names))):  # all of them, in order (an importer's usual call)
                reader = list.copy
            elif idx and None not in idx:
                reader = (lambda out, idx=tuple(idx): [out[i] for i in idx])
            last = self._out_getter = (list(vrs), reader)
        return last[1]

    def _check_outputs(self) -> None:
        # the step's outputs were summed as they were published: when they are all the Real
        # outputs and none is bounded, that sum is the base class's check
        plain = self.__dict__.get("_outputs_plain")
        if plain is None:
            reals = {n for n, s in self.specs.items() if s.causality == "output" and s.is_real}
            bounded = any(s.bounded for s in self.specs.values() if s.causality == "output")
            plain = self._outputs_plain = reals == set(self.output_names) and not bounded
        if not (plain and self.__dict__.pop("_published_finite", False)):  # (one check per publish)
            self._flush_outputs()
            super()._check_outputs()

    @property
    def direct_feedthrough(self) -> bool:
        """True when an output depends on an input within the step (declared ``depends_on``)."""
        flag = self.__dict__.get("_feedthrough")
        if flag is None:
            flag = self._feedthrough = any(
                s.causality == "output" and (s.depends_on is None or len(s.depends_on) > 0)
                for s in self.specs.values())
        return flag

    # ------------------------------------------------------------------ Facade hooks
    def initialize(self) -> None:
        self._sync_simulator()
        key = self._input_key()
        try:
            inputs = self._current_inputs(key)
            state = self.initial_state(inputs)
            out = self.outputs(state, inputs)
        except self.library_errors as exc:
            raise FmuError(str(exc)) from None
        self.state = state
        self.initialized()
        self._publish(out, key)

    def step(self, t: float, dt: float) -> None:
        if dt > self.max_communication_step:
            raise FmuError(f"communication step size {dt:g} s exceeds the maximum of "
                           f"{self.max_communication_step:g} s")
        if abs(t - self.state.t) > self.time_tolerance * max(1.0, abs(t)):
            raise FmuError(f"currentCommunicationPoint {t!r} s does not match the FMU's time "
                           f"{self.state.t!r} s")
        key = self._input_key()
        try:
            inputs = self._current_inputs(key)
            state = self.advance(self.state, t + dt, inputs)
            out = self.outputs(state, inputs)
        except self.library_errors as exc:
            raise FmuError(str(exc)) from None
        self.state = state  # the base class rolls back values and state if a check fails later
        self._publish(out, key)
        self._step_key = key  # the inputs of the step that led to the state (the lane's premise)
        if "_lane_names" not in self.__dict__ and self.__dict__.get("_outputs_plain"):
            lane = self.lane_advance()
            if lane is not None:
                # (outputs without bounds: the lane checks none; the lane inputs' declared bounds it
                # checks, as inclusive (lo, hi) pairs: an exclusive bound as the double inside)
                self._lane_bounds = tuple(
                    (i, *_inclusive(self.specs[n])) for i, n in enumerate(lane[1]) if self.specs[n].bounded)
                self._lane_names = frozenset(lane[1])
                self._lane_advance, self._lane_reader = lane[0], values_getter(lane[1])
                self._lane_validates = type(self).validate is not Facade.validate  # (else a no-op)
                self._input_pos = {n: i for i, n in enumerate(self.input_names)}

    def do_step(self, current_time: float, step_size: float) -> bool:
        if "_lane_names" in self.__dict__ and self._lane_step(current_time, step_size):
            return True
        return super().do_step(current_time, step_size)

    def _lane_step(self, t: float, dt: float) -> bool:
        """do_step's steady case, all of it: since the last step only the lane's inputs were set
        (through fmi2SetReal, which rejected non-finite values; within their declared bounds), or other
        inputs to the values the last step was taken with, the step size and time are valid,
        and the library's step (:meth:`lane_advance`) takes it. It changes the state only when
        it takes it, so there is no rollback snapshot. False, nothing changed: the general path
        takes the step (and reports what is wrong)."""
        dirty = self._dirty
        if dirty is None or self.phase != STEPPING:
            return False
        if not dirty <= self._lane_names and not self._set_to_same_values(dirty - self._lane_names):
            return False
        # (self.time is the state's time: both are set together, by every step and restore)
        if not (0.0 < dt <= self.max_communication_step
                and abs(t - self.time) <= self.time_tolerance * max(1.0, abs(t))):  # (NaN fails)
            return False
        args = self._lane_reader(self.values)
        for i, lo, hi in self._lane_bounds:  # (NaN fails; the general path reports the value)
            if not lo <= args[i] <= hi:
                return False
        try:
            if self._lane_validates:
                self.validate()
            out = self._lane_advance(self.state, t + dt, *args)
        except Exception:  # the general path takes the step and reports it
            return False
        if out is None:
            return False
        dirty.clear()  # (what _check_step_values does once the values passed)
        self._step_checked_version = self._version
        self._step_key = key = self._input_key()
        self._set_published(out, key)  # (finite: lane_advance's contract)
        self.time = t + dt
        return True

    def _set_to_same_values(self, names) -> bool:
        """Whether the inputs ``names`` hold the values the last step was taken with (a master
        that sets every input at every step, most of them unchanged, keeps the lane)."""
        pos, key, values = self._input_pos, self._step_key, self.values
        return all(n in pos and values[n] == key[pos[n]] for n in names)

    # ------------------------------------------------------------------ FMI overrides
    def _refresh_outputs(self) -> None:
        """Direct feedthrough: after fmi2SetReal of an input, outputs reflect it (no step)."""
        if self.__dict__.get("_outputs_version") == self._version:
            return  # nothing was set since they were published
        if self._outputs_key is not None and self.state is not None and self.direct_feedthrough:
            key = self._input_key()
            if key != self._outputs_key:
                try:
                    inputs = self.check_inputs(self._current_inputs(key))
                    # the new values hold from now: evaluate them at the current time
                    self._publish(self.outputs(self.state, inputs, t_in=self.state.t), key)
                except self.library_errors:
                    pass  # invalid inputs: keep the outputs; the next fmi2DoStep reports the problem

    def _preview_outputs(self) -> None:
        """Initialization mode: outputs of the initial state the current values give.

        An importer that propagates outputs to inputs during initialization (libcosim
        does) must not see the start values of the outputs (a motor at speed 0, a gas
        model at pressure 0). Computed on demand, cached by the parameter and input
        values; nothing is committed (exitInitializationMode computes it again). With
        values that are not valid yet the start values stay: the error surfaces at
        exitInitializationMode.
        """
        key = (tuple(self.values[n] for n, s in self.specs.items() if s.causality == "parameter"), self._input_key())
        if key == self.__dict__.get("_preview_key"):
            return
        self._preview_key = key
        try:
            self._check_values(("parameter", "input"))
            self._sync_simulator()
            inputs = self._current_inputs(key[1])
            out = self.outputs(self.initial_state(inputs), inputs)
        except (FmuError,) + tuple(self.library_errors):
            return
        self._out, self._out_pending = out.tolist(), True  # (not published: _outputs_key stays)

    def get_real(self, vrs):
        if self.phase == INITIALIZING:
            self._preview_outputs()
        else:
            self._refresh_outputs()
        out = self.__dict__.get("_out")
        if out is not None:
            reader = self._output_getter(vrs)
            if reader is not None:
                return reader(out)
        self._flush_outputs()
        return super().get_real(vrs)

    def _get_fmu_state(self) -> dict:
        self._refresh_outputs()  # saved outputs always match the saved inputs
        return super()._get_fmu_state()

    def _set_fmu_state(self, state: dict) -> None:
        before = self._snapshot()
        super()._set_fmu_state(state)
        try:
            # a state from another instance (deserialized) may carry other parameters
            if self.state is not None:
                self._sync_simulator()
            self._outputs_key = self._input_key() if self.state is not None else None
        except Exception as exc:
            self._restore(before)
            self._fail("fmi2SetFMUstate", exc)
