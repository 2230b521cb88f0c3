"""What every `formation` command shares: one line on stderr and exit code 2 for bad input
(`fail`, `read_design`), never a traceback; and plain JSON for reports (`jsonable`)."""

from __future__ import annotations

import dataclasses
import math
import sys

import click

from ..exceptions import ToolkitError
from ..model.design import IMPLEMENTATIONS, Design
from ..model.loader import load_design

__all__ = ["fail", "jsonable", "read_design", "with_implementation"]


def fail(message: str, code: int = 2) -> None:
    """One line on stderr and a non-zero exit, never a traceback."""
    click.echo(f"error: {message}", err=True)
    sys.exit(code)


def read_design(path: str) -> Design:
    """The design in path; on any toolkit error, its one line (naming the key) and exit 2."""
    try:
        return load_design(path)
    except ToolkitError as exc:
        fail(f"{path}: {exc}")


def with_implementation(design: Design, implementation: str | None) -> Design:
    """The design with `--implementation` applied (None: unchanged); one line and exit 2 when it
    is neither "paper" nor "safe"."""
    if implementation is None:
        return design
    if implementation not in IMPLEMENTATIONS:
        fail(f"--implementation: must be one of {', '.join(IMPLEMENTATIONS)}, got {implementation!r}")
    return design.replace(control=dataclasses.replace(design.control, implementation=implementation))


def jsonable(x, path: str = ""):
    """Plain JSON data: inf -> "inf" / "-inf", tuples -> lists; NaN raises (naming the key)."""
    if isinstance(x, float):
        if math.isnan(x):
            raise ValueError(f"{path or 'value'}: NaN in the report")
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return x
    if isinstance(x, dict):
        return {str(k): jsonable(v, f"{path}.{k}" if path else str(k)) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v, f"{path}[{i}]") for i, v in enumerate(x)]
    return x
