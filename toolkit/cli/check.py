"""`formation check DESIGN [--json] [--max-memory SIZE]`: validate a design and report its
conditioning and what each command would cost (docs/cli.md).

Unstable modes, growth over one delay, kernel peaks at D_lo and D_hi, double-precision
feasibility, the continuum vs network formation, the sampling verdict (the known-delay loop's
spectral radius at the design's own Ts and implementation, toolkit.analysis), and every command's
estimated peak memory and wall time on this machine (toolkit.budget.command_budgets).  The
sampling verdict is computed only when it fits the memory limit with the rest of the check (a
nanosecond sample time makes its delay line billions of taps long): otherwise the report says
why it was left out.  Exit codes: 0 (an ill-conditioned but valid design included), 2 bad input
or a design over the memory budget.
"""

from __future__ import annotations

import json

import click
from rich.console import Console
from rich.table import Table

from ..analysis.certificate import sampled_loop_certificate
from ..budget import command_budgets
from ..exceptions import ToolkitError
from ..model.budget import format_bytes
from ..proof.conditioning import check_design
from .common import enforce_budget, guarded, jsonable, max_memory_option, read_design

__all__ = ["check", "sampling_verdict"]


def _fmt(x: float) -> str:
    return f"{x:.4g}"


def _seconds(s: float) -> str:
    return f"{s:.3g} s" if s < 120 else (f"{s / 60:.3g} min" if s < 7200 else f"{s / 3600:.3g} h")


def _budget_dict(b) -> dict:
    return {"error": str(b), "key": b.key} if isinstance(b, ToolkitError) else b.to_dict()


def _budget_table(budgets: dict) -> Table:
    limit = next((b.limit for b in budgets.values() if not isinstance(b, ToolkitError)), None)
    t = Table(title=f"resources, estimated before anything is allocated (limit {format_bytes(limit or 0)})")
    for col in ("command", "peak memory", "expected time", "samples x modes", "fits", "largest item"):
        t.add_column(col, justify="right" if col in ("peak memory", "expected time") else "left")
    for cmd, b in budgets.items():
        if isinstance(b, ToolkitError):
            t.add_row(cmd, "-", "-", "-", "NO", b.key or "")
            continue
        work = f"{b.samples:.3g} x {b.modes}" if b.samples else "-"
        t.add_row(cmd, format_bytes(b.peak), _seconds(b.seconds), work, "yes" if b.fits else "NO", b.driver.key)
    return t


@click.command("check")
@click.argument("design", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON (keys in docs/cli.md).")
@max_memory_option
@guarded
def check(design, as_json, max_memory):
    """Validate DESIGN and report its conditioning: unstable modes, growth over one delay,
    kernel peaks at D_lo and D_hi, double-precision feasibility, formation differences, and the
    estimated memory and time of every command."""
    d = read_design(design, max_memory)
    budget = enforce_budget(d, "check", design, max_memory)
    report = check_design(d)
    if budget.adjustments.get("sampling", True):
        sampling = sampling_verdict(d)
    else:
        sampling = {"verdict": "not computed", "reason": budget.notes[0]}
    budgets = command_budgets(d, max_memory)
    if as_json:
        doc = {**report.to_dict(), "sampling": sampling}
        doc["budget"] = {cmd: _budget_dict(b) for cmd, b in budgets.items()}
        click.echo(json.dumps(jsonable(doc), indent=2))
        return
    con = Console()
    con.print(f"[bold]{d.name}[/bold]  ({d.source})")
    con.print(
        f"delay D = {d.delay.true:g} in [{d.delay.lower:g}, {d.delay.upper:g}], Dh(0) = {d.delay.initial_estimate:g}, "
        f"rho = {d.adaptation.rho:g} ({d.adaptation.estimate} estimate), grid {d.grid.M} x {d.grid.N}, "
        f"actuator nodes {d.grid.actuator_nodes}"
    )
    for family, reports in (("continuum", report.fields), ("network-exact", report.network)):
        t = Table(title=f"unstable modes, {family} kernels")
        for col in ("field", "n", "growth rate a", "exp(a D)", "peak |gamma_n(1,.)| D_lo", "at D_hi", "eps exp(a D_hi)"):
            t.add_column(col, justify="right")
        for name, fr in reports.items():
            for m in fr.modes:
                if m.growth_rate <= 0:
                    continue
                t.add_row(
                    name,
                    str(m.n),
                    _fmt(m.growth_rate),
                    _fmt(m.growth_over_delay),
                    _fmt(m.kernel_peak_lower),
                    _fmt(m.kernel_peak_upper),
                    _fmt(m.feasibility),
                )
        con.print(t)
    for name, fr in report.fields.items():
        lp = fr.lam_prime
        con.print(
            f"{name}: lam' = {complex(*lp):.6g}; continuum vs network formation: max |difference| = "
            f"{fr.steady_state_difference:.3g} ({fr.steady_state_relative:.3g} relative)"
        )
    for msg in report.messages:
        con.print(f"[yellow]{msg}[/yellow]")
    if "reason" in sampling:
        con.print(f"[yellow]sampling: {sampling['reason']}[/yellow]")
    else:
        con.print(_sampling_table(d, sampling))
    con.print(_budget_table(budgets))
    for cmd, b in budgets.items():
        if isinstance(b, ToolkitError):
            con.print(f"[yellow]{cmd} would stop before it allocates: {b}[/yellow]")
        elif not b.fits:
            con.print(f"[yellow]{cmd} would be refused: {b.driver.key}: {b.message()}[/yellow]")
    colour = "green" if report.verdict == "ok" else "red"
    con.print(f"verdict: [{colour}]{report.verdict}[/{colour}]")


def _sampling_table(d, sampling: dict) -> Table:
    t = Table(title="sampling: the known-delay loop at the design's Ts (formation robustness)")
    for col in ("implementation", "Ts", "D/(K Ts)", "spectral radius", "decay rate [1/s]", "worst", "verdict"):
        t.add_column(col, justify="right")
    K = d.grid.actuator_nodes - 1
    t.add_row(sampling["implementation"], f"{sampling['sample_time']:g}", _fmt(sampling["delay"] / (K * sampling["sample_time"])),
              f"{sampling['spectral_radius']:.8f}", _fmt(sampling["decay_rate"]),
              f"{sampling['worst']['field']}, n = {sampling['worst']['mode']}", sampling["verdict"])
    return t


def sampling_verdict(design) -> dict:
    """The known-delay spectral radius of the implemented loop at the design's own Ts and
    implementation (toolkit.sampled_loop_certificate): the `sampling` key of `check --json`.

    Parameters
    ----------
    design : Design
        The design.

    Returns
    -------
    dict
        implementation, sample_time, delay, spectral_radius, decay_rate, stable, worst {field,
        mode}, radius_error (the round-off bound on r), verdict ("stable", "unstable", or "not
        resolved in double precision" when radius_error exceeds |1 - r|).
    """
    c = sampled_loop_certificate(design)
    return {
        "implementation": c.implementation,
        "sample_time": c.sample_time,
        "delay": c.delay,
        "spectral_radius": c.spectral_radius,
        "decay_rate": c.decay_rate,
        "stable": c.stable,
        "worst": {"field": c.worst[0], "mode": c.worst[1]},
        "radius_error": c.radius_error,
        "verdict": ("stable" if c.stable else "unstable") if c.resolved else "not resolved in double precision",
    }
