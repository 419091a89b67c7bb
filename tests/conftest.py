"""Shared fixtures: the circle parameters and task, loaded once per test session."""
from __future__ import annotations

import pytest


def load_circle(overrides=()):
    """The circle scenario's parameters (file values and the typed values of its blocks) with ``overrides``."""
    from coopfmu.scenarios import get_scenario
    return get_scenario("circle").load_params(list(overrides) if not isinstance(overrides, dict) else overrides)


@pytest.fixture(scope="session")
def params():
    """Default circle parameters (read-only: tests that change values load their own)."""
    return load_circle()


@pytest.fixture(scope="session")
def task(params):
    return params.circle_task()


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory):
    """Every coopfmu FMU, built once per session with ``coopfmu build --force`` into a temporary folder.

    Returns ``{model_name: path}``. The build runs in a subprocess, so the test process never imports the
    vendored copies pythonfmu loads while it builds.
    """
    import subprocess
    import sys

    from fmus.build import BLOCKS

    out = tmp_path_factory.mktemp("fmus")
    proc = subprocess.run([sys.executable, "-m", "coopfmu.cli", "build", "--out", str(out), "--force"],
                          capture_output=True, text=True, timeout=300, encoding="utf-8")
    assert proc.returncode == 0, f"coopfmu build failed:\n{proc.stdout}\n{proc.stderr}"
    paths = {block.model_name: out / f"{block.model_name}.fmu" for block in BLOCKS}
    missing = [name for name, path in paths.items() if not path.is_file()]
    assert not missing, f"coopfmu build did not write {missing}:\n{proc.stdout}"
    return paths


@pytest.fixture(scope="module")
def own_fmu_dir(built_fmus, tmp_path_factory):
    """A copy of the session's FMUs for a module that writes more FMUs beside them (a container export writes
    ``CoopfmuMechanics.fmu`` into its FMU folder), so the session's folder holds only what ``coopfmu build``
    wrote."""
    import shutil

    folder = tmp_path_factory.mktemp("own_fmus")
    for path in built_fmus.values():
        shutil.copy2(path, folder / path.name)
    return folder


@pytest.fixture(scope="session")
def c_fmus(tmp_path_factory):
    """The C test FMUs (``master_test_support.build_c_fmus``), compiled once per session.

    A machine without a C compiler fails every test that uses them (a test never skips for a missing tool), as a
    compilation error does, with the compiler's messages.
    """
    import sys
    from pathlib import Path

    from fmus.c_build import CompilerMissing

    sys.path.insert(0, str(Path(__file__).resolve().parent / "master_fmus"))
    import master_test_support

    try:
        return master_test_support.build_c_fmus(tmp_path_factory.mktemp("c_fmus"))
    except CompilerMissing as exc:
        pytest.fail(f"the C test FMUs need a C compiler: {exc}")


@pytest.fixture(scope="session")
def circle_reference():
    """``circle_reference(overrides, stop_time_s)``: the monolithic circle reference for those parameter
    overrides, computed once per session and shared by the test modules (a full run costs ~10 s)."""
    from coopfmu.scenarios.circle.reference import run_reference

    cache = {}

    def run(overrides=(), stop_time_s=None):
        key = (tuple(sorted(overrides)), stop_time_s)
        if key not in cache:
            cache[key] = run_reference(load_circle(overrides), None, stop_time_s)
        return cache[key]

    return run


OMSIMULATOR_TARBALL = "tools/omsimulator/omsimulator-linux64.tar.xz"


@pytest.fixture(scope="session")
def omsimulator():
    """The OMSimulator executable of ``tools/omsimulator/omsimulator-linux64.tar.xz``, unpacked once into the
    cache (``coopfmu.omsimulator_run.unpack_omsimulator``). A test that needs it fails, never skips, when the
    tarball is missing or the program does not run here."""
    from pathlib import Path

    from coopfmu.omsimulator_run import unpack_omsimulator

    return unpack_omsimulator(Path(__file__).resolve().parent.parent / OMSIMULATOR_TARBALL)
