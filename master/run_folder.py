"""One run owns its output folder (``--out``): :class:`RunFolder`.

The rules (master/README.md, "The output folder"):

* ``--out`` must be new or empty.  A folder that holds a previous run is refused, unless the caller asks to
  replace it (``overwrite=True``, the command lines' ``--overwrite``): then the files *that run wrote* are
  removed first -- never a file it did not write.  A folder holding anything no run recorded is refused
  even with ``--overwrite`` (nothing is removed then).  An empty path is an error (it would mean the
  current directory).
* While a run writes, it holds a lock on the folder: a second run into the same folder refuses at once,
  naming the folder.  The lock is an ``flock`` on the run record, so it ends with the process, also when
  it is killed.
* The run record :data:`MANIFEST` (``.coopfmu-run``, in the folder) names the kind of run (``run``,
  ``reference``, ``demo``, ...) and every file the run wrote, one per line, each added (with one write)
  *before* the file is created, so a run killed while writing a file still owns it -- and the temporary
  ``NAME.xxxx.tmp`` of a recorded ``NAME`` it was replacing.  A sub-folder that is itself a run folder is
  listed as ``name/``.

A caller that writes files of its own into the folder (``coopfmu run SCENARIO``: the SSP archive and the
plots) claims the folder, registers its files with :meth:`RunFolder.file`, and hands the claimed folder to
:func:`master.run.run_system`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

try:
    import fcntl
except ImportError:  # Windows
    fcntl = None  # type: ignore[assignment]
    import msvcrt

__all__ = ["RunFolder", "FolderLock", "OutputFolderError", "MANIFEST"]

MANIFEST = ".coopfmu-run"
_HEADER = "# coopfmu run folder: the files this run wrote, one per line; locked while the run writes"
_KIND = "# kind: "


class OutputFolderError(ValueError):
    """The output folder cannot be used as asked: the message names the folder, what is in it and what to do."""


@dataclass
class _Record:
    """A previous run's record: its kind and the names it wrote (``name/`` for a sub-folder)."""

    kind: str
    names: list[str]


def _lock(fd: int) -> bool:
    """Take the folder's lock without waiting; ``False`` when another process holds it."""
    try:
        if fcntl is not None:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        else:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
    except OSError:
        return False
    return True


class _Held:
    """A folder held through an open, locked file descriptor until :meth:`release` (also as a context manager)."""

    def __init__(self, path: Path, fd: int):
        self.path = path
        self._fd: int | None = fd

    def release(self) -> None:
        """Close the descriptor, which releases the lock (twice: nothing)."""
        if self._fd is not None:
            fd, self._fd = self._fd, None
            os.close(fd)

    def __enter__(self) -> Any:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.release()


class FolderLock(_Held):
    """A lock on a folder that is not one run's (a campaign's): held until :meth:`release`, so a second
    process that asks for it refuses at once; it ends with the process.  The lock file is
    :attr:`NAME` in the folder (created; empty)."""

    NAME = ".coopfmu-lock"

    def __init__(self, folder: str | os.PathLike, what: str = "run"):
        path = Path(folder)
        path.mkdir(parents=True, exist_ok=True)
        fd = os.open(path / self.NAME, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        if not _lock(fd):
            os.close(fd)
            raise OutputFolderError(f"{path}: another {what} is writing into this folder now: wait for it "
                                    "to end or choose another --out")
        super().__init__(path, fd)


def _read_all(fd: int) -> str:
    os.lseek(fd, 0, os.SEEK_SET)
    chunks = []
    while chunk := os.read(fd, 65536):
        chunks.append(chunk)
    return b"".join(chunks).decode("utf-8", "replace")


def _parse_record(text: str, path: Path) -> _Record | None:
    """The record in ``text`` (``None``: an empty file); a line cut by a kill (no newline) is left out."""
    if not text:
        return None
    lines = text.split("\n")[:-1]
    if len(lines) < 2 or lines[0] != _HEADER or not lines[1].startswith(_KIND):
        raise OutputFolderError(f"{path} is not a coopfmu run record; this folder was not written by a run "
                                "of this version: choose another --out")
    return _Record(lines[1][len(_KIND):], [n for n in lines[2:] if n])


def _check_name(name: str) -> str:
    bare = name[:-1] if name.endswith("/") else name
    if not bare or "/" in bare or "\\" in bare or bare in (".", "..") or bare == MANIFEST:
        raise ValueError(f"a run folder entry must be a plain file or folder name, got {name!r}")
    return name


class RunFolder(_Held):
    """An output folder claimed by one run (see the module docstring); release it with :meth:`release`
    (or use it as a context manager).  ``path`` is the folder, ``kind`` what ran in it."""

    def __init__(self, path: Path, fd: int, kind: str):
        super().__init__(path, fd)
        self.kind = kind
        self.created = False  # the claim made the folder
        self._names: list[str] = []

    @classmethod
    def claim(cls, path: str | os.PathLike, *, overwrite: bool = False, kind: str = "run",
              renew: bool = False) -> "RunFolder":
        """Claim ``path`` for a run of ``kind``.

        ``overwrite``: a previous run's files are removed first.  ``renew``: the same, but only when the
        previous run was of the same ``kind`` (``coopfmu demo`` renews its own folder).

        Raises:
            OutputFolderError: an empty path, not a folder, another run writing there, files no run wrote,
                or a previous run without ``overwrite``.
        """
        if not str(os.fspath(path)).strip():
            raise OutputFolderError("the output folder is an empty path (it would be the current directory): "
                                    "give --out a folder")
        folder = Path(path)
        if folder.exists() and not folder.is_dir():
            raise OutputFolderError(f"{folder}: exists and is not a folder: give --out a new or empty folder")
        created = not folder.exists()
        folder.mkdir(parents=True, exist_ok=True)
        recorded = (folder / MANIFEST).exists()
        fd = os.open(folder / MANIFEST, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        if not _lock(fd):
            os.close(fd)
            raise OutputFolderError(f"{folder}: another run is writing into this folder now (it holds the lock "
                                    f"on {MANIFEST}): wait for it to end or choose another --out")
        try:
            _clear_previous(folder, fd, kind, overwrite, renew)
            os.ftruncate(fd, 0)
            os.lseek(fd, 0, os.SEEK_SET)
            os.write(fd, f"{_HEADER}\n{_KIND}{kind}\n".encode("utf-8"))
        except BaseException:  # refused: the folder is left as it was
            if not recorded:
                (folder / MANIFEST).unlink(missing_ok=True)
            os.close(fd)
            _remove_if_unused(folder, created)
            raise
        run = cls(folder, fd, kind)
        run.created = created
        return run

    def file(self, name: str) -> Path:
        """Register ``name`` as written by this run (before it is created) and return its path."""
        self._register(_check_name(name))
        return self.path / name.rstrip("/")

    def subfolder(self, name: str, kind: str = "run") -> "RunFolder":
        """Register the sub-folder ``name`` and claim it as a run folder of its own."""
        return RunFolder.claim(self.file(name + "/"), overwrite=True, kind=kind)

    def record_new_files(self) -> None:
        """Register whatever appeared in the folder and is not registered yet (files a caller's code wrote
        without naming them first, such as plots): only this run writes here while it holds the lock."""
        known = {n.rstrip("/") for n in self._names}
        for entry in sorted(os.listdir(self.path)):
            if entry != MANIFEST and entry not in known:
                self._register(entry + "/" if (self.path / entry).is_dir() else entry)

    def _register(self, name: str) -> None:
        if self._fd is None:
            raise ValueError(f"{self.path}: the run folder is released")
        if name not in self._names:
            self._names.append(name)
            os.lseek(self._fd, 0, os.SEEK_END)
            os.write(self._fd, f"{name}\n".encode("utf-8"))

    def release(self) -> None:
        """Record the files written without registration, then release the lock (twice: nothing).  A run that
        wrote nothing (it failed before its first file) leaves nothing: no record, no folder it made."""
        held = self._fd is not None
        try:
            if held and self.path.is_dir():
                self.record_new_files()
        finally:
            super().release()
            if held:
                _remove_if_unused(self.path, self.created)

    def __fspath__(self) -> str:
        return str(self.path)

    def __truediv__(self, name: str) -> Path:
        return self.path / name


def _remove_if_unused(folder: Path, created: bool) -> None:
    """Remove the run record of a folder that holds nothing else, and the folder when the claim made it."""
    try:
        if folder.is_dir() and os.listdir(folder) == [MANIFEST]:
            (folder / MANIFEST).unlink()
        if created and folder.is_dir() and not os.listdir(folder):
            folder.rmdir()
    except OSError:  # another process put something there meanwhile: leave it
        pass


def _clear_previous(folder: Path, fd: int, kind: str, overwrite: bool, renew: bool) -> None:
    """Refuse the folder, or remove the previous run's files (the rules of the module docstring)."""
    record = _parse_record(_read_all(fd), folder / MANIFEST)
    entries = sorted(e for e in os.listdir(folder) if e != MANIFEST)
    if not entries:
        return
    if record is None:
        raise OutputFolderError(f"{folder}: is not empty ({_listing(entries)}) and no coopfmu run wrote it: "
                                "give --out a new or empty folder")
    owned = {n.rstrip("/") for n in record.names}
    # a temporary file of a recorded file (master.results.atomic_output: NAME.xxxx.tmp) is the run's own too:
    # a run killed while it replaced that file leaves it behind
    temporary = [e for e in entries if any(e.startswith(f"{n}.") and e.endswith(".tmp") and len(e) > len(n) + 5
                                           for n in owned)]
    foreign = [e for e in entries if e not in owned and e not in temporary]
    if foreign:
        raise OutputFolderError(f"{folder}: holds files that no run recorded ({_listing(foreign)}); --overwrite "
                                "removes only a previous run's own files: move them away or choose another --out")
    if not (overwrite or (renew and record.kind == kind)):
        raise OutputFolderError(f"{folder}: holds a previous {record.kind} ({_listing(entries)}): pass "
                                "--overwrite to replace its files, or choose another --out")
    for name in [*record.names, *temporary]:
        _remove_entry(folder, name)


def _remove_entry(folder: Path, name: str) -> None:
    """Remove one recorded entry: a file, or a sub-folder run by its own record."""
    path = folder / name.rstrip("/")
    if name.endswith("/") and path.is_dir():
        with RunFolder.claim(path, overwrite=True, kind="run") as sub:  # its own files, and only those
            pass
        sub_manifest = path / MANIFEST
        sub_manifest.unlink(missing_ok=True)
        if not any(path.iterdir()):
            path.rmdir()
    elif path.is_dir() and not path.is_symlink():
        raise OutputFolderError(f"{path}: the previous run recorded a file of this name, but it is a folder now: "
                                "move it away or choose another --out")
    elif path.exists() or path.is_symlink():
        path.unlink()


def _listing(entries: list[str], most: int = 6) -> str:
    shown = ", ".join(entries[:most])
    return shown + (f", ... ({len(entries)} entries)" if len(entries) > most else "")
