"""The closed loop of Section 6: the agent network (toolkit.plant) behind the unknown delay
(toolkit.delay), driven by the sampled delay-adaptive controller (equ-controller), (equ-law1)-(equ-law2).

At every sample t_k = k Ts:

1. the positions of all M x N agents are measured (followers from the plant; ring 0 at f(theta),
   ring M-1 at g(theta) + U(theta, t_k - D), the delayed, held command);
2. the actuator state vartheta(tau_j, t_k) = Phi(t_k - D (1 - tau_j)), j = 0..K-1, is read from the
   delay line (the controller never sees D: it receives a measured state, SPEC section 3);
3. one controller step returns U_k, Phi_k, tau_k and the Lyapunov functional V_k with the
   normaliser 1 + N_k; the run's update law gives Dh_{k+1} = clip(Dh_k + Ts rho Proj{tau_k / n_k})
   with n_k = 1 (adaptation.law = "paper", (equ-law1) as printed) or 1 + N_k ("normalized",
   docs/adaptation.md): forward Euler, the clip keeps Dh in [D_lo, D_hi] exactly; with
   implementation "safe" the command is the law through the command filter, whose states the
   loop carries from sample to sample (toolkit.control.command_filter);
4. the delay line stores (U_k, Phi_k), and the plant is advanced to t_{k+1} with the held input
   U(t - D), split at the kinks of the delayed hold (exact on every piece for the exact backend).

At t = 0 the parameters switch from the initial formation (the agents start at its network steady
state) to the target one; no command was issued before (the samples before t = 0 are zero).  For
the region-of-attraction study the initial deviation is scaled by r (`initial_scale`: followers
at target + r (initial - target)), and the line may hold the pre-switch command r (g_initial - g)
that kept the initial formation's leaders in place (`initial_line = "hold"`).

Divergence: a non-finite value, a NumericalOverflow from the controller, or max |u - ubar| beyond
`divergence_factor * (max |u(0) - ubar| + 1)` (both fields) stops the run; the result says so.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time

import numpy as np

from ..control.command_filter import STATES
from ..control.controller import Controller
from ..control.evaluate import FIELDS
from ..control.field import FieldLaw
from ..control.operators import mass_matrix
from ..control.update import estimate_rate, estimate_step
from ..exceptions import NumericalOverflow
from ..model.agents import field_networks, initial_positions
from ..model.design import Design
from ..model.network import s_grid, theta_grid, to_angular_modes
from ..proof.normalizer import normalizer_weights
from .delay import DelayLine
from .options import SimulationOptions, prepare_design
from .plant import make_backend
from .result import SimulationResult
from .stepper import BoundStep, step_function

__all__ = ["SNAPSHOT_TIMES", "TRACKED_RINGS", "initial_state", "mass_matrices", "run_scenario", "simulate"]

#: The paper's snapshot times (Figure fig:6-formation) and tracked rings i (1-based, fig:6-error).
SNAPSHOT_TIMES = (0.0, 0.09, 0.2, 2.0, 4.0, 40.0)
TRACKED_RINGS = (5, 15, 30, 51)


def mass_matrices(K: int) -> tuple[np.ndarray, np.ndarray]:
    """(M0, M1): int_0^1 f g ds = f^T M0 g and int_0^1 (1+s) f g ds = f^T M1 g for piecewise-linear
    f, g on s_k = k/K: the controller's quadrature of tau (operators.mass_matrix)."""
    return mass_matrix(K, weighted=False), mass_matrix(K)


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


def simulate(design: Design, options: SimulationOptions | None = None, progress=None, monitor=None) -> SimulationResult:
    """Run the sampled-data closed loop on the agent network (module docstring).

    Parameters
    ----------
    design : Design
        The design (its [simulation] table gives t_end and Ts unless the options override them).
    options : SimulationOptions, optional
        How to run (backend, kernels, hold, adaptation, ...); the defaults run the exact
        backend with network-exact kernels and the compiled controller.
    progress : callable, optional
        progress(k, n_steps), called after every sample.
    monitor : callable, optional
        monitor(k, t, positions, vartheta, dhat, step) after every controller step: the measured
        state (field -> (M, N) positions, (K, N) actuator modes), the estimates used and the
        `StepOutput` (tests and studies of the update law).

    Returns
    -------
    SimulationResult
        The trajectory; a run that diverged says so (`diverged`, `diverged_at`, `message`) and
        keeps its record up to the last finite sample.

    Examples
    --------
    >>> import toolkit
    >>> d = toolkit.load_design("designs/complex-spiral.toml")
    >>> r = toolkit.simulate(d, toolkit.SimulationOptions(t_end=0.1))
    >>> r.diverged
    False
    """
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
    r = float(options.initial_scale)
    for name, positions in _start(d, nets, r).items():
        plant.set_positions(name, positions[1:-1])

    # one compiled step per design, whatever its true delay, initial estimate, law, t_end or Ts
    fn, kind = step_function(d, options.kernels, options.compiled)
    step = BoundStep(fn, M, N, K)
    Kd = K * options.diagnostic_refinement
    diag_ctrl = None
    if options.diagnostics:
        diag_ctrl = Controller(d.replace(grid=dataclasses.replace(g, actuator_nodes=Kd + 1)), options.kernels)
    M0, M1 = mass_matrices(Kd)

    line = DelayLine({f"{k}_{f}": N for k in ("U", "Phi") for f in FIELDS}, Ts, n_steps + 2, options.hold)
    filter_state = None  # zero: nothing commanded before t = 0
    if options.initial_line == "hold":
        held = _held_command(d, nets, options.kernels, r)
        line.hold_before(held)
        filter_state = {f: held[f"q_{f}"] for f in FIELDS} if d.control.implementation == "safe" else None
    adaptive = options.adaptive
    dhat = np.full(2, options.dhat if options.dhat is not None else dl.initial_estimate)
    ad = d.adaptation
    shared = ad.estimate == "shared"
    normalised = ad.law == "normalized"

    n = n_steps + 1
    rec = {
        "t": np.zeros(n), "dhat": np.zeros((n, 2)), "dhat_dot": np.zeros((n, 2)), "tau": np.full((n, 2), np.nan),
        "V": np.full((n, 2), np.nan), "normaliser": np.full((n, 2), np.nan),
        "error_max": np.zeros(n), "position_max": np.zeros(n),
    }
    U = {f: np.zeros((n, N), dtype=complex) for f in FIELDS}
    U_app = {f: np.zeros((n, N), dtype=complex) for f in FIELDS}
    e_ring = {f: np.zeros((n, M)) for f in FIELDS}
    e_mean = {f: np.zeros(n) for f in FIELDS}
    e_l2 = {f: np.zeros(n) for f in FIELDS}
    keys = ("h_norm2", "h_weighted_norm2", "h0_norm2", "tau", "p1_forms", "phi_check")
    diag = {k: np.full((n, 2), np.nan) for k in keys} if options.diagnostics else None
    frame_idx = _frame_indices(n_steps, Ts, options.output_interval)
    frames_t, frames = [], {"x": [], "y": [], "z": []}
    errors = _Errors(M, N)
    formation = {f: nets[f].formation for f in FIELDS}

    bound = None
    diverged, diverged_at, message = False, None, "completed"
    count, last = 0, None
    loop0 = time.perf_counter()
    for k in range(n_steps + 1):
        t = k * Ts
        applied = {f: line.value(f"U_{f}", t - D) for f in FIELDS}
        pos = {}
        for f in FIELDS:
            p = np.empty((M, N), dtype=complex)
            p[0] = nets[f].leader0
            p[1:-1] = plant.positions(f)
            p[-1] = nets[f].leader1 + applied[f]
            pos[f] = p
        err = {f: pos[f] - formation[f] for f in FIELDS}
        finite = all(np.all(np.isfinite(pos[f])) for f in FIELDS)
        if not finite:
            diverged, diverged_at, message = True, t, f"non-finite agent state at t = {t:.6g} s"
            break
        last = (t, pos)
        emax = 0.0
        for f in FIELDS:
            ring, mean, l2, mx = errors(err[f])
            e_ring[f][k], e_mean[f][k], e_l2[f][k] = ring, mean, l2
            emax = max(emax, mx)
            U_app[f][k] = applied[f]
        rec["t"][k], rec["error_max"][k] = t, emax
        rec["position_max"][k] = max(float(np.max(np.abs(pos[f]))) for f in FIELDS)
        rec["dhat"][k] = dhat
        count = k + 1
        if k in frame_idx:
            _store_frame(frames_t, frames, t, pos)
        if bound is None:
            bound = options.divergence_factor * (emax + 1.0)
        if emax > bound:
            diverged, diverged_at = True, t
            message = f"tracking error {emax:.3g} exceeds the divergence bound {bound:.3g} at t = {t:.6g} s"
        elif options.stop_ratio is not None and k > 0 and _total(e_l2, k) <= options.stop_ratio * _total(e_l2, 0):
            message = f"regulated: the error fell below {options.stop_ratio:g} times its initial value at t = {t:.6g} s"
            break
        vt = {f: line.actuator_state(f"Phi_{f}", t, D, K) for f in FIELDS}
        try:
            out = step(pos["u"], pos["z"], vt["u"], vt["z"], dhat, Ts, filter_state)
        except NumericalOverflow as exc:
            if not diverged:
                diverged, diverged_at, message = True, t, f"controller overflow at t = {t:.6g} s: {exc}"
            count = max(k, 1)  # this sample has no command: keep the record to the previous one
            break
        filter_state = out.filter_next  # the safe implementation's command filter, carried
        U["u"][k], U["z"][k] = out.U["u"], out.U["z"]
        tau_k = np.array([out.tau[f] for f in FIELDS])
        rec["tau"][k] = tau_k
        rec["V"][k] = [out.V[f] for f in FIELDS]
        norm_k = [out.normaliser[f] for f in FIELDS] if normalised else [1.0, 1.0]
        rec["normaliser"][k] = norm_k
        line.push({f"{kind}_{f}": getattr(out, kind)[f] for kind in ("U", "Phi") for f in FIELDS})
        if diag is not None:
            # after the push: the finer nodes in the last interval read the ramp towards Phi_k
            vt_d = {f: line.actuator_state(f"Phi_{f}", t, D, Kd) for f in FIELDS}
            _diagnose(diag, k, diag_ctrl, pos, vt_d, dhat, out, M0, M1)
        if monitor is not None:
            monitor(k, t, pos, vt, dhat.copy(), out)
        if adaptive:
            drive = np.full(2, tau_k.sum()) if shared else tau_k
            drive = drive / np.asarray(norm_k) if normalised else drive
            rec["dhat_dot"][k] = [float(estimate_rate(dhat[i], drive[i], ad.rho, dl.lower, dl.upper)) for i in range(2)]
        if k == n_steps or diverged:
            break  # the last command is issued (and recorded), not applied
        try:
            _advance(plant, line, t, t + Ts, D)
        except (FloatingPointError, ArithmeticError) as exc:
            diverged, diverged_at, message = True, t, f"plant integration failed after t = {t:.6g} s: {exc}"
            break
        if adaptive:
            dhat = np.array([estimate_step(dhat[i], drive[i], ad.rho, Ts, dl.lower, dl.upper) for i in range(2)])
        if progress is not None:
            progress(k + 1, n_steps)
    loop_time = time.perf_counter() - loop0

    if diverged and last is not None and (not frames_t or frames_t[-1] != last[0]):
        _store_frame(frames_t, frames, *last)  # the last finite state, for the snapshot at divergence
    cut = slice(0, count)
    result = SimulationResult(
        design_name=d.name,
        design_digest=d.digest(),
        options={**dataclasses.asdict(options), "adaptive": adaptive, "estimate": ad.estimate, "law": ad.law,
                 "functional": ad.functional, "scaling": ad.scaling, "implementation": d.control.implementation},
        delay_true=D, delay_lower=dl.lower, delay_upper=dl.upper,
        dhat_initial=float(options.dhat if options.dhat is not None else dl.initial_estimate),
        sample_time=Ts, t_end=t_end,
        s=s_grid(M), theta=theta_grid(N), formation=formation,
        t=rec["t"][cut], dhat=rec["dhat"][cut], dhat_dot=rec["dhat_dot"][cut], tau=rec["tau"][cut],
        V=rec["V"][cut], normaliser=rec["normaliser"][cut], weights=normalizer_weights(d).to_dict(),
        U={f: U[f][cut] for f in FIELDS}, U_applied={f: U_app[f][cut] for f in FIELDS},
        error_ring={f: e_ring[f][cut] for f in FIELDS}, error_mean={f: e_mean[f][cut] for f in FIELDS},
        error_l2={f: e_l2[f][cut] for f in FIELDS},
        error_max=rec["error_max"][cut], position_max=rec["position_max"][cut],
        t_frame=np.array(frames_t), frames={k: np.array(v).reshape(-1, M, N) for k, v in frames.items()},
        diverged=diverged, diverged_at=diverged_at, message=message,
        wall_time_s=time.perf_counter() - wall0, loop_time_s=loop_time,
        backend=options.backend, kernels=options.kernels, controller=kind,
        diagnostics=None if diag is None else {k: v[cut] for k, v in diag.items()},
    )
    return result


def _total(e_l2: dict, k: int) -> float:
    return math.hypot(e_l2["u"][k], e_l2["z"][k])


def _start(design: Design, nets: dict, r: float) -> dict:
    """The agents at t = 0: target + r (initial formation - target), field -> M x N
    (`model.agents.initial_positions` at r = 1)."""
    return {f: nets[f].formation + r * (p - nets[f].formation) for f, p in initial_positions(design).items()}


def initial_state(design: Design, options: SimulationOptions | None = None) -> tuple[dict, dict]:
    """The measured state at t = 0 of a run: positions of every agent (leader rings included)
    and the actuator state the line holds (before the first command).

    Parameters
    ----------
    design : Design
        The design.
    options : SimulationOptions, optional
        Its initial_scale and initial_line (and kernels) are read.

    Returns
    -------
    (dict, dict)
        field -> (M, N) positions, field -> (K, N) vartheta in angular modes.
    """
    options = options or SimulationOptions()
    d = prepare_design(design, options)
    g, K = d.grid, d.grid.actuator_nodes - 1
    nets = {net.name: net for net in field_networks(d)}
    held = _held_command(d, nets, options.kernels, float(options.initial_scale))
    hold = options.initial_line == "hold"
    pos, vt = {}, {}
    for fs in d.fields:
        p = _start(d, nets, float(options.initial_scale))[fs.name].astype(complex)
        p[0], p[-1] = nets[fs.name].leader0, nets[fs.name].leader1 + (held[f"U_{fs.name}"] if hold else 0.0)
        pos[fs.name] = p
        vt[fs.name] = np.tile(held[f"Phi_{fs.name}"] if hold else np.zeros(g.N, complex), (K, 1))
    return pos, vt


def _held_command(design: Design, nets: dict, kernels: str, r: float) -> dict:
    """The pre-switch content of the line: U = r (g_initial - g) at the leaders of ring M-1 (the
    command that kept the initial formation's leaders in place, scaled like the followers) and its
    modal form Phi = w_M DFT(U) (vartheta(1) = w_M U, `toolkit.control.fieldgraph.leader_values`);
    q_<field>: the safe command filter at rest on it (q1 = q2 = Phi of the computed modes)."""
    g, K = design.grid, design.grid.actuator_nodes - 1
    out = {}
    for fs in design.fields:
        net = nets[fs.name]
        U = net.physical(r * (fs.initial.profile("g", net.theta) - fs.target.profile("g", net.theta)))
        law = FieldLaw(fs, g.M, g.N, K, kernels, design.delay.lower, g.tolerance)
        out[f"U_{fs.name}"], out[f"Phi_{fs.name}"] = U, law.weights[-1] * to_angular_modes(U)
        out[f"q_{fs.name}"] = np.tile(out[f"Phi_{fs.name}"][law.used_modes], (STATES, 1))
    return out


def _store_frame(frames_t: list, frames: dict, t: float, pos: dict) -> None:
    frames_t.append(t)
    frames["x"].append(pos["u"].real.copy())
    frames["y"].append(pos["u"].imag.copy())
    frames["z"].append(pos["z"].real.copy())


def _advance(plant, line: DelayLine, ta: float, tb: float, D: float) -> None:
    """Advance the plant over [ta, tb], one exact piece per kink of the delayed hold."""
    cuts = line.breakpoints(ta, tb, D)
    for a, b in itertools.pairwise(cuts):
        inputs = {f: line.segment(f"U_{f}", a - D, b - D) for f in FIELDS}
        plant.advance(b - a, inputs)


def _diagnose(diag: dict, k: int, ctrl: Controller, pos: dict, vt: dict, dhat, out, M0, M1) -> None:
    """h, P1 and tau of both fields at t_k (Controller.evaluate_field), as norms (Parseval)."""
    for i, f in enumerate(FIELDS):
        r = ctrl.evaluate_field(f, pos[f], vt[f], float(dhat[i]))
        h = r.h
        two_pi = 2.0 * np.pi
        diag["h_norm2"][k, i] = two_pi * float(np.real(np.einsum("kn,kl,ln->", h.conj(), M0, h)))
        diag["h_weighted_norm2"][k, i] = two_pi * float(np.real(np.einsum("kn,kl,ln->", h.conj(), M1, h)))
        diag["h0_norm2"][k, i] = two_pi * float(np.sum(np.abs(h[0]) ** 2))
        diag["tau"][k, i] = r.tau
        scale = max(float(np.max(np.abs(r.P1))), 1e-300)
        diag["p1_forms"][k, i] = float(np.max(np.abs(r.P1 - r.P1_form_b))) / scale
        phi = out.Phi[f]
        diag["phi_check"][k, i] = float(np.max(np.abs(r.Phi - phi))) / max(float(np.max(np.abs(phi))), 1e-300)


def run_scenario(design: Design, options: SimulationOptions | None = None, compare: bool = True, progress=None):
    """The run and, for the L2 comparison figure, its companion with Dh fixed at the design's
    initial estimate and adaptation off.

    Parameters
    ----------
    design : Design
        The design.
    options : SimulationOptions, optional
        Options of the main run (the companion takes them with adapt off).
    compare : bool
        Run the companion.
    progress : callable, optional
        progress(k, n_steps) of the main run.

    Returns
    -------
    (SimulationResult, SimulationResult or None)
        The run and its companion.
    """
    options = options or SimulationOptions()
    main = simulate(design, options, progress=progress)
    companion = None
    if compare:
        comp_opts = options.replace(adapt=False, dhat=design.delay.initial_estimate, diagnostics=False)
        companion = simulate(design, comp_opts, progress=None)
    return main, companion
