"""A certification batch: the designs (files, directories or a sweep), resumed where a previous
run stopped, run on an engine, with the batch's index (index.json, index.html) rewritten
atomically after every design, and for a sweep its results (results.nc, verdict_map.png).

A design that cannot be read is an `error` row naming its key; a diverging run, an overflow or a
worker that dies makes its design `not-certified` or `error`; the other designs go on.  Re-running
skips every design whose certificate matches its digest, the toolkit version and the settings.
"""

from __future__ import annotations

import datetime
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..codegen.key import toolkit_version
from .engines import Engine, run_dask, run_local
from .report import render_index
from .section import CertifySettings, plain
from .sweep import Member, Sweep
from .task import certify_task, directory_name, error_row, resumable_row

__all__ = ["BatchResult", "run_batch", "write_atomic"]


def write_atomic(path: Path, text: str) -> None:
    """Write a file through a temporary file in its directory and a rename."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(text)
    os.replace(tmp, path)


@dataclass(frozen=True)
class BatchResult:
    """The batch's rows (in input order), engine, times, and exit code (0: all certified)."""

    rows: tuple
    engine: Engine
    started: str
    finished: str | None

    @property
    def exit_code(self) -> int:
        """0 when every design is certified, 1 otherwise (some not certified, or an error)."""
        return 0 if self.rows and all(r["verdict"] == "certified" for r in self.rows) else 1

    def to_dict(self) -> dict:
        """index.json.

        Returns
        -------
        dict
            designs (name, file, verdict, reasons, report, certificate, wall_time_s), engine,
            started, finished.
        """
        keys = ("name", "file", "verdict", "reasons", "report", "certificate", "wall_time_s")
        return plain(
            {
                "designs": [{k: r[k] for k in keys} for r in self.rows],
                "engine": self.engine.to_dict(),
                "started": self.started,
                "finished": self.finished,
            }
        )


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _write_index(out: Path, result: BatchResult) -> None:
    data = result.to_dict()
    write_atomic(out / "index.json", json.dumps(data, indent=2, allow_nan=False) + "\n")
    write_atomic(out / "index.html", render_index(data, list(result.rows), out))


def _clean_leftovers(out: Path) -> None:
    """Temporary directories of an interrupted earlier run (never a certificate)."""
    for p in out.glob(".*.tmp-*"):
        shutil.rmtree(p, ignore_errors=True)
    for p in out.glob(".*.old-*"):
        shutil.rmtree(p, ignore_errors=True)


def run_batch(
    members: list[Member], out_dir, settings: CertifySettings, engine: Engine, sweep: Sweep | None = None,
    task: Callable = certify_task, progress=None,
) -> BatchResult:
    """Certify every member into out_dir.

    Parameters
    ----------
    members : list of Member
        From `sweep.expand_inputs` or a `Sweep`'s members.
    out_dir : str or os.PathLike
        The batch directory (created).
    settings : CertifySettings
    engine : Engine
        process-pool (workers) or dask (address).
    sweep : Sweep, optional
        For results.nc and the verdict map.
    task : callable
        The per-design task (tests pass a stand-in).
    progress : object, optional
        With methods start(total), stage(name, section), done(row) (the CLI's rich bar).

    Returns
    -------
    BatchResult
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _clean_leftovers(out)
    started = _now()
    version = toolkit_version()
    rows: dict[str, dict] = {}
    todo = []
    for m in members:
        if m.design is None:
            rows[m.name] = error_row(m, m.error or "invalid design")
        elif (row := resumable_row(m, out, settings, version)) is not None:
            rows[m.name] = row
        else:
            todo.append(m)
    order = [m.name for m in members]

    def snapshot(finished=None) -> BatchResult:
        return BatchResult(tuple(rows[n] for n in order if n in rows), engine, started, finished)

    if progress is not None:
        progress.start(len(members), len(members) - len(todo))
    _write_index(out, snapshot())
    try:
        if engine.kind == "dask":
            stream = run_dask(todo, str(out), settings, engine.address, task)
        else:
            stream = run_local(todo, str(out), settings, engine.workers, task, None if progress is None else progress.stage)
        for row in stream:
            rows[row["name"]] = row
            if progress is not None:
                progress.done(row)
            _write_index(out, snapshot())
    except KeyboardInterrupt:
        for m in todo:
            rows.setdefault(m.name, error_row(m, "interrupted before it finished"))
        _write_index(out, snapshot())
        _clean_leftovers(out)  # the stopped workers' temporary directories
        raise
    result = snapshot(_now())
    if sweep is not None:
        from .sweep_outputs import write_sweep_outputs

        write_sweep_outputs(out, sweep, result.rows)
    _write_index(out, result)
    return result


def member_dir(out_dir, member: Member) -> Path:
    """DIR/NAME of a member."""
    return Path(out_dir) / directory_name(member.name)
