"""Read and write SSP 1.0 system descriptions (``.ssp`` archives or folders).

What is read from ``SystemStructure.ssd``
-----------------------------------------
* ``ssd:System/ssd:Elements/ssd:Component`` -- ``name``, ``source`` (FMU path
  relative to the SSD, e.g. ``resources/plant.fmu``), ``ssd:Connectors``
  (``name``, ``kind``, type element ``ssc:Real|Integer|Boolean|String`` with
  optional ``unit``), ``ssd:ParameterBindings`` and annotations.
* ``ssd:System/ssd:Connections/ssd:Connection`` -- ``startElement/startConnector``
  to ``endElement/endConnector``, optional ``ssc:LinearTransformation``
  (``factor``, ``offset``).  Connections to system-level connectors and nested
  systems are reported as unsupported.
* ``ssd:ParameterBindings/ssd:ParameterBinding`` at component or system level,
  either inline (``ssd:ParameterValues/ssv:ParameterSet/ssv:Parameters/ssv:Parameter``
  with ``ssv:Real|Integer|Boolean|String value=...``) or from an ``.ssv`` file
  (``source="params.ssv"``, resolved relative to the SSD, or to the FMU when
  ``sourceBase="component"`` -- not supported, reported).  ``prefix`` is prepended
  to every parameter name, as the SSP schema says.  System-level bindings use
  ``component.variable`` names.  These values **are applied** to the FMUs
  (fmpy's own SSP runner ignores them).
* ``ssd:DefaultExperiment`` ``startTime``/``stopTime``.

Step sizes: the libcosim (Open Simulation Platform) annotations
----------------------------------------------------------------
SSP 1.0 has no step-size element.  We use the annotations that libcosim's
``src/cosim/ssp/ssp_parser.cpp`` reads, so libcosim/``cosim run`` can execute our
files unchanged::

    <ssd:DefaultExperiment startTime="0" stopTime="10">
      <ssd:Annotations>
        <ssc:Annotation type="com.opensimulationplatform">
          <osp:Algorithm>
            <osp:FixedStepAlgorithm baseStepSize="0.001"/>
          </osp:Algorithm>
        </ssc:Annotation>
      </ssd:Annotations>
    </ssd:DefaultExperiment>
    ...
    <ssd:Component name="controller" source="resources/ctrl.fmu">
      ...
      <ssd:Annotations>
        <ssc:Annotation type="com.opensimulationplatform">
          <osp:StepSizeHint value="0.009"/>
        </ssc:Annotation>
      </ssd:Annotations>
    </ssd:Component>

with ``xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations"``.
libcosim matches the literal prefixes (``ssd:``, ``ssc:``, ``osp:``; it uses
boost property trees), so the writer always uses exactly these prefixes.
As in libcosim's ``fixed_step_algorithm``, ``baseStepSize`` is the *finest*
step and a component's ``StepSizeHint`` must be a multiple of it (its
"decimation factor"); libcosim rounds a non-multiple down with a warning, we
report it as an error.  The macro step of :mod:`master.algorithm` is the least common
multiple of all component steps.

Our own annotation (ignored by libcosim): inputs that may stay unconnected and
keep their FMU start value::

    <ssc:Annotation type="org.coopfmu.master">
      <cf:UseStartValues inputs="u1 u2"/>   <!-- no 'inputs' attribute: all inputs -->
    </ssc:Annotation>

and, in ``ssd:DefaultExperiment``, the algorithm and the feedthrough semantics the system is meant for
(used when the caller names none)::

    <ssc:Annotation type="org.coopfmu.master">
      <cf:Master><cf:Algorithm name="jacobi"/><cf:Feedthrough mode="delay"/></cf:Master>
    </ssc:Annotation>

with ``xmlns:cf="urn:coopfmu:master:ssp-annotations:1"``.  SSP 1.0 allows one element per
``ssc:Annotation``, hence the ``cf:Master`` wrapper; files of earlier versions, with ``cf:Algorithm`` and
``cf:Feedthrough`` directly in the annotation, are read as well.

OMSimulator (OpenModelica) reads neither: it needs its own system annotation, the *first* annotation of
``ssd:System`` (``Model::getSystemType`` looks at no other), which :func:`write_ssp` writes with the base
step whenever there is one::

    <ssd:System name="...">
      ...
      <ssd:Annotations>
        <ssc:Annotation type="org.openmodelica">
          <oms:Annotations><oms:SimulationInformation>
            <oms:FixedStepMaster description="oms-ma" stepSize="0.001" relativeTolerance="0.0001"/>
          </oms:SimulationInformation></oms:Annotations>
        </ssc:Annotation>
      </ssd:Annotations>
    </ssd:System>

with ``xmlns:oms="https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"``.
OMSimulator gives every component that one step and rejects component annotations: a component whose
step is the base step gets no ``osp:StepSizeHint`` (libcosim's default is the base step too).
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

from lxml import etree

from foundation.values import FMI_TYPES, ValueTypeError, format_value, infer_type, parse_literal, parse_typed

from .errors import CheckReport
from .fmu import archive_problem
from .options import ALGORITHMS, FEEDTHROUGH
from .results import atomic_output

__all__ = [
    "NS",
    "OSP_ANNOTATION_TYPE",
    "COOPFMU_ANNOTATION_TYPE",
    "ConnectorSpec",
    "ParameterValue",
    "ComponentSpec",
    "ConnectionSpec",
    "SystemSpec",
    "read_ssp",
    "write_ssp",
    "single_fmu_system",
    "infer_type",
]

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "cf": "urn:coopfmu:master:ssp-annotations:1",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
}
OSP_ANNOTATION_TYPE = "com.opensimulationplatform"
COOPFMU_ANNOTATION_TYPE = "org.coopfmu.master"
OMS_ANNOTATION_TYPE = "org.openmodelica"
SSD_NAME = "SystemStructure.ssd"
TYPES = FMI_TYPES
KINDS = ("input", "output", "parameter", "calculatedParameter", "inout")


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


@dataclass
class ConnectorSpec:
    """A connector of a component: ``kind`` is input/output/parameter/...,
    ``type`` Real/Integer/Boolean/String or ``None`` (take it from the FMU)."""

    name: str
    kind: str
    type: str | None = None
    unit: str | None = None


@dataclass
class ParameterValue:
    """A value bound to a variable before initialization.

    ``name`` is the variable name inside the component (or
    ``component.variable`` for system-level bindings), ``type`` one of
    Real/Integer/Boolean/String, ``origin`` where it came from (for messages).
    """

    name: str
    type: str
    value: Any
    origin: str = ""


@dataclass
class ComponentSpec:
    """One FMU instance of the system.

    ``source``: FMU path as written in the SSD (relative to the SSD); for
    :func:`write_ssp` any path to an existing ``.fmu``.  ``step_size``: the
    component's own step in s (``osp:StepSizeHint``), ``None`` = base step.
    ``use_start_values``: ``None`` (no input may stay unconnected), ``"all"`` or
    a set of input names that may stay unconnected and keep their start value.
    """

    name: str
    source: str
    connectors: list[ConnectorSpec] = field(default_factory=list)
    parameters: list[ParameterValue] = field(default_factory=list)
    step_size: float | None = None
    use_start_values: str | set[str] | None = None
    fmu_path: Path | None = None  # resolved absolute path (set by read_ssp)


@dataclass
class ConnectionSpec:
    """``start_element.start_connector -> end_element.end_connector``
    with optional linear transformation ``end = factor*start + offset``."""

    start_element: str
    start_connector: str
    end_element: str
    end_connector: str
    factor: float | None = None
    offset: float | None = None
    origin: str = ""

    @property
    def label(self) -> str:
        return f"{self.start_element}.{self.start_connector} -> {self.end_element}.{self.end_connector}"


@dataclass
class SystemSpec:
    """A whole system: components, connections, experiment settings.

    Times in s.  ``step_size`` is the base step (``osp:FixedStepAlgorithm
    baseStepSize``).  ``system_parameters`` are system-level bindings whose
    names are ``component.variable``.
    """

    name: str = "System"
    components: list[ComponentSpec] = field(default_factory=list)
    connections: list[ConnectionSpec] = field(default_factory=list)
    start_time: float = 0.0
    stop_time: float | None = None
    step_size: float | None = None
    #: the master algorithm the system is meant for (``cf:Algorithm``), ``None`` = the master's default
    algorithm: str | None = None
    #: the feedthrough semantics the system is meant for (``cf:Feedthrough``), ``None`` = the master's default
    feedthrough: str | None = None
    system_parameters: list[ParameterValue] = field(default_factory=list)
    ssd_path: Path | None = None
    base_dir: Path | None = None
    extracted_dir: Path | None = None  # temp folder of an unpacked .ssp, removed by cleanup()
    label: str = ""  # how messages name the SSD, e.g. "system.ssp!SystemStructure.ssd"

    def component(self, name: str) -> ComponentSpec:
        for c in self.components:
            if c.name == name:
                return c
        raise KeyError(f"no component named {name!r}; components are {[c.name for c in self.components]}")

    def cleanup(self) -> None:
        """Remove the temporary folder an ``.ssp`` archive was unpacked into."""
        if self.extracted_dir is not None:
            shutil.rmtree(self.extracted_dir, ignore_errors=True)
            self.extracted_dir = None


# ----------------------------------------------------------------------------
# reading
# ----------------------------------------------------------------------------


def _where(path: Path, element: etree._Element | None = None) -> str:
    if element is not None and element.sourceline:
        return f"{path} line {element.sourceline}"
    return str(path)


def _parse_xml(path: Path, report: CheckReport) -> etree._Element | None:
    try:
        return etree.parse(str(path)).getroot()
    except OSError as e:
        report.add(f"cannot read file: {e}", str(path))
    except etree.XMLSyntaxError as e:
        report.add(f"malformed XML: {e}", str(path))
    return None


def _parse_parameter_set(pset: etree._Element, path: Path, prefix: str, report: CheckReport) -> list[ParameterValue]:
    values: list[ParameterValue] = []
    params = pset.find("ssv:Parameters", NS)
    if params is None:
        return values
    for p in params.findall("ssv:Parameter", NS):
        name = p.get("name")
        if not name:
            report.add("ssv:Parameter without 'name'", _where(path, p))
            continue
        typed = None
        for t in TYPES:
            typed = p.find(f"ssv:{t}", NS)
            if typed is not None:
                break
        if typed is None:
            kinds = [etree.QName(c).localname for c in p if isinstance(c.tag, str)]
            report.add(
                f"parameter {name!r} has no ssv:Real/Integer/Boolean/String value (found {kinds or 'nothing'}); "
                "Enumeration and Binary parameters are not supported",
                _where(path, p),
            )
            continue
        try:
            value = parse_typed(typed.get("value"), t, where=f"parameter {name!r}")
        except ValueTypeError as e:
            report.add(f"parameter {name!r}: bad ssv:{t} value: {e.reason}", _where(path, typed))
            continue
        values.append(ParameterValue(prefix + name, t, value, _where(path, typed)))
    return values


def _parse_bindings(
    element: etree._Element, ssd_path: Path, report: CheckReport, label: Path | None = None
) -> list[ParameterValue]:
    """Parameter values of ``element``'s bindings; ``label`` names the SSD in messages."""
    values: list[ParameterValue] = []
    label = label or ssd_path
    for b in element.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        prefix = b.get("prefix", "")
        source = b.get("source")
        btype = b.get("type", "application/x-ssp-parameter-set")
        if btype != "application/x-ssp-parameter-set":
            report.add(f"parameter binding type {btype!r} is not supported", _where(label, b))
            continue
        if b.find("ssd:ParameterMapping", NS) is not None:
            report.add("ssd:ParameterMapping is not supported", _where(label, b))
        if source is not None:
            if b.get("sourceBase", "SSD") != "SSD":
                report.add("ParameterBinding sourceBase='component' is not supported", _where(label, b))
                continue
            if "://" in source:
                report.add(f"remote parameter source {source!r} is not supported", _where(label, b))
                continue
            ssv_path = (ssd_path.parent / source).resolve()
            if not ssv_path.is_file():
                report.add(f"parameter file {source!r} not found (looked for {ssv_path})", _where(label, b))
                continue
            root = _parse_xml(ssv_path, report)
            if root is None:
                continue
            if root.tag != _q("ssv", "ParameterSet"):
                report.add(f"root element is {root.tag!r}, expected ssv:ParameterSet", str(ssv_path))
                continue
            values += _parse_parameter_set(root, ssv_path, prefix, report)
        else:
            pv = b.find("ssd:ParameterValues", NS)
            if pv is None:
                report.add("ParameterBinding has neither 'source' nor ssd:ParameterValues", _where(label, b))
                continue
            for pset in pv.findall("ssv:ParameterSet", NS):
                values += _parse_parameter_set(pset, label, prefix, report)
    return values


def _annotations(element: etree._Element, type_: str) -> list[etree._Element]:
    """Children of ``ssc:Annotation[@type=type_]`` directly under ``element/ssd:Annotations``."""
    out: list[etree._Element] = []
    for a in element.findall("ssd:Annotations/ssc:Annotation", NS):
        if a.get("type") == type_:
            out += [c for c in a if isinstance(c.tag, str)]
    return out


def _float_attr(el: etree._Element, name: str, path: Path, report: CheckReport) -> float | None:
    text = el.get(name)
    if text is None:
        return None
    try:
        v = float(text)
    except ValueError:
        report.add(f"attribute {name}={text!r} is not a number", _where(path, el))
        return None
    if not math.isfinite(v):
        report.add(f"attribute {name}={text!r} is not finite", _where(path, el))
        return None
    return v


def _locate_ssd(path: Path, report: CheckReport) -> tuple[Path | None, Path | None]:
    """Return (ssd file, temp dir to clean up)."""
    if path.is_dir():
        ssd = path / SSD_NAME
        if not ssd.is_file():
            report.add(f"folder has no {SSD_NAME}", str(path))
            return None, None
        return ssd, None
    if not path.exists():
        report.add("system file not found", str(path))
        return None, None
    if path.suffix.lower() == ".ssd":
        return path, None
    return _extract_archive(path, report)


def _extract_archive(path: Path, report: CheckReport) -> tuple[Path | None, Path | None]:
    """Unpack an ``.ssp`` archive into a temporary folder: (its SSD, the folder), or (None, None) reported.

    The archive is checked whole first (:func:`~master.fmu.archive_problem`): a truncated one can end in an
    inner FMU's own zip directory (FMUs stored uncompressed), which zipfile would take for the archive's."""
    tmp: Path | None = None
    try:
        with zipfile.ZipFile(path) as zf:
            problem = archive_problem(zf)
            if problem is not None:
                report.add(problem, str(path))
                return None, None
            if SSD_NAME not in zf.namelist():
                report.add(f"SSP archive has no {SSD_NAME} (entries: {zf.namelist()[:10]})", str(path))
                return None, None
            tmp = Path(tempfile.mkdtemp(prefix="coopfmu_ssp_"))
            root = tmp.resolve()
            outside = [n for n in zf.namelist() if not (root / n).resolve().is_relative_to(root)]
            if outside:  # refuse entries escaping the folder
                report.add(f"SSP archive entry {outside[0]!r} points outside the archive", str(path))
                shutil.rmtree(tmp, ignore_errors=True)
                return None, None
            zf.extractall(tmp)
            return tmp / SSD_NAME, tmp
    except zipfile.BadZipFile as e:
        report.add(f"truncated or corrupt archive: not a valid SSP (zip) file ({e})", str(path))
    except OSError as e:  # reading it, or unpacking it (a full disk)
        report.add(f"cannot read or unpack the SSP archive: {e}", str(path))
    except Exception as e:  # EOFError, zlib.error on a damaged member
        report.add(f"truncated or corrupt archive: {type(e).__name__}: {e}", str(path))
    if tmp is not None:
        shutil.rmtree(tmp, ignore_errors=True)
    return None, None


def single_fmu_system(fmu_path: str | os.PathLike) -> SystemSpec:
    """One FMU as a one-component system (``coopfmu run MODEL.fmu``).

    The component is named after the file (``controller.fmu`` -> ``controller``); every input keeps its
    start value (``cf:UseStartValues`` for all); every output is recorded (the default); start and stop
    time come from the FMU's ``DefaultExperiment`` (the step rule of :mod:`master.system` then takes its
    ``stepSize``).  A file that is no FMU is reported by :func:`master.system.load_system`.
    """
    path = Path(fmu_path).resolve()
    start, stop = 0.0, None
    try:
        from fmpy import read_model_description

        experiment = read_model_description(str(path)).defaultExperiment
    except Exception:  # load_system names the file and what is wrong with it
        experiment = None
    if experiment is not None:
        start = float(experiment.startTime) if experiment.startTime is not None else 0.0
        stop = float(experiment.stopTime) if experiment.stopTime is not None else None
    name = path.stem
    component = ComponentSpec(name, str(path), use_start_values="all", fmu_path=path)
    return SystemSpec(name=name, components=[component], start_time=start, stop_time=stop, label=str(path))


def parameter_overrides(target: str | os.PathLike, items: Iterable[str]) -> dict[str, Any]:
    """``--param`` items (``COMPONENT.VAR=VALUE``, the value in TOML syntax) as ``{"component.var": value}``,
    the meaning both command lines give them; for a single ``MODEL.fmu`` an item names one of its variables
    (``VAR=VALUE``: its one component is named after the file, :func:`single_fmu_system`).

    Raises:
        ValueTypeError: an item that is not ``NAME=VALUE`` or whose value cannot be parsed, naming it.
    """
    prefix = f"{Path(target).stem}." if str(target).lower().endswith(".fmu") else ""
    overrides: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ValueTypeError(f"expected {'VAR' if prefix else 'COMPONENT.VAR'}=VALUE", f"--param {item!r}",
                                 None, item)
        overrides[prefix + key] = parse_literal(text, where=f"--param {key}")
    return overrides


def read_ssp(path: str | os.PathLike) -> SystemSpec:
    """Read an SSP system: an ``.ssp`` archive, a folder with ``SystemStructure.ssd``,
    or an ``.ssd`` file.

    An archive is unpacked into a temporary folder kept until
    :meth:`SystemSpec.cleanup` (``run_system`` calls it).  Component FMU paths
    are resolved (``ComponentSpec.fmu_path``) but not opened: FMU problems are
    found by :func:`master.system.load_system`.

    Raises:
        SystemCheckError: listing every problem found in the SSD/SSV files.
    """
    path = Path(path)
    report = CheckReport()
    ssd_path, tmp = _locate_ssd(path, report)
    if ssd_path is None:
        report.raise_if_problems()
    root = _parse_xml(ssd_path, report)
    if root is None:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        report.raise_if_problems()
    where = str(path) if tmp is not None else str(ssd_path)
    ssd_label = Path(f"{path}!{SSD_NAME}") if tmp is not None else ssd_path

    spec = SystemSpec(ssd_path=ssd_path, base_dir=ssd_path.parent, extracted_dir=tmp, label=str(ssd_label))
    try:
        if root.tag != _q("ssd", "SystemStructureDescription"):
            report.add(
                f"root element is {root.tag!r}, expected ssd:SystemStructureDescription "
                f"in namespace {NS['ssd']}",
                where,
            )
            report.raise_if_problems()
        spec.name = root.get("name", "System")
        de = root.find("ssd:DefaultExperiment", NS)
        if de is not None:
            _read_default_experiment(de, spec, ssd_label, report)
        _read_system(root, spec, where, ssd_label, report)
    except BaseException:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    if report.problems:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        report.raise_if_problems()
    return spec


def _read_default_experiment(de: etree._Element, spec: SystemSpec, label: Path, report: CheckReport) -> None:
    """Start/stop time, ``osp:FixedStepAlgorithm`` base step, ``cf:Algorithm`` and ``cf:Feedthrough``."""
    start = _float_attr(de, "startTime", label, report)
    spec.start_time = 0.0 if start is None else start
    spec.stop_time = _float_attr(de, "stopTime", label, report)
    for el in _annotations(de, OSP_ANNOTATION_TYPE):
        if el.tag == _q("osp", "Algorithm"):
            for alg in el:
                if not isinstance(alg.tag, str):
                    continue
                if alg.tag == _q("osp", "FixedStepAlgorithm"):
                    spec.step_size = _float_attr(alg, "baseStepSize", label, report)
                else:
                    report.add(f"unknown OSP algorithm {alg.tag!r}", _where(label, alg))
    for el in _coopfmu_master_annotations(de):
        for tag, (attribute, field_name, allowed) in _EXPERIMENT_CHOICES.items():
            if el.tag == _q("cf", tag):
                value = el.get(attribute)
                if value not in allowed:
                    report.add(f"cf:{tag} {attribute}={value!r}: expected {' or '.join(map(repr, allowed))}",
                               _where(label, el))
                else:
                    setattr(spec, field_name, value)


def _coopfmu_master_annotations(de: etree._Element) -> list[etree._Element]:
    """The ``cf:`` elements of ``ssd:DefaultExperiment``: the children of ``cf:Master``, or (files written before
    it existed) the elements directly in the annotation."""
    out: list[etree._Element] = []
    for el in _annotations(de, COOPFMU_ANNOTATION_TYPE):
        out += [c for c in el if isinstance(c.tag, str)] if el.tag == _q("cf", "Master") else [el]
    return out


#: ``cf:`` annotations of ``ssd:DefaultExperiment``: tag -> (attribute, SystemSpec field, allowed values)
_EXPERIMENT_CHOICES = {"Algorithm": ("name", "algorithm", ALGORITHMS), "Feedthrough": ("mode", "feedthrough", FEEDTHROUGH)}


def _read_system(root: etree._Element, spec: SystemSpec, where: str, label: Path, report: CheckReport) -> None:
    """The ``ssd:System``: system-level bindings, components, connections."""
    system = root.find("ssd:System", NS)
    if system is None:
        report.add("no ssd:System element", where)
        report.raise_if_problems()
    if system.find("ssd:Connectors/ssd:Connector", NS) is not None:
        report.add("system-level connectors are not supported (connect components directly)", _where(label, system))
    spec.system_parameters = _parse_bindings(system, spec.ssd_path, report, label)
    elements = system.find("ssd:Elements", NS)
    for el in (elements if elements is not None else []):
        if not isinstance(el.tag, str):
            continue
        if el.tag != _q("ssd", "Component"):
            report.add(f"element {etree.QName(el).localname} {el.get('name')!r} is not supported (only ssd:Component)", _where(label, el))
            continue
        comp = _read_component(el, spec.ssd_path, label, report)
        if comp is not None:
            spec.components.append(comp)
    for c in system.findall("ssd:Connections/ssd:Connection", NS):
        conn = _read_connection(c, label, report)
        if conn is not None:
            spec.connections.append(conn)


def _read_component(el: etree._Element, ssd_path: Path, label: Path, report: CheckReport) -> ComponentSpec | None:
    """One ``ssd:Component``: FMU source, connectors, bindings, step size hint, ``cf:UseStartValues``."""
    name, source = el.get("name"), el.get("source")
    if not name or not source:
        report.add("ssd:Component needs 'name' and 'source'", _where(label, el))
        return None
    ctype = el.get("type", "application/x-fmu-sharedlibrary")
    if ctype != "application/x-fmu-sharedlibrary":
        report.add(f"component type {ctype!r} is not supported (need an FMU)", _where(label, el), name)
    comp = ComponentSpec(name=name, source=source)
    comp.fmu_path = (ssd_path.parent / source).resolve() if "://" not in source else None
    if "://" in source and not source.startswith("file:"):
        report.add(f"FMU source {source!r} is not a relative path", _where(label, el), name)
    for c in el.findall("ssd:Connectors/ssd:Connector", NS):
        connector = _read_connector(c, name, label, report)
        if connector is not None:
            comp.connectors.append(connector)
    comp.parameters = _parse_bindings(el, ssd_path, report, label)
    for a in _annotations(el, OSP_ANNOTATION_TYPE):
        if a.tag == _q("osp", "StepSizeHint"):
            comp.step_size = _float_attr(a, "value", label, report)
    for a in _annotations(el, COOPFMU_ANNOTATION_TYPE):
        if a.tag == _q("cf", "UseStartValues"):
            names = a.get("inputs")
            comp.use_start_values = "all" if names is None else set(names.split())
    return comp


def _read_connector(c: etree._Element, component: str, label: Path, report: CheckReport) -> ConnectorSpec | None:
    cname, kind = c.get("name"), c.get("kind")
    if not cname or kind not in KINDS:
        report.add(f"connector {cname!r} has bad kind {kind!r} (expected one of {KINDS})", _where(label, c), component)
        return None
    ctyp, unit = None, None
    for t in TYPES:
        te = c.find(f"ssc:{t}", NS)
        if te is not None:
            ctyp, unit = t, te.get("unit")
            break
    for t in ("Enumeration", "Binary"):
        if c.find(f"ssc:{t}", NS) is not None:
            report.add(f"connector type {t} is not supported", _where(label, c), component, cname)
    return ConnectorSpec(cname, kind, ctyp, unit)


def _read_connection(c: etree._Element, label: Path, report: CheckReport) -> ConnectionSpec | None:
    """One component-to-component ``ssd:Connection`` with its optional linear transformation."""
    se, sc, ee, ec = (c.get(k) for k in ("startElement", "startConnector", "endElement", "endConnector"))
    if not se or not ee:
        report.add("connections to system-level connectors are not supported (startElement/endElement missing)", _where(label, c))
        return None
    if not sc or not ec:
        report.add("ssd:Connection needs startConnector and endConnector", _where(label, c))
        return None
    conn = ConnectionSpec(se, sc, ee, ec, origin=_where(label, c))
    lt = c.find("ssc:LinearTransformation", NS)
    if lt is not None:
        f = _float_attr(lt, "factor", label, report)
        o = _float_attr(lt, "offset", label, report)
        conn.factor = 1.0 if f is None else f
        conn.offset = 0.0 if o is None else o
    for t in ("BooleanMappingTransformation", "IntegerMappingTransformation", "EnumerationMappingTransformation"):
        if c.find(f"ssc:{t}", NS) is not None:
            report.add(f"ssc:{t} is not supported", _where(label, c))
    return conn


# ----------------------------------------------------------------------------
# writing
# ----------------------------------------------------------------------------


def _fmt(v: float) -> str:
    return format_value(v, "Real")


def _fmu_variables(fmu_path: Path) -> dict[str, tuple[str, str, str | None]]:
    """name -> (causality, type, unit) from an FMU's modelDescription."""
    from fmpy import read_model_description

    from .fmu import unit_of

    md = read_model_description(str(fmu_path), validate=False)
    return {v.name: (v.causality, v.type, unit_of(v)) for v in md.modelVariables}


def write_ssp(
    path: str | os.PathLike,
    system: SystemSpec,
    *,
    connectors: str = "auto",
) -> Path:
    """Write ``system`` as an ``.ssp`` archive with the FMUs copied to ``resources/``.

    Parameters:
        path: the ``.ssp`` file to create (parent folders are created).
        system: components with ``source`` = path of an existing FMU (absolute,
            or relative to the current directory), connections, experiment
            (``start_time``/``stop_time`` in s, ``step_size`` = base step in s) and
            per-component ``step_size`` (s) and ``use_start_values``.
            ``ComponentSpec.parameters`` may hold :class:`ParameterValue` objects;
            their type is taken from the FMU variable when it exists.
        connectors: ``"auto"`` writes one ``ssd:Connector`` per FMU input and
            output (with type and unit) plus one per bound parameter -- libcosim
            requires connectors for every connection end; ``"given"`` writes only
            ``ComponentSpec.connectors``.

    Returns:
        The path of the archive.  Components sharing one FMU file share one copy.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    copies = _resource_names(system.components)
    nsmap = {k: NS[k] for k in ("ssd", "ssc", "ssv", "osp", "cf", "oms")}
    root = etree.Element(_q("ssd", "SystemStructureDescription"), nsmap=nsmap)
    root.set("version", "1.0")
    root.set("name", system.name)
    sysel = etree.SubElement(root, _q("ssd", "System"), name=system.name)
    if system.system_parameters:
        _write_bindings(sysel, _param_list(system.system_parameters), {})
    elements = etree.SubElement(sysel, _q("ssd", "Elements"))
    variables = {src: _fmu_variables(src) for src in copies}  # components sharing an FMU read it once
    for comp in system.components:
        _write_component(elements, comp, copies, variables, connectors, system.step_size)
    if system.connections:
        _write_connections(sysel, system.connections)
    if system.step_size is not None:
        _write_omsimulator_annotation(sysel, system.step_size)
    _write_default_experiment(root, system)
    xml = etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    with atomic_output(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:  # no .tmp left
        zf.writestr(SSD_NAME, xml)
        for src, arc in copies.items():
            zf.write(src, arc, compress_type=zipfile.ZIP_STORED)  # an FMU is a zip already: copied, not deflated again
    return path


def _resource_names(components: Iterable[ComponentSpec]) -> dict[Path, str]:
    """FMU file -> its name in the archive (``resources/x.fmu``, ``x_2.fmu`` when names collide)."""
    copies: dict[Path, str] = {}
    used: set[str] = set()
    for comp in components:
        src = Path(comp.fmu_path or comp.source).resolve()
        if not src.is_file():
            raise FileNotFoundError(f"component {comp.name!r}: FMU {src} not found")
        if src not in copies:
            base = src.name
            stem, suffix = os.path.splitext(base)
            n = 1
            while base in used:
                n += 1
                base = f"{stem}_{n}{suffix}"
            used.add(base)
            copies[src] = f"resources/{base}"
    return copies


def _auto_connectors(comp: ComponentSpec, variables: dict) -> list[ConnectorSpec]:
    """The given connectors plus one per FMU input/output and per bound parameter (libcosim needs them)."""
    conns: list[ConnectorSpec] = list(comp.connectors)
    have = {c.name for c in conns}
    for name, (caus, typ, unit) in variables.items():
        if caus in ("input", "output") and name not in have and typ in TYPES:
            conns.append(ConnectorSpec(name, caus, typ, unit))
            have.add(name)
    for p in _param_list(comp.parameters):
        if p.name in variables and p.name not in have:
            caus, typ, unit = variables[p.name]
            if typ in TYPES:
                conns.append(ConnectorSpec(p.name, "parameter" if caus == "parameter" else caus, typ, unit))
                have.add(p.name)
    return conns


def _write_connectors(cel: etree._Element, conns: list[ConnectorSpec], variables: dict) -> None:
    cs = etree.SubElement(cel, _q("ssd", "Connectors"))
    for c in conns:
        ce = etree.SubElement(cs, _q("ssd", "Connector"), name=c.name, kind=c.kind)
        typ = c.type or (variables[c.name][1] if c.name in variables else None)
        if typ in TYPES:
            te = etree.SubElement(ce, _q("ssc", typ))
            unit = c.unit if c.unit is not None else (variables[c.name][2] if c.name in variables else None)
            if unit and typ == "Real":
                te.set("unit", unit)


def _write_component(elements: etree._Element, comp: ComponentSpec, copies: dict[Path, str],
                     fmu_variables: Mapping[Path, dict[str, tuple[str, str, str | None]]], connectors: str,
                     base_step: float | None) -> None:
    """One ``ssd:Component``: connectors, bindings, ``osp:StepSizeHint`` (unless it steps at ``base_step``),
    ``cf:UseStartValues``."""
    src = Path(comp.fmu_path or comp.source).resolve()
    variables = fmu_variables[src]
    cel = etree.SubElement(elements, _q("ssd", "Component"), name=comp.name, source=copies[src])
    cel.set("type", "application/x-fmu-sharedlibrary")
    conns = _auto_connectors(comp, variables) if connectors == "auto" else list(comp.connectors)
    if conns:
        _write_connectors(cel, conns, variables)
    if comp.parameters:
        _write_bindings(cel, _param_list(comp.parameters), variables)
    ann = []
    if comp.step_size is not None and comp.step_size != base_step:
        ann.append((OSP_ANNOTATION_TYPE, _q("osp", "StepSizeHint"), {"value": _fmt(comp.step_size)}))
    if comp.use_start_values is not None:
        attrs = {} if comp.use_start_values == "all" else {"inputs": " ".join(sorted(comp.use_start_values))}
        ann.append((COOPFMU_ANNOTATION_TYPE, _q("cf", "UseStartValues"), attrs))
    if ann:
        anns = etree.SubElement(cel, _q("ssd", "Annotations"))
        for type_, tag, attrs in ann:
            a = etree.SubElement(anns, _q("ssc", "Annotation"), type=type_)
            etree.SubElement(a, tag, **attrs)


def _write_connections(sysel: etree._Element, connections: Iterable[ConnectionSpec]) -> None:
    cs = etree.SubElement(sysel, _q("ssd", "Connections"))
    for c in connections:
        ce = etree.SubElement(
            cs,
            _q("ssd", "Connection"),
            startElement=c.start_element,
            startConnector=c.start_connector,
            endElement=c.end_element,
            endConnector=c.end_connector,
        )
        if c.factor is not None or c.offset is not None:
            etree.SubElement(
                ce,
                _q("ssc", "LinearTransformation"),
                factor=_fmt(1.0 if c.factor is None else c.factor),
                offset=_fmt(0.0 if c.offset is None else c.offset),
            )


def _write_omsimulator_annotation(sysel: etree._Element, step_size: float) -> None:
    """OMSimulator's fixed-step master with the base step, as the first annotation of ``ssd:System``."""
    anns = etree.SubElement(sysel, _q("ssd", "Annotations"))
    a = etree.SubElement(anns, _q("ssc", "Annotation"), type=OMS_ANNOTATION_TYPE)
    info = etree.SubElement(etree.SubElement(a, _q("oms", "Annotations")), _q("oms", "SimulationInformation"))
    # the tolerance is not used by the fixed-step master; OMSimulator reads the attribute and writes it back
    etree.SubElement(info, _q("oms", "FixedStepMaster"), description="oms-ma", stepSize=_fmt(step_size),
                     relativeTolerance="0.0001")


def _write_default_experiment(root: etree._Element, system: SystemSpec) -> None:
    """Start/stop time, ``osp:FixedStepAlgorithm`` base step, ``cf:Algorithm`` and ``cf:Feedthrough``."""
    de = etree.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=_fmt(system.start_time))
    if system.stop_time is not None:
        de.set("stopTime", _fmt(system.stop_time))
    if system.step_size is not None or system.algorithm is not None or system.feedthrough is not None:
        anns = etree.SubElement(de, _q("ssd", "Annotations"))
        if system.step_size is not None:
            a = etree.SubElement(anns, _q("ssc", "Annotation"), type=OSP_ANNOTATION_TYPE)
            alg = etree.SubElement(a, _q("osp", "Algorithm"))
            etree.SubElement(alg, _q("osp", "FixedStepAlgorithm"), baseStepSize=_fmt(system.step_size))
        if system.algorithm is not None or system.feedthrough is not None:
            master = etree.SubElement(etree.SubElement(anns, _q("ssc", "Annotation"), type=COOPFMU_ANNOTATION_TYPE),
                                      _q("cf", "Master"))
            if system.algorithm is not None:
                etree.SubElement(master, _q("cf", "Algorithm"), name=system.algorithm)
            if system.feedthrough is not None:
                etree.SubElement(master, _q("cf", "Feedthrough"), mode=system.feedthrough)


def _param_list(values: Iterable[ParameterValue] | Mapping[str, Any]) -> list[ParameterValue]:
    """Accept ``{name: value}`` as well as a list of :class:`ParameterValue`."""
    if isinstance(values, Mapping):
        return [ParameterValue(k, "", v) for k, v in values.items()]
    return list(values)


def _write_bindings(parent: etree._Element, values: list[ParameterValue], variables: dict) -> None:
    pbs = etree.SubElement(parent, _q("ssd", "ParameterBindings"))
    pb = etree.SubElement(pbs, _q("ssd", "ParameterBinding"))
    pvs = etree.SubElement(pb, _q("ssd", "ParameterValues"))
    pset = etree.SubElement(pvs, _q("ssv", "ParameterSet"), version="1.0", name="parameters")
    params = etree.SubElement(pset, _q("ssv", "Parameters"))
    for p in values:
        typ = p.type or (variables[p.name][1] if p.name in variables else infer_type(p.value, where=f"parameter {p.name!r}"))
        if typ not in TYPES:
            raise TypeError(f"parameter {p.name!r}: type {typ!r} cannot be written to SSP")
        pe = etree.SubElement(params, _q("ssv", "Parameter"), name=p.name)
        etree.SubElement(pe, _q("ssv", typ), value=format_value(p.value, typ))
