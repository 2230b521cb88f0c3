"""Writing a simulation run: the trajectory (netCDF), `summary.json` and the figures.

Everything is written into a staging directory beside the output directory and swapped into place
whole (toolkit.io.output_directory), so an interrupted or failed run leaves the previous output or
none, never a mix (docs/reliability.md; docs/cli.md lists the files and the summary keys).
`run_fingerprint` is what two runs of the same design and options must share: the summary
without its timing fields and every value of the netCDF files.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np

from ..io import output_directory

__all__ = [
    "TRAJECTORY",
    "COMPANION",
    "SUMMARY",
    "TIMING_KEYS",
    "comparable_summary",
    "json_safe",
    "run_fingerprint",
    "write_run",
    "write_run_files",
]

TRAJECTORY = "trajectory.nc"
COMPANION = "companion.nc"
SUMMARY = "summary.json"


def json_safe(value):
    """Plain JSON: non-finite floats become null (the summary must stay valid JSON)."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _write_dataset(result, path: Path, frames: bool = True) -> None:
    ds = result.to_dataset()
    if not frames:
        ds = ds.drop_dims("t_frame")
    ds.to_netcdf(path, engine="netcdf4")


def write_run_files(directory, result, companion=None, figures: bool = True) -> dict:
    """Write trajectory.nc (+ companion.nc), summary.json and the PNG figures into an existing
    directory (a staging directory: `write_run` swaps it into place).

    Parameters
    ----------
    directory : str or os.PathLike
        Where the files go.
    result, companion : SimulationResult
        The run and its companion (or None).
    figures : bool
        Draw the figures of Section 6.

    Returns
    -------
    dict
        The summary as written, with a "files" entry.
    """
    tmp = Path(directory)
    files = {"trajectory": TRAJECTORY}
    _write_dataset(result, tmp / TRAJECTORY)
    summary = result.to_dict()
    if companion is not None:
        _write_dataset(companion, tmp / COMPANION, frames=False)
        files["companion"] = COMPANION
        summary["companion"] = companion.to_dict()
    if figures:
        from .plots import make_figures

        files["figures"] = [p.name for p in make_figures(result, companion, tmp)]
    summary["files"] = files
    (tmp / SUMMARY).write_text(json.dumps(json_safe(summary), indent=2, allow_nan=False) + "\n")
    return summary


def write_run(out_dir, result, companion=None, figures: bool = True, lock: bool = True) -> dict:
    """Write a run into out_dir, staged beside it and swapped in whole (toolkit.io).

    Parameters
    ----------
    out_dir : str or os.PathLike
        The output directory: absent, empty or a previous run's (it holds summary.json).
    result, companion : SimulationResult
        The run and its companion (or None).
    figures : bool
        Draw the figures of Section 6.
    lock : bool
        Take the output's lock (False when the caller holds it for the whole run).

    Returns
    -------
    dict
        The summary as written, with a "files" entry.
    """
    with output_directory(out_dir, marker=SUMMARY, lock=lock) as staged:
        return write_run_files(staged.path, result, companion, figures)


#: The summary's (and the netCDF attributes') fields that measure time, not the run.
TIMING_KEYS = ("wall_time_s", "loop_time_s")


def comparable_summary(summary: dict) -> dict:
    """The summary without its timing fields (at every level: the companion's too).

    Parameters
    ----------
    summary : dict
        A summary as `write_run` returns it or summary.json holds it.

    Returns
    -------
    dict
        The same without `TIMING_KEYS`: equal for two runs of the same design and options.
    """
    return {
        k: comparable_summary(v) if isinstance(v, dict) else v for k, v in summary.items() if k not in TIMING_KEYS
    }


def run_fingerprint(out_dir) -> str:
    """SHA-256 over what a run must reproduce: summary.json without `TIMING_KEYS` (canonical JSON)
    and, for each netCDF file, every variable's name, dimensions and values and the attributes
    without the timing ones.  Two runs of one design and options, in one process or two, on one
    worker or several, have the same fingerprint (tests/test_reliability.py).

    Parameters
    ----------
    out_dir : str or os.PathLike
        A directory `write_run` wrote.

    Returns
    -------
    str
        64 hex digits.
    """
    import xarray as xr

    out = Path(out_dir)
    h = hashlib.sha256()
    summary = json.loads((out / SUMMARY).read_text(encoding="utf-8"))
    h.update(json.dumps(comparable_summary(summary), sort_keys=True).encode())
    for name in (TRAJECTORY, COMPANION):
        if not (out / name).exists():
            continue
        with xr.open_dataset(out / name, engine="netcdf4") as ds:
            attrs = {k: str(v) for k, v in ds.attrs.items() if k not in TIMING_KEYS}
            h.update(json.dumps([name, attrs], sort_keys=True).encode())
            for var in sorted(ds.variables):
                values = np.ascontiguousarray(ds[var].values)
                h.update(json.dumps([var, list(ds[var].dims), str(values.dtype), values.shape]).encode())
                h.update(values.tobytes())
    return h.hexdigest()
