"""The C step loop of the compiled exchange schedule (``master/native/exchange.c``): compiled once, then loaded.

The master is a Python package that ships C source, not a binary: the library is compiled with the machine's C
compiler (``$CC``, else cc, gcc or clang) the first time a run needs it, into
``$XDG_CACHE_HOME/coopfmu/`` (else ``~/.cache/coopfmu/``; ``COOPFMU_CACHE`` overrides), named by the SHA-256 of
the source, the compiler and the flags, so a changed source or compiler compiles again and an unchanged one never
does.  It is written to a temporary file and renamed into place (processes compiling at the same moment each
rename a whole file); a cache folder that cannot be written compiles into a temporary folder of this process.

:func:`load_library` raises :class:`NativeExchangeUnavailable` saying why (no compiler, the compiler failed, the
library does not load): the algorithm then steps with the Python schedule and its summary and warnings say so.
"""
from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

from foundation.c_compiler import CompilerMissing, find_c_compiler

__all__ = ["NativeExchangeUnavailable", "load_library", "unavailable", "SOURCE", "VERSION"]

SOURCE = Path(__file__).resolve().parent / "native" / "exchange.c"
#: what ``cf_version()`` of a library compiled from :data:`SOURCE` returns
VERSION = b"coopfmu-exchange/1"
# -ffp-contract=off: no fused multiply-add, so t0 + m*h and factor*v + offset round as in Python
CFLAGS = ("-shared", "-fPIC", "-O2", "-std=c99", "-ffp-contract=off", "-Wall", "-Wextra")


class NativeExchangeUnavailable(RuntimeError):
    """The C step loop cannot be compiled or loaded here (the message says why)."""


def _compiler() -> str:
    try:
        return find_c_compiler()
    except CompilerMissing as exc:
        raise NativeExchangeUnavailable(f"{exc} (to build {SOURCE.name})") from exc


def cache_folder() -> Path:
    """Where compiled libraries are kept (``COOPFMU_CACHE``, else ``$XDG_CACHE_HOME/coopfmu``, else
    ``~/.cache/coopfmu``)."""
    root = os.environ.get("COOPFMU_CACHE")
    if root:
        return Path(root)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "coopfmu"


def _compile(compiler: str, target: Path) -> None:
    """Compile :data:`SOURCE` into ``target`` (through a temporary file beside it, renamed into place)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=target.stem + ".", suffix=".tmp", dir=target.parent)
    os.close(fd)
    try:
        try:
            done = subprocess.run([compiler, *CFLAGS, "-o", tmp, str(SOURCE)], capture_output=True, text=True,
                                  encoding="utf-8", errors="replace", timeout=120)
        except (OSError, subprocess.TimeoutExpired) as exc:  # the compiler did not run, or hung
            raise NativeExchangeUnavailable(f"{compiler} could not compile {SOURCE}: {exc}") from exc
        if done.returncode != 0:
            raise NativeExchangeUnavailable(f"{compiler} failed to compile {SOURCE} (exit {done.returncode}): "
                                            f"{done.stderr.strip()[-2000:]}")
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _library_path(compiler: str) -> Path:
    """Where the library compiled from this source with ``compiler`` is kept."""
    key = hashlib.sha256(SOURCE.read_bytes() + b"\0" + compiler.encode() + b"\0" + " ".join(CFLAGS).encode())
    return cache_folder() / f"exchange-{key.hexdigest()[:16]}.so"


def _compiled(compiler: str, target: Path) -> Path:
    """``target`` compiled now (or, when its folder cannot be written, a copy in a temporary folder)."""
    try:
        _compile(compiler, target)
    except OSError:  # the cache cannot be written: this process's own copy
        try:
            target = Path(tempfile.mkdtemp(prefix="coopfmu-exchange-")) / target.name
            _compile(compiler, target)
        except OSError as exc:
            raise NativeExchangeUnavailable(f"no folder to compile {SOURCE.name} into: {exc}") from exc
    return target


def _open(path: Path) -> ctypes.PyDLL:
    """The library at ``path``, checked to be one compiled from :data:`SOURCE` (OSError: it is not)."""
    try:
        lib = ctypes.PyDLL(str(path))
        lib.cf_version.restype = ctypes.c_char_p
        version = lib.cf_version()
    except AttributeError as exc:
        raise OSError(f"{path} has no cf_version: {exc}") from exc
    if version != VERSION:
        raise OSError(f"{path} is {version!r}, not {VERSION!r}")
    return lib


@functools.lru_cache(maxsize=1)
def load_library() -> ctypes.PyDLL:
    """The loaded C step loop (once per process), compiled first when the cache has none for this source and
    compiler; a cached file that does not load (damaged, another version) is compiled again.  ``PyDLL``: the GIL
    stays held during ``cf_run``, so an FMU that enters Python (pythonfmu's binary, ours) takes it without a
    thread switch."""
    compiler = _compiler()
    path = _library_path(compiler)
    try:
        lib = _open(path) if path.is_file() else None
    except OSError:
        lib = None
    if lib is None:
        path = _compiled(compiler, path)
        try:
            lib = _open(path)
        except OSError as exc:
            raise NativeExchangeUnavailable(f"the compiled exchange {path} does not load: {exc}") from exc
    lib.cf_run.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64, ctypes.c_int32]
    lib.cf_run.restype = ctypes.c_int
    return lib


@functools.lru_cache(maxsize=1)
def unavailable() -> str | None:
    """Why the C step loop cannot be used in this process, or ``None``: it loads. Asked once per process, as
    :func:`load_library` loads once: a compiler that failed is not run again by every run (or twice by one, its
    plan and its warnings)."""
    try:
        load_library()
    except NativeExchangeUnavailable as exc:
        return str(exc)
    return None
