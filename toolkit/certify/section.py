"""What a section of a certificate is: its numbers, whether it passed, its reasons in plain words,
its figures and its cost (`Section`), and how a section function becomes one (`run_section`:
a toolkit error becomes a failed section naming the key, never a crashed batch).  The settings
every section reads are `CertifySettings`."""

from __future__ import annotations

import io
import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..exceptions import ToolkitError

__all__ = ["CertifySettings", "Figure", "Section", "plain", "png", "run_section"]


@dataclass(frozen=True)
class CertifySettings:
    """How much a certificate computes.

    Attributes
    ----------
    quick : bool
        A first look: coarser maps, fewer delays, no radius probing beyond r = 1.
    codegen : bool
        Add the generated C's build and its agreement with Python.
    """

    quick: bool = False
    codegen: bool = False

    @property
    def roa_delays(self) -> int:
        """True delays of the radius search (`toolkit.sim.roa.roa_delays`): the design's own (the
        spectrum over [D_lo, D_hi] is `sampled_loop`'s; `formation roa --delays N` searches more)."""
        return 1

    @property
    def roa_grid(self) -> tuple:
        """The radius search's scan: r = 1 only (quick: is the design's own start inside?), or
        0.1 to the cap, refined by bisection."""
        return (1.0,) if self.quick else (0.1, 1.0, 10.0, 100.0)

    @property
    def delay_points(self) -> int:
        """True delays on which the known-delay spectrum is computed over [D_lo, D_hi]."""
        return 5 if self.quick else 9

    @property
    def map_points(self) -> int:
        """Points per axis of the robustness map (true delay x estimate)."""
        return 5 if self.quick else 9

    def to_dict(self) -> dict:
        """Plain data.

        Returns
        -------
        dict
        """
        return {"quick": self.quick, "codegen": self.codegen}


@dataclass(frozen=True)
class Figure:
    """A figure of a section: file name (PNG), caption, and the PNG's bytes."""

    name: str
    caption: str
    data: bytes


@dataclass(frozen=True)
class Section:
    """One section of a certificate.

    Attributes
    ----------
    name : str
        The key in certificate.json ("conditioning", "gains", "sampled_loop", ...).
    data : dict
        Its numbers (plain JSON after `plain`).
    passed : bool or None
        Whether it meets its part of the verdict (None: informative, no part of it).
    reasons : tuple of str
        One line each: why it did not pass, in plain words.
    notes : tuple of str
        One line each: what a reader should know although it is no reason (e.g. what M1 covers).
    figures : tuple of Figure
    seconds : float
        Its wall time.
    error : str or None
        The one-line error that stopped it (then passed is False).
    """

    name: str
    data: dict
    passed: bool | None
    reasons: tuple = ()
    notes: tuple = ()
    figures: tuple = field(default_factory=tuple)
    seconds: float = 0.0
    error: str | None = None

    def to_dict(self) -> dict:
        """The section as it stands in certificate.json.

        Returns
        -------
        dict
            data, with "passed", "reasons", "notes", "figures" (file names), "seconds", "error".
        """
        return plain(
            {
                **self.data,
                "passed": self.passed,
                "reasons": list(self.reasons),
                "notes": list(self.notes),
                "figures": [f.name for f in self.figures],
                "seconds": self.seconds,
                "error": self.error,
            }
        )


def plain(x):
    """JSON-able data: numpy scalars and arrays as Python numbers and lists, +-inf as "inf" /
    "-inf", NaN as None (never NaN in JSON), tuples as lists, dict keys as strings."""
    if isinstance(x, dict):
        return {str(k): plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return plain(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer, int)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        v = float(x)
        if math.isnan(v):
            return None
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return v
    if isinstance(x, complex):
        return [plain(x.real), plain(x.imag)]
    return x


def png(fig) -> bytes:
    """A matplotlib figure as PNG bytes (the figure is closed)."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def run_section(name: str, fn, *args) -> Section:
    """fn(*args) -> Section, timed; a toolkit error (bad key, overflow, non-convergence) or a
    numerical failure becomes a failed Section with its one line, so the certificate goes on."""
    t0 = time.perf_counter()
    try:
        sec = fn(*args)
    except (ToolkitError, ArithmeticError, MemoryError, ValueError) as exc:
        line = f"{exc.__class__.__name__}: {exc}" if not isinstance(exc, ToolkitError) else str(exc)
        return Section(name, {}, False, (f"{name}: {line}",), (), (), time.perf_counter() - t0, line)
    return Section(sec.name, sec.data, sec.passed, sec.reasons, sec.notes, sec.figures, time.perf_counter() - t0, sec.error)
