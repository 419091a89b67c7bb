"""The Python side of coopfmu's FMI 2.0 co-simulation binary (``fmus/native/coopfmu_fmi2.c``).

The binary implements the FMI 2.0 API in C: the state machine, every argument check, and the values of all
variables, in C arrays. It enters Python only to run the model: one :class:`Bridge` per FMU instance drives the
block's pythonfmu ``Fmi2Slave`` through its public methods (``set_real``, ``get_real``, ``do_step``, ...), so any
slave works, ours or another pythonfmu script; the slaves our build generates, which forward those to a coopfmu
adapter, exchange Real values with the adapter itself, as sequences in slot order (:meth:`Bridge._exchange_of`).
This module depends on the standard library and :mod:`.state_codec` only.

Contract (the C side holds the GIL for every call; every method but :func:`open_instance` and :meth:`Bridge.layout`
answers with an ``int`` code: bits 0-7 the ``fmi2Status``, :data:`HAS_LOG` when messages wait in
:meth:`Bridge.drain_log`, :data:`OUTPUTS_READY` when the output values were just written, :data:`TERMINATED` when
the slave's ``do_step`` returned False, :data:`INTERRUPTED` when a KeyboardInterrupt hit the model; a method never
raises, a failure is ``fmi2Error`` with its message logged):

1. ``open_instance(script, class_name, instance_name, resources, visible)`` (``fmi2Instantiate``) imports the FMU
   script, creates the slave and returns its Bridge; :meth:`Bridge.layout` describes every variable once (value
   reference, type, causality, variability, initial, slot, name, start value), each output's direct dependencies,
   and whether outputs are computed right after each step (see :data:`LAYOUT_MAGIC`).
2. :meth:`Bridge.bind` hands over memoryviews on the C arrays: Real, Integer and Boolean values by slot (each
   type's outputs first), the ``changed`` list of value references, the per-variable ``failed`` flags.
3. Before every entry that runs the model, the C side lists in ``changed[:n]`` the variables the host set since
   Python last saw them (no repeats; Strings come first through :meth:`Bridge.set_strings`; ``n = -k`` when they
   are ``k`` Real inputs and nothing else: the Real inputs are one slice of the Real array, which a coopfmu
   adapter takes whole, see :meth:`Bridge._apply`); the entry passes them to the slave (``set_real`` ...) and
   then does one thing: set up, enter or exit initialization, compute the
   outputs (:meth:`Bridge.refresh`: all outputs into their slots, each that cannot be computed flagged in ``failed``
   with its reason kept for :meth:`Bridge.output_error`), step (:meth:`Bridge.step`), terminate. For a coopfmu
   adapter the binary runs step and refresh itself (``fmus/native/coopfmu_exchange.c``: the adapter's methods of
   :meth:`Bridge.exchange_entries`, called from C) and hands back to :meth:`Bridge.exchange_failed` and
   :meth:`Bridge.exchange_outputs_taken` whatever is not plain floats.
4. FMU state: :meth:`Bridge.get_state` returns the slave's state encoded data-only (:mod:`.state_codec`),
   :meth:`Bridge.set_state` checks such bytes against the instance's own state before using them;
   :meth:`Bridge.reset` replaces the slave with a fresh one, as ``fmi2Instantiate`` made it.
5. Messages: the slave's own log queue and this module's messages, as records of
   ``u8 status, u16 category length, category, u32 message length, message`` (UTF-8, little-endian).
"""
from __future__ import annotations

import importlib
import struct
import traceback
from typing import Any, Callable

from . import state_codec

OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3
HAS_LOG = 0x100
OUTPUTS_READY = 0x200
TERMINATED = 0x400
INTERRUPTED = 0x800  # a KeyboardInterrupt hit the model: the binary re-raises it in the host's main thread
#: the variable table's format tag (see :meth:`Bridge.layout`)
LAYOUT_MAGIC = b"CFL1"
TYPES = ("Real", "Integer", "Boolean", "String")
CAUSALITIES = ("parameter", "calculatedParameter", "input", "output", "local", "independent")
VARIABILITIES = ("constant", "fixed", "tunable", "discrete", "continuous")
INITIALS = ("none", "exact", "approx", "calculated")
ALL_INPUTS = -1  # an output's dependency count when it may depend on every input (FMI 2.0's default)


def open_instance(script: str, class_name: str, instance_name: str, resources: str, visible: int) -> "Bridge":
    """The Bridge of a new instance of ``class_name`` (an ``Fmi2Slave``) from the FMU script module ``script``.

    Raises what the import or the slave's constructor raises (``fmi2Instantiate`` then returns NULL with it)."""
    module = importlib.import_module(script)
    slave_class = getattr(module, class_name, None)
    if not isinstance(slave_class, type):
        raise LookupError(f"the FMU script {module.__file__} defines no class {class_name!r}")
    return Bridge(slave_class, dict(instance_name=instance_name, resources=resources, visible=bool(visible)))


def _entry_name(t: float | None) -> str:
    """How a failure names the step at ``t`` s, or (None) the refresh of the outputs."""
    return "fmi2GetReal" if t is None else f"fmi2DoStep at t = {t!r} s"


class _Variable:
    __slots__ = ("vr", "name", "type", "causality", "variability", "initial", "slot", "var")

    def __init__(self, var: Any, slot: int):
        self.var, self.vr, self.name, self.slot = var, int(var.value_reference), var.name, slot
        self.type = TYPES.index(type(var).__name__)
        self.causality = CAUSALITIES.index(var.causality.name) if var.causality is not None else 4
        self.variability = VARIABILITIES.index(var.variability.name) if var.variability is not None else 4
        self.initial = INITIALS.index(var.initial.name) if var.initial is not None else 0


class Bridge:
    """One FMU instance: its slave, the views on the binary's arrays, and the messages for the host."""

    def __init__(self, slave_class: type, kwargs: dict[str, Any]):
        self._slave_class, self._kwargs = slave_class, kwargs
        self._log: list[tuple[int, str, str]] = []
        self._output_errors: dict[int, str] = {}
        self._views: list[memoryview] = []
        self._take_slave(slave_class(**kwargs))

    def _take_slave(self, slave: Any) -> None:
        """Use ``slave`` (at creation and fmi2Reset): its variables, in the lookups the entries use."""
        self.slave = slave
        #: the slave's log queue (pythonfmu's Fmi2Slave.log appends to it)
        self._queue: list[Any] = getattr(slave, "log_queue", None)
        if self._queue is None:
            self._queue = []
        self._variables = self._table()
        self._by_vr = {v.vr: v for v in self._variables}
        self._outputs = [[v for v in self._variables if v.causality == 3 and v.type == t] for t in range(4)]
        self._output_vrs = [[v.vr for v in outputs] for outputs in self._outputs]
        self._output_types = [t for t in range(3) if self._outputs[t]]
        self._real_slot = [-1] * (max((v.vr for v in self._variables), default=-1) + 1)
        for v in self._variables:
            if v.type == 0:
                self._real_slot[v.vr] = v.slot
        real_inputs = sorted((v for v in self._variables if v.type == 0 and v.causality == 2), key=lambda v: v.slot)
        self._real_inputs = [v.vr for v in real_inputs]  # slots n_real_outputs ... + len - 1 (see _table)
        self._real_input_names = [v.name for v in real_inputs]
        self._getters = (slave.get_real, slave.get_integer, slave.get_boolean)
        self._exchange = self._exchange_of(slave)
        self._output_errors.clear()

    def _exchange_of(self, slave: Any) -> Any:
        """The coopfmu adapter of a slave our build generated (fmus/build.py: its ``do_step``, ``set_real`` and
        ``get_real`` forward to the adapter), bound to this table's order: it takes every Real input and gives
        every output as sequences in slot order, one call each (fmus/adapter.py, ``exchange_*``); None for
        any other slave, or when the outputs are not all Real."""
        adapter = getattr(slave, "_adapter", None)
        if not hasattr(adapter, "bind_exchange") or self._output_types != [0]:
            return None
        adapter.bind_exchange(self._real_input_names, [v.name for v in self._outputs[0]])
        return adapter

    # --- the variable table ---------------------------------------------------------------------------------
    def _table(self) -> list[_Variable]:
        """Every variable with its slot in the array of its type: the outputs first, then the inputs, then the rest,
        each group in value-reference order (so all Real inputs are one slice, see :meth:`_apply`)."""
        def group(var: Any) -> int:
            causality = var.causality.name if var.causality is not None else "local"
            return {"output": 0, "input": 1}.get(causality, 2)

        slots = [0, 0, 0, 0]
        out: list[_Variable] = []
        for var in sorted(self.slave.vars.values(), key=lambda v: (group(v), v.value_reference)):
            t = TYPES.index(type(var).__name__)
            out.append(_Variable(var, slots[t]))
            slots[t] += 1
        return sorted(out, key=lambda v: v.vr)

    def _dependencies(self) -> dict[int, list[int] | None]:
        """Output vr -> the input vrs it depends on directly (None: all), as the FMU's ModelStructure declares:
        from the coopfmu adapter when the slave has one, else FMI 2.0's default (every input)."""
        outputs = [v for v in self._variables if v.causality == 3]
        adapter = getattr(self.slave, "_adapter", None)
        if adapter is None or not hasattr(adapter, "dependencies"):
            return {v.vr: None for v in outputs}
        by_name = {v.name: v.vr for v in self._variables}
        declared = adapter.dependencies()
        return {v.vr: ([by_name[n] for n in declared[v.name]] if v.name in declared else None) for v in outputs}

    def layout(self) -> bytes:
        """``CFL1``, u32 n, n x (u32 vr, u8 type, u8 causality, u8 variability, u8 initial, u32 slot, u16 name
        length, name), n start values (Real f64, Integer i32, Boolean u8, String u32 length + UTF-8), u32 outputs,
        per output u32 vr, i32 dependency count (-1: all inputs) and the input vrs, u8 eager (1: every output
        depends on no input, so :meth:`step` computes them all)."""
        out = bytearray(LAYOUT_MAGIC) + struct.pack("<I", len(self._variables))
        for v in self._variables:
            name = v.name.encode("utf-8")
            out += struct.pack("<IBBBBIH", v.vr, v.type, v.causality, v.variability, v.initial, v.slot, len(name))
            out += name
        for v in self._variables:
            out += self._start_value(v)
        deps = self._dependencies()
        out += struct.pack("<I", len(deps))
        for vr, inputs in deps.items():
            out += struct.pack("<Ii", vr, ALL_INPUTS if inputs is None else len(inputs))
            out += b"".join(struct.pack("<I", i) for i in inputs or [])
        eager = all(inputs == [] for inputs in deps.values())
        return bytes(out + struct.pack("<B", int(eager)))

    def _start_value(self, v: _Variable) -> bytes:
        """The variable's value as the slave holds it now; outputs (computed later) start at 0."""
        if v.causality == 3:
            value = None
        else:
            value = v.var.getter() if v.var.getter is not None else None
        if v.type == 0:  # -0.0 stays -0.0: a coopfmu adapter takes every Real input from the array (see _apply)
            return struct.pack("<d", 0.0 if value is None else float(value))
        if v.type == 1:
            return struct.pack("<i", int(value or 0))
        if v.type == 2:
            return struct.pack("<B", int(bool(value)))
        data = ("" if value is None else str(value)).encode("utf-8")
        return struct.pack("<I", len(data)) + data

    # --- shared memory ----------------------------------------------------------------------------------------
    def bind(self, reals: memoryview, integers: memoryview, booleans: memoryview, changed: memoryview,
             failed: memoryview) -> int:
        """Take the views on the binary's arrays (released again by :meth:`close`)."""
        self._raw = [reals, integers, booleans, changed, failed]
        self._values = [reals.cast("d"), integers.cast("i"), booleans.cast("i")]
        self._changed, self._failed = changed.cast("I"), failed.cast("B")
        self._views = [*self._values, self._changed, self._failed]
        self._pack = [struct.Struct(f"<{len(self._outputs[t])}{'dii'[t]}").pack_into for t in range(3)]
        first = len(self._outputs[0])
        self._real_input_values = self._values[0][first:first + len(self._real_inputs)]
        self._views.insert(0, self._real_input_values)
        return OK

    def close(self) -> int:
        """Release the views (the C arrays are freed next) and the slave."""
        for view in self._views + getattr(self, "_raw", []):
            try:
                view.release()
            except BufferError:  # a view still exported somewhere: dropped with this bridge all the same
                pass
        self._views, self._raw, self.slave = [], [], None
        return OK

    # --- entries ----------------------------------------------------------------------------------------------
    def _entry(self, what: str, fn: Callable[[], int]) -> int:
        """Run one entry: its code, or fmi2Error with one message saying why."""
        queued = len(self._queue)
        try:
            code = fn()
        except BaseException as exc:  # noqa: BLE001 -- nothing may propagate into C
            code = self._failure(what, exc, queued)
        return code | (HAS_LOG if self._log or self._queue else 0)

    def _failure(self, what: str, exc: BaseException, queued: int) -> int:
        """fmi2Error, with the slave's own message if it logged an error since ``queued``, else the exception's.
        Nothing may unwind into C: a KeyboardInterrupt is flagged, and the binary raises it again in the host's
        main thread once the call has returned (PyErr_SetInterrupt), so Ctrl-C still stops a Python host."""
        if not any(int(m.status) >= ERROR for m in self._queue[queued:]):
            trace = "".join(traceback.format_exception(exc, limit=6))  # from exc itself: the binary calls this too
            self._log.append((ERROR, "logStatusError", f"{what}: {type(exc).__name__}: {exc}\n{trace}"))
        return ERROR | (INTERRUPTED if isinstance(exc, KeyboardInterrupt) else 0)

    def _apply(self, n: int) -> None:
        """Hand the variables the host set (``changed[:n]``) to the slave: one ``set_real`` when all are Real
        (the exchange), else one call per type. ``n = -k``: ``k`` Real inputs and nothing else (a master's usual
        exchange); a coopfmu adapter then takes every Real input, one slice of the Real array (those not set
        hold the values it already has: the array and the adapter start alike and see every set and state
        restore alike), another slave ``set_real`` of the ``k`` (of all of them, in slot order, when ``k`` is
        their number)."""
        if n < 0:
            if self._exchange is not None:
                self._exchange.take_real_inputs(self._real_input_values.tolist())
            elif -n == len(self._real_inputs):
                self.slave.set_real(self._real_inputs, self._real_input_values.tolist())
            else:
                vrs, reals, slot = self._changed[:-n].tolist(), self._values[0], self._real_slot
                self.slave.set_real(vrs, [reals[slot[vr]] for vr in vrs])
            return
        if not n:
            return
        vrs = self._changed[:n].tolist()
        slots = [self._real_slot[vr] for vr in vrs]
        if min(slots) >= 0:
            reals = self._values[0]
            self.slave.set_real(vrs, [reals[k] for k in slots])
            return
        groups: list[list[_Variable]] = [[], [], []]
        for vr in vrs:
            v = self._by_vr[vr]
            if v.type < 3:  # Strings come through set_strings
                groups[v.type].append(v)
        setters = (self.slave.set_real, self.slave.set_integer, self.slave.set_boolean)
        for t, group in enumerate(groups):
            if group:
                values = self._values[t]
                setters[t]([v.vr for v in group], [bool(values[v.slot]) if t == 2 else values[v.slot]
                                                   for v in group])

    def set_strings(self, vrs: list[int], values: list[str]) -> int:
        return self._entry("fmi2SetString", lambda: self.slave.set_string(list(vrs), list(values)) or OK)

    def setup_experiment(self, n: int, tolerance_defined: int, tolerance: float, start: float, stop_defined: int,
                         stop: float) -> int:
        def run() -> int:
            self._apply(n)
            self.slave.setup_experiment(start, stop if stop_defined else None, tolerance if tolerance_defined else None)
            return OK
        return self._entry("fmi2SetupExperiment", run)

    def enter_initialization_mode(self, n: int) -> int:
        return self._entry("fmi2EnterInitializationMode", lambda: self._apply(n) or
                           self.slave.enter_initialization_mode() or OK)

    def exit_initialization_mode(self, n: int) -> int:
        return self._entry("fmi2ExitInitializationMode", lambda: self._apply(n) or
                           self.slave.exit_initialization_mode() or OK)

    def terminate(self, n: int) -> int:
        return self._entry("fmi2Terminate", lambda: self._apply(n) or self.slave.terminate() or OK)

    # the two entries of the exchange: written out, without the closures of _entry (they run every step); with a
    # coopfmu adapter the Real inputs go in with the adapter's own entry (n < 0: see _apply)
    def refresh(self, n: int) -> int:
        """The host reads an output that is not current: take the changed inputs, compute every output."""
        queued = len(self._queue)
        try:
            if n < 0 and self._exchange is not None:
                code = self._write_outputs(self._real_input_values.tolist())
            else:
                if n:
                    self._apply(n)
                code = self._write_outputs()
        except BaseException as exc:  # noqa: BLE001 -- nothing may propagate into C
            code = self._failure(_entry_name(None), exc, queued)
        return code | HAS_LOG if self._log or self._queue else code

    def step(self, n: int, t: float, h: float, eager: int) -> int:
        """``fmi2DoStep``: the changed inputs, one step of the slave, then (``eager``) all outputs."""
        queued = len(self._queue)
        try:
            exchange = self._exchange
            if n < 0 and exchange is not None:
                going = exchange.exchange_step(self._real_input_values.tolist(), t, h)
            else:
                if n:
                    self._apply(n)
                going = self.slave.do_step(t, h) if exchange is None else exchange.exchange_step(None, t, h)
            if not going:
                code = DISCARD | TERMINATED
            else:
                code = self._write_outputs() if eager else OK
        except BaseException as exc:  # noqa: BLE001 -- nothing may propagate into C
            code = self._failure(_entry_name(t), exc, queued)
        return code | HAS_LOG if self._log or self._queue else code

    def _write_outputs(self, real_inputs: list[float] | None = None) -> int:
        """Every output into its slot (a coopfmu adapter first takes ``real_inputs``, every Real input, when
        given); one that cannot be computed is flagged in ``failed``, its reason kept."""
        if self._exchange is not None:  # Real outputs only (see _exchange_of)
            queued = len(self._queue)
            try:
                values = self._exchange.exchange_outputs(real_inputs)
            except Exception as exc:  # noqa: BLE001 -- find which outputs fail, keep the others
                return self._exchanged(None, exc, queued)
            return self._exchanged(values, None, queued)
        for t in self._output_types:
            queued = len(self._queue)
            try:
                values = self._getters[t](self._output_vrs[t])
                if self._output_errors:
                    self._clear_failures(self._outputs[t])
            except Exception:  # noqa: BLE001 -- find which outputs fail, keep the others
                values = self._each_output(t, queued)
            self._pack[t](self._raw[t], 0, *values)
        return OK | OUTPUTS_READY

    def _exchanged(self, values: Any, exc: Exception | None, queued: int) -> int:
        """The Real outputs into their slots, as the adapter's ``exchange_outputs`` gave them, or (it raised
        ``exc``) one by one, keeping what they log since ``queued``."""
        if exc is None:
            if self._output_errors:
                self._clear_failures(self._outputs[0])
        else:
            values = self._each_output(0, queued)
        self._pack[0](self._raw[0], 0, *values)
        return OK | OUTPUTS_READY

    def _each_output(self, t: int, queued: int) -> list[Any]:
        """The outputs of type ``t`` one by one, after computing them all failed: what the attempts logged since
        ``queued`` is told when the host reads a failed output (:meth:`output_error`), once."""
        values = [self._one_output(self._getters[t], v) for v in self._outputs[t]]
        del self._queue[queued:]
        return values

    def _clear_failures(self, outputs: list[_Variable]) -> None:
        for v in outputs:
            self._failed[v.vr] = 0
            self._output_errors.pop(v.vr, None)

    def _one_output(self, getter: Callable[[list[int]], list[Any]], v: _Variable) -> Any:
        try:
            value = getter([v.vr])[0]
            self._failed[v.vr] = 0
            self._output_errors.pop(v.vr, None)
            return value
        except Exception as exc:  # noqa: BLE001 -- reported when the host reads this output
            self._failed[v.vr] = 1
            self._output_errors[v.vr] = f"{type(exc).__name__}: {exc}"
            return float("nan") if v.type == 0 else 0

    # --- the exchange the binary runs itself (fmus/native/coopfmu_exchange.c) ---------------------------------
    # With a coopfmu adapter, the binary's step and refresh call the adapter's exchange_step and exchange_outputs
    # directly and write plain float outputs into the Real array; whatever else comes back, and every exception,
    # is handed to the two methods below, which end the entry as step and refresh do. ``t``: the step's time, None
    # for a refresh (fmi2GetReal).
    def exchange_entries(self) -> tuple[Any, ...] | None:
        """What the binary calls and reads itself: the adapter's bound ``exchange_step`` and ``exchange_outputs``,
        the slave's log queue, this bridge's log, the reasons of failed outputs (the lists and the dict change
        only at :meth:`_take_slave`: the binary asks again after :meth:`reset`); None without a coopfmu adapter."""
        if self._exchange is None or type(self._queue) is not list:
            return None
        return (self._exchange.exchange_step, self._exchange.exchange_outputs, self._queue, self._log,
                self._output_errors)

    def exchange_failed(self, t: float | None, exc: BaseException, queued: int) -> int:
        """The entry's end after ``exc`` (from ``exchange_step``, or a KeyboardInterrupt from ``exchange_outputs``),
        ``queued`` messages in the slave's queue when it began."""
        code = self._failure(_entry_name(t), exc, queued)
        return code | HAS_LOG if self._log or self._queue else code

    def exchange_outputs_taken(self, t: float | None, values: Any, exc: BaseException | None, entry_queued: int,
                               outputs_queued: int) -> int:
        """The entry's end after ``exchange_outputs`` gave ``values`` the binary did not write, or raised ``exc``;
        the slave's queue held ``entry_queued`` messages when the entry began, ``outputs_queued`` before the call."""
        if exc is not None and not isinstance(exc, Exception):
            return self.exchange_failed(t, exc, entry_queued)
        try:
            code = self._exchanged(values, exc, outputs_queued)
        except BaseException as error:  # noqa: BLE001 -- nothing may propagate into C
            return self.exchange_failed(t, error, entry_queued)
        return code | HAS_LOG if self._log or self._queue else code

    def output_error(self, vr: int) -> str:
        """Why the output ``vr`` could not be computed from the current state and inputs."""
        return self._output_errors.get(int(vr), "not computed")

    def get_strings(self, vrs: list[int]) -> list[str] | None:
        """String outputs and locals as the slave computes them now (None: it failed, message logged)."""
        out: list[str] = []
        code = self._entry("fmi2GetString", lambda: out.extend(str(s) for s in self.slave.get_string(list(vrs)))
                           or OK)
        return out if code & 0xFF < ERROR else None

    # --- FMU state --------------------------------------------------------------------------------------------
    def get_state(self, n: int) -> bytes:
        """The slave's whole state, data-only (b"" when it failed: the message is logged)."""
        out: list[bytes] = []
        self._entry("fmi2GetFMUstate", lambda: self._apply(n) or out.append(
            state_codec.encode(self.slave._get_fmu_state())) or OK)
        return out[0] if out else b""

    def _checked(self, blob: bytes) -> Any:
        state = state_codec.decode(blob)
        problem = state_codec.same_structure(self.slave._get_fmu_state(), state)
        if problem:
            raise state_codec.StateFormatError(f"the state does not fit this instance: {problem}")
        return state

    def check_state(self, blob: bytes) -> int:
        """``fmi2DeSerializeFMUstate``: are these bytes (the model's part) a state of this instance?"""
        return self._entry("fmi2DeSerializeFMUstate", lambda: self._checked(blob) and OK)

    def set_state(self, blob: bytes) -> int:
        """Restore bytes of :meth:`get_state`, after checking they have this instance's structure."""
        return self._entry("fmi2SetFMUstate", lambda: self.slave._set_fmu_state(self._checked(blob)) or OK)

    def reset(self) -> int:
        """``fmi2Reset``: a new slave, exactly as ``fmi2Instantiate`` created it."""
        def run() -> int:
            before = [(v.vr, v.type, v.slot) for v in self._variables]
            self._take_slave(self._slave_class(**self._kwargs))
            if [(v.vr, v.type, v.slot) for v in self._variables] != before:
                raise RuntimeError("the slave registered other variables than at fmi2Instantiate")
            return OK
        return self._entry("fmi2Reset", run)

    # --- messages ---------------------------------------------------------------------------------------------
    def drain_log(self) -> bytes:
        """Every message waiting, oldest first (see the module docstring), and forget them."""
        records = [(int(m.status), m.category or "", str(m.msg)) for m in self._queue] + self._log
        del self._queue[:]
        self._log.clear()
        out = bytearray()
        for status, category, message in records:
            cat, msg = category.encode("utf-8"), message.encode("utf-8", "replace")
            out += struct.pack("<BH", max(0, min(status, 4)), len(cat)) + cat + struct.pack("<I", len(msg)) + msg
        return bytes(out)

