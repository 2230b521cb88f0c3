"""`formation robustness DESIGN [--json] [--delay D] [--dhat X] [--implementation paper|safe]
[--map [--points N]] [--out DIR]`: the implemented loop's spectral certificate, its margins and
the robustness map (docs/robustness.md, docs/cli.md).

The point, its margins and the map are budgeted before anything is allocated
(toolkit.analysis.budget: the delay line's taps D/Ts, the rings, the map's points); DIR is locked
and written through a staging directory swapped into place whole (toolkit.io): robustness.json
(the report) and the figures.  Exit codes: 0 success (an unstable loop included: the report says
so), 2 bad input (one line on stderr naming the option, nothing written), 130/143 interrupted.
"""

from __future__ import annotations

import contextlib
import json
import math
from pathlib import Path

import click
from rich.console import Console
from rich.table import Table

from ..analysis.certificate import point_arguments, sampled_loop_certificate
from ..analysis.figures import plot_bode, plot_map, plot_nyquist
from ..analysis.loopmodel import DesignLoops
from ..analysis.report import field_margins, margins_summary, worst_mode_response
from ..analysis.robustness import robustness_map
from ..exceptions import AnalysisError, ToolkitError
from ..io import output_directory
from ..model.design import IMPLEMENTATIONS
from .common import enforce_budget, fail, guarded, jsonable, max_memory_option, read_design

__all__ = ["robustness"]

REPORT = "robustness.json"

#: The analysis' keys as the command's options.
_OPTIONS = {"delay": "--delay", "dhat": "--dhat", "implementation": "--implementation", "points": "--points",
            "sample_time": "simulation.sample_time"}


def _option_error(design_path: str, exc: ToolkitError) -> None:
    if isinstance(exc, AnalysisError) and exc.key in _OPTIONS:
        fail(f"{_OPTIONS[exc.key]}: {exc.reason}")
    fail(f"{design_path}: {exc}")


@click.command("robustness")
@click.argument("design_path", metavar="DESIGN", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON (keys in docs/cli.md).")
@click.option("--delay", type=float, default=None, help="True delay D [s] (default: delay.true).")
@click.option("--dhat", type=float, default=None, help="Fixed estimate Dh [s] (default: the delay, known).")
@click.option("--implementation", default=None, metavar="paper|safe",
              help="The law's implementation (default: the design's control.implementation).")
@click.option("--map", "with_map", is_flag=True, help="Also the spectral radius over (true D, Dh) in [D_lo, D_hi]^2.")
@click.option("--points", type=int, default=None, help="Grid points per axis of the map (default 21).")
@click.option("--out", "out_dir", default=None, type=click.Path(file_okay=False),
              help=f"Write {REPORT} and the figures (map with its stability boundary, Nyquist and Bode of the worst mode).")
@max_memory_option
@guarded
def robustness(design_path, as_json, delay, dhat, implementation, with_map, points, out_dir, max_memory):
    """The implemented loop of DESIGN with a fixed delay estimate: its exact sampled-data spectral
    radius and decay rate (worst field and mode), the worst modes' gain, phase, disk and delay
    margins, and with --map the spectral radius over (true D, Dh) and the delays Dh stabilises."""
    design = read_design(design_path, max_memory)
    if implementation is not None and implementation not in IMPLEMENTATIONS:
        fail(f"--implementation: must be one of {', '.join(IMPLEMENTATIONS)}, got {implementation!r}")
    if points is not None and not with_map:
        fail("--points: needs --map")
    if points is not None and points < 2:
        fail(f"--points: must be at least 2, got {points}")
    try:
        D, Dh, Ts, impl = point_arguments(design, delay, dhat, None, implementation)
    except ToolkitError as exc:
        _option_error(design_path, exc)
    enforce_budget(design, "robustness", design_path, max_memory, delay=delay, with_map=with_map, points=points,
                   figures=out_dir is not None, sample_time=Ts)
    staging = output_directory(out_dir, key="--out", marker=REPORT) if out_dir is not None else contextlib.nullcontext()
    with staging as staged:
        try:
            report, loops, cert, rmap = _analysis(design, D, Dh, Ts, impl, with_map, points, out_dir is not None)
        except ToolkitError as exc:
            _option_error(design_path, exc)
        if staged is not None:
            report["files"] = _write_figures(staged.path, design, loops, cert, rmap)
            (staged.path / REPORT).write_text(json.dumps(jsonable(report), indent=2) + "\n", encoding="utf-8")
    if as_json:
        click.echo(json.dumps(jsonable(report), indent=2))
        return
    _print(design, report, cert)


def _analysis(design, D, Dh, Ts, impl, with_map, points, figures):
    """The certificate, each field's worst mode's margins and (with the map or the figures) the map."""
    loops = DesignLoops(design)
    cert = sampled_loop_certificate(design, D, Dh, Ts, impl, loops=loops)
    margins = field_margins(design, cert, loops)
    rmap = None
    if with_map or figures:
        rmap = robustness_map(design, points=points or 21, sample_time=Ts, implementation=impl, dhat=Dh)
    report = {
        "design": design.name,
        "sample_time": Ts,
        "actuator_nodes": design.grid.actuator_nodes,
        "implementation": impl,
        "point": {k: v for k, v in cert.to_dict().items()
                  if k in ("delay", "dhat", "stable", "spectral_radius", "decay_rate", "worst")},
        "margins": {name: margins_summary(m) for name, m in margins.items()},
    }
    if with_map:
        report.update({k: v for k, v in rmap.to_dict().items() if k in ("map", "stable_delays")})
    return report, loops, cert, rmap


def _write_figures(out: Path, design, loops, cert, rmap) -> list[str]:
    """The three figures into the staging directory (the command swaps it into place whole)."""
    w, L, title = worst_mode_response(design, loops, cert)
    return [plot_map(rmap, out / "robustness_map.png").name, plot_nyquist(w, L, title, out / "nyquist.png").name,
            plot_bode(w, L, title, out / "bode.png").name]


def _fmt(x) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.4g}"


def _print(design, report: dict, cert) -> None:
    con = Console()
    p = report["point"]
    con.print(f"[bold]{design.name}[/bold]  ({design.source}): {report['implementation']} implementation, "
              f"Ts = {report['sample_time']:g} s, {report['actuator_nodes']} actuator nodes")
    verdict = "[green]stable[/green]" if p["stable"] else "[red]unstable[/red]"
    con.print(f"D = {p['delay']:g} s, Dh = {p['dhat']:g} s fixed: spectral radius {p['spectral_radius']:.8f}, "
              f"decay rate {p['decay_rate']:.4g} /s ({verdict}); worst: {p['worst']['field']}, n = {p['worst']['mode']}")
    t = Table(title="margins of each field's worst mode (loop broken at the actuator)")
    for col in ("field", "n", "gain margin (lower, upper)", "phase margin [deg]", "disk margin alpha", "delay margin [s]"):
        t.add_column(col, justify="right")
    for name, m in report["margins"].items():
        t.add_row(name, str(m["mode"]), f"{_fmt(m['gain']['lower'])}, {_fmt(m['gain']['upper'])}", _fmt(m["phase"]),
                  _fmt(m["disk"]), _fmt(m["delay"]))
    con.print(t)
    if "map" in report:
        rows = report["map"]["spectral_radius"]
        stable = sum(1 for row in rows for v in row if v is not None and v < 1)
        total = sum(1 for row in rows for v in row if v is not None)
        spans = ", ".join(f"[{lo:.4g}, {hi:.4g}]" for lo, hi in report["stable_delays"]) or "none"
        con.print(f"map: {stable} of {total} admissible (D, Dh) points stable; Dh = {p['dhat']:g} stabilises D in {spans}")
    if "files" in report:
        con.print(f"figures: {', '.join(report['files'])}")
