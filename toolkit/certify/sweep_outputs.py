"""A sweep's results: every scalar metric of its certificates over the sweep's axes (results.nc,
xarray) and the verdict map (verdict_map.png)."""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from .section import png
from .sweep import Sweep

__all__ = ["VERDICT_CODES", "flat_metrics", "sweep_dataset", "write_sweep_outputs"]

#: verdict -> number in results.nc
VERDICT_CODES = {"certified": 1.0, "not-certified": 0.0, "error": -1.0}


def flat_metrics(cert: dict) -> dict[str, float]:
    """Every numeric leaf of a certificate's sections as "section.key.subkey" -> float (booleans
    as 0/1; strings, lists and the design table left out)."""
    out: dict[str, float] = {}

    def walk(prefix: str, x) -> None:
        if isinstance(x, dict):
            for k, v in x.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        elif isinstance(x, (bool, int, float)):
            out[prefix] = float(x)
        elif x in ("inf", "-inf"):
            out[prefix] = math.inf if x == "inf" else -math.inf

    for k, v in cert.items():
        if k in ("design_table", "settings", "coords", "stages") or not isinstance(v, dict):
            continue
        walk(k, v)
    out["wall_time_s"] = float(cert.get("wall_time_s", math.nan))
    return out


def sweep_dataset(out_dir, sweep: Sweep, rows):
    """The sweep's metrics as an xarray Dataset with one dimension per axis."""
    import xarray as xr

    by_name = {r["name"]: r for r in rows}
    shape = sweep.shape
    metrics: dict[str, np.ndarray] = {}
    verdict = np.full(shape, np.nan)
    for flat, m in enumerate(sweep.members):
        idx = np.unravel_index(flat, shape)
        row = by_name.get(m.name)
        if row is None:
            continue
        verdict[idx] = VERDICT_CODES[row["verdict"]]
        if row["certificate"]:
            try:
                cert = json.loads((Path(out_dir) / row["certificate"]).read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
            for k, v in flat_metrics(cert).items():
                metrics.setdefault(k, np.full(shape, np.nan))[idx] = v
    dims = [k.replace(".", "_") for k in sweep.axes]
    coords = {d: np.asarray(v) for d, v in zip(dims, sweep.axes.values())}
    data = {"verdict": (dims, verdict, {"long_name": "1 certified, 0 not certified, -1 error"})}
    for k, v in sorted(metrics.items()):
        data[k.replace(".", "__")] = (dims, v, {"long_name": k})
    ds = xr.Dataset(data, coords=coords)
    ds.attrs.update({"sweep": sweep.name, "base": sweep.base, "axes": json.dumps(list(sweep.axes))})
    return ds


def _verdict_map(sweep: Sweep, verdict: np.ndarray) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    keys = list(sweep.axes)
    v = verdict if verdict.ndim >= 2 else verdict.reshape(1, -1)
    if v.ndim > 2:  # the fraction certified over the other axes
        v = np.nanmean(np.where(v >= 0, v, 0.0), axis=tuple(range(2, v.ndim)))
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    cmap = ListedColormap(["#6d4c41", "#c62828", "#2e7d32"])
    im = ax.imshow(v.T, origin="lower", aspect="auto", cmap=cmap, vmin=-1, vmax=1, interpolation="nearest")
    x = sweep.axes[keys[0]]
    ax.set_xticks(range(len(x)), [f"{t:g}" if isinstance(t, float) else str(t) for t in x])
    ax.set_xlabel(keys[0])
    if verdict.ndim >= 2:
        y = sweep.axes[keys[1]]
        ax.set_yticks(range(len(y)), [f"{t:g}" if isinstance(t, float) else str(t) for t in y])
        ax.set_ylabel(keys[1])
    else:
        ax.set_yticks([])
    cb = fig.colorbar(im, ax=ax, ticks=[-1, 0, 1])
    cb.ax.set_yticklabels(["error", "not certified", "certified"])
    ax.set_title(f"sweep {sweep.name}: verdicts")
    return png(fig)


def write_sweep_outputs(out_dir, sweep: Sweep, rows) -> None:
    """results.nc and verdict_map.png in out_dir (each written through a temporary file)."""
    out = Path(out_dir)
    ds = sweep_dataset(out, sweep, rows)
    fd, tmp = tempfile.mkstemp(prefix=".results.", suffix=".nc", dir=out)
    os.close(fd)
    ds.to_netcdf(tmp, engine="netcdf4")
    os.replace(tmp, out / "results.nc")
    fd, tmp = tempfile.mkstemp(prefix=".verdict_map.", suffix=".png", dir=out)
    with os.fdopen(fd, "wb") as fh:
        fh.write(_verdict_map(sweep, ds["verdict"].values))
    os.replace(tmp, out / "verdict_map.png")
