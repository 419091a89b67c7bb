"""What every coopfmu FMU adapter shares: FMI variables bound to a pure block, no physics.

An adapter is composed into a pythonfmu slave (the generated FMU script holds a class deriving directly
from ``Fmi2Slave``, as pythonfmu's loader requires, and forwards every FMI call here). It

* exposes the block's typed parameters (:attr:`Adapter.parameters`, :mod:`foundation.typed`) as FMI
  parameters: names, SI units, descriptions and ranges from their declarations, start values the block's
  own defaults; a scenario binds its values (SSP). No parameter file is read: the FMU belongs to no scenario;
* keeps inputs as plain floats and computes outputs lazily from the block's state and the current
  inputs, so declared direct feedthrough holds between ``fmi2SetReal`` and ``fmi2GetReal``; the outputs are one
  list of floats in the order of the FMU's output variables (no name per value: the exchange hands it on whole);
* saves and restores the **whole** state (parameters, inputs, time, the block's hidden state) for
  ``fmi2GetFMUstate``/``fmi2SetFMUstate`` and serialization, encoded data-only (:mod:`.state_codec`: numbers,
  strings, arrays; never pickle);
* turns every exception into a log message naming the FMI call and the time before re-raising it, so
  the importer's log shows it (our binary, ``fmus/native/``, then answers fmi2Error for that instance only;
  pythonfmu's own binary maps any Python exception to fmi2Fatal).
"""
from __future__ import annotations

import copy
import operator
import traceback
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real, String

from foundation.params import ParameterError
from foundation.signals import row
from foundation.typed import FieldError, Typed

from . import state_codec
from .ports import ScalarSpec, parameter_scalars, typed_from_scalars


@dataclass(frozen=True)
class PortSpec:
    """An input or output port: FMI name, SI unit, description."""

    name: str
    unit: str
    description: str
    kind: str = "Real"


@dataclass(frozen=True)
class DefaultExperiment:
    """A block's own DefaultExperiment [s]: the step it is meant to be exchanged at and a run of its own."""

    step_size_s: float
    stop_time_s: float
    start_time_s: float = 0.0


@dataclass(frozen=True)
class BlockInterface:
    """What an FMU declares beside pythonfmu's variables: every variable's SI unit (Real) and description, the
    inputs each output depends on directly (FMI ModelStructure; empty list = state only), and each bounded
    variable's ``(min, max)`` (None: unbounded): a parameter's from its typed range (an open end is given as its
    bound, the FMU checks the strict rule itself; a choice: 1 to the number of choices), an output's where the
    physics bounds it for the block's own parameters (:meth:`Adapter.output_bounds`)."""

    units: dict[str, str]
    descriptions: dict[str, str]
    dependencies: dict[str, list[str]]
    ranges: dict[str, tuple[float | None, float | None]]


def ports(table: Any) -> list[PortSpec]:
    """The ports of a block's port table (:class:`foundation.signals.Output`), in order."""
    return [PortSpec(name, port.unit, text) for port in table for name, text in zip(port.names, port.descriptions)]


def output_values(table: Any, values: Mapping[str, Any]) -> list[float]:
    """The values of a block's output table, in the order of its FMU's output variables (Python floats), from the
    block's values keyed by output key: what :meth:`Adapter.compute_outputs` returns."""
    return row(table, values)


_VARIABLE_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}


class ValueReferenceError(LookupError):
    """An FMI call named a value reference that is not a variable of the requested type."""


class Adapter:
    """Base of the block adapters. Subclasses define the parameters, the ports and the calls into their block."""

    #: the block's typed parameters with its own defaults (the FMU's start values)
    parameters: Typed
    #: the block's input and output tables (:mod:`foundation.signals`), in the order of the FMU's variables
    inputs_table: tuple = ()
    outputs_table: tuple = ()
    #: the FMU's DefaultExperiment, the block's own
    default_experiment: DefaultExperiment
    #: FMI variability of the outputs ("discrete": they change only at sample instants, fmus/sampled.py)
    output_variability = "continuous"

    def __init__(self, slave: Any):
        self.slave = slave
        self.time_s = 0.0
        self.start_time_s = 0.0
        self.step_count = 0
        self._grid_step_s: float | None = None
        self.block: Any = None
        #: the outputs in the order of the output ports (see compute_outputs), None when not current
        self._outputs: list[float] | None = None
        self._output_index = {port.name: k for k, port in enumerate(self.output_ports())}
        #: an input was set since the block last took the inputs (see :meth:`take_inputs`)
        self._inputs_changed = True
        self.parameter_specs: list[ScalarSpec] = parameter_scalars(self.parameters)
        self.parameter_values: dict[str, Any] = {s.name: s.start for s in self.parameter_specs}
        interface = self.interface()
        #: SI unit and description of every variable, for the modelDescription post-processing
        self.units, self.descriptions = interface.units, interface.descriptions
        self.inputs: dict[str, Any] = {}
        for spec in self.parameter_specs:
            self._register_parameter(spec)
        for port in self.input_ports():
            self.inputs[port.name] = self.input_start(port.name)
            self._register_input(port)
        for port in self.output_ports():
            self._register_output(port)

    @classmethod
    def interface(cls) -> BlockInterface:
        """Units, descriptions and dependencies of the FMU's variables, from the class alone (the build's
        modelDescription patch): the parameters' from :attr:`parameters`, the ports' from the port lists."""
        scalars = parameter_scalars(cls.parameters)
        units = {s.name: s.unit for s in scalars if s.kind == "Real"}
        descriptions = {s.name: s.description for s in scalars}
        for port in cls.input_ports() + cls.output_ports():
            units[port.name], descriptions[port.name] = port.unit, port.description
        ranges = {s.name: (s.minimum, s.maximum) for s in scalars if (s.minimum, s.maximum) != (None, None)}
        ranges.update(cls.output_bounds(cls.parameters))
        return BlockInterface(units, descriptions, cls.dependencies(), ranges)

    # --- to be provided by the block adapters (classmethods: the build reads them without an FMU) ---
    @classmethod
    def dependencies(cls) -> dict[str, list[str]]:
        """Inputs each output depends on directly (FMI ModelStructure); empty list = state only."""
        raise NotImplementedError

    @classmethod
    def input_ports(cls) -> list[PortSpec]:
        return ports(cls.inputs_table)

    @classmethod
    def output_ports(cls) -> list[PortSpec]:
        return ports(cls.outputs_table)

    def input_start(self, name: str) -> float:
        """Start value of an input (the value used until the importer sets one): :meth:`input_starts`, else 0."""
        if "_input_starts" not in self.__dict__:
            self._input_starts = self.input_starts()
        return float(self._input_starts.get(name, 0.0))

    def input_starts(self) -> dict[str, float]:
        """Start values of the inputs by name, from the block's own parameters (missing ones are 0)."""
        return {}

    def make_block(self, params: Any) -> Any:
        """The block built from its typed parameters (an instance of the type of :attr:`parameters`)."""
        raise NotImplementedError

    @classmethod
    def output_bounds(cls, params: Any) -> dict[str, tuple[float | None, float | None]]:
        """``{output: (min, max)}`` the physics bounds for the typed parameters ``params`` (a saturation, a
        flag, a projection); none by default."""
        return {}

    def compute_outputs(self) -> list[float]:
        """Every output, in the order of :meth:`output_ports` (:func:`output_values` of the block's values); a
        sequence whose item access raises for an output the block cannot compute now (EH_Ctrl's feedthrough)."""
        raise NotImplementedError

    def step_block(self, t: float, h: float) -> None:
        raise NotImplementedError

    def block_state(self) -> Any:
        return self.block.get_state()

    def set_block_state(self, state: Any) -> None:
        self.block.set_state(state)

    # --- FMI variable registration ------------------------------------------------------------
    def _register_value(self, kind: str, name: str, causality: Fmi2Causality, store: str, description: str | None,
                        changed: Callable[[], None], **kwargs: Any) -> None:
        """Register ``name`` read from and written to the dict attribute ``store`` (looked up at each call: a
        state restore replaces the dict); ``changed`` runs after each write."""
        def get() -> Any:
            return getattr(self, store)[name]

        def set_(value: Any) -> None:
            getattr(self, store)[name] = value
            changed()

        self.slave.register_variable(_VARIABLE_TYPES[kind](name, causality=causality, description=description,
                                                           getter=get, setter=set_, **kwargs))

    def _register_parameter(self, spec: ScalarSpec) -> None:
        self._register_value(spec.kind, spec.name, Fmi2Causality.parameter, "parameter_values",
                             spec.description or None, self._parameters_changed, variability=Fmi2Variability.fixed)

    def _parameters_changed(self) -> None:
        self.block = None  # rebuilt from the new values
        self._outputs = None

    def _register_input(self, port: PortSpec) -> None:
        kwargs = {} if port.kind == "Real" else {"variability": Fmi2Variability.discrete}
        self._register_value(port.kind, port.name, Fmi2Causality.input, "inputs", port.description,
                             self._inputs_set, **kwargs)

    def _inputs_set(self) -> None:
        self._inputs_changed = True
        self._outputs = None

    def _register_output(self, port: PortSpec) -> None:
        index = self._output_index[port.name]

        def get() -> float:
            return self._call("fmi2GetReal", lambda: self.outputs()[index])

        self.slave.register_variable(Real(port.name, causality=Fmi2Causality.output, initial=Fmi2Initial.exact,
                                          variability=Fmi2Variability[self.output_variability],
                                          description=port.description, getter=get))

    # --- parameters -> the block's typed parameters ----------------------------------------------------
    def model_parameters(self) -> Any:
        """The block's typed parameters with this FMU's parameter values (checked: ranges, choices, rules).

        Raises:
            foundation.params.ParameterError: naming the FMI variable and what it must be.
        """
        try:
            params = typed_from_scalars(self.parameters, self.parameter_specs, self.parameter_values)
        except FieldError as exc:
            raise ParameterError(f"FMU parameter {exc}") from None
        self._check_output_bounds(params)
        return params

    def _check_output_bounds(self, params: Any) -> None:
        """Parameters that would let an output leave the ``min``/``max`` the modelDescription declares (for the
        block's own parameters) are refused, naming the output: an importer trusts the declared bounds."""
        declared = self.output_bounds(self.parameters)
        for name, (low, high) in self.output_bounds(params).items():
            d_low, d_high = declared[name]
            wider_below = d_low is not None and (low is None or low < d_low)
            if wider_below or (d_high is not None and (high is None or high > d_high)):
                raise ParameterError(f"these FMU parameters let output {name} range over [{low}, {high}], wider than "
                                     f"the [{d_low}, {d_high}] this FMU's modelDescription declares (for its block's "
                                     "own parameters)")

    # --- lifecycle ------------------------------------------------------------------------------
    def ensure_block(self) -> Any:
        if self.block is None:
            self.block = self.make_block(self.model_parameters())
            self._block_parameters = copy.deepcopy(self.parameter_values)
            self._inputs_changed = True  # a new block has not seen the inputs yet
            self._outputs = None
        return self.block

    def take_inputs(self) -> bool:
        """True once after each change of the inputs (or a new block): for blocks that keep their own copy
        of the inputs and advance it inside a step (the contact block extrapolates the tool tips), so that
        outputs read after ``fmi2DoStep`` without new inputs describe the block's state, not stale inputs."""
        changed, self._inputs_changed = self._inputs_changed, False
        return changed

    def outputs(self) -> list[float]:
        if self._outputs is None:
            self.ensure_block()
            self._outputs = self.compute_outputs()
        return self._outputs

    def setup_experiment(self, start_time: float) -> None:
        self.time_s = float(start_time)
        self.start_time_s = float(start_time)
        self.step_count = 0
        self._grid_step_s = None

    def exit_initialization_mode(self) -> None:
        self._call("fmi2ExitInitializationMode", self._rebuild)

    def _rebuild(self) -> None:
        self.block = None
        self.ensure_block()

    def do_step(self, current_time: float, step_size: float) -> bool:
        """``fmi2DoStep`` (runs every step: no closure, no indirection beyond :meth:`step_over`)."""
        try:
            if not step_size > 0.0:
                raise ValueError(f"communication step size must be > 0 s, got {step_size!r}")
            self.ensure_block()
            self.step_over(current_time, step_size)
            self._outputs = None
            return True
        except Exception as exc:
            self._log_failure("fmi2DoStep", exc, current_time)
            raise

    def step_over(self, current_time: float, step_size: float) -> None:
        """Advance the block (built) over the communication step ``[current_time, current_time + step_size]``."""
        self.step_block(current_time, step_size)
        self._advance_time(current_time, step_size)

    def _advance_time(self, current_time: float, step_size: float) -> None:
        """Count the step and set ``time_s`` to its end: on a uniform grid ``t0 + n h`` from the step counter
        (no accumulated rounding), so outputs are evaluated at exactly the time the master's grid names."""
        self.step_count += 1
        if self._grid_step_s is None:
            self._grid_step_s = step_size
        grid_s, n = self._grid_step_s, self.step_count
        if step_size == grid_s and current_time == self.start_time_s + (n - 1) * grid_s:
            self.time_s = self.start_time_s + n * grid_s
        else:
            self._grid_step_s = float("nan")
            self.time_s = current_time + step_size

    # --- Real access by value reference (the exchange hot path) ----------------------------------
    _PARAMETER, _INPUT, _OUTPUT = 0, 1, 2

    def _real_table(self) -> dict[int, tuple[int, str | int]]:
        """value reference -> (parameter | input | output, name; for an output its index in the outputs) for the
        Real variables."""
        table: dict[int, tuple[int, str | int]] = {}
        for vr, var in self.slave.vars.items():
            if isinstance(var, Real):
                kind = {Fmi2Causality.parameter: self._PARAMETER, Fmi2Causality.input: self._INPUT,
                        Fmi2Causality.output: self._OUTPUT}[var.causality]
                table[vr] = (kind, self._output_index[var.name] if kind == self._OUTPUT else var.name)
        return table

    def get_real(self, vrs: list[int]) -> list[float]:
        """Values of Real variables; outputs are computed once for all the references asked."""
        table = self.__dict__.get("_table") or self.__dict__.setdefault("_table", self._real_table())
        try:
            entries = [table[vr] for vr in vrs]
        except KeyError:
            self.check_references("fmi2GetReal", vrs, "Real")
            raise
        outputs = None
        values = []
        for kind, name in entries:
            if kind == self._OUTPUT:  # name: the output's index
                if outputs is None:
                    outputs = self.current_outputs()
                values.append(outputs[name])
            elif kind == self._INPUT:
                values.append(self.inputs[name])
            else:
                values.append(self.parameter_values[name])
        return values

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        """Set Real inputs (outputs are invalidated) or parameters (the block is rebuilt)."""
        table = self.__dict__.get("_table") or self.__dict__.setdefault("_table", self._real_table())
        try:
            entries = [table[vr] for vr in vrs]
        except KeyError:
            self.check_references("fmi2SetReal", vrs, "Real")
            raise
        for (kind, name), value in zip(entries, values):
            if kind == self._INPUT:
                self.inputs[name] = value
            elif kind == self._PARAMETER:
                self.parameter_values[name] = value
                self.block = None
            else:
                self._call("fmi2SetReal", self._refuse_output_set, name)
        self._inputs_changed = True
        self._outputs = None

    # --- the exchange with coopfmu's binary (fmus/bridge.py): Real inputs and outputs as sequences in its order
    def bind_exchange(self, input_names: Sequence[str], output_names: Sequence[str]) -> None:
        """The order of the binary's Real inputs and outputs (its slots): :meth:`exchange_outputs` and
        :meth:`exchange_step` take and give values in it, without a value reference or a name per value."""
        self._exchange_inputs = tuple(input_names)
        order = [self._output_index[name] for name in output_names]
        #: the binary's order is the outputs' own (as our build makes it): the computed list is handed on as it is
        self._outputs_in_order = order == list(range(len(self._output_index)))
        self._pick_outputs = (operator.itemgetter(*order) if len(order) > 1 else
                              (lambda outputs: (outputs[order[0]],)) if order else (lambda outputs: ()))

    def take_real_inputs(self, values: Sequence[float]) -> None:
        """Every Real input, in :meth:`bind_exchange`'s order: what :meth:`set_real` does for inputs."""
        self.inputs.update(zip(self._exchange_inputs, values))
        self._inputs_changed = True
        self._outputs = None

    def exchange_outputs(self, inputs: Sequence[float] | None) -> Sequence[float]:
        """Take ``inputs`` (every Real input; None: none changed), then give every Real output in
        :meth:`bind_exchange`'s order, computed once from the block's state and the current inputs (as for
        :meth:`get_real`); an output the block could not compute raises its error (logged)."""
        if inputs is not None:
            self.take_real_inputs(inputs)
        outputs = self._outputs
        if outputs is None:
            outputs = self.current_outputs()
        # a list subclass (outputs the block cannot compute) is read item by item, so that those raise
        return outputs if self._outputs_in_order and type(outputs) is list else self._pick_outputs(outputs)

    def exchange_step(self, inputs: Sequence[float] | None, current_time: float, step_size: float) -> bool:
        """Take ``inputs`` (as :meth:`exchange_outputs`), then :meth:`do_step`."""
        if inputs is not None:
            self.take_real_inputs(inputs)
        return self.do_step(current_time, step_size)

    def current_outputs(self) -> Sequence[float]:
        """Every output (in the order of :meth:`output_ports`), computed once from the block's state and the current
        inputs (as for :meth:`get_real`); reading an output the block could not compute raises its error."""
        return self._outputs if self._outputs is not None else self._call("fmi2GetReal", self.outputs)

    @staticmethod
    def _refuse_output_set(name: str) -> None:
        raise ValueError(f"{name!r} is an output; FMI 2.0 does not allow setting it")

    def check_references(self, what: str, vrs: Any, kind: str) -> None:
        """Raise (and log) a clear error if a value reference is not a variable of type ``kind``.

        pythonfmu itself fails with a bare ``KeyError`` (logged as ``(vr,)``) on an unknown reference.
        """
        def check() -> None:
            variables = self.slave.vars
            for vr in vrs:
                var = variables.get(vr)
                if var is None:
                    known = sorted(variables)
                    span = f"{known[0]}..{known[-1]}" if known else "none"
                    raise ValueReferenceError(f"no variable has value reference {vr} "
                                              f"(this FMU's value references are {span})")
                if type(var).__name__ != kind:
                    raise ValueReferenceError(f"value reference {vr} is {var.name!r}, a {type(var).__name__} "
                                              f"variable, not {kind}")

        self._call(what, check)

    def _call(self, what: str, fn: Callable[..., Any], *args: Any, t: float | None = None) -> Any:
        try:
            return fn(*args)
        except Exception as exc:
            self._log_failure(what, exc, t)
            raise

    def _log_failure(self, what: str, exc: Exception, t: float | None) -> None:
        """Log the exception being handled as an error of the FMI call ``what`` at ``t`` (default: the block's
        time), with its traceback."""
        when = self.time_s if t is None else t
        self.slave.log(f"{what} at t = {when:.12g} s: {type(exc).__name__}: {exc}\n"
                       f"{traceback.format_exc(limit=4)}", Fmi2Status.error)

    # --- FMU state ------------------------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        self.ensure_block()
        return copy.deepcopy({"time_s": self.time_s, "step_count": self.step_count,
                              "start_time_s": self.start_time_s, "grid_step_s": self._grid_step_s,
                              "parameters": self.parameter_values, "inputs": self.inputs,
                              "inputs_changed": self._inputs_changed, "block": self.block_state()})

    def set_state(self, state: Mapping[str, Any]) -> None:
        state = copy.deepcopy(dict(state))
        if self.block is None or state["parameters"] != self._block_parameters:
            self.parameter_values = state["parameters"]
            self.block = None  # a restore to other parameters rebuilds the models (costly, rare)
        self.inputs = state["inputs"]
        self.ensure_block()
        self.set_block_state(state["block"])
        self.time_s = state["time_s"]
        self.step_count = state["step_count"]
        self.start_time_s = state["start_time_s"]
        self._grid_step_s = state["grid_step_s"]
        self._inputs_changed = state.get("inputs_changed", True)
        self._outputs = None


class Seed002Adapter(Adapter):
    """An adapter of a seed-002 block (EH_Plant, EH_Object, EH_Ctrl): exchanged at the seed's 9 ms, its
    DefaultExperiment one run of the scenario."""

    default_experiment = DefaultExperiment(step_size_s=0.009, stop_time_s=120.006)


def state_to_bytes(state: Any, owner: str) -> bytes:
    """A serialized FMU state for pythonfmu's own binaries: ``state`` encoded data-only, with the FMU and build it
    belongs to (``owner``, e.g. ``"CoopfmuPlant 3f2a..."``)."""
    return state_codec.encode({"owner": owner, "state": state})


def state_from_bytes(data: bytes, owner: str) -> Any:
    """The state of :func:`state_to_bytes`; raises :class:`~fmus.state_codec.StateFormatError` for bytes of another
    FMU or build and for anything that is not such a state (no code from ``data`` ever runs)."""
    record = state_codec.decode(data)
    if not isinstance(record, dict) or set(record) != {"owner", "state"}:
        raise state_codec.StateFormatError("not a serialized coopfmu FMU state")
    if record["owner"] != owner:
        raise state_codec.StateFormatError(f"a state of {record['owner']!r}, not of this FMU ({owner!r})")
    return record["state"]
