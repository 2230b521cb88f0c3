"""The pages a control engineer reads: one report per design (report.html: the verdict and its
reasons first, then the design as a table and every section with its figures and numbers, each
with a link to the doc that explains it) and the batch's index (index.html: one sortable row per
design).  Self-contained: the figures are embedded (base64 PNG), so a report opens from disk and
can be mailed; the PNG files lie beside it too."""

from __future__ import annotations

import base64
import os
from pathlib import Path

__all__ = ["DOCS", "render_index", "render_report"]

_TEMPLATES = Path(__file__).parent / "templates"

#: Where the docs are (the repository's docs/, when the toolkit runs from a checkout).
DOCS = Path(__file__).resolve().parents[2] / "docs"

TITLES = {
    "conditioning": "Conditioning: what double precision can compute",
    "gains": "The stability proof's constants",
    "sampled_loop": "The loop as implemented: its exact spectrum",
    "simulations": "Simulations of the loop as implemented",
    "roa": "Empirical region of attraction",
    "codegen": "Generated C",
}
BLURBS = {
    "conditioning": "Growth of the unstable modes over one delay, the kernels' peaks, and the digits a predictor "
    "that cancels exp(a D_hi) loses.",
    "gains": "The constants of the Lyapunov proof (Section 5), the region of attraction M1 it certifies, and whether "
    "the paper's closed-form bounds are sound.",
    "sampled_loop": "For a fixed estimate the sampled loop is linear and time-invariant per angular mode: its "
    "spectral radius, margins, and which true delays each estimate stabilises.",
    "simulations": "The agent network under the compiled controller: the delay known, the estimate fixed at Dh(0), "
    "and adaptive.",
    "roa": "How far the adaptive loop really reaches: the largest scale of the initial deviation that still "
    "regulates, beside the proof's Omega(0) and M1.",
    "codegen": "The controller step generated to C, built with the strict flags, and compared with Python.",
}
DOC_OF = {
    "conditioning": "cli.md",
    "gains": "conditions.md",
    "sampled_loop": "robustness.md",
    "simulations": "simulation.md",
    "roa": "adaptation.md",
    "codegen": "codegen.md",
}


def _environment():
    import jinja2

    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(_TEMPLATES)),
        undefined=jinja2.StrictUndefined,
        autoescape=jinja2.select_autoescape(["html", "j2"]),
    )


def _fmt(v) -> str:
    if isinstance(v, bool) or v is None:
        return {True: "yes", False: "no", None: "-"}[v]
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v[:12]) + (", ..." if len(v) > 12 else "") + "]"
    return str(v)


def _rows(data: dict, prefix: str = "", skip=("passed", "reasons", "notes", "figures", "seconds", "error")) -> list:
    """Flattened (key, value) rows of a section's numbers (nested tables as dotted keys)."""
    out = []
    for k, v in data.items():
        if not prefix and k in skip:
            continue
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out += _rows(v, key + ".")
        elif isinstance(v, list) and v and isinstance(v[0], (list, dict)):
            out.append((key, f"{len(v)} entries (certificate.json)"))
        else:
            out.append((key, _fmt(v)))
    return out


def _design_rows(d: dict) -> list:
    dl, a, g, sim = d["delay"], d["adaptation"], d["grid"], d["simulation"]

    def cplx(x):
        return f"{x[0]:g}" if not x[1] else f"{x[0]:g}{x[1]:+g}j"

    rows = [
        ("true delay D", f"{dl['true']:g} s"),
        ("delay interval [D_lo, D_hi]", f"[{dl['lower']:g}, {dl['upper']:g}] s"),
        ("initial estimate Dh(0)", f"{dl['initial_estimate']:g} s"),
        ("adaptation", ", ".join(f"{k} = {v}" for k, v in a.items())),
        ("agents (rings M x agents N)", f"{g['M']} x {g['N']}"),
        ("actuator nodes", str(g["actuator_nodes"])),
        ("sample time Ts, t_end", f"{sim['sample_time']:g} s, {sim['t_end']:g} s"),
        ("series tolerance", f"{g['tolerance']:g}"),
    ]
    if "control" in d:
        rows.append(("implementation of the law", ", ".join(f"{k} = {v}" for k, v in d["control"].items())))
    for f in ("u", "z"):
        t = d[f]["target"]
        rows.append((f"{f}: lam, beta (target)", f"{cplx(t['lam'])}, {cplx(t['beta'])}"))
    return rows


def _docs_link(report_dir: Path | None):
    def link(name: str) -> str:
        target = DOCS / name
        if report_dir is not None and DOCS.is_dir():
            return os.path.relpath(target, report_dir)
        return name

    return link


def render_report(cert: dict, sections, report_dir=None) -> str:
    """report.html of one certificate.

    Parameters
    ----------
    cert : dict
        certificate.json's data.
    sections : sequence of Section
        The sections (their figures are embedded).
    report_dir : str or os.PathLike, optional
        Where the page will live (the doc links are made relative to it).

    Returns
    -------
    str
        The page.
    """
    env = _environment()
    return env.get_template("report.html.j2").render(
        cert=cert,
        sections=sections,
        design_rows=_design_rows(cert["design_table"]),
        rows={s.name: _rows(cert[s.name]) for s in sections},
        titles=TITLES,
        blurbs=BLURBS,
        doc_of=DOC_OF,
        docs=_docs_link(Path(report_dir) if report_dir else None),
        b64=lambda data: base64.b64encode(data).decode("ascii"),
    )


def render_index(index: dict, rows: list, out_dir=None) -> str:
    """index.html of a batch.

    Parameters
    ----------
    index : dict
        index.json's data (engine, started, finished).
    rows : list of dict
        One per design: name, file, verdict, reasons, report, wall_time_s, thumbs (figure paths
        relative to the batch directory).
    out_dir : str or os.PathLike, optional
        The batch directory (the doc link is made relative to it).

    Returns
    -------
    str
        The page.
    """
    counts = {"total": len(rows), "certified": 0, "not-certified": 0, "error": 0}
    for r in rows:
        counts[r["verdict"]] += 1
    env = _environment()
    return env.get_template("index.html.j2").render(
        designs=rows,
        counts=counts,
        engine=index["engine"],
        started=index["started"],
        finished=index["finished"] or "running",
        docs=_docs_link(Path(out_dir) if out_dir else None)("certification.md"),
    )
