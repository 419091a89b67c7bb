"""The master's shape (function length) and its command line agreeing with ``coopfmu run SYSTEM.ssp``."""

import ast
import json
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).parent / "master_fmus"))

import master_test_support as support  # noqa: E402

from master import ComponentSpec, ConnectionSpec, ParameterValue, SystemSpec, write_ssp  # noqa: E402
from master.__main__ import main as master_main  # noqa: E402

#: issues 8 and 18: every function of master/, fmus/ and coopfmu/ reads at once (docstring and nested functions
#: included)
MAX_FUNCTION_LINES = 60
#: (file, function) allowed over that, and why; an entry that is no longer over is an error (the list stays true)
LONG_FUNCTION_EXEMPTIONS: dict[tuple[str, str], str] = {}


def long_functions(folders: tuple[str, ...], limit: int) -> dict[tuple[str, str], int]:
    """``{(file, function): lines}`` of the functions over ``limit`` lines (docstring and nested functions
    included) in the Python files below ``folders``."""
    found = {}
    for folder in folders:
        for path in sorted((REPO / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    n = node.end_lineno - node.lineno + 1
                    if n > limit:
                        found[(path.relative_to(REPO).as_posix(), node.name)] = n
    return found


def test_no_function_in_master_fmus_or_coopfmu_is_longer_than_60_lines():
    too_long = long_functions(("master", "fmus", "coopfmu"), MAX_FUNCTION_LINES)
    unexplained = {f"{file}: {name} ({n} lines)" for (file, name), n in too_long.items()
                   if (file, name) not in LONG_FUNCTION_EXEMPTIONS}
    assert not unexplained, sorted(unexplained)
    stale = set(LONG_FUNCTION_EXEMPTIONS) - set(too_long)
    assert not stale, f"no longer over {MAX_FUNCTION_LINES} lines, drop the exemption: {sorted(stale)}"


def test_the_length_check_sees_a_long_function(tmp_path, monkeypatch):
    (tmp_path / "pkg").mkdir()
    body = "".join(f"    x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES))
    (tmp_path / "pkg" / "m.py").write_text(f"def short():\n    pass\n\n\ndef long():\n{body}", encoding="utf-8")
    monkeypatch.setattr(sys.modules[__name__], "REPO", tmp_path)
    assert long_functions(("pkg",), MAX_FUNCTION_LINES) == {("pkg/m.py", "long"): MAX_FUNCTION_LINES + 1}


@pytest.fixture(scope="module")
def chain_ssp(tmp_path_factory):
    """ramp -> hold with cf:Algorithm jacobi: the hold shows the ramp one step late under Jacobi, on time
    under Gauss-Seidel (the delay table of master/README.md)."""
    tmp = tmp_path_factory.mktemp("cli")
    fmus = support.build_all(tmp / "fmus")
    spec = SystemSpec(
        name="chain",
        components=[ComponentSpec("src", str(fmus["ramp"]), parameters=[ParameterValue("offset", "", 1.0),
                                                                        ParameterValue("slope", "", 2.0)]),
                    ComponentSpec("hold", str(fmus["hold"]), parameters=[ParameterValue("y0", "", -1.0)])],
        connections=[ConnectionSpec("src", "y", "hold", "u")],
        stop_time=1.0, step_size=0.1, algorithm="jacobi",
    )
    return write_ssp(tmp / "chain.ssp", spec)


def _columns(out: Path) -> dict[str, np.ndarray]:
    data = np.genfromtxt(out / "results.csv", delimiter=",", names=True)
    return {n: data[n] for n in data.dtype.names}


def test_master_cli_uses_the_ssp_algorithm_and_param_overrides(chain_ssp, tmp_path):
    assert master_main(["run", str(chain_ssp), "--out", str(tmp_path / "a"), "--no-progress",
                        "--param", "src.slope=3"]) == 0
    summary = json.loads((tmp_path / "a" / "summary.json").read_text(encoding="utf-8"))
    assert summary["algorithm"] == "jacobi"
    c = _columns(tmp_path / "a")
    t = c["time"]
    np.testing.assert_allclose(c["srcy"], 1.0 + 3.0 * t, rtol=1e-15)     # the override, an int, as a Real
    np.testing.assert_array_equal(c["holdy"][1:], c["srcy"][:-1])         # jacobi: one step late
    assert master_main(["run", str(chain_ssp), "--out", str(tmp_path / "b"), "--no-progress",
                        "--algorithm", "gauss-seidel"]) == 0
    c = _columns(tmp_path / "b")
    np.testing.assert_array_equal(c["holdy"][1:], c["srcy"][1:])          # gauss-seidel: on time


def test_both_command_lines_mean_the_same(chain_ssp, tmp_path):
    from coopfmu import cli
    args = [str(chain_ssp), "--param", "src.offset=0.5"]
    assert master_main(["run", *args, "--out", str(tmp_path / "m"), "--no-progress"]) == 0
    assert cli.main(["run", *args, "--out", str(tmp_path / "c")]) == 0
    assert (tmp_path / "m" / "results.csv").read_bytes() == (tmp_path / "c" / "results.csv").read_bytes()
    for out in ("m", "c"):
        assert json.loads((tmp_path / out / "summary.json").read_text(encoding="utf-8"))["algorithm"] == "jacobi"


def test_master_cli_reports_a_bad_override_by_name(chain_ssp, tmp_path, capsys):
    assert master_main(["run", str(chain_ssp), "--out", str(tmp_path / "x"), "--param", "src.slope=fast"]) == 2
    err = capsys.readouterr().err
    assert "src.slope" in err and "expected a number" in err
