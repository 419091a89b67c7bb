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

MAX_FUNCTION_LINES = 60


#: the modules outside master/ that run, record and store runs (issue 18: functions that read at once there too)
RUN_MODULES = ["coopfmu/cosim.py", "coopfmu/cli.py", "coopfmu/results.py", "coopfmu/libcosim_run.py",
               "coopfmu/campaign/store.py", "coopfmu/campaign/execute.py", "coopfmu/campaign/cli.py"]


def test_no_function_of_the_master_and_the_run_modules_is_longer_than_60_lines():
    """Issues 8 and 18: every function of master/ and of the modules that run and record runs reads at once
    (docstring and nested functions included)."""
    too_long = []
    for path in [*sorted((REPO / "master").glob("*.py")), *(REPO / m for m in RUN_MODULES)]:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    too_long.append(f"{path.name}:{node.lineno} {node.name} ({n} lines)")
    assert not too_long, too_long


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
