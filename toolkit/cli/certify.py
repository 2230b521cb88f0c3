"""`formation certify FILES_OR_DIRS... --out DIR`: batch certification reports (docs/certification.md).

Exit codes: 0 every design certified; 1 the batch completed and some design is not certified or
is an error; 2 a bad invocation (one line); 130 interrupted (what finished is written, whole).
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from ..certify.batch import run_batch
from ..certify.engines import Engine, default_workers
from ..certify.section import CertifySettings
from ..certify.sweep import expand_inputs, load_sweep
from ..exceptions import ToolkitError
from .common import fail

__all__ = ["certify"]


class _Progress:
    """A rich progress bar over the designs, with the stage each worker is in."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.bar = None

    def start(self, total: int, done: int) -> None:
        if self.quiet:
            return
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self.bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                            transient=False)
        self.bar.start()
        self.task = self.bar.add_task("certifying", total=total, completed=done)

    def stage(self, name: str, section: str) -> None:
        if self.bar is not None:
            self.bar.update(self.task, description=f"{name}: {section}")

    def done(self, row: dict) -> None:
        if self.bar is not None:
            self.bar.update(self.task, advance=1, description=f"{row['name']}: {row['verdict']}")

    def stop(self) -> None:
        if self.bar is not None:
            self.bar.stop()


@click.command("certify")
@click.argument("inputs", nargs=-1, type=click.Path())
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False), help="Batch directory.")
@click.option("--workers", type=int, default=None, help="Local worker processes (default: the number of cores).")
@click.option("--scheduler", default=None, metavar="ADDRESS", help="A Dask distributed scheduler, tcp://HOST:PORT.")
@click.option("--sweep", "sweep_file", type=click.Path(dir_okay=False), default=None, help="A sweep file (TOML).")
@click.option("--quick", is_flag=True, help="Coarser maps and fewer probes: a first look.")
@click.option("--codegen", is_flag=True, help="Add the generated C's build and its agreement with Python.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def certify(inputs, out_dir, workers, scheduler, sweep_file, quick, codegen, quiet):
    """Certify every design in FILES_OR_DIRS (a directory stands for its *.toml files) and write a
    certificate, a report and figures per design, and the batch's index, into DIR."""
    if not inputs and not sweep_file:
        fail("give design files or directories, or --sweep SWEEP.toml")
    if workers is not None and workers < 1:
        fail(f"--workers: must be at least 1, got {workers}")
    if workers is not None and scheduler:
        fail("--workers and --scheduler exclude each other (the cluster has its own workers)")
    missing = [p for p in inputs if not Path(p).exists()]
    if missing:
        fail(f"{missing[0]}: no such file or directory")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        fail(f"--out: {out} is not a directory")
    try:
        sweep = load_sweep(sweep_file) if sweep_file else None
    except ToolkitError as exc:
        fail(f"{sweep_file}: {exc}")
    members = expand_inputs(inputs) + (list(sweep.members) if sweep else [])
    if not members:
        fail("no design files found (a directory stands for its *.toml files)")
    engine = Engine("dask", address=scheduler) if scheduler else Engine("process-pool", workers=workers or default_workers())
    progress = _Progress(quiet)
    try:
        result = run_batch(members, out, CertifySettings(quick=quick, codegen=codegen), engine, sweep, progress=progress)
    except ToolkitError as exc:
        progress.stop()
        fail(str(exc))
    except KeyboardInterrupt:
        progress.stop()
        click.echo(f"interrupted: the finished designs are in {out} (index.json)", err=True)
        sys.exit(130)
    progress.stop()
    counts = {v: sum(r["verdict"] == v for r in result.rows) for v in ("certified", "not-certified", "error")}
    click.echo(
        f"{counts['certified']} certified, {counts['not-certified']} not certified, {counts['error']} error "
        f"({len(result.rows)} designs); index: {out / 'index.html'}"
    )
    for r in result.rows:
        if r["verdict"] != "certified":
            click.echo(f"  {r['name']}: {r['verdict']}: {r['reasons'][0] if r['reasons'] else ''}")
    sys.exit(result.exit_code)
