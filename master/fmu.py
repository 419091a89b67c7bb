"""Load FMI 2.0 co-simulation FMUs with fmpy and call them with checked, counted calls.

* :func:`load_fmu_model` opens an ``.fmu`` without instantiating it and turns
  every way it can be broken (missing file, corrupt or truncated zip, no or
  invalid ``modelDescription.xml``, not FMI 2.0, no co-simulation interface, no
  binary for this platform) into one readable problem naming the file.
* :class:`FmuInstance` wraps one ``fmpy.fmi2.FMU2Slave``: it instantiates with
  ``loggingOn=True`` and a logger callback that keeps the FMU's messages per
  instance (pythonfmu drops the text of a Python exception unless logging is
  on), counts calls (``doStep``/``get``/``set``/``other``), and turns every failed
  call (fmpy's ``FMICallException`` for ``fmi2Discard``/``fmi2Error``/``fmi2Fatal``)
  into a :class:`~master.errors.MasterError` naming component, FMI function,
  simulation time and the FMU's last log messages.

Logger note: variadic C logger calls cannot be received by ctypes, so -- like
``fmpy.simulation`` -- we route them through fmpy's native ``addLoggerProxy``,
which formats the message and forwards it to *one* process-wide Python
callback.  We therefore register a single module-level dispatcher and tell the
instances apart by ``componentEnvironment`` (a per-instance integer we pass at
``fmi2Instantiate``).  Code in the same process that registers its own proxy
callback later takes the messages over (fmpy keeps one static pointer).
"""

from __future__ import annotations

import collections
import ctypes
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import fmpy
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2Boolean,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Integer,
    fmi2Real,
    fmi2LastSuccessfulTime,
    fmi2String,
    fmi2Terminated,
    fmi2ValueReference,
)

from .errors import CheckReport, FmuLogMessage, MasterError, format_time

__all__ = ["VariableInfo", "FmuModel", "FmuInstance", "load_fmu_model", "archive_problem", "STATUS_LABELS"]

STATUS_LABELS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]
_DISCARD = STATUS_LABELS.index("DISCARD")
_CTYPE = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean, "String": fmi2String}
#: how many of an FMU's last log messages an error and the summary quote
RECENT_MESSAGES = 20


@dataclass
class VariableInfo:
    """A scalar variable of an FMU (subset of fmpy's ``ModelVariable``)."""

    name: str
    vr: int
    type: str  # Real / Integer / Boolean / String / Enumeration
    causality: str
    variability: str
    initial: str | None
    start: str | None
    unit: str | None
    description: str | None
    index: int  # 1-based position in ModelVariables
    #: the declared range (the variable's own, else its declared type's), in the variable's unit; None = none
    min: float | None = None
    max: float | None = None


@dataclass
class FmuModel:
    """An FMU file that passed the loading checks (not instantiated)."""

    path: Path
    model_description: Any  # fmpy.model_description.ModelDescription
    variables: dict[str, VariableInfo]
    model_identifier: str
    # output name -> names of inputs it depends on directly; None = all inputs
    deps_step: dict[str, list[str] | None] = field(default_factory=dict)
    deps_init: dict[str, list[str] | None] = field(default_factory=dict)
    can_get_set_state: bool = False
    can_variable_step: bool = False  # canHandleVariableCommunicationStepSize
    default_step_size: float | None = None  # DefaultExperiment stepSize (s)

    @property
    def inputs(self) -> list[VariableInfo]:
        return [v for v in self.variables.values() if v.causality == "input"]

    @property
    def outputs(self) -> list[VariableInfo]:
        return [v for v in self.variables.values() if v.causality == "output"]

    def depends_on(self, output: str, mode: str = "step") -> list[str]:
        """Inputs that ``output`` depends on directly (``mode`` 'step' or 'init')."""
        deps = (self.deps_step if mode == "step" else self.deps_init).get(output)
        if deps is None:
            return [v.name for v in self.inputs]
        return list(deps)


def unit_of(v: Any) -> str | None:
    """The unit of an fmpy ``ScalarVariable``: its own, else its declared type's (``None``: none)."""
    if v.unit:
        return v.unit
    dt = getattr(v, "declaredType", None)
    return getattr(dt, "unit", None) if dt is not None else None


def archive_problem(zf: zipfile.ZipFile) -> str | None:
    """Why an opened zip archive (an FMU, an SSP) is not whole, or ``None``: a member fails its CRC check, or
    the directory zipfile found describes only the end of the file -- a cut archive whose last bytes are an
    inner archive (an FMU stored uncompressed in an SSP), which zipfile reads as data prepended to a zip."""
    members = zf.infolist()
    if members and min(m.header_offset for m in members) > 0:
        return (f"truncated or corrupt archive: its last {zf.fp.seek(0, 2) - min(m.header_offset for m in members)} "
                "bytes are a zip archive of their own (an inner FMU's?): the file was cut")
    bad = zf.testzip()
    if bad is not None:
        return f"truncated or corrupt archive: CRC check failed for member {bad!r}"
    return None


def _archive_members(path: Path, where: str, component: str, report: CheckReport) -> list[str] | None:
    """The member names of a readable FMU zip with a modelDescription.xml, or ``None`` (reported)."""
    if not path.exists():
        report.add("FMU file not found", where, component)
        return None
    if not path.is_file():
        report.add("FMU path is not a file", where, component)
        return None
    try:
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
            problem = archive_problem(zf)
            if problem is not None:
                report.add(problem, where, component)
                return None
            if "modelDescription.xml" not in names:
                report.add("not an FMU: the zip archive has no modelDescription.xml", where, component)
                return None
    except zipfile.BadZipFile as e:
        report.add(f"truncated or corrupt archive: not a valid FMU zip file ({e})", where, component)
        return None
    except (OSError, EOFError, zipfile.LargeZipFile) as e:
        report.add(f"cannot read FMU: {e}", where, component)
        return None
    except Exception as e:  # zlib.error and friends on damaged members
        report.add(f"truncated or corrupt archive: {type(e).__name__}: {e}", where, component)
        return None
    return names


def _fmi_version(path: Path) -> str | None:
    """The ``fmiVersion`` attribute of the FMU's modelDescription.xml (``None``: unreadable or absent), read
    before the schema check, whose errors for an FMI 1.0 or 3.0 file would not say what is wrong."""
    from lxml import etree

    try:
        with zipfile.ZipFile(path) as zf, zf.open("modelDescription.xml") as f:
            for _, element in etree.iterparse(f, events=("start",)):
                return element.get("fmiVersion")
    except Exception:  # reported by the schema check
        return None
    return None


def _co_simulation_description(path: Path, names: list[str], where: str, component: str,
                               report: CheckReport) -> Any | None:
    """The schema-valid FMI 2.0 co-simulation model description with a binary for this platform, or ``None``."""
    version = _fmi_version(path)
    if version is not None and version != "2.0":
        report.add(f"FMI {version} is not supported; this master runs FMI 2.0 co-simulation FMUs", where, component)
        return None
    try:
        md = fmpy.read_model_description(str(path), validate=True)
    except Exception as e:  # ValidationError (schema), XMLSyntaxError, Exception('Unsupported FMI version')
        problems = getattr(e, "problems", None)
        detail = "; ".join(str(p) for p in problems) if problems else str(e)
        report.add(f"invalid modelDescription.xml: {detail}", where, component)
        return None
    if md.fmiVersion != "2.0":
        report.add(f"FMI version {md.fmiVersion!r} is not supported (need 2.0)", where, component)
        return None
    if md.coSimulation is None:
        report.add("not a co-simulation FMU (modelDescription.xml has no <CoSimulation> element)", where, component)
        return None
    binary = f"binaries/{fmpy.platform}/{md.coSimulation.modelIdentifier}{fmpy.sharedLibraryExtension}"
    if binary not in names:
        have = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
        report.add(f"no binary for this platform: {binary} missing (platforms in FMU: {have or 'none'})", where, component)
        return None
    return md


def _bound(v: Any, which: str) -> float | None:
    """``min``/``max`` of an fmpy ScalarVariable: its own, else its declared type's (``None``: not declared)."""
    text = getattr(v, which, None)
    if text is None and getattr(v, "declaredType", None) is not None:
        text = getattr(v.declaredType, which, None)
    try:
        return float(text) if text is not None else None
    except ValueError:
        return None


def _variables(md: Any) -> dict[str, VariableInfo]:
    return {
        v.name: VariableInfo(
            name=v.name,
            vr=v.valueReference,
            type=v.type,
            causality=v.causality,
            variability=v.variability,
            initial=v.initial,
            start=v.start,
            unit=unit_of(v) if v.type == "Real" else None,
            description=v.description,
            index=i + 1,
            min=_bound(v, "min") if v.type in ("Real", "Integer") else None,
            max=_bound(v, "max") if v.type in ("Real", "Integer") else None,
        )
        for i, v in enumerate(md.modelVariables)
    }


def _dependencies(md: Any, variables: dict[str, VariableInfo]
                  ) -> tuple[dict[str, list[str] | None], dict[str, list[str] | None]]:
    """Output -> direct inputs when stepping (ModelStructure/Outputs) and in Initialization Mode
    (InitialUnknowns where listed); ``None`` = depends on all inputs."""
    inputs = {v.name for v in variables.values() if v.causality == "input"}

    def deps_of(unknown: Any) -> list[str] | None:
        if unknown.dependencies is None:
            return None
        return [d.name for d in unknown.dependencies if d.name in inputs]

    deps_step = {u.variable.name: deps_of(u) for u in md.outputs}
    for v in variables.values():  # outputs missing from ModelStructure: assume all inputs
        if v.causality == "output":
            deps_step.setdefault(v.name, None)
    deps_init = dict(deps_step)
    for u in md.initialUnknowns:
        if u.variable.name in deps_init:
            deps_init[u.variable.name] = deps_of(u)
    return deps_step, deps_init


def _default_step_size(md: Any) -> float | None:
    step = getattr(md.defaultExperiment, "stepSize", None) if md.defaultExperiment is not None else None
    return float(step) if step is not None else None


def load_fmu_model(
    path: str | os.PathLike, report: CheckReport, component: str = "", display: str | None = None
) -> FmuModel | None:
    """Open ``path`` and read its model description; on failure add a problem and return None.

    ``display`` is how messages name the file (e.g. ``system.ssp!resources/plant.fmu``).
    """
    path = Path(path)
    where = display or str(path)
    names = _archive_members(path, where, component, report)
    if names is None:
        return None
    md = _co_simulation_description(path, names, where, component, report)
    if md is None:
        return None
    ident = md.coSimulation.modelIdentifier
    variables = _variables(md)
    deps_step, deps_init = _dependencies(md, variables)
    return FmuModel(
        path=path,
        model_description=md,
        variables=variables,
        model_identifier=ident,
        deps_step=deps_step,
        deps_init=deps_init,
        can_get_set_state=bool(getattr(md.coSimulation, "canGetAndSetFMUstate", False)),
        can_variable_step=bool(getattr(md.coSimulation, "canHandleVariableCommunicationStepSize", False)),
        default_step_size=_default_step_size(md),
    )


# ----------------------------------------------------------------------------
# logger dispatch (one process-wide callback, see module docstring)
# ----------------------------------------------------------------------------

_INSTANCES: dict[int, "FmuInstance"] = {}
_LEAKED: list["FmuInstance"] = []  # instances deliberately never freed (after fmi2Fatal)
_NEXT_ENV = [1]


def _dispatch_log(env: Any, instance_name: bytes | None, status: int, category: bytes | None, message: bytes | None) -> None:
    try:
        inst = _INSTANCES.get(int(env or 0))
        if inst is None and instance_name:
            name = instance_name.decode("utf-8", "replace")
            inst = next((i for i in _INSTANCES.values() if i.name == name), None)
        if inst is None:
            return
        label = STATUS_LABELS[status] if 0 <= status < len(STATUS_LABELS) else str(status)
        inst.messages.append(
            FmuLogMessage(
                instance=inst.name,
                status=label,
                category=(category or b"").decode("utf-8", "replace"),
                message=(message or b"").decode("utf-8", "replace").rstrip(),
            )
        )
        if status >= 1:
            inst.warning_count += 1
    except Exception:  # never let an exception escape into C
        pass


_LOGGER = fmi2CallbackLoggerTYPE(_dispatch_log)
_ALLOC = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
_FREE = fmi2CallbackFreeMemoryTYPE(fmpy.free)


# ----------------------------------------------------------------------------
# instance wrapper
# ----------------------------------------------------------------------------


class _Batch:
    """Pre-allocated ctypes arrays for repeated get/set of a fixed set of variables."""

    __slots__ = ("type", "vrs", "vr_arr", "sub_vr", "val_arr", "n")

    def __init__(self, type_: str, vrs: Sequence[int]):
        self.type = type_
        self.vrs = list(vrs)
        self.n = len(self.vrs)
        self.vr_arr = (fmi2ValueReference * self.n)(*self.vrs)
        self.sub_vr = (fmi2ValueReference * self.n)()  # scratch for subsets
        self.val_arr = (_CTYPE[type_] * self.n)()

    def select(self, positions: Sequence[int] | None) -> tuple[Any, int]:
        """(value-reference array, count) for all variables or the given positions."""
        if positions is None:
            return self.vr_arr, self.n
        sub, vrs = self.sub_vr, self.vrs
        for i, p in enumerate(positions):
            sub[i] = vrs[p]
        return sub, len(positions)


class FmuInstance:
    """One instantiated co-simulation FMU (an SSP component).

    All times are simulation times in s.  ``time`` is the communication point
    of the last call and is what error messages report.
    """

    def __init__(self, name: str, model: FmuModel, unzip_dir: str | os.PathLike, max_messages: int = 200):
        self.name = name
        self.model = model
        self.unzip_dir = str(unzip_dir)
        self.messages: collections.deque[FmuLogMessage] = collections.deque(maxlen=max_messages)
        self.warning_count = 0
        self.counts = {"doStep": 0, "get": 0, "set": 0, "other": 0}
        self.time: float | None = None
        self.slave: FMU2Slave | None = None
        self._instantiated = False
        self._env = _NEXT_ENV[0]
        _NEXT_ENV[0] += 1
        self._callbacks: fmi2CallbackFunctions | None = None
        self.failed_status: str | None = None  # "fmi2Error" / "fmi2Fatal" once a call returned it
        self.discard_count = 0  # fmi2DoStep calls that returned fmi2Discard
        self.teardown = "not instantiated"  # what terminate_and_free did (the summary's "teardown")

    # -- error handling -------------------------------------------------------

    def recent_messages(self, n: int = RECENT_MESSAGES) -> list[FmuLogMessage]:
        """The FMU's last ``n`` log messages, oldest first: what an error or the summary quotes."""
        return list(self.messages)[-n:]

    def _fail(self, call: str, exc: BaseException) -> MasterError:
        status = None
        if isinstance(exc, FMICallException):
            status = "fmi2" + STATUS_LABELS[exc.status].capitalize() if 0 <= exc.status < 6 else str(exc.status)
            what = f"{call} returned {status}"
            if status in ("fmi2Error", "fmi2Fatal") and self.failed_status != "fmi2Fatal":
                self.failed_status = status
        else:
            what = f"{call} raised {type(exc).__name__}: {exc}"
        t = "" if self.time is None else f" at t={format_time(self.time)}"
        return MasterError(
            f"component {self.name!r} ({self.model.path.name}): {what}{t}",
            component=self.name,
            call=call,
            time=self.time,
            status=status,
            fmu_messages=self.recent_messages(),
        )

    def _call(self, call: str, kind: str, fn: Callable, *args: Any) -> Any:
        self.counts[kind] += 1
        try:
            return fn(*args)
        except (FMICallException, OSError, ctypes.ArgumentError) as e:
            raise self._fail(call, e) from e

    # -- life cycle -----------------------------------------------------------

    def instantiate(self) -> None:
        """Load the shared library and call ``fmi2Instantiate`` (logging on)."""
        md = self.model.model_description
        try:
            self.slave = FMU2Slave(
                guid=md.guid,
                unzipDirectory=self.unzip_dir,
                modelIdentifier=self.model.model_identifier,
                instanceName=self.name,
            )
        except Exception as e:
            raise MasterError(
                f"component {self.name!r} ({self.model.path}): cannot load the FMU's shared library: {e}",
                component=self.name,
                call="load",
            ) from e
        cb = fmi2CallbackFunctions()
        cb.logger = _LOGGER
        cb.allocateMemory = _ALLOC
        cb.freeMemory = _FREE
        cb.componentEnvironment = ctypes.c_void_p(self._env)
        try:
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(ctypes.byref(cb))
        except Exception:  # pragma: no cover - platform without the proxy library
            pass
        self._callbacks = cb
        _INSTANCES[self._env] = self
        self.counts["other"] += 1
        try:
            self.slave.instantiate(visible=False, callbacks=cb, loggingOn=True)
        except Exception as e:
            raise MasterError(
                f"component {self.name!r} ({self.model.path.name}): fmi2Instantiate failed: {e}",
                component=self.name,
                call="fmi2Instantiate",
                fmu_messages=self.recent_messages(),
            ) from e
        self._instantiated = True

    def setup_experiment(self, start_time: float, stop_time: float | None) -> None:
        self.time = start_time
        self._call("fmi2SetupExperiment", "other", self.slave.setupExperiment, None, start_time, stop_time)

    def enter_initialization_mode(self) -> None:
        self._call("fmi2EnterInitializationMode", "other", self.slave.enterInitializationMode)

    def exit_initialization_mode(self) -> None:
        self._call("fmi2ExitInitializationMode", "other", self.slave.exitInitializationMode)

    def do_step(self, t: float, h: float) -> bool:
        """``fmi2DoStep(t, h)``: advance from communication point ``t`` by ``h`` (s).

        Returns ``True`` when the step completed (fmi2OK/fmi2Warning), ``False`` when the FMU returned
        fmi2Discard (see :meth:`terminated` and :meth:`last_successful_time`); raises
        :class:`MasterError` for fmi2Error, fmi2Fatal, fmi2Pending and failed calls.
        """
        self.time = t
        self.counts["doStep"] += 1
        try:
            self.slave.fmi2DoStep(self.slave.component, t, h, 1)
        except FMICallException as e:
            if e.status == _DISCARD:
                self.discard_count += 1
                return False
            raise self._fail("fmi2DoStep", e) from e
        except (OSError, ctypes.ArgumentError) as e:
            raise self._fail("fmi2DoStep", e) from e
        self.time = t + h
        return True

    def terminated(self) -> bool:
        """``fmi2GetBooleanStatus(fmi2Terminated)``; an FMU that cannot tell (status not fmi2OK) has not ended."""
        value = fmi2Boolean()
        self.counts["other"] += 1
        try:
            status = self.slave.fmi2GetBooleanStatus(self.slave.component, fmi2Terminated, ctypes.byref(value))
        except (FMICallException, OSError, ctypes.ArgumentError):
            return False
        return status == 0 and bool(value.value)

    def last_successful_time(self) -> float | None:
        """``fmi2GetRealStatus(fmi2LastSuccessfulTime)`` in s, ``None`` when the FMU cannot tell."""
        value = fmi2Real()
        self.counts["other"] += 1
        try:
            status = self.slave.fmi2GetRealStatus(self.slave.component, fmi2LastSuccessfulTime, ctypes.byref(value))
        except (FMICallException, OSError, ctypes.ArgumentError):
            return None
        return float(value.value) if status == 0 else None

    def terminate_and_free(self, fatal: bool = False) -> list[str]:
        """Terminate and free the instance; never raises, returns problems as text.

        Follows the FMI 2.0 state machine: after ``fmi2Error`` only
        ``fmi2FreeInstance`` is called (no ``fmi2Terminate``); after ``fmi2Fatal``
        of this FMU (``fatal=True`` for every instance of an FMU one of whose
        instances returned it) nothing is called and the instance and library are
        left loaded -- "no further calls for any instance" (it also avoids a
        pythonfmu crash: it releases its Python objects twice if freed after a
        Python exception).
        """
        errors: list[str] = []
        if self.slave is None:
            return errors
        if fatal or self.failed_status == "fmi2Fatal":
            self.teardown = "left loaded after fmi2Fatal"
            _LEAKED.append(self)
            errors.append(f"{self.name}: not freed after fmi2Fatal (FMI 2.0 allows no further calls)")
            self.slave = None
            return errors
        if self._instantiated:
            self.teardown = "freed after fmi2Error" if self.failed_status else "terminated and freed"
            if self.failed_status is None:
                try:
                    self.slave.terminate()
                except Exception as e:  # e.g. refused: a call interrupted by a second signal left it in error
                    self.teardown = "freed after a failed fmi2Terminate"
                    errors.append(f"{self.name}: fmi2Terminate: {e}")
            try:
                self.slave.freeInstance()  # also unloads the library
            except Exception as e:
                errors.append(f"{self.name}: fmi2FreeInstance: {e}")
        else:
            try:
                self.slave.freeLibrary()
            except Exception:
                pass
        self._instantiated = False
        _INSTANCES.pop(self._env, None)
        self.slave = None
        return errors

    # -- values ---------------------------------------------------------------

    def batch(self, type_: str, vrs: Sequence[int]) -> _Batch:
        return _Batch(type_, vrs)

    def get_batch(self, b: _Batch, positions: Sequence[int] | None = None) -> list:
        """Read the variables of batch ``b`` (or those at ``positions``), one FMI call."""
        vr, n = b.select(positions)
        self.counts["get"] += 1
        s = self.slave
        try:
            if b.type == "Real":
                s.fmi2GetReal(s.component, vr, n, b.val_arr)
                return b.val_arr[:n]
            if b.type == "Integer":
                s.fmi2GetInteger(s.component, vr, n, b.val_arr)
                return b.val_arr[:n]
            if b.type == "Boolean":
                s.fmi2GetBoolean(s.component, vr, n, b.val_arr)
                return [x != 0 for x in b.val_arr[:n]]
            s.fmi2GetString(s.component, vr, n, b.val_arr)
            return [(x or b"").decode("utf-8", "replace") for x in b.val_arr[:n]]
        except (FMICallException, OSError, ctypes.ArgumentError) as e:
            raise self._fail(f"fmi2Get{b.type}", e) from e

    def set_batch(self, b: _Batch, values: Sequence[Any], positions: Sequence[int] | None = None) -> None:
        """Write ``values`` to the variables of batch ``b`` (or those at ``positions``), one FMI call."""
        vr, n = b.select(positions)
        self.counts["set"] += 1
        s = self.slave
        arr = b.val_arr
        try:
            if b.type == "Real":
                for i in range(n):
                    arr[i] = values[i]
                s.fmi2SetReal(s.component, vr, n, arr)
            elif b.type == "Integer":
                for i in range(n):
                    arr[i] = int(values[i])
                s.fmi2SetInteger(s.component, vr, n, arr)
            elif b.type == "Boolean":
                for i in range(n):
                    arr[i] = 1 if values[i] else 0
                s.fmi2SetBoolean(s.component, vr, n, arr)
            else:
                for i in range(n):
                    arr[i] = str(values[i]).encode("utf-8")
                s.fmi2SetString(s.component, vr, n, arr)
        except (FMICallException, OSError, ctypes.ArgumentError) as e:
            raise self._fail(f"fmi2Set{b.type}", e) from e

    def get(self, names: Sequence[str]) -> list:
        """Convenience: read variables by name (one call per type)."""
        out: dict[str, Any] = {}
        by_type: dict[str, list[VariableInfo]] = {}
        for n in names:
            v = self.model.variables[n]
            by_type.setdefault(v.type, []).append(v)
        for t, vs in by_type.items():
            vals = self.get_batch(_Batch(t, [v.vr for v in vs]))
            out.update({v.name: x for v, x in zip(vs, vals)})
        return [out[n] for n in names]

    def set(self, items: dict[str, Any]) -> None:
        """Convenience: write variables by name (one call per type)."""
        by_type: dict[str, list[tuple[VariableInfo, Any]]] = {}
        for n, x in items.items():
            v = self.model.variables[n]
            by_type.setdefault(v.type, []).append((v, x))
        for t, pairs in by_type.items():
            self.set_batch(_Batch(t, [v.vr for v, _ in pairs]), [x for _, x in pairs])
