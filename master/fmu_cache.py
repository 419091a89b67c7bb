"""Reuse unpacked FMUs between runs of one process.

:func:`master.run.run_system` unpacks every FMU of a system into a temporary folder and removes it after
the run. A process that runs many systems built from the same FMUs (a campaign worker) can instead hold
an :class:`ExtractedFmuCache` and install it with :func:`reusing`: every ``run_system`` call inside the
``with`` block takes the unpacked folder from the cache and leaves it in place afterwards.

The key is the FMU file's content (size and SHA-256), not its path: scenario runs usually reach their
FMUs through a freshly unpacked ``.ssp`` archive, so the same FMU arrives under a new path each run, and
a rebuilt FMU at the same path must not reuse the old binary. fmpy's ``FMU2Slave`` loads the shared
library from the unpacked folder; several instances and several runs can share one folder because an
FMU only reads its unpacked files (the master already lets two instances of one FMU share a folder).

Example::

    cache = ExtractedFmuCache(Path("/tmp/worker-fmus"))
    with reusing(cache):
        run_system("a.ssp", "out/a")
        run_system("b.ssp", "out/b")   # same FMUs: nothing unpacked again
    cache.close()
"""
from __future__ import annotations

import contextlib
import contextvars
import hashlib
import shutil
import tempfile
import threading
from pathlib import Path
from typing import Iterator

__all__ = ["ExtractedFmuCache", "reusing", "current_cache"]

_CURRENT: contextvars.ContextVar["ExtractedFmuCache | None"] = contextvars.ContextVar(
    "coopfmu_extracted_fmu_cache", default=None)


def _content_key(fmu_path: Path) -> str:
    """``<size>-<sha256>`` of the FMU file (hashing a 1 MB FMU takes ~2 ms, unpacking it ~6 ms)."""
    digest = hashlib.sha256()
    with open(fmu_path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return f"{fmu_path.stat().st_size}-{digest.hexdigest()[:32]}"


class ExtractedFmuCache:
    """Unpacked FMU folders under ``root`` (created; a temporary folder when ``None``), one per FMU content.

    ``hits`` and ``extractions`` count how often a folder was reused or unpacked.
    """

    def __init__(self, root: Path | None = None):
        self._owns_root = root is None
        self.root = Path(tempfile.mkdtemp(prefix="coopfmu_fmu_cache_")) if root is None else Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self._dirs: dict[str, str] = {}
        self._lock = threading.Lock()
        self.hits = 0
        self.extractions = 0

    def unzip_dir(self, fmu_path: Path) -> str:
        """The folder holding ``fmu_path`` unpacked, unpacking it on first use of its content.

        Raises:
            OSError / zipfile.BadZipFile: the FMU cannot be read or unpacked (nothing is cached then).
        """
        import fmpy

        key = _content_key(Path(fmu_path))
        with self._lock:
            if key in self._dirs:
                self.hits += 1
                return self._dirs[key]
            target = self.root / key
            partial = self.root / f"{key}.partial"
            shutil.rmtree(partial, ignore_errors=True)
            fmpy.extract(str(fmu_path), str(partial))
            shutil.rmtree(target, ignore_errors=True)
            partial.rename(target)  # a folder in the cache is always completely unpacked
            self._dirs[key] = str(target)
            self.extractions += 1
            return self._dirs[key]

    def close(self) -> None:
        """Forget the folders; remove them when the cache made its own root."""
        with self._lock:
            self._dirs.clear()
            if self._owns_root:
                shutil.rmtree(self.root, ignore_errors=True)


def current_cache() -> ExtractedFmuCache | None:
    """The cache installed by the innermost :func:`reusing` block of this context, if any."""
    return _CURRENT.get()


@contextlib.contextmanager
def reusing(cache: ExtractedFmuCache) -> Iterator[ExtractedFmuCache]:
    """Let every :func:`master.run.run_system` call in this block take its unpacked FMUs from ``cache``."""
    token = _CURRENT.set(cache)
    try:
        yield cache
    finally:
        _CURRENT.reset(token)
