"""`formation simulate DESIGN --out DIR`: the closed loop of Section 6 (docs/cli.md).

The run is budgeted before anything is allocated (toolkit.sim.budget; the stored frames are
thinned rather than the run refused where that serves), DIR is locked for the whole run and
written into a staging directory swapped into place at the end (toolkit.io): an interrupted or
failed run leaves DIR as it was.  Exit codes: 0 the run completed, 2 bad input (design file,
option, a design over the budget, an unwritable or busy DIR: one line naming it, nothing written),
3 the run diverged (outputs written, the summary says so), 130/143 interrupted.
"""

from __future__ import annotations

import sys

import click

from ..exceptions import ToolkitError
from ..io import output_directory
from ..sim.loop import run_scenario
from ..sim.loop import simulate as run
from ..sim.options import SimulationOptions
from ..sim.outputs import SUMMARY, write_run_files
from .common import EXIT_DIVERGED, enforce_budget, fail, guarded, max_memory_option, read_design

__all__ = ["simulate"]


@click.command("simulate")
@click.argument("design", type=click.Path(dir_okay=False))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False), help="Output folder.")
@click.option("--backend", default="exact", show_default=True, help="exact (per-mode exact discretisation) or casadi (CVODES reference).")
@click.option("--kernels", default="network", show_default=True, help="network (network-exact) or continuum.")
@click.option("--hold", default="foh", show_default=True, help="foh (first-order hold) or zoh.")
@click.option("--implementation", default=None, metavar="paper|safe",
              help="The law's implementation (default: the design's control.implementation; docs/robustness.md).")
@click.option("--estimate", default=None, help="shared or separate delay estimates for u and z (default: the design's).")
@click.option("--law", default=None, help="The update law: normalized or paper (default: the design's adaptation.law).")
@click.option("--initial-scale", type=float, default=1.0, show_default=True,
              help="Scale r of the initial deviation: followers at target + r (initial - target).")
@click.option("--initial-line", default="zero", show_default=True,
              help="zero (nothing commanded before t = 0) or hold (the line holds r (g_initial - g)).")
@click.option("--no-adapt", is_flag=True, help="Freeze Dh at its initial value (no update law).")
@click.option("--dhat", type=float, default=None, help="Freeze Dh at this value (the mismatch study).")
@click.option("--t-end", type=float, default=None, help="Simulated time [s] (default: the design's).")
@click.option("--sample-time", type=float, default=None, help="Controller sample time Ts [s] (default: the design's).")
@click.option("--output-interval", type=float, default=None, help="Time between stored position frames [s].")
@click.option("--divergence-factor", type=float, default=1e6, show_default=True,
              help="Stop when max |u - ubar| exceeds this times (max |u(0) - ubar| + 1).")
@click.option("--no-compare", is_flag=True, help="Skip the companion run with Dh fixed at its initial value.")
@click.option("--no-figures", is_flag=True, help="Write the data only.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@max_memory_option
@guarded
def simulate(design, out_dir, backend, kernels, hold, implementation, estimate, law, initial_scale, initial_line, no_adapt,
             dhat, t_end, sample_time, output_interval, divergence_factor, no_compare, no_figures, quiet, max_memory):
    """Simulate DESIGN's agent network under the delay-adaptive controller and write the trajectory
    (netCDF), summary.json and the figures of Section 6 into DIR."""
    options = SimulationOptions(
        backend=backend, kernels=kernels, hold=hold, implementation=implementation, adapt=not no_adapt, dhat=dhat,
        estimate=estimate, law=law, initial_scale=initial_scale, initial_line=initial_line,
        t_end=t_end, sample_time=sample_time, output_interval=output_interval, divergence_factor=divergence_factor,
    )
    d = read_design(design, max_memory)
    budget = enforce_budget(d, "simulate", design, max_memory, options=options, compare=not no_compare,
                            figures=not no_figures)
    if budget.adjustments:
        options = options.replace(**budget.adjustments)
        for note in budget.notes:
            click.echo(f"note: {note}", err=True)
    try:
        with output_directory(out_dir, key="--out", marker=SUMMARY) as staged:
            if quiet:
                result, companion = run_scenario(d, options, compare=not no_compare)
            else:
                n_steps = budget.samples // (1 if no_compare else 2) - 1
                result, companion = _with_progress(d, options, not no_compare, n_steps)
            summary = write_run_files(staged.path, result, companion, figures=not no_figures)
    except ToolkitError as exc:
        fail(f"{design}: {exc}")
    _report(summary, out_dir)
    if result.diverged:
        click.echo(f"diverged: {result.message}", err=True)
        sys.exit(EXIT_DIVERGED)


def _with_progress(d, options, compare: bool, n_steps: int):
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    columns = (TextColumn("{task.description}"), BarColumn(), TextColumn("t = {task.fields[t]:.2f} s"),
               TimeElapsedColumn(), TimeRemainingColumn())
    with Progress(*columns, transient=False) as bar:
        Ts = options.sample_time or d.simulation.sample_time
        task = bar.add_task("adaptive" if options.adaptive else "fixed Dh", total=n_steps, t=0.0)
        result = run(d, options, progress=lambda k, n: bar.update(task, completed=k, t=k * Ts))
        companion = None
        if compare:
            comp = options.replace(adapt=False, dhat=d.delay.initial_estimate, diagnostics=False)
            task2 = bar.add_task(f"companion, Dh = {d.delay.initial_estimate:g}", total=n_steps, t=0.0)
            companion = run(d, comp, progress=lambda k, n: bar.update(task2, completed=k, t=k * Ts))
    return result, companion


def _report(summary: dict, out_dir) -> None:
    def fmt(x):
        return "n/a" if x is None else f"{x:.4g}"

    click.echo(
        f"{summary['design']}: {'DIVERGED at t = ' + fmt(summary['diverged_at']) + ' s' if summary['diverged'] else 'completed'}"
        f"; Dh {fmt(summary['dhat_initial'])} -> {fmt(summary['dhat_final'])} (range {fmt(summary['dhat_min'])}"
        f"..{fmt(summary['dhat_max'])}); L2 error {fmt(summary['error_initial'])} -> {fmt(summary['error_final'])}"
        f"; wall {summary['wall_time_s']:.1f} s ({summary['backend']}, {summary['kernels']} kernels)"
    )
    click.echo(f"  update law {summary['law']}: V {fmt(summary['V_initial'])} -> {fmt(summary['V_final'])}, "
               f"max |Dh'| {fmt(summary['dhat_dot_max'])}")
    comp = summary.get("companion")
    if comp:
        click.echo(
            f"  companion, Dh = {fmt(comp['dhat_initial'])} fixed: "
            f"{'DIVERGED at t = ' + fmt(comp['diverged_at']) + ' s' if comp['diverged'] else 'completed'}"
            f"; L2 error {fmt(comp['error_initial'])} -> {fmt(comp['error_final'])}"
        )
    click.echo(f"  written to {out_dir}")
