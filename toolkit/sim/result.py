"""A simulation run as plain arrays (`SimulationResult`, frozen): its summary (`to_dict`, the keys
of docs/cli.md) and its netCDF form (`to_dataset`, xarray)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..control.evaluate import FIELDS

__all__ = ["SimulationResult"]


@dataclass(frozen=True)
class SimulationResult:
    """A run as plain arrays (per sample unless noted) and its settings; `to_dict()` is the
    summary (summary.json), `to_dataset()` the trajectory (netCDF).  Array names: docs/naming.md."""

    design_name: str
    design_digest: str
    options: dict
    delay_true: float
    delay_lower: float
    delay_upper: float
    dhat_initial: float
    sample_time: float
    t_end: float
    s: np.ndarray
    theta: np.ndarray
    formation: dict  # field -> M x N target formation
    t: np.ndarray
    dhat: np.ndarray  # (n, 2) estimate used at t_k (u, z)
    dhat_dot: np.ndarray  # (n, 2) rho Proj{tau} (0 when not adapting)
    tau: np.ndarray  # (n, 2) tau_u, tau_z (equ-law1)
    V: np.ndarray  # (n, 2) the Lyapunov functional of each field (docs/adaptation.md)
    normaliser: np.ndarray  # (n, 2) what each estimate's drive was divided by (1 for the law as printed)
    weights: dict  # b1, b2 of V
    U: dict  # field -> (n, N) command issued at t_k (physical, at the leaders)
    U_applied: dict  # field -> (n, N) the delayed held command acting at t_k
    error_ring: dict  # field -> (n, M) RMS over the ring of |u - ubar|
    error_mean: dict  # field -> (n,) mean over all agents of |u - ubar|
    error_l2: dict  # field -> (n,) sqrt(int int |u - ubar|^2 dtheta ds)
    error_max: np.ndarray  # (n,) max over agents and fields of |u - ubar|
    position_max: np.ndarray  # (n,) max over agents and fields of |position|
    t_frame: np.ndarray
    frames: dict  # "x", "y", "z" -> (F, M, N)
    diverged: bool
    diverged_at: float | None
    message: str
    wall_time_s: float
    loop_time_s: float
    backend: str
    kernels: str
    controller: str
    diagnostics: dict | None = None

    @property
    def error_total(self) -> np.ndarray:
        """(n,) sqrt(error_l2_u^2 + error_l2_z^2): the L2 error of both fields."""
        return np.sqrt(self.error_l2["u"] ** 2 + self.error_l2["z"] ** 2)

    def to_dict(self) -> dict:
        """The summary of the run (summary.json).

        Returns
        -------
        dict
            The keys of docs/cli.md, plain JSON types.
        """
        e = self.error_total
        dh = self.dhat
        V = self.V.sum(axis=1)
        fin = V[np.isfinite(V)]
        return {
            "design": self.design_name,
            "design_digest": self.design_digest,
            "diverged": bool(self.diverged),
            "diverged_at": None if self.diverged_at is None else float(self.diverged_at),
            "message": self.message,
            "t_end": float(self.t_end),
            "t_last": float(self.t[-1]),
            "samples": int(self.t.size),
            "sample_time": float(self.sample_time),
            "D_true": float(self.delay_true),
            "D_lower": float(self.delay_lower),
            "D_upper": float(self.delay_upper),
            "dhat_initial": float(self.dhat_initial),
            "dhat_final": float(dh[-1, 0]),
            "dhat_final_fields": {"u": float(dh[-1, 0]), "z": float(dh[-1, 1])},
            "dhat_min": float(dh.min()),
            "dhat_max": float(dh.max()),
            "error_initial": float(e[0]),
            "error_final": float(e[-1]),
            "error_ratio": float(e[-1] / e[0]) if e[0] > 0 else None,
            "error_fields": {
                f: {"initial": float(self.error_l2[f][0]), "final": float(self.error_l2[f][-1])} for f in FIELDS
            },
            "peak_state": float(self.error_max.max()),
            "peak_position": float(self.position_max.max()),
            "wall_time_s": float(self.wall_time_s),
            "loop_time_s": float(self.loop_time_s),
            "backend": self.backend,
            "kernels": self.kernels,
            "controller": self.controller,
            "hold": self.options["hold"],
            "implementation": self.options["implementation"],
            "adapt": bool(self.options["adaptive"]),
            "dhat_fixed": self.options["dhat"],
            "estimate": self.options["estimate"],
            "law": self.options["law"],
            "functional": self.options["functional"],
            "scaling": self.options["scaling"],
            "weights": dict(self.weights),
            "initial_scale": float(self.options["initial_scale"]),
            "initial_line": self.options["initial_line"],
            "V_initial": float(V[0]) if V.size else None,
            "V_final": float(fin[-1]) if fin.size else None,
            "V_max": float(fin.max()) if fin.size else None,
            "normaliser_max": float(np.nanmax(self.normaliser)) if np.any(np.isfinite(self.normaliser)) else None,
            "dhat_dot_max": float(np.max(np.abs(self.dhat_dot))),
        }

    def to_dataset(self):
        """xarray Dataset: dims t (samples), t_frame (stored frames), s (rings), theta (agents)."""
        import xarray as xr

        ring = np.arange(1, self.s.size + 1)
        data = {
            "x": (("t_frame", "s", "theta"), self.frames["x"]),
            "y": (("t_frame", "s", "theta"), self.frames["y"]),
            "z": (("t_frame", "s", "theta"), self.frames["z"]),
            "x_target": (("s", "theta"), self.formation["u"].real),
            "y_target": (("s", "theta"), self.formation["u"].imag),
            "z_target": (("s", "theta"), self.formation["z"].real),
            "U_x": (("t", "theta"), self.U["u"].real),
            "U_y": (("t", "theta"), self.U["u"].imag),
            "U_z": (("t", "theta"), self.U["z"].real),
            "U_applied_x": (("t", "theta"), self.U_applied["u"].real),
            "U_applied_y": (("t", "theta"), self.U_applied["u"].imag),
            "U_applied_z": (("t", "theta"), self.U_applied["z"].real),
            "Dh": (("t", "field"), self.dhat),
            "Dh_dot": (("t", "field"), self.dhat_dot),
            "tau": (("t", "field"), self.tau),
            "V": (("t", "field"), self.V),
            "normaliser": (("t", "field"), self.normaliser),
            "error_ring_u": (("t", "s"), self.error_ring["u"]),
            "error_ring_z": (("t", "s"), self.error_ring["z"]),
            "error_mean_u": (("t",), self.error_mean["u"]),
            "error_mean_z": (("t",), self.error_mean["z"]),
            "error_l2_u": (("t",), self.error_l2["u"]),
            "error_l2_z": (("t",), self.error_l2["z"]),
            "error_max": (("t",), self.error_max),
        }
        if self.diagnostics:
            for k, v in self.diagnostics.items():
                data[f"diag_{k}"] = (("t", "field"), v)
        ds = xr.Dataset(
            data,
            coords={
                "t": self.t,
                "t_frame": self.t_frame,
                "s": self.s,
                "theta": self.theta,
                "field": list(FIELDS),
                "ring": ("s", ring),
            },
        )
        attrs = {k: v for k, v in self.to_dict().items() if not isinstance(v, dict)}
        ds.attrs.update({k: ("null" if v is None else (int(v) if isinstance(v, bool) else v)) for k, v in attrs.items()})
        _describe(ds)
        return ds


def _describe(ds) -> None:
    units = {
        "x": "agent x position", "y": "agent y position", "z": "agent z position",
        "U_x": "command Re U issued at t (leaders, ring M)", "U_y": "command Im U issued at t",
        "U_z": "command Z issued at t", "U_applied_x": "Re U(t - D) acting on ring M",
        "U_applied_y": "Im U(t - D) acting on ring M", "U_applied_z": "Z(t - D) acting on ring M",
        "Dh": "delay estimate used at t", "Dh_dot": "rho Proj{tau / normaliser} (equ-law1)", "tau": "tau(t) of each field",
        "V": "Lyapunov functional V of each field (docs/adaptation.md)",
        "normaliser": "what each estimate's drive tau was divided by: 1 + N (normalised law) or 1 (as printed)",
        "error_ring_u": "RMS over the ring of |u - ubar|", "error_ring_z": "RMS over the ring of |z - zbar|",
        "error_mean_u": "mean over agents of |u - ubar|", "error_mean_z": "mean over agents of |z - zbar|",
        "error_l2_u": "sqrt(int int |u - ubar|^2 dtheta ds)", "error_l2_z": "sqrt(int int |z - zbar|^2 dtheta ds)",
        "error_max": "max over agents and fields of the tracking error",
    }
    for k, v in units.items():
        if k in ds:
            ds[k].attrs["long_name"] = v
