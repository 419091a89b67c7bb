"""A campaign folder: ``campaign.json`` (the plan), ``runs.csv`` (one row per finished run), ``runs/<id>/``.

``runs.csv`` is append-only. Its header is fixed when the campaign is planned: ``run_id``, ``status``
(``ok`` / ``failed``), ``error``, the swept parameters, the scenario's summary figures, ``wall_time_s``
and ``run_dir``. Each row is written with one ``write`` call on a file opened in append mode, as soon as
its run finishes, so a campaign that is killed keeps every finished row; a row cut by a kill while it was
being written (no final newline) is removed when the campaign is resumed. Floats are written with
``repr`` so that they read back to the same binary value.

A new campaign needs a new or empty folder. ``--resume`` checks every row of ``runs.csv`` against the
stored plan -- a run id of the plan, met once, with the plan's parameter values and run folder -- and
refuses a foreign or edited row, naming its line. While a campaign runs it holds the folder's lock
(:class:`master.run_folder.FolderLock`): a second sweep into the same folder refuses at once.
"""
from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from master.results import write_json_atomic
from master.run_folder import FolderLock

from .plan import CampaignError, CampaignPlan

PLAN_FILE = "campaign.json"
RUNS_FILE = "runs.csv"
RUNS_DIR = "runs"
HEAD_COLUMNS = ("run_id", "status", "error")
TAIL_COLUMNS = ("wall_time_s", "run_dir")
STATUSES = ("ok", "failed")


def columns(plan: CampaignPlan) -> list[str]:
    """The ``runs.csv`` header of ``plan``."""
    return [*HEAD_COLUMNS, *plan.parameter_columns, *plan.figure_names, *TAIL_COLUMNS]


def is_campaign(folder: Path) -> bool:
    """Whether ``folder`` is a campaign folder (holds ``campaign.json`` and ``runs.csv``)."""
    return (Path(folder) / PLAN_FILE).is_file() and (Path(folder) / RUNS_FILE).is_file()


def cell(value: Any) -> str:
    """A value as a ``runs.csv`` cell: exact floats, TOML-like lists, one line."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(cell(v) if not isinstance(v, str) else json.dumps(v) for v in value) + "]"
    return " | ".join(str(value).splitlines())


def format_row(header: Sequence[str], row: Mapping[str, Any]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([cell(row.get(c)) for c in header])
    return buf.getvalue()


class RunsTable:
    """``runs.csv`` of a campaign: read the finished rows, append whole rows."""

    def __init__(self, path: Path, header: Sequence[str]):
        self.path = Path(path)
        self.header = list(header)
        self._rows: list[dict[str, str]] = []
        self._ids: set[str] = set()

    @classmethod
    def create(cls, path: Path, header: Sequence[str]) -> "RunsTable":
        table = cls(path, header)
        with open(table.path, "x", encoding="utf-8", newline="") as f:
            f.write(format_row(header, {c: c for c in header}))
        return table

    @classmethod
    def open(cls, path: Path, plan: CampaignPlan) -> "RunsTable":
        """The existing table of ``plan``, every row checked against it (:func:`_check_row`); a trailing
        partial row (cut by a kill) is removed."""
        table = cls(path, columns(plan))
        _drop_partial_last_line(table.path)
        planned = {run.run_id: run for run in plan.runs}
        with open(table.path, encoding="utf-8", newline="") as f:
            reader = csv.reader(f)
            found = next(reader, None)
            if found != table.header:
                raise CampaignError(f"{table.path}: header {found} differs from the campaign's columns "
                                    f"{table.header}")
            for n, cells in enumerate(reader, start=2):
                row = _check_row(table, planned, cells, f"{table.path}: line {n}")
                table._rows.append(row)
                table._ids.add(row["run_id"])
        return table

    @property
    def rows(self) -> list[dict[str, str]]:
        return list(self._rows)

    @property
    def finished_ids(self) -> set[str]:
        return set(self._ids)

    def append(self, row: Mapping[str, Any]) -> None:
        """Append one whole row with one write call (unbuffered, so it is on disk when this returns)."""
        run_id = str(row["run_id"])
        if run_id in self._ids:
            raise CampaignError(f"{self.path}: run {run_id} already has a row")
        if row.get("status") not in STATUSES:
            raise CampaignError(f"run {run_id}: status {row.get('status')!r}, expected one of {STATUSES}")
        line = format_row(self.header, row).encode("utf-8")
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)
        try:
            written = os.write(fd, line)
        finally:
            os.close(fd)
        if written != len(line):
            raise OSError(f"{self.path}: short write ({written} of {len(line)} bytes) for run {run_id}")
        self._ids.add(run_id)
        self._rows.append({c: cell(row.get(c)) for c in self.header})


def _check_row(table: RunsTable, planned: Mapping[str, Any], cells: Sequence[str], where: str) -> dict[str, str]:
    """A finished row of ``table``: complete, a run of the plan met once, with the plan's values and folder."""
    if len(cells) != len(table.header) or cells[1] not in STATUSES:
        raise CampaignError(f"{where} is not a complete row of this campaign")
    row = dict(zip(table.header, cells))
    run_id = row["run_id"]
    if run_id not in planned:
        raise CampaignError(f"{where}: run id {run_id!r} is not a run of this campaign's plan ({PLAN_FILE}): the "
                            "row was edited or comes from another campaign; remove it to run the plan's run again")
    if run_id in table._ids:
        raise CampaignError(f"{where}: run {run_id} appears twice")
    expected = {**{c: cell(v) for c, v in planned[run_id].values.items()},
                "run_dir": os.path.join(RUNS_DIR, run_id)}
    edited = [f"{c}={row[c]!r} (the plan: {v!r})" for c, v in expected.items() if row[c] != v]
    if edited:
        raise CampaignError(f"{where}: run {run_id} has {', '.join(edited)}: the row was edited; remove it to run "
                            "that run again")
    return row


def _drop_partial_last_line(path: Path) -> None:
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as f:
            f.truncate(data.rfind(b"\n") + 1)


def write_plan(folder: Path, plan: CampaignPlan) -> Path:
    return write_json_atomic(Path(folder) / PLAN_FILE, plan.to_json())


def read_plan(folder: Path) -> CampaignPlan:
    path = Path(folder) / PLAN_FILE
    try:
        return CampaignPlan.from_json(json.loads(path.read_text(encoding="utf-8")))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CampaignError(f"{path}: not a readable campaign plan: {exc}") from exc


def open_campaign(folder: Path, plan: CampaignPlan, resume: bool) -> RunsTable:
    """Create the campaign folder for ``plan``, or reopen it with ``resume`` (the plan must be the same).

    Raises:
        CampaignError: the folder already holds a campaign and ``resume`` is not set, or it holds a
        different campaign, or ``resume`` is set and there is nothing to resume.
    """
    folder = Path(folder)
    runs_csv = folder / RUNS_FILE
    if not resume:
        if runs_csv.exists() or (folder / PLAN_FILE).exists():
            raise CampaignError(f"{folder}: already holds a campaign ({RUNS_FILE}); pass --resume to finish "
                                "it or choose another --out")
        others = sorted(e for e in os.listdir(folder) if e != FolderLock.NAME) if folder.is_dir() else []
        if others:
            raise CampaignError(f"{folder}: is not empty ({', '.join(others[:6])}); a campaign needs a new or "
                                "empty --out")
        (folder / RUNS_DIR).mkdir(parents=True, exist_ok=True)
        write_plan(folder, plan)
        return RunsTable.create(runs_csv, columns(plan))
    if not is_campaign(folder):
        raise CampaignError(f"--resume: {folder} holds no campaign ({PLAN_FILE} and {RUNS_FILE})")
    stored = read_plan(folder)
    _check_same_plan(folder, stored, plan)
    return RunsTable.open(runs_csv, plan)


def _check_same_plan(folder: Path, stored: CampaignPlan, plan: CampaignPlan) -> None:
    if _as_json(stored) == _as_json(plan):
        return
    for what in ("scenario", "stop_time_s", "fixed", "figure_names"):
        if getattr(stored, what) != getattr(plan, what):
            raise CampaignError(f"--resume: {folder / PLAN_FILE} has {what} {getattr(stored, what)!r}, this "
                                f"command gives {getattr(plan, what)!r}; resume with the same arguments")
    raise CampaignError(f"--resume: {folder / PLAN_FILE} plans other runs ({len(stored.runs)} runs over "
                        f"{stored.parameter_columns}) than this command ({len(plan.runs)} runs over "
                        f"{plan.parameter_columns}); resume with the same arguments")


def _as_json(plan: CampaignPlan) -> Any:
    return json.loads(json.dumps(plan.to_json()))


def ok_rows(rows: Iterable[Mapping[str, str]]) -> list[Mapping[str, str]]:
    return [r for r in rows if r["status"] == "ok"]
