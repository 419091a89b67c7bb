"""Edit the ``modelDescription.xml`` inside a built FMU (FMI 2.0).

pythonfmu writes no ``dependencies`` in ``ModelStructure``, no units and no
variable descriptions beyond what the script declares.  A co-simulation master
needs the declared direct feedthrough (which outputs depend *directly* on which
inputs) to initialize and exchange values in the right order, and unit
attributes to check connections.  :func:`patch_model_description` adds them
after the build, rewriting ``modelDescription.xml`` inside the ``.fmu`` zip.

FMI 2.0 semantics of ``<Unknown dependencies=...>`` (spec section 2.2.8):

* attribute **absent**: the output may depend on *all* inputs (and states);
* attribute present and **empty** (``dependencies=""``): depends on no input
  (its value changes only in ``fmi2DoStep``);
* otherwise a space separated list of 1-based ``ScalarVariable`` indices.

Example::

    patch_model_description(
        "build/gain.fmu",
        dependencies={"y": ["u"]},          # y = k*u: direct feedthrough
        units={"u": "m", "y": "m"},
        descriptions={"y": "amplified signal"},
    )
"""

from __future__ import annotations

import os
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Mapping, Sequence

from lxml import etree

__all__ = ["patch_model_description", "read_model_description_xml"]

# FMI 2.0 order of the children of <fmiModelDescription>
_MD_CHILD_ORDER = [
    "ModelExchange",
    "CoSimulation",
    "UnitDefinitions",
    "TypeDefinitions",
    "LogCategories",
    "DefaultExperiment",
    "VendorAnnotations",
    "ModelVariables",
    "ModelStructure",
]
# FMI 2.0 order of the children of <ModelStructure>
_MS_CHILD_ORDER = ["Outputs", "Derivatives", "InitialUnknowns"]
_TYPE_TAGS = ("Real", "Integer", "Boolean", "String", "Enumeration")


def read_model_description_xml(fmu_path: str | os.PathLike) -> bytes:
    """Return the raw bytes of ``modelDescription.xml`` in ``fmu_path``."""
    with zipfile.ZipFile(fmu_path) as zf:
        return zf.read("modelDescription.xml")


def _insert_in_order(parent: etree._Element, child: etree._Element, order: list[str]) -> None:
    """Insert ``child`` into ``parent`` respecting the schema's element order."""
    rank = order.index(child.tag)
    for i, existing in enumerate(parent):
        if existing.tag in order and order.index(existing.tag) > rank:
            parent.insert(i, child)
            return
    parent.append(child)


def _variables(root: etree._Element) -> tuple[list[etree._Element], dict[str, int]]:
    svs = root.findall("ModelVariables/ScalarVariable")
    index = {sv.get("name"): i + 1 for i, sv in enumerate(svs)}  # 1-based, as in FMI
    return svs, index


def _index_list(names: Sequence[str], index: Mapping[str, int], what: str, fmu: str) -> str:
    missing = [n for n in names if n not in index]
    if missing:
        raise KeyError(
            f"{fmu}: {what} names unknown variable(s) {missing}; "
            f"variables are {sorted(index)}"
        )
    return " ".join(str(i) for i in sorted({index[n] for n in names}))


def _set_unknowns(
    structure: etree._Element,
    section: str,
    deps: Mapping[str, Sequence[str]],
    svs: list[etree._Element],
    index: Mapping[str, int],
    fmu: str,
    create_missing: bool,
) -> None:
    node = structure.find(section)
    if node is None:
        node = etree.Element(section)
        _insert_in_order(structure, node, _MS_CHILD_ORDER)
    by_index = {int(u.get("index")): u for u in node.findall("Unknown")}
    for name, inputs in deps.items():
        if name not in index:
            raise KeyError(
                f"{fmu}: {section} dependency given for unknown variable {name!r}; "
                f"variables are {sorted(index)}"
            )
        i = index[name]
        unknown = by_index.get(i)
        if unknown is None:
            if not create_missing:
                raise KeyError(
                    f"{fmu}: {name!r} is not listed in ModelStructure/{section} "
                    f"(causality={svs[i - 1].get('causality')!r})"
                )
            unknown = etree.SubElement(node, "Unknown", index=str(i))
            by_index[i] = unknown
        unknown.set("dependencies", _index_list(list(inputs), index, f"dependency list of {name!r}", fmu))
        if "dependenciesKind" in unknown.attrib:
            del unknown.attrib["dependenciesKind"]
    # FMI requires Unknowns ordered by index
    ordered = sorted(node.findall("Unknown"), key=lambda u: int(u.get("index")))
    for u in ordered:
        node.remove(u)
    for u in ordered:
        node.append(u)


def _drop_exact_initial_unknowns(root: etree._Element, svs: list[etree._Element]) -> None:
    node = root.find("ModelStructure/InitialUnknowns")
    if node is None:
        return
    for unknown in node.findall("Unknown"):
        sv = svs[int(unknown.get("index")) - 1]
        if sv.get("causality") == "output" and sv.get("initial") == "exact":
            node.remove(unknown)
    if not len(node):
        node.getparent().remove(node)


def patch_model_description(
    fmu_path: str | os.PathLike,
    dependencies: Mapping[str, Sequence[str]] | None = None,
    units: Mapping[str, str] | None = None,
    descriptions: Mapping[str, str] | None = None,
    initial_dependencies: Mapping[str, Sequence[str]] | None = None,
    output_path: str | os.PathLike | None = None,
    base_units: Mapping[str, Mapping[str, float]] | None = None,
    drop_exact_initial_unknowns: bool = False,
    bounds: Mapping[str, tuple[float | None, float | None]] | None = None,
    log_categories: Mapping[str, str] | None = None,
) -> Path:
    """Add feedthrough dependencies, units, descriptions, bounds and log categories to an FMU's XML.

    Parameters:
        fmu_path: the ``.fmu`` to edit (FMI 2.0).
        dependencies: ``{output_name: [input_name, ...]}``; written to ``ModelStructure/Outputs/Unknown/@dependencies``.
            An empty list declares *no* direct feedthrough. Outputs not in the mapping are left as they are (absent
            attribute = depends on all inputs).
        units: ``{variable_name: unit}`` for Real variables; adds the unit to ``UnitDefinitions`` (once) and sets
            ``<Real unit=...>``.
        descriptions: ``{variable_name: text}`` sets ``ScalarVariable/@description``.
        initial_dependencies: ``{name: [names]}`` for ``ModelStructure/InitialUnknowns`` (created if missing). FMI 2.0
            lists there only outputs with ``initial="approx"/"calculated"`` (and calculated parameters, states):
            leave ``None`` for FMUs whose outputs are ``initial="exact"``.
        output_path: write the result here instead of replacing ``fmu_path``.
        base_units: ``{unit_name: {"kg": 1, "m": 2, "s": -2, ...}}``: SI exponents written as the
            ``<BaseUnit>`` of each unit definition (FMI 2.0 attributes kg, m, s, A, K, mol, cd, rad,
            factor, offset).
        drop_exact_initial_unknowns: remove from ``InitialUnknowns`` the outputs with ``initial="exact"``,
            which FMI 2.0 does not allow there (fmucontainer lists every output), and the section if empty.
        bounds: ``{variable_name: (min, max)}`` for Real or Integer variables (``None``: that side unbounded);
            written as the type element's ``min``/``max``.
        log_categories: ``{name: description}`` replacing ``LogCategories``: every category the FMU's binary
            logs with (FMI 2.0 section 2.2.4: hosts select and filter messages by them).

    Returns the path of the written FMU.

    Raises:
        KeyError: a name is not a variable of the FMU (message lists the names).
        ValueError: a unit is given for a non-Real variable.
    """
    fmu_path = Path(fmu_path)
    target = Path(output_path) if output_path is not None else fmu_path
    root = etree.fromstring(read_model_description_xml(fmu_path))
    svs, index = _variables(root)
    _set_descriptions(svs, index, descriptions or {}, fmu := str(fmu_path))
    if units:
        _set_units(root, svs, index, units, base_units or {}, fmu)
    for name, (low, high) in (bounds or {}).items():
        _set_bounds(svs, index, name, low, high, fmu)
    if dependencies or initial_dependencies:
        _set_model_structure(root, svs, index, dependencies, initial_dependencies, fmu)
    if drop_exact_initial_unknowns:
        _drop_exact_initial_unknowns(root, svs)
    if log_categories is not None:
        _set_log_categories(root, log_categories)
    xml = etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    _replace_model_description(fmu_path, target, xml)
    return target


def _set_descriptions(svs: list, index: Mapping[str, int], descriptions: Mapping[str, str], fmu: str) -> None:
    for name, text in descriptions.items():
        if name not in index:
            raise KeyError(f"{fmu}: description given for unknown variable {name!r}; variables are {sorted(index)}")
        svs[index[name] - 1].set("description", text)


def _set_model_structure(root: etree._Element, svs: list, index: Mapping[str, int],
                         dependencies: Mapping[str, Sequence[str]] | None,
                         initial_dependencies: Mapping[str, Sequence[str]] | None, fmu: str) -> None:
    """The declared dependencies of the outputs and of the initial unknowns in ``ModelStructure``."""
    structure = root.find("ModelStructure")
    if structure is None:
        structure = etree.Element("ModelStructure")
        _insert_in_order(root, structure, _MD_CHILD_ORDER)
    if dependencies:
        _set_unknowns(structure, "Outputs", dependencies, svs, index, fmu, create_missing=False)
    if initial_dependencies:
        _set_unknowns(structure, "InitialUnknowns", initial_dependencies, svs, index, fmu, create_missing=True)


def _set_units(root: etree._Element, svs: list, index: Mapping[str, int], units: Mapping[str, str],
               base_units: Mapping[str, Mapping[str, float]], fmu: str) -> None:
    """``<Real unit=...>`` on each named variable and one ``UnitDefinitions/Unit`` per new unit."""
    unit_defs = root.find("UnitDefinitions")
    if unit_defs is None:
        unit_defs = etree.Element("UnitDefinitions")
        _insert_in_order(root, unit_defs, _MD_CHILD_ORDER)
    known = {u.get("name") for u in unit_defs.findall("Unit")}
    for name, unit in units.items():
        if name not in index:
            raise KeyError(f"{fmu}: unit given for unknown variable {name!r}; variables are {sorted(index)}")
        sv = svs[index[name] - 1]
        real = sv.find("Real")
        if real is None:
            kind = next((c.tag for c in sv if c.tag in _TYPE_TAGS), "?")
            raise ValueError(f"{fmu}: variable {name!r} is {kind}; FMI 2.0 allows units on Real variables only")
        real.set("unit", unit)
        if unit not in known:
            definition = etree.SubElement(unit_defs, "Unit", name=unit)
            exponents = base_units.get(unit)
            if exponents:
                etree.SubElement(definition, "BaseUnit",
                                 {k: (str(int(v)) if float(v).is_integer() else repr(float(v)))
                                  for k, v in exponents.items() if v})
            known.add(unit)


def _set_bounds(svs: list, index: Mapping[str, int], name: str, low: float | None, high: float | None,
                fmu: str) -> None:
    """``min``/``max`` on the Real or Integer element of variable ``name``."""
    if name not in index:
        raise KeyError(f"{fmu}: bounds given for unknown variable {name!r}; variables are {sorted(index)}")
    sv = svs[index[name] - 1]
    element = sv.find("Real")
    kind = "Real"
    if element is None:
        element, kind = sv.find("Integer"), "Integer"
    if element is None:
        raise ValueError(f"{fmu}: variable {name!r} is neither Real nor Integer; FMI 2.0 bounds only those")
    text = (lambda v: repr(float(v))) if kind == "Real" else (lambda v: str(int(v)))
    for attribute, value in (("min", low), ("max", high)):
        if value is not None:
            element.set(attribute, text(value))


def _set_log_categories(root: etree._Element, categories: Mapping[str, str]) -> None:
    old = root.find("LogCategories")
    if old is not None:
        root.remove(old)
    node = etree.Element("LogCategories")
    for name, description in categories.items():
        etree.SubElement(node, "Category", name=name, description=description)
    _insert_in_order(root, node, _MD_CHILD_ORDER)


def _replace_model_description(fmu_path: Path, target: Path, xml: bytes) -> None:
    """Write ``target``: the FMU's members with ``xml`` as modelDescription.xml (temp file, then move)."""
    fd, tmp_name = tempfile.mkstemp(suffix=".fmu", dir=str(target.parent))
    os.close(fd)
    try:
        with zipfile.ZipFile(fmu_path) as src, zipfile.ZipFile(tmp_name, "w", zipfile.ZIP_DEFLATED) as dst:
            for item in src.infolist():
                if item.filename == "modelDescription.xml":
                    continue
                dst.writestr(item, src.read(item.filename))
            dst.writestr("modelDescription.xml", xml)
        shutil.move(tmp_name, target)
    except BaseException:
        if os.path.exists(tmp_name):
            os.unlink(tmp_name)
        raise
