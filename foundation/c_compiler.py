"""The machine's C compiler, found as make and setuptools find it: the one place both the FMUs' builds
(fmus/c_build.py, fmus/native_build.py) and the master's C step loop (master/native_exchange.py) look for it."""
from __future__ import annotations

import os
import shutil

__all__ = ["CompilerMissing", "find_c_compiler"]


class CompilerMissing(RuntimeError):
    """No C compiler on this machine (see :func:`find_c_compiler`)."""


def find_c_compiler() -> str:
    """Path of the C compiler: ``$CC`` if set (as make and setuptools do), else cc, gcc or clang on PATH."""
    names = [n for n in (os.environ.get("CC"), "cc", "gcc", "clang") if n]
    for name in names:
        path = shutil.which(name)
        if path:
            return path
    raise CompilerMissing(f"no C compiler: none of {', '.join(names)} is on PATH")
