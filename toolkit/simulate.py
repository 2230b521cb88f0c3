"""The closed loop of Section 6: the agent network (toolkit.plant) behind the unknown delay
(toolkit.delay), driven by the sampled delay-adaptive controller (equ-controller), (equ-law1)-(equ-law2).

At every sample t_k = k Ts:

1. the positions of all M x N agents are measured (followers from the plant; ring 0 at f(theta),
   ring M-1 at g(theta) + U(theta, t_k - D), the delayed, held command);
2. the actuator state vartheta(tau_j, t_k) = Phi(t_k - D (1 - tau_j)), j = 0..K-1, is read from the
   delay line (the controller never sees D: it receives a measured state, SPEC section 3);
3. one controller step returns U_k, Phi_k, tau_k and the projected update Dh_{k+1} = clip(Dh_k +
   Ts rho Proj{tau_k}) (forward Euler of (equ-law1); the clip keeps Dh in [D_lo, D_hi] exactly);
4. the delay line stores (U_k, Phi_k), and the plant is advanced to t_{k+1} with the held input
   U(t - D), split at the kinks of the delayed hold (exact on every piece for the exact backend).

At t = 0 the parameters switch from the initial formation (the agents start at its network steady
state) to the target one; no command was issued before (the samples before t = 0 are zero).

Divergence: a non-finite value, a NumericalOverflow from the controller, or max |u - ubar| beyond
`divergence_factor * (max |u(0) - ubar| + 1)` (both fields) stops the run; the result says so.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from .controller import KERNEL_FAMILIES, Controller, NumericalOverflow, projection
from .delay import HOLDS, DelayLine
from .design import AdaptationSpec, Design, DesignError, SimulationSpec
from .formation import network_formation
from .network import s_grid, theta_grid
from .operators import mass_matrix
from .plant import BACKENDS, field_networks, make_backend

__all__ = [
    "SimulationError",
    "SimulationOptions",
    "SimulationResult",
    "prepare_design",
    "simulate",
    "run_scenario",
    "mass_matrices",
    "SNAPSHOT_TIMES",
    "TRACKED_RINGS",
]

#: The paper's snapshot times (Figure fig:6-formation) and tracked rings i (1-based, fig:6-error).
SNAPSHOT_TIMES = (0.0, 0.09, 0.2, 2.0, 4.0, 40.0)
TRACKED_RINGS = (5, 15, 30, 51)
_FIELDS = ("u", "z")


class SimulationError(DesignError):
    """An invalid simulation option; `key` names the option."""


@dataclass(frozen=True)
class SimulationOptions:
    """How to run the loop.  None means: take it from the design.

    backend      "exact" (per-mode exact discretisation, default), "casadi" (CVODES, the reference),
                 "scipy" (solve_ivp BDF of the agent network, the benchmark baseline)
    kernels      "network" (network-exact, default) or "continuum"
    hold         "foh" (default) or "zoh"
    adapt        run the update law (equ-law1); False freezes Dh
    dhat         freeze Dh at this value (implies adapt=False): the mismatch study
    estimate     "shared" | "separate" (overrides adaptation.estimate)
    t_end, sample_time   override the design's [simulation] values
    output_interval      time between stored position frames (default: about 400 frames)
    diagnostics  evaluate h, P1 (both forms) and tau per field at every sample (slow, for tests)
    diagnostic_refinement  the diagnostics use an actuator grid this many times finer than the
                 controller's (the delay line supplies vartheta there exactly), so that the
                 piecewise-linear quadrature of ||h||^2 resolves h between the controller's nodes
    divergence_factor    the divergence bound, see the module docstring
    rtol, atol   tolerances of the casadi and scipy backends
    compiled     use the compiled controller (toolkit.codegen) when available
    """

    backend: str = "exact"
    kernels: str = "network"
    hold: str = "foh"
    adapt: bool = True
    dhat: float | None = None
    estimate: str | None = None
    t_end: float | None = None
    sample_time: float | None = None
    output_interval: float | None = None
    diagnostics: bool = False
    diagnostic_refinement: int = 1
    divergence_factor: float = 1e6
    rtol: float = 1e-10
    atol: float = 1e-12
    compiled: bool = True

    def replace(self, **changes) -> SimulationOptions:
        return dataclasses.replace(self, **changes)

    @property
    def adaptive(self) -> bool:
        return self.adapt and self.dhat is None


def prepare_design(design: Design, options: SimulationOptions) -> Design:
    """The design with the options' overrides applied and validated (errors name the key)."""
    for key, value, allowed in (
        ("backend", options.backend, BACKENDS),
        ("kernels", options.kernels, KERNEL_FAMILIES),
        ("hold", options.hold, HOLDS),
    ):
        if value not in allowed:
            raise SimulationError(key, f"must be one of {', '.join(allowed)}, got {value!r}")
    if options.estimate is not None and options.estimate not in ("shared", "separate"):
        raise SimulationError("estimate", f'must be "shared" or "separate", got {options.estimate!r}')
    for key in ("t_end", "sample_time", "output_interval", "dhat"):
        v = getattr(options, key)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise SimulationError(key, f"must be a positive number, got {v}")
    if not (isinstance(options.diagnostic_refinement, int) and options.diagnostic_refinement >= 1):
        raise SimulationError("diagnostic_refinement", f"must be a positive integer, got {options.diagnostic_refinement!r}")
    if not options.divergence_factor > 1:
        raise SimulationError("divergence_factor", f"must exceed 1, got {options.divergence_factor}")
    sim = design.simulation
    new_sim = SimulationSpec(
        t_end=options.t_end if options.t_end is not None else sim.t_end,
        sample_time=options.sample_time if options.sample_time is not None else sim.sample_time,
    )
    est = options.estimate or design.adaptation.estimate
    d = design.replace(simulation=new_sim, adaptation=AdaptationSpec(design.adaptation.rho, est))
    dl = d.delay
    if options.dhat is not None and not dl.lower <= options.dhat <= dl.upper:
        raise SimulationError("dhat", f"must lie in [delay.lower, delay.upper] = [{dl.lower}, {dl.upper}], got {options.dhat}")
    K = d.grid.actuator_nodes - 1
    if dl.true / K < d.simulation.sample_time * (1 - 1e-9):
        raise SimulationError(
            "grid.actuator_nodes",
            f"D/K = {dl.true / K:.4g} s is below the sample time {d.simulation.sample_time:g} s: the actuator node "
            "next to tau = 1 would need the sample being computed; use at most D/Ts + 1 nodes",
        )
    return d


def mass_matrices(K: int) -> tuple[np.ndarray, np.ndarray]:
    """(M0, M1): int_0^1 f g ds = f^T M0 g and int_0^1 (1+s) f g ds = f^T M1 g for piecewise-linear
    f, g on s_k = k/K: the controller's quadrature of tau (operators.mass_matrix)."""
    return mass_matrix(K, weighted=False), mass_matrix(K)


# ---------------------------------------------------------------------------- controller


def step_function(design: Design, kernels: str, compiled: bool = True):
    """(CasADi Function controller_step, "compiled" | "mx")."""
    if compiled:
        try:
            from .codegen import compiled_controller
        except ImportError:
            compiled_controller = None
        if compiled_controller is not None:
            import warnings

            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                fn = compiled_controller(design, kernels=kernels)
            fell_back = any("uncompiled" in str(w.message) for w in caught)
            return fn, "mx" if fell_back else "compiled"
    return Controller(design, kernels=kernels).step_function, "mx"


class _BoundStep:
    """controller_step with numpy buffers bound once (Function.buffer(), CASADI-NOTES)."""

    def __init__(self, fn, M: int, N: int, K: int):
        self.fn = fn
        self.buf, self.trigger = fn.buffer()
        shapes_in = [(M, N)] * 3 + [(K, N)] * 4 + [(2, 1), (1, 1)]
        self._flat_in = [np.zeros(r * c) for r, c in shapes_in]
        # column-major views: casadi stores matrices by columns
        self.ins = [a.reshape(c, r).T for a, (r, c) in zip(self._flat_in, shapes_in)]
        for i, a in enumerate(self._flat_in):
            if fn.nnz_in(i) != a.size:
                raise ValueError(f"controller_step input {fn.name_in(i)} is not dense")
            self.buf.set_arg(i, memoryview(a))
        self.outs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate(self.outs):
            if fn.numel_out(i) != a.size:
                raise ValueError(f"controller_step output {fn.name_out(i)} is not dense")
            self.buf.set_res(i, memoryview(a))

    def __call__(self, pos_u, pos_z, vt_u, vt_z, dhat, Ts) -> dict:
        x, y, z, ur, ui, zr, zi, dh, ts = self.ins
        x[:], y[:], z[:] = pos_u.real, pos_u.imag, pos_z.real
        ur[:], ui[:], zr[:], zi[:] = vt_u.real, vt_u.imag, vt_z.real, vt_z.imag
        dh[:, 0] = dhat
        ts[0, 0] = Ts
        self.trigger()
        o = self.outs
        out = {
            "U_u": o[0] + 1j * o[1],
            "U_z": o[2].copy(),
            "Phi_u": o[3] + 1j * o[4],
            "Phi_z": o[5] + 1j * o[6],
            "tau": o[7].copy(),
            "dhat_next": o[8].copy(),
        }
        if not all(np.all(np.isfinite(v)) for v in out.values()):
            raise NumericalOverflow("controller output is not finite")
        return out


# ---------------------------------------------------------------------------- result


@dataclass
class SimulationResult:
    """A run as plain arrays (per sample unless noted) and its settings."""

    design_name: str
    design_digest: str
    options: dict
    D: float
    D_lower: float
    D_upper: float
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
    extra: dict = field(default_factory=dict)

    @property
    def error_total(self) -> np.ndarray:
        return np.sqrt(self.error_l2["u"] ** 2 + self.error_l2["z"] ** 2)

    def summary(self) -> dict:
        """The keys of docs/cli.md (plain JSON types)."""
        e = self.error_total
        dh = self.dhat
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
            "D_true": float(self.D),
            "D_lower": float(self.D_lower),
            "D_upper": float(self.D_upper),
            "dhat_initial": float(self.dhat_initial),
            "dhat_final": float(dh[-1, 0]),
            "dhat_final_fields": {"u": float(dh[-1, 0]), "z": float(dh[-1, 1])},
            "dhat_min": float(dh.min()),
            "dhat_max": float(dh.max()),
            "error_initial": float(e[0]),
            "error_final": float(e[-1]),
            "error_ratio": float(e[-1] / e[0]) if e[0] > 0 else None,
            "error_fields": {
                f: {"initial": float(self.error_l2[f][0]), "final": float(self.error_l2[f][-1])} for f in _FIELDS
            },
            "peak_state": float(self.error_max.max()),
            "peak_position": float(self.position_max.max()),
            "wall_time_s": float(self.wall_time_s),
            "loop_time_s": float(self.loop_time_s),
            "backend": self.backend,
            "kernels": self.kernels,
            "controller": self.controller,
            "hold": self.options["hold"],
            "adapt": bool(self.options["adaptive"]),
            "dhat_fixed": self.options["dhat"],
            "estimate": self.options["estimate"],
            **self.extra,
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
                "field": list(_FIELDS),
                "ring": ("s", ring),
            },
        )
        attrs = {k: v for k, v in self.summary().items() if not isinstance(v, dict)}
        ds.attrs.update({k: ("null" if v is None else (int(v) if isinstance(v, bool) else v)) for k, v in attrs.items()})
        _describe(ds)
        return ds


def _describe(ds) -> None:
    units = {
        "x": "agent x position", "y": "agent y position", "z": "agent z position",
        "U_x": "command Re U issued at t (leaders, ring M)", "U_y": "command Im U issued at t",
        "U_z": "command Z issued at t", "U_applied_x": "Re U(t - D) acting on ring M",
        "U_applied_y": "Im U(t - D) acting on ring M", "U_applied_z": "Z(t - D) acting on ring M",
        "Dh": "delay estimate used at t", "Dh_dot": "rho Proj{tau} (equ-law1)", "tau": "tau(t) of each field",
        "error_ring_u": "RMS over the ring of |u - ubar|", "error_ring_z": "RMS over the ring of |z - zbar|",
        "error_mean_u": "mean over agents of |u - ubar|", "error_mean_z": "mean over agents of |z - zbar|",
        "error_l2_u": "sqrt(int int |u - ubar|^2 dtheta ds)", "error_l2_z": "sqrt(int int |z - zbar|^2 dtheta ds)",
        "error_max": "max over agents and fields of the tracking error",
    }
    for k, v in units.items():
        if k in ds:
            ds[k].attrs["long_name"] = v


# ---------------------------------------------------------------------------- the loop


class _Errors:
    """Tracking-error measures of one field (trapezoid in s, rectangle rule in theta)."""

    def __init__(self, M: int, N: int):
        w = np.full(M, 1.0 / (M - 1))
        w[0] = w[-1] = 0.5 / (M - 1)
        self.w = w * (2 * np.pi / N)

    def __call__(self, e: np.ndarray) -> tuple[np.ndarray, float, float, float]:
        a2 = np.abs(e) ** 2
        ring = np.sqrt(a2.mean(axis=1))
        return ring, float(np.sqrt(a2).mean()), float(np.sqrt(self.w @ a2.sum(axis=1))), float(np.sqrt(a2.max()))


def _frame_indices(n_steps: int, Ts: float, interval: float | None) -> set[int]:
    stride = max(1, round(interval / Ts)) if interval else max(1, math.ceil(n_steps / 400))
    idx = set(range(0, n_steps + 1, stride)) | {n_steps}
    for t in SNAPSHOT_TIMES:
        k = round(t / Ts)
        if k <= n_steps:
            idx.add(k)
    return idx


def simulate(design: Design, options: SimulationOptions | None = None, progress=None) -> SimulationResult:
    """Run the closed loop; `progress(k, n_steps)` is called after every sample if given."""
    wall0 = time.perf_counter()
    options = options or SimulationOptions()
    d = prepare_design(design, options)
    g, dl = d.grid, d.delay
    M, N, K = g.M, g.N, g.actuator_nodes - 1
    Ts, D = d.simulation.sample_time, dl.true
    n_steps = max(1, round(d.simulation.t_end / Ts))
    t_end = n_steps * Ts

    networks = field_networks(d)
    nets = {net.name: net for net in networks}
    kw = {} if options.backend == "exact" else {"rtol": options.rtol, "atol": options.atol}
    plant = make_backend(options.backend, networks, **kw)
    for fs in d.fields:
        plant.set_positions(fs.name, nets[fs.name].physical(network_formation(fs.initial, M, N))[1:-1])

    # the controller does not depend on [simulation]: keep the design's own (one compiled step
    # per design, whatever t_end or Ts a run uses)
    fn, kind = step_function(d.replace(simulation=design.simulation), options.kernels, options.compiled)
    step = _BoundStep(fn, M, N, K)
    Kd = K * options.diagnostic_refinement
    diag_ctrl = None
    if options.diagnostics:
        diag_ctrl = Controller(d.replace(grid=dataclasses.replace(g, actuator_nodes=Kd + 1)), options.kernels)
    M0, M1 = mass_matrices(Kd)

    line = DelayLine({f"{k}_{f}": N for k in ("U", "Phi") for f in _FIELDS}, Ts, n_steps + 2, options.hold)
    adaptive = options.adaptive
    dhat = np.full(2, options.dhat if options.dhat is not None else dl.initial_estimate)
    rho = d.adaptation.rho
    shared = d.adaptation.estimate == "shared"

    n = n_steps + 1
    rec = {
        "t": np.zeros(n), "dhat": np.zeros((n, 2)), "dhat_dot": np.zeros((n, 2)), "tau": np.full((n, 2), np.nan),
        "error_max": np.zeros(n), "position_max": np.zeros(n),
    }
    U = {f: np.zeros((n, N), dtype=complex) for f in _FIELDS}
    U_app = {f: np.zeros((n, N), dtype=complex) for f in _FIELDS}
    e_ring = {f: np.zeros((n, M)) for f in _FIELDS}
    e_mean = {f: np.zeros(n) for f in _FIELDS}
    e_l2 = {f: np.zeros(n) for f in _FIELDS}
    diag = {k: np.full((n, 2), np.nan) for k in ("h_norm2", "h_weighted_norm2", "h0_norm2", "tau", "p1_forms", "phi_check")} \
        if options.diagnostics else None
    frame_idx = _frame_indices(n_steps, Ts, options.output_interval)
    frames_t, frames = [], {"x": [], "y": [], "z": []}
    errors = _Errors(M, N)
    formation = {f: nets[f].formation for f in _FIELDS}

    bound = None
    diverged, diverged_at, message = False, None, "completed"
    count, last = 0, None
    loop0 = time.perf_counter()
    for k in range(n_steps + 1):
        t = k * Ts
        applied = {f: line.value(f"U_{f}", t - D) for f in _FIELDS}
        pos = {}
        for f in _FIELDS:
            p = np.empty((M, N), dtype=complex)
            p[0] = nets[f].leader0
            p[1:-1] = plant.positions(f)
            p[-1] = nets[f].leader1 + applied[f]
            pos[f] = p
        err = {f: pos[f] - formation[f] for f in _FIELDS}
        finite = all(np.all(np.isfinite(pos[f])) for f in _FIELDS)
        if not finite:
            diverged, diverged_at, message = True, t, f"non-finite agent state at t = {t:.6g} s"
            break
        last = (t, pos)
        emax = 0.0
        for f in _FIELDS:
            ring, mean, l2, mx = errors(err[f])
            e_ring[f][k], e_mean[f][k], e_l2[f][k] = ring, mean, l2
            emax = max(emax, mx)
            U_app[f][k] = applied[f]
        rec["t"][k], rec["error_max"][k] = t, emax
        rec["position_max"][k] = max(float(np.max(np.abs(pos[f]))) for f in _FIELDS)
        rec["dhat"][k] = dhat
        count = k + 1
        if k in frame_idx:
            _store_frame(frames_t, frames, t, pos)
        if bound is None:
            bound = options.divergence_factor * (emax + 1.0)
        if emax > bound:
            diverged, diverged_at = True, t
            message = f"tracking error {emax:.3g} exceeds the divergence bound {bound:.3g} at t = {t:.6g} s"
        vt = {f: line.actuator_state(f"Phi_{f}", t, D, K) for f in _FIELDS}
        try:
            out = step(pos["u"], pos["z"], vt["u"], vt["z"], dhat, Ts)
        except NumericalOverflow as exc:
            if not diverged:
                diverged, diverged_at, message = True, t, f"controller overflow at t = {t:.6g} s: {exc}"
            count = max(k, 1)  # this sample has no command: keep the record to the previous one
            break
        U["u"][k], U["z"][k] = out["U_u"], out["U_z"]
        rec["tau"][k] = out["tau"]
        line.push({"U_u": out["U_u"], "U_z": out["U_z"], "Phi_u": out["Phi_u"], "Phi_z": out["Phi_z"]})
        if diag is not None:
            # after the push: the finer nodes in the last interval read the ramp towards Phi_k
            vt_d = {f: line.actuator_state(f"Phi_{f}", t, D, Kd) for f in _FIELDS}
            _diagnose(diag, k, diag_ctrl, pos, vt_d, dhat, out, M0, M1)
        if adaptive:
            drive = np.full(2, out["tau"].sum()) if shared else out["tau"]
            rec["dhat_dot"][k] = [rho * float(projection(dhat[i], drive[i], dl.lower, dl.upper)) for i in range(2)]
        if k == n_steps or diverged:
            break  # the last command is issued (and recorded), not applied
        try:
            _advance(plant, line, t, t + Ts, D)
        except (FloatingPointError, ArithmeticError) as exc:
            diverged, diverged_at, message = True, t, f"plant integration failed after t = {t:.6g} s: {exc}"
            break
        if adaptive:
            dhat = out["dhat_next"]
        if progress is not None:
            progress(k + 1, n_steps)
    loop_time = time.perf_counter() - loop0

    if diverged and last is not None and (not frames_t or frames_t[-1] != last[0]):
        _store_frame(frames_t, frames, *last)  # the last finite state, for the snapshot at divergence
    cut = slice(0, count)
    result = SimulationResult(
        design_name=d.name,
        design_digest=d.digest(),
        options={**dataclasses.asdict(options), "adaptive": adaptive, "estimate": d.adaptation.estimate},
        D=D, D_lower=dl.lower, D_upper=dl.upper,
        dhat_initial=float(options.dhat if options.dhat is not None else dl.initial_estimate),
        sample_time=Ts, t_end=t_end,
        s=s_grid(M), theta=theta_grid(N), formation=formation,
        t=rec["t"][cut], dhat=rec["dhat"][cut], dhat_dot=rec["dhat_dot"][cut], tau=rec["tau"][cut],
        U={f: U[f][cut] for f in _FIELDS}, U_applied={f: U_app[f][cut] for f in _FIELDS},
        error_ring={f: e_ring[f][cut] for f in _FIELDS}, error_mean={f: e_mean[f][cut] for f in _FIELDS},
        error_l2={f: e_l2[f][cut] for f in _FIELDS},
        error_max=rec["error_max"][cut], position_max=rec["position_max"][cut],
        t_frame=np.array(frames_t), frames={k: np.array(v).reshape(-1, M, N) for k, v in frames.items()},
        diverged=diverged, diverged_at=diverged_at, message=message,
        wall_time_s=time.perf_counter() - wall0, loop_time_s=loop_time,
        backend=options.backend, kernels=options.kernels, controller=kind,
        diagnostics=None if diag is None else {k: v[cut] for k, v in diag.items()},
    )
    return result


def _store_frame(frames_t: list, frames: dict, t: float, pos: dict) -> None:
    frames_t.append(t)
    frames["x"].append(pos["u"].real.copy())
    frames["y"].append(pos["u"].imag.copy())
    frames["z"].append(pos["z"].real.copy())


def _advance(plant, line: DelayLine, ta: float, tb: float, D: float) -> None:
    """Advance the plant over [ta, tb], one exact piece per kink of the delayed hold."""
    cuts = line.breakpoints(ta, tb, D)
    for a, b in itertools.pairwise(cuts):
        inputs = {f: line.segment(f"U_{f}", a - D, b - D) for f in _FIELDS}
        plant.advance(b - a, inputs)


def _diagnose(diag: dict, k: int, ctrl: Controller, pos: dict, vt: dict, dhat, out: dict, M0, M1) -> None:
    """h, P1 and tau of both fields at t_k (Controller.evaluate_field), as norms (Parseval)."""
    for i, f in enumerate(_FIELDS):
        r = ctrl.evaluate_field(f, pos[f], vt[f], float(dhat[i]))
        h = r["h"]
        two_pi = 2.0 * np.pi
        diag["h_norm2"][k, i] = two_pi * float(np.real(np.einsum("kn,kl,ln->", h.conj(), M0, h)))
        diag["h_weighted_norm2"][k, i] = two_pi * float(np.real(np.einsum("kn,kl,ln->", h.conj(), M1, h)))
        diag["h0_norm2"][k, i] = two_pi * float(np.sum(np.abs(h[0]) ** 2))
        diag["tau"][k, i] = r["tau"]
        scale = max(float(np.max(np.abs(r["P1"]))), 1e-300)
        diag["p1_forms"][k, i] = float(np.max(np.abs(r["P1"] - r["P1_form_b"]))) / scale
        phi = out[f"Phi_{f}"]
        diag["phi_check"][k, i] = float(np.max(np.abs(r["Phi"] - phi))) / max(float(np.max(np.abs(phi))), 1e-300)


def run_scenario(design: Design, options: SimulationOptions | None = None, compare: bool = True, progress=None):
    """The run and, for the L2 comparison figure, its companion with Dh fixed at the design's
    initial estimate and adaptation off.  Returns (result, companion or None)."""
    options = options or SimulationOptions()
    main = simulate(design, options, progress=progress)
    companion = None
    if compare:
        comp_opts = options.replace(adapt=False, dhat=design.delay.initial_estimate, diagnostics=False)
        companion = simulate(design, comp_opts, progress=None)
    return main, companion

