"""Compiling and loading the C step loop (master/native_exchange.py): the cache, a damaged cached file, a cache
folder that cannot be written, no compiler.  Each case runs in a fresh process (the library is loaded once per
process) with its own cache folder (``COOPFMU_CACHE``)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from master.native_exchange import SOURCE, VERSION

_LOAD = ("import sys; from master.native_exchange import load_library, unavailable; "
         "why = unavailable(); print('WHY', why); lib = None if why else load_library(); "
         "print('PATH', lib._name if lib else None)")


def load_in_process(env: dict[str, str]) -> tuple[str | None, Path | None]:
    """(why the library is unavailable or None, the loaded library's path) in a new process with ``env``."""
    done = subprocess.run([sys.executable, "-c", _LOAD], capture_output=True, text=True, encoding="utf-8", timeout=300,
                          env={**os.environ, **env})
    assert done.returncode == 0, done.stderr
    lines = dict(line.split(" ", 1) for line in done.stdout.splitlines() if " " in line)
    why, path = lines["WHY"], lines["PATH"]
    return (None if why == "None" else why), (None if path == "None" else Path(path))


def test_the_library_is_compiled_once_into_the_cache_and_reused(tmp_path):
    why, first = load_in_process({"COOPFMU_CACHE": str(tmp_path)})
    assert why is None
    assert first.parent == tmp_path and first.is_file()
    stamp = first.stat().st_mtime_ns
    assert load_in_process({"COOPFMU_CACHE": str(tmp_path)}) == (None, first)
    assert first.stat().st_mtime_ns == stamp  # not compiled again
    assert VERSION in first.read_bytes()
    assert [p.name for p in tmp_path.iterdir()] == [first.name]  # no temporary file left behind


def test_a_damaged_cached_library_is_compiled_again(tmp_path):
    _, path = load_in_process({"COOPFMU_CACHE": str(tmp_path)})
    path.write_bytes(b"\x7fELF but cut short")
    why, again = load_in_process({"COOPFMU_CACHE": str(tmp_path)})
    assert why is None and again == path
    assert path.read_bytes()[:4] == b"\x7fELF" and len(path.read_bytes()) > 1000


def test_a_cache_that_cannot_be_written_compiles_into_a_folder_of_the_process(tmp_path):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("a file where the cache folder would be", encoding="utf-8")
    why, path = load_in_process({"COOPFMU_CACHE": str(blocker / "cache")})
    assert why is None
    assert blocker not in path.parents and path.is_file()


def test_without_a_compiler_the_reason_is_given(tmp_path):
    empty = tmp_path / "bin"
    empty.mkdir()
    why, path = load_in_process({"COOPFMU_CACHE": str(tmp_path / "cache"), "CC": "", "PATH": str(empty)})
    assert path is None
    assert why == f"no C compiler: none of cc, gcc, clang is on PATH (to build {SOURCE.name})"


def test_a_changed_source_gets_its_own_library(tmp_path, monkeypatch):
    """The cache key is the source's hash: an edited exchange.c never loads a library of the old source."""
    from master import native_exchange

    copy = tmp_path / "exchange.c"
    copy.write_bytes(SOURCE.read_bytes() + b"\n/* another version */\n")
    monkeypatch.setattr(native_exchange, "SOURCE", copy)
    monkeypatch.setenv("COOPFMU_CACHE", str(tmp_path / "cache"))
    edited = native_exchange._library_path("cc")
    monkeypatch.setattr(native_exchange, "SOURCE", SOURCE)
    assert native_exchange._library_path("cc") != edited
