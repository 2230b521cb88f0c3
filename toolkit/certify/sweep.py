"""Sweeps: a base design and axes, expanded into the product of their values (docs/certification.md).

A sweep file is TOML::

    name = "lam-sweep"                       # optional: the members are named <name>-<index>
    base = "../designs/lam10-delay2.toml"    # relative to the sweep file
    [axes]
    "u.lam" = [8, 10, 12]                    # a list of values
    "delay.true" = { start = 0.5, stop = 1.5, num = 3 }   # or linspace(start, stop, num)

Each axis is a dotted key of the design file (a table's key, e.g. `simulation.sample_time`,
`u.initial.lam`).  Every member of the product is validated like a design file: an invalid one
becomes a `Member` whose `error` names its key, so a batch turns it into an `error` row and goes
on with the others.
"""

from __future__ import annotations

import copy
import itertools
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..exceptions import DesignError, ToolkitError
from ..model.design import Design
from ..model.loader import load_design, parse_design

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["Member", "Sweep", "expand_inputs", "load_sweep"]

_MAX_MEMBERS = 10_000


@dataclass(frozen=True)
class Member:
    """One design of a batch: a design file, or a member of a sweep.

    Attributes
    ----------
    name : str
        Its name (the output directory DIR/name).
    file : str
        The design file (for a sweep member: the sweep file).
    design : Design or None
        The validated design; None when it is invalid.
    error : str or None
        The one-line reason it is invalid (naming the key), else None.
    coords : dict
        A sweep member's axis values ({} for a design file).
    """

    name: str
    file: str
    design: Design | None
    error: str | None = None
    coords: dict | None = None


@dataclass(frozen=True)
class Sweep:
    """A parsed sweep: its name, base file, axes (key -> values) and members (row-major)."""

    name: str
    file: str
    base: str
    axes: dict
    members: tuple[Member, ...]

    @property
    def shape(self) -> tuple[int, ...]:
        """The product's shape, one entry per axis (in the file's order)."""
        return tuple(len(v) for v in self.axes.values())


def _axis_values(key: str, spec) -> list:
    if isinstance(spec, list):
        if not spec:
            raise DesignError(f"axes.{key}", "needs at least one value")
        return list(spec)
    if isinstance(spec, dict):
        unknown = set(spec) - {"start", "stop", "num"}
        if unknown or not {"start", "stop", "num"} <= set(spec):
            raise DesignError(f"axes.{key}", "a range is { start = ..., stop = ..., num = ... }")
        start, stop, num = spec["start"], spec["stop"], spec["num"]
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (start, stop)):
            raise DesignError(f"axes.{key}", "start and stop must be numbers")
        if not (isinstance(num, int) and not isinstance(num, bool) and num >= 1):
            raise DesignError(f"axes.{key}.num", f"must be a positive integer, got {num!r}")
        if not (math.isfinite(start) and math.isfinite(stop)):
            raise DesignError(f"axes.{key}", "start and stop must be finite")
        return [float(v) for v in np.linspace(start, stop, num)]
    raise DesignError(f"axes.{key}", "must be a list of values or { start, stop, num }")


def _set(doc: dict, key: str, value) -> None:
    """doc[a][b] = value for key "a.b" (the tables must exist in the base design)."""
    parts = key.split(".")
    table = doc
    for i, p in enumerate(parts[:-1]):
        nxt = table.get(p)
        if not isinstance(nxt, dict):
            raise DesignError(f"axes.{key}", f"the base design has no table {'.'.join(parts[: i + 1])}")
        table = nxt
    table[parts[-1]] = value


def load_sweep(path) -> Sweep:
    """Read and expand a sweep file.

    Parameters
    ----------
    path : str or os.PathLike
        The sweep file (TOML: `base`, `[axes]`, optional `name`).

    Returns
    -------
    Sweep
        Its members in row-major order of the axes; an invalid member carries its error.
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DesignError("(sweep)", f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DesignError("(sweep)", f"{path}: cannot read ({exc.__class__.__name__})") from None
    except tomllib.TOMLDecodeError as exc:
        raise DesignError("(sweep)", f"{path}: malformed TOML: {exc}") from None
    unknown = set(doc) - {"name", "base", "axes"}
    if unknown:
        raise DesignError(min(unknown), "unknown key of a sweep file (name, base, axes)")
    if not isinstance(doc.get("base"), str):
        raise DesignError("base", "missing: the design file the sweep varies (a path)")
    if not isinstance(doc.get("axes"), dict) or not doc["axes"]:
        raise DesignError("axes", "missing: a table of dotted design keys and their values")
    name = doc.get("name", path.stem)
    if not isinstance(name, str) or not name.strip() or "/" in name:
        raise DesignError("name", "must be a non-empty string without '/'")
    base_path = (path.parent / doc["base"]).resolve()
    try:
        base_doc = tomllib.loads(base_path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise DesignError("base", f"{base_path}: cannot read the base design ({exc.__class__.__name__})") from None
    axes = {key: _axis_values(key, spec) for key, spec in doc["axes"].items()}
    count = math.prod(len(v) for v in axes.values())
    if count > _MAX_MEMBERS:
        raise DesignError("axes", f"{count} members exceed the limit of {_MAX_MEMBERS}")
    members = []
    width = len(str(count - 1))
    for i, values in enumerate(itertools.product(*axes.values())):
        coords = dict(zip(axes, values))
        mname = f"{name}-{i:0{width}d}"
        member_doc = copy.deepcopy(base_doc)
        member_doc["name"] = mname
        try:
            for key, value in coords.items():
                _set(member_doc, key, value)
            design = parse_design(member_doc, source=str(path))
        except ToolkitError as exc:
            members.append(Member(mname, str(path), None, str(exc), coords))
            continue
        members.append(Member(mname, str(path), design, None, coords))
    return Sweep(name=name, file=str(path), base=str(base_path), axes=axes, members=tuple(members))


def expand_inputs(paths) -> list[Member]:
    """The designs of `formation certify FILES_OR_DIRS...`: each file, and each directory's *.toml.

    Parameters
    ----------
    paths : sequence of str or os.PathLike
        Design files and directories.

    Returns
    -------
    list of Member
        In the order given (a directory's files sorted); a file that does not load is a member
        with its error.  Two designs of one name get the file's stem as a suffix.
    """
    members: list[Member] = []
    for p in map(Path, paths):
        files = sorted(p.glob("*.toml")) if p.is_dir() else [p]
        for f in files:
            try:
                d = load_design(f)
                members.append(Member(d.name, str(f), d))
            except ToolkitError as exc:
                members.append(Member(f.stem, str(f), None, str(exc)))
    seen: dict[str, int] = {}
    out = []
    for m in members:
        n = seen.get(m.name, 0)
        seen[m.name] = n + 1
        out.append(m if n == 0 else Member(f"{m.name}-{Path(m.file).stem}-{n}", m.file, m.design, m.error, m.coords))
    return out
