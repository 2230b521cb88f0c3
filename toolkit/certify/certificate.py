"""One design's certificate: its sections in the order data flows (conditioning, gains, the sampled
loop, simulations, the empirical region of attraction, and the generated C when asked), the
verdict that rests on them, and its files (docs/certification.md).

`certify_design` computes; `write_certificate` writes certificate.json, the figures and
report.html into a directory (the batch writes that directory atomically)."""

from __future__ import annotations

import platform
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca

from ..codegen.key import toolkit_version
from ..model.design import Design
from .code_section import codegen_section
from .loop_section import sampled_loop_section
from .proof_sections import conditioning_section, gains_section
from .roa_section import roa_section
from .section import CertifySettings, Section, plain, run_section
from .sim_sections import simulations_section

__all__ = ["SCHEMA_VERSION", "SECTIONS", "Certificate", "certify_design", "write_certificate"]

#: Bumped when certificate.json changes shape (a batch re-runs certificates of another version).
SCHEMA_VERSION = 1

#: The sections in order: (name, function, part of the verdict).  The gains section is
#: informative: the theorem's region is reported, never required (docs/certification.md).
SECTIONS: tuple[tuple[str, Callable, bool], ...] = (
    ("conditioning", conditioning_section, True),
    ("gains", gains_section, False),
    ("sampled_loop", sampled_loop_section, True),
    ("simulations", simulations_section, True),
    ("roa", roa_section, True),
)


@dataclass(frozen=True)
class Certificate:
    """A design's certificate.

    Attributes
    ----------
    design : Design
    file : str
        The design file (or the sweep file of a sweep member).
    settings : CertifySettings
    sections : tuple of Section
    verdict : str
        "certified" or "not-certified".
    reasons : tuple of str
        Why it is not certified, one line each (empty when certified).
    notes : tuple of str
        What a reader should know besides (what M1 covers, where Dh settled, ...).
    wall_time_s : float
    coords : dict
        A sweep member's axis values.
    """

    design: Design
    file: str
    settings: CertifySettings
    sections: tuple
    verdict: str
    reasons: tuple
    notes: tuple
    wall_time_s: float
    coords: dict = field(default_factory=dict)

    def section(self, name: str) -> Section | None:
        """The section of that name, or None."""
        return next((s for s in self.sections if s.name == name), None)

    def to_dict(self) -> dict:
        """certificate.json.

        Returns
        -------
        dict
            schema_version, design, file, digest, settings, one key per section, verdict,
            reasons, notes, wall_time_s, stages, toolkit_version, casadi_version, python_version.
        """
        return plain(
            {
                "schema_version": SCHEMA_VERSION,
                "design": self.design.name,
                "file": self.file,
                "digest": self.design.digest(),
                "coords": self.coords,
                "settings": self.settings.to_dict(),
                "design_table": self.design.to_dict(),
                **{s.name: s.to_dict() for s in self.sections},
                "verdict": self.verdict,
                "reasons": list(self.reasons),
                "notes": list(self.notes),
                "wall_time_s": self.wall_time_s,
                "stages": {s.name: s.seconds for s in self.sections},
                "toolkit_version": toolkit_version(),
                "casadi_version": ca.__version__,
                "python_version": platform.python_version(),
            }
        )


def _sections(settings: CertifySettings) -> list[tuple[str, Callable, bool]]:
    out = list(SECTIONS)
    if settings.codegen:
        out.append(("codegen", codegen_section, True))
    return out


def certify_design(
    design: Design, out_dir, settings: CertifySettings | None = None, file: str = "", coords: dict | None = None,
    progress: Callable[[str], None] | None = None,
) -> Certificate:
    """Compute a design's certificate.

    Parameters
    ----------
    design : Design
        The validated design.
    out_dir : str or os.PathLike
        Where sections that write files (the generated C) write them.
    settings : CertifySettings, optional
        quick / codegen (default: full, without the C).
    file : str
        The design file, for the record.
    coords : dict, optional
        A sweep member's axis values, for the record.
    progress : callable, optional
        progress(stage name), called before each section.

    Returns
    -------
    Certificate
        certified when every required section passed; a failed section's one-line reason
        otherwise (a toolkit error in a section fails that section, not the batch).
    """
    settings = settings or CertifySettings()
    t0 = time.perf_counter()
    context = {"out_dir": str(out_dir)}
    sections, required = [], []
    for name, fn, part in _sections(settings):
        if progress is not None:
            progress(name)
        sec = run_section(name, fn, design, settings, context)
        sections.append(sec)
        if part:
            required.append(sec)
    reasons = tuple(r for s in required for r in s.reasons) + tuple(
        f"{s.name}: did not run" for s in required if s.passed is None
    )
    verdict = "certified" if all(s.passed is True for s in required) else "not-certified"
    notes = tuple(n for s in sections for n in s.notes)
    return Certificate(
        design, file, settings, tuple(sections), verdict, reasons, notes, time.perf_counter() - t0, dict(coords or {})
    )


def write_certificate(cert: Certificate, out_dir, final_dir=None) -> dict:
    """Write certificate.json, the figures (PNG) and report.html into out_dir (which exists).

    Parameters
    ----------
    cert : Certificate
    out_dir : str or os.PathLike
    final_dir : str or os.PathLike, optional
        Where out_dir will be moved (the report's doc links are relative to it).

    Returns
    -------
    dict
        The certificate as written.
    """
    import json

    from .report import render_report

    out = Path(out_dir)
    data = cert.to_dict()
    for s in cert.sections:
        for f in s.figures:
            (out / f.name).write_bytes(f.data)
    (out / "certificate.json").write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    page = render_report(data, cert.sections, final_dir or out)
    (out / "report.html").write_text(page, encoding="utf-8")
    return data
