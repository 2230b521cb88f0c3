"""`formation gains DESIGN [--json]`: the proof's constants and the region of attraction (Section 5).

Thin over `toolkit.proof.gains`.  JSON: floats as numbers; a quantity that overflows a double is written
as the string "inf" (its log10 is in "log10"); NaN is never written (it is an error).
"""

from __future__ import annotations

import json
import math

import click
from rich.console import Console
from rich.table import Table

from ..exceptions import ToolkitError
from ..proof.gains import GainsReport, gains_report
from .common import enforce_budget, fail, guarded, jsonable, max_memory_option, read_design

__all__ = ["gains"]


def _num(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "NO"
    if isinstance(x, (int,)) and not isinstance(x, bool):
        return str(x)
    return f"{x:.6g}"


def _table(r: GainsReport) -> Table:
    d = r.to_dict()
    g = r.optimum.constants
    pc = r.paper_choice["corrected"]
    t = Table(title=f"formation gains: {r.design}  (Section 5, SPEC section 7; margin {r.margin:g})")
    t.add_column("quantity")
    t.add_column("value", justify="right")
    t.add_column("note")
    src = r.norms.source
    rows = [
        ("L1", g.L1, f"{src['L1']}; 10^{d['log10']['L1']:.3f}"),
        ("R1", g.R1, f"{src['R1']}; 10^{d['log10']['R1']:.3f}"),
        ("R2", g.R2, f"{src['R2']}; 10^{d['log10']['R2']:.3f}"),
        ("paper bounds sound", r.paper.sound, f"{r.paper.violations} violations sampled"),
        ("b2 conservatism", r.paper.b2_conservatism, "exact b2 bound / paper's, at the paper's b1"),
        ("b1 conservatism", r.paper.b1_conservatism, "exact b1 bound / paper's"),
        (
            "area ratio",
            r.paper.area_ratio,
            f"exact/paper, log space, {r.paper.area_box_decades:g}-decade box",
        ),
        ("b1", g.b1, "optimised"),
        ("b2", g.b2, "optimised"),
        (
            "eps1",
            g.eps1,
            f"10^{g.log10_eps1:.3f}; bound {g.eps1_bound:.4g} (printed {g.eps1_bound_printed:.4g})",
        ),
        ("kappa1", g.kappa1, f"printed formula {g.kappa1_paper_formula:.6g}"),
        ("zeta1", g.zeta1, "min{b1, D_lo, b2 D_lo}"),
    ]
    rows += [(f"alpha{i + 1}", a, "") for i, a in enumerate(g.alpha)]
    rows += [
        (
            f"mu1 term t{k + 1}",
            v,
            f"printed {p:.6g}" + ("  <- active" if k + 1 in r.optimum.active_terms else ""),
        )
        for k, (v, p) in enumerate(zip(g.mu1_terms, g.mu1_terms_printed))
    ]
    rows += [
        ("mu1", g.mu1, f"(equ-initial-coditions1), corrected; 10^{g.log10_mu1:.3f}"),
        ("c_up", g.c_up, f"max{{max{{b1, 2Dbar, b2 Dbar}} R2, 1/(2 rho)}}; 10^{g.log10_c_up:.3f}"),
        ("mu2", g.mu2, "printed: max{R1,1}/min{b1, D_lo, b2 D_lo, 1/(2 rho)}"),
        ("M1 printed formula", g.M1_paper_formula, "mu1_printed * mu2 at the optimum"),
        (
            "M1 printed, paper's choice",
            r.paper_choice["printed"].M1_paper_formula,
            "midpoints of the printed b1, b2, eps1 intervals",
        ),
        (
            "M1 corrected, paper's choice",
            pc.M1,
            f"paper's b1, b2; best eps1 (10^{pc.log10_M1:.3f})" if pc.valid else "",
        ),
        ("M1 optimised", g.M1, f"mu1 / c_up (10^{g.log10_M1:.3f})"),
        (
            "gain over paper's choice",
            g.M1 / pc.M1 if pc.M1 > 0 else math.inf,
            "M1 optimised / corrected at paper's choice",
        ),
    ]
    rows += [(f"delta{k + 1} at V1 = mu1", v, "relative; >= 0 needed") for k, v in enumerate(g.deltas)]
    rows += [
        ("kappa1, sigmas optimised", r.sigma_kappa1.value, f"x{r.sigma_kappa1.ratio:.4g} the paper's sigmas"),
        ("area, sigmas optimised", r.sigma_area.value, f"x{r.sigma_area.ratio:.4g} the paper's sigmas"),
        ("optimiser", r.optimum.wall_time, f"s; {r.optimum.converged}/{r.optimum.starts} starts converged"),
    ]
    for name, v, note in rows:
        t.add_row(name, _num(v), note)
    return t


@click.command("gains")
@click.argument("design", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON (keys: docs/cli.md).")
@max_memory_option
@guarded
def gains(design, as_json, max_memory):
    """Gain conditions, proof constants and region of attraction M1 of DESIGN (Section 5)."""
    d = read_design(design, max_memory)
    enforce_budget(d, "gains", design, max_memory)
    try:
        report = gains_report(d)
    except ToolkitError as exc:
        fail(f"{design}: {exc}")
    if as_json:
        click.echo(json.dumps(jsonable(report.to_dict()), indent=2))
    else:
        Console().print(_table(report))
