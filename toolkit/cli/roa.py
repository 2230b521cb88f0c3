"""`formation roa DESIGN`: the empirical region of attraction of the update laws against the
certified one (docs/cli.md, docs/adaptation.md).

The search is budgeted before anything is allocated (toolkit.sim.budget.roa_budget_of: every
worker's run at once; fewer workers than the cores when that fits and --workers is not given);
DIR is locked for the whole search and written through a staging directory swapped into place
whole (toolkit.io).  Exit codes: 0 success, 2 bad input (design file or option, one line naming
it, nothing written), 130/143 interrupted (the pool's workers stopped, DIR as it was).
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

import click

from ..exceptions import ToolkitError
from ..io import output_directory
from ..model.design import LAWS
from ..sim.outputs import json_safe
from ..sim.roa import empirical_roa
from .common import enforce_budget, fail, guarded, jsonable, max_memory_option, read_design

__all__ = ["roa"]

REPORT = "roa.json"
FIGURE = "roa.png"


@click.command("roa")
@click.argument("design_path", metavar="DESIGN")
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
@click.option("--law", type=click.Choice([*LAWS, "both"]), default="both", show_default=True, help="The update law(s).")
@click.option("--delays", type=click.IntRange(1, 20), default=3, show_default=True,
              help="True delays: the design's and evenly spaced interior points of [D_lo, D_hi].")
@click.option("--out", "out_dir", default=None, metavar="DIR", help=f"Write {REPORT} and {FIGURE} into DIR.")
@click.option("--workers", type=click.IntRange(1, 256), default=None, help="Processes (default: the cores).")
@click.option("--t-end", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Longest run [s] (default: twice the design's simulation.t_end).")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@max_memory_option
@guarded
def roa(design_path, as_json, law, delays, out_dir, workers, t_end, quiet, max_memory):
    """The largest scale r of DESIGN's initial deviation at which each update law regulates, over a
    few true delays (the worst reported), beside the proof's Omega(0) at r and the certified M1."""
    design = read_design(design_path, max_memory)
    laws = LAWS if law == "both" else (law,)
    laws = tuple(sorted(laws, key=("paper", "normalized").index))
    budget = enforce_budget(design, "roa", design_path, max_memory, laws=laws, delays=delays, workers=workers,
                            t_end=t_end)
    workers = budget.adjustments.get("workers", workers)
    for note in budget.notes:
        click.echo(f"note: {note}", err=True)
    staging = output_directory(out_dir, key="--out", marker=REPORT) if out_dir is not None else contextlib.nullcontext()
    with staging as staged:
        try:
            if quiet or as_json:
                report = empirical_roa(design, laws, delays, workers, t_end)
            else:
                report = _with_progress(design, laws, delays, workers, t_end)
        except ToolkitError as exc:
            fail(f"{design_path}: {exc}")
        doc = jsonable(json_safe(report.to_dict()))
        if staged is not None:
            _write(staged.path, doc)
    if as_json:
        click.echo(json.dumps(doc, indent=2))
    else:
        _summary(doc, out_dir)


def _write(out: Path, doc: dict) -> None:
    """The report and its figure into the staging directory (swapped into place by the command)."""
    from ..sim.plots import plot_roa

    (out / REPORT).write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    plot_roa(doc, out / FIGURE)


def _with_progress(design, laws, delays, workers, t_end):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (TextColumn("runs"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, transient=False) as bar:
        task = bar.add_task("runs", total=None)
        return empirical_roa(design, laws, delays, workers, t_end,
                             progress=lambda done, total: bar.update(task, completed=done, total=total))


def _summary(doc: dict, out_dir) -> None:
    c = doc["certified"]
    click.echo(f"{doc['design']}: certified M1 = {c['M1']:.3g} (log10 {c['log10_M1']:.1f}), in the norm of Psi1")
    for d in doc["delays"]:
        state = "regulates" if d["known_delay_regulates"] else f"does NOT regulate (error ratio {d['known_delay_ratio']:.3g})"
        click.echo(f"  D = {d['D']:.4g} (Ts = D/K = {d['sample_time']:.4g} s): the known-delay loop {state}")
    for law, e in doc["empirical"].items():
        if e["radius"] is None:
            click.echo(f"  {law}: no delay at which the known-delay loop regulates")
            continue
        cap = " (capped)" if e["capped"] else ""
        mono = "" if e["monotone"] else "; NOT monotone in r: a smaller r can fail where a larger one regulates"
        click.echo(
            f"  {law}: radius {e['radius']:.4g}{cap} at the worst delay D = {e['delay']:.4g}; Omega(0) = {e['omega0']:.3g}, "
            f"Omega(0)/M1 = 10^{e['log10_omega0_over_M1']:.1f}; {len(e['runs'])} runs{mono}"
        )
    click.echo(f"  wall {doc['wall_time_s']:.1f} s on {doc['settings']['workers']} processes"
               + (f"; written to {out_dir}" if out_dir else ""))
