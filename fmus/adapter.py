"""What every coopfmu FMU adapter shares: FMI variables bound to a pure block, no physics.

An adapter is composed into a pythonfmu slave (the generated FMU script holds a class deriving directly
from ``Fmi2Slave``, as pythonfmu's loader requires, and forwards every FMI call here). It

* exposes parameters taken from the parameter source as FMI parameters (names, SI units, descriptions
  and start values from ``foundation/data/*.toml``), validated with the same rules as the loader;
* keeps inputs as plain floats and computes outputs lazily from the block's state and the current
  inputs, so declared direct feedthrough holds between ``fmi2SetReal`` and ``fmi2GetReal``;
* saves and restores the **whole** state (parameters, inputs, time, the block's hidden state) for
  ``fmi2GetFMUstate``/``fmi2SetFMUstate`` and serialization, encoded data-only (:mod:`.state_codec`: numbers,
  strings, arrays; never pickle);
* turns every exception into a log message naming the FMI call and the time before re-raising it, so
  the importer's log shows it (our binary, ``fmus/native/``, then answers fmi2Error for that instance only;
  pythonfmu's own binary maps any Python exception to fmi2Fatal).
"""
from __future__ import annotations

import copy
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real, String

from foundation import params as P

from . import state_codec
from .ports import ScalarSpec, parameter_scalars, toml_comments


@dataclass(frozen=True)
class PortSpec:
    """An input or output port: FMI name, SI unit, description."""

    name: str
    unit: str
    description: str
    kind: str = "Real"


@dataclass(frozen=True)
class ExperimentKeys:
    """Dotted parameter keys of an FMU's DefaultExperiment: the step size the block is meant for and its
    scenario's start and stop time [s] (None: not written)."""

    step_size: str
    stop_time: str
    start_time: str | None = None


class ValueReferenceError(LookupError):
    """An FMI call named a value reference that is not a variable of the requested type."""


class Adapter:
    """Base of the block adapters. Subclasses define the ports and the calls into their block."""

    #: scenario parameter file the adapter's parameters come from
    scenario = "circle"
    #: dotted keys exposed as FMI parameters, and their renaming to FMI names
    parameter_keys: tuple[str, ...] = ()
    parameter_rename: Mapping[str, str] = {}
    #: the FMU's DefaultExperiment, read from the parameter source at build time
    default_experiment_keys: ExperimentKeys | None = None

    def __init__(self, slave: Any):
        self.slave = slave
        self.time_s = 0.0
        self.start_time_s = 0.0
        self.step_count = 0
        self._grid_step_s: float | None = None
        self.block: Any = None
        self._outputs: dict[str, float] | None = None
        #: an input was set since the block last took the inputs (see :meth:`take_inputs`)
        self._inputs_changed = True
        parameter_file = self.parameter_file(getattr(slave, "resources", None))
        self._defaults = P.load(self.scenario, path=parameter_file)
        self.configure(self._defaults)
        comments = toml_comments(parameter_file)
        self.parameter_specs: list[ScalarSpec] = parameter_scalars(
            self._defaults, self.parameter_keys, comments, self.parameter_rename)
        self.parameter_values: dict[str, Any] = {s.name: s.start for s in self.parameter_specs}
        #: SI unit and description of every variable, for the modelDescription post-processing
        self.units: dict[str, str] = {s.name: s.unit for s in self.parameter_specs if s.kind == "Real"}
        self.descriptions: dict[str, str] = {s.name: s.description for s in self.parameter_specs}
        self.inputs: dict[str, Any] = {}
        for spec in self.parameter_specs:
            self._register_parameter(spec)
        for port, start in self.extra_parameters():
            self.parameter_values[port.name] = start
            self._register_parameter(ScalarSpec(port.name, "", None, port.kind, start, port.unit,
                                                port.description))
            self.descriptions[port.name] = port.description
            if port.kind == "Real":
                self.units[port.name] = port.unit
        for port in self.input_ports():
            self.inputs[port.name] = self.input_start(port.name)
            self._register_input(port)
            self.units[port.name], self.descriptions[port.name] = port.unit, port.description
        for port in self.output_ports():
            self._register_output(port)
            self.units[port.name], self.descriptions[port.name] = port.unit, port.description

    @classmethod
    def parameter_file(cls, resources: str | None) -> Path:
        """The parameter file (``foundation/data/<scenario>.toml``) shipped in *this* FMU's resources.

        Inside an FMU our packages are relocated to ``coopfmu_<hash>``; modules of that name are shared by
        every FMU of the process built from the same sources, and their ``__file__`` may point into
        another instance's (possibly already deleted) extraction folder. Each instance therefore reads
        the file from the resources folder the importer gave it.
        """
        package = __name__.split(".")[0]
        if resources and package.startswith("coopfmu_"):
            path = Path(resources) / package / "foundation" / "data" / f"{cls.scenario}.toml"
            if path.is_file():
                return path
            raise FileNotFoundError(f"FMU resources {resources} hold no parameter file {path}")
        return P.scenario_file(cls.scenario)

    # --- to be provided by the block adapters -------------------------------------------------
    def configure(self, defaults: dict[str, Any]) -> None:
        """Set instance-level choices (e.g. ``parameter_keys``) from the default parameters."""

    def dependencies(self) -> dict[str, list[str]]:
        """Inputs each output depends on directly (FMI ModelStructure); empty list = state only."""
        raise NotImplementedError

    def input_ports(self) -> list[PortSpec]:
        return []

    def output_ports(self) -> list[PortSpec]:
        return []

    def input_start(self, name: str) -> float:
        """Start value of an input (the value used until the importer sets one)."""
        return 0.0

    def extra_parameters(self) -> list[tuple[PortSpec, Any]]:
        """Parameters not taken from the parameter file (e.g. initial joint angles)."""
        return []

    def make_block(self, params: dict[str, Any]) -> Any:
        raise NotImplementedError

    def compute_outputs(self) -> dict[str, float]:
        raise NotImplementedError

    def step_block(self, t: float, h: float) -> None:
        raise NotImplementedError

    def block_state(self) -> Any:
        return self.block.get_state()

    def set_block_state(self, state: Any) -> None:
        self.block.set_state(state)

    # --- FMI variable registration ------------------------------------------------------------
    def _register_parameter(self, spec: ScalarSpec) -> None:
        name = spec.name

        def get() -> Any:
            return self.parameter_values[name]

        def set_(value: Any) -> None:
            self.parameter_values[name] = value
            self.block = None  # rebuilt from the new values
            self._outputs = None

        cls = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}[spec.kind]
        self.slave.register_variable(cls(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                         description=spec.description or None, getter=get, setter=set_))

    def _register_input(self, port: PortSpec) -> None:
        name = port.name

        def get() -> Any:
            return self.inputs[name]

        def set_(value: Any) -> None:
            self.inputs[name] = value
            self._inputs_changed = True
            self._outputs = None

        cls = {"Real": Real, "Integer": Integer, "Boolean": Boolean}[port.kind]
        kwargs = {} if port.kind == "Real" else {"variability": Fmi2Variability.discrete}
        self.slave.register_variable(cls(name, causality=Fmi2Causality.input, description=port.description,
                                         getter=get, setter=set_, **kwargs))

    def _register_output(self, port: PortSpec) -> None:
        name = port.name

        def get() -> float:
            return self._call("fmi2GetReal", lambda: self.outputs()[name])

        self.slave.register_variable(Real(name, causality=Fmi2Causality.output, initial=Fmi2Initial.exact,
                                          description=port.description, getter=get))

    # --- parameters -> model parameters ---------------------------------------------------------
    def model_parameters(self) -> dict[str, Any]:
        """The parameter dict of the scenario with this FMU's parameter values applied and validated."""
        params = copy.deepcopy(self._defaults)
        for spec in self.parameter_specs:
            if not spec.key:
                continue
            value = self.parameter_values[spec.name]
            if spec.element is None:
                P.set_by_key(params, spec.key, value, source=f"FMU parameter {spec.name}")
            else:
                current = list(P.get_by_key(params, spec.key))
                current[spec.element] = value
                P.set_by_key(params, spec.key, current, source=f"FMU parameter {spec.name}")
        try:
            P.validate(params, source="FMU parameters")
        except P.ParameterError as exc:
            raise P.ParameterError(self._fmi_names_in(str(exc))) from None
        return params

    def _fmi_names_in(self, message: str) -> str:
        """Rewrite dotted parameter keys in a message to this FMU's variable names."""
        for prefix, new in self.parameter_rename.items():
            message = message.replace(prefix + ".", new + ".")
        return message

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

    def outputs(self) -> dict[str, float]:
        if self._outputs is None:
            self.ensure_block()
            self._outputs = self.compute_outputs()
        return self._outputs

    def setup_experiment(self, start_time: float) -> None:
        self.time_s = float(start_time)
        self.start_time_s = float(start_time)
        self.step_count = 0
        self._grid_step_s = None

    def _grid_time(self, n: int) -> float:
        return self.start_time_s + n * self._grid_step_s

    def exit_initialization_mode(self) -> None:
        self._call("fmi2ExitInitializationMode", self._rebuild)

    def _rebuild(self) -> None:
        self.block = None
        self.ensure_block()

    def do_step(self, current_time: float, step_size: float) -> bool:
        def step() -> bool:
            if not step_size > 0.0:
                raise ValueError(f"communication step size must be > 0 s, got {step_size!r}")
            self.ensure_block()
            self.step_block(current_time, step_size)
            self.step_count += 1
            # On a uniform grid the time is t0 + n h from the step counter (no accumulated rounding), so
            # outputs are evaluated at exactly the time the master's grid names.
            if self._grid_step_s is None:
                self._grid_step_s = step_size
            if step_size == self._grid_step_s and current_time == self._grid_time(self.step_count - 1):
                self.time_s = self._grid_time(self.step_count)
            else:
                self._grid_step_s = float("nan")
                self.time_s = current_time + step_size
            self._outputs = None
            return True

        return self._call("fmi2DoStep", step, t=current_time)

    # --- Real access by value reference (the exchange hot path) ----------------------------------
    _PARAMETER, _INPUT, _OUTPUT = 0, 1, 2

    def _real_table(self) -> dict[int, tuple[int, str]]:
        """value reference -> (parameter | input | output, name) for the Real variables."""
        table: dict[int, tuple[int, str]] = {}
        for vr, var in self.slave.vars.items():
            if isinstance(var, Real):
                kind = {Fmi2Causality.parameter: self._PARAMETER, Fmi2Causality.input: self._INPUT,
                        Fmi2Causality.output: self._OUTPUT}[var.causality]
                table[vr] = (kind, var.name)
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
            if kind == self._OUTPUT:
                if outputs is None:
                    outputs = self._outputs if self._outputs is not None else self._call("fmi2GetReal", self.outputs)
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

    # --- bulk access for coopfmu's binary (fmus/bridge.py): set_real of every Real input, get_real of every output
    def set_real_inputs(self, names: Sequence[str], values: Sequence[float]) -> None:
        """Set the Real inputs ``names`` (all of them, in one go): what :meth:`set_real` does for inputs."""
        self.inputs.update(zip(names, values))
        self._inputs_changed = True
        self._outputs = None

    def current_outputs(self) -> Mapping[str, Any]:
        """Every output by name, computed once from the block's state and the current inputs (as for
        :meth:`get_real`); reading an output the block could not compute raises its error."""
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
            when = self.time_s if t is None else t
            self.slave.log(f"{what} at t = {when:.12g} s: {type(exc).__name__}: {exc}\n"
                           f"{traceback.format_exc(limit=4)}", Fmi2Status.error)
            raise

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


class MetadataProbe:
    """Stands in for the pythonfmu slave when an adapter is instantiated only to read its variables'
    metadata (the build's modelDescription patch, the SSP parameter bindings)."""

    def register_variable(self, var: Any, nested: bool = True) -> None:
        pass

    def log(self, *args: Any, **kwargs: Any) -> None:
        pass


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
