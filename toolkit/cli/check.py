"""`formation check DESIGN [--json] [--max-memory SIZE]`: validate a design and report its
conditioning and what each command would cost (docs/cli.md).

Unstable modes, growth over one delay, kernel peaks at D_lo and D_hi, double-precision
feasibility, the continuum vs network formation, and every command's estimated peak memory and
wall time on this machine (toolkit.sim.budget.command_budgets).  Exit codes: 0 (an
ill-conditioned but valid design included), 2 bad input or a design over the memory budget.
"""

from __future__ import annotations

import json

import click
from rich.console import Console
from rich.table import Table

from ..exceptions import ToolkitError
from ..model.budget import format_bytes
from ..proof.conditioning import check_design
from ..sim.budget import command_budgets
from .common import enforce_budget, guarded, jsonable, max_memory_option, read_design

__all__ = ["check"]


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
    enforce_budget(d, "check", design, max_memory)
    report = check_design(d)
    budgets = command_budgets(d, max_memory)
    if as_json:
        doc = report.to_dict()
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
    con.print(_budget_table(budgets))
    for msg in report.messages:
        con.print(f"[yellow]{msg}[/yellow]")
    for cmd, b in budgets.items():
        if isinstance(b, ToolkitError):
            con.print(f"[yellow]{cmd} would stop before it allocates: {b}[/yellow]")
        elif not b.fits:
            con.print(f"[yellow]{cmd} would be refused: {b.driver.key}: {b.message()}[/yellow]")
    colour = "green" if report.verdict == "ok" else "red"
    con.print(f"verdict: [{colour}]{report.verdict}[/{colour}]")
