"""One design's task in a batch, as the engines run it in a worker: certify, write DIR/NAME
atomically, and return the design's row of the index.  A module-level function of picklable
arguments, so a process pool and a Dask cluster run the same code."""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
import traceback
from pathlib import Path

from .certificate import SCHEMA_VERSION, certify_design, write_certificate
from .section import CertifySettings
from .sweep import Member

__all__ = ["THUMBNAILS", "certify_task", "directory_name", "error_row", "resumable_row", "row_of"]

#: The figures the index shows beside each design, in this order, where they exist.
THUMBNAILS = ("simulations_error.png", "robustness_map.png")


def directory_name(name: str) -> str:
    """A safe directory name for a design name (anything but letters, digits, '.', '_', '-' -> '_')."""
    safe = re.sub(r"[^A-Za-z0-9._-]", "_", name).strip("._") or "design"
    return safe[:120]


def row_of(cert: dict, name: str, resumed: bool = False) -> dict:
    """The index row of a written certificate."""
    d = directory_name(name)
    figures = {f for s in ("conditioning", "gains", "sampled_loop", "simulations", "roa") for f in cert.get(s, {}).get("figures", [])}
    return {
        "name": name,
        "file": cert["file"],
        "verdict": cert["verdict"],
        "reasons": cert["reasons"],
        "report": f"{d}/report.html",
        "certificate": f"{d}/certificate.json",
        "wall_time_s": cert["wall_time_s"],
        "thumbs": [f"{d}/{f}" for f in THUMBNAILS if f in figures],
        "coords": cert.get("coords", {}),
        "resumed": resumed,
    }


def error_row(member: Member, reason: str) -> dict:
    """The index row of a design that could not be certified at all (one-line reason)."""
    return {
        "name": member.name,
        "file": member.file,
        "verdict": "error",
        "reasons": [reason],
        "report": None,
        "certificate": None,
        "wall_time_s": None,
        "thumbs": [],
        "coords": member.coords or {},
        "resumed": False,
    }


def resumable_row(member: Member, out_dir, settings: CertifySettings, version: str) -> dict | None:
    """The row of DIR/NAME/certificate.json when it certifies this very design (same digest,
    toolkit version, schema and settings): a re-run skips it."""
    path = Path(out_dir) / directory_name(member.name) / "certificate.json"
    try:
        cert = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    same = (
        member.design is not None
        and cert.get("schema_version") == SCHEMA_VERSION
        and cert.get("digest") == member.design.digest()
        and cert.get("toolkit_version") == version
        and cert.get("settings") == settings.to_dict()
    )
    return row_of(cert, member.name, resumed=True) if same else None


def _swap_into_place(tmp: Path, final: Path) -> None:
    """Replace final by tmp with two renames (the old one moved aside first, then removed)."""
    old = None
    if final.exists():
        old = final.with_name(f".{final.name}.old-{os.getpid()}")
        os.replace(final, old)
    os.replace(tmp, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def certify_task(member: Member, out_dir: str, settings: CertifySettings, stage=None) -> dict:
    """Certify one design into out_dir/NAME (written atomically) and return its index row.

    Parameters
    ----------
    member : Member
        A valid member (its design is not None).
    out_dir : str
        The batch directory.
    settings : CertifySettings
    stage : callable, optional
        stage(name, section) before each section (progress).

    Returns
    -------
    dict
        The index row; an unexpected failure is an "error" row with one line (the exception's
        class and message), never an exception.
    """
    final = Path(out_dir) / directory_name(member.name)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.tmp-", dir=out_dir))
    try:
        cert = certify_design(
            member.design, tmp, settings, member.file, member.coords,
            progress=None if stage is None else (lambda s: stage(member.name, s)),
        )
        data = write_certificate(cert, tmp, final_dir=final)
        _swap_into_place(tmp, final)
        return row_of(data, member.name)
    except Exception as exc:  # noqa: BLE001 - the batch's boundary: the row says what happened, the batch goes on
        last = traceback.extract_tb(exc.__traceback__)[-1]
        where = f" (at {Path(last.filename).name}:{last.lineno})"
        return error_row(member, f"internal error: {exc.__class__.__name__}: {exc}{where}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
