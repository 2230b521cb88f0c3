"""A linear MPC on the exported discrete model: where the agent network meets the CasADi world.

    python docs/examples/mpc_export.py [--design designs/complex-spiral.toml] [--steps 40] [--horizon 6]

1. formation-toolkit exports the design's network, on a coarse 11 x 8 grid, with the sample time
   Ts = 0.05 s (`toolkit.export_model`, what `formation export` writes).
2. From there on only CasADi and numpy, as for a user without the toolkit: `discrete.casadi` is the
   MPC's prediction model inside `casadi.Opti`, `integrator.casadi` (CVODES) is the plant, and
   `layout.json` gives the initial state (the design's initial formation: the paper's scenario
   switches to the target formation at t = 0, which is x = 0 in modes coordinates).
3. The command reaches the leaders after the delay D = d Ts (d = 10 here, taken as known): at
   sample k the MPC predicts the state d - 1 samples ahead through the commands already issued (a
   predictor, the discrete model applied to the held input), then plans H commands from there.
   With the first-order hold the plant's step k is x_{k+1} = F(x_k, S_{k-d}, S_{k-d+1}).

The script checks what it shows: the model's one-step prediction is the plant's to 1e-8 (relative
to the largest state of the run), and the error after the run is below its initial value (exit 1
otherwise).  With the defaults the formation change is over in about 2.5 s: ||x|| 19.9 -> 0.05.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parents[2]


def export(design_path: Path, out: Path, Ts: float) -> None:
    """Step 1: the toolkit writes the model files (the only use of the toolkit here)."""
    import toolkit

    d = toolkit.load_design(design_path)
    d = d.replace(grid=dataclasses.replace(d.grid, M=11, N=8, actuator_nodes=11))
    toolkit.export_model(d, out, coordinates="modes", sample_time=Ts, delay=d.delay.true)


def mpc(F: ca.Function, nx: int, nu: int, H: int, u_max: float, r: float) -> ca.Function:
    """The MPC as a Function (x_hat, S_prev) -> S_0: min sum ||x_i||^2 + r ||S_i||^2 over the
    horizon, the states predicted by the discrete model (condensed: the commands are the only
    unknowns), |S| <= u_max.  A QP; IPOPT solves it here."""
    opti = ca.Opti()
    S = opti.variable(nu, H)
    x_hat, s_prev = opti.parameter(nx), opti.parameter(nu)
    x, cost = x_hat, 0
    for i in range(H):
        x = F(x, s_prev if i == 0 else S[:, i - 1], S[:, i])
        cost += ca.sumsqr(x) + r * ca.sumsqr(S[:, i])
    opti.subject_to(opti.bounded(-u_max, ca.vec(S), u_max))
    opti.minimize(cost)
    qp = {"hessian_constant": "yes", "jac_c_constant": "yes", "jac_d_constant": "yes"}  # IPOPT: it is a QP
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", **qp})
    return opti.to_function("mpc", [x_hat, s_prev], [S[:, 0]], ["x_hat", "S_prev"], ["S0"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--design", type=Path, default=ROOT / "designs" / "complex-spiral.toml")
    ap.add_argument("--steps", type=int, default=40, help="MPC samples after the delay has passed")
    ap.add_argument("--horizon", type=int, default=6)
    args = ap.parse_args(argv)
    Ts = 0.05
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        export(args.design, out, Ts)
        # ---- from here on: CasADi and numpy only
        layout = json.loads((out / "layout.json").read_text())
        F = ca.Function.load(str(out / "discrete.casadi"))
        plant = ca.Function.load(str(out / "integrator.casadi"))
    nx, nu = layout["state_size"], layout["input_size"]
    d = round(layout["sample"]["delay"] / Ts)
    assert layout["sample"]["kink"] is None, "D/Ts is a whole number here"
    ctrl = mpc(F, nx, nu, args.horizon, u_max=2.0, r=1e-3)

    x = np.array(layout["initial_state"])
    S = [np.zeros(nu) for _ in range(d)]  # S_{-d} .. S_{-1}: nothing commanded before t = 0
    err0, gap, scale = float(np.linalg.norm(x)), 0.0, float(np.max(np.abs(x)))
    t0 = time.perf_counter()
    for k in range(d + args.steps):
        # the predictor: d - 1 steps through the commands already issued
        x_hat = x
        for j in range(d - 1):
            x_hat = np.asarray(F(x_hat, S[-d + j], S[-d + j + 1])).ravel()
        S.append(np.asarray(ctrl(x_hat, S[-1])).ravel())
        # the plant (CVODES) and the model's prediction of the same step
        x_next = np.asarray(plant(x, S[-d - 1], S[-d])).ravel()
        model = np.asarray(F(x, S[-d - 1], S[-d])).ravel()
        gap, scale = max(gap, float(np.max(np.abs(model - x_next)))), max(scale, float(np.max(np.abs(x_next))))
        x = x_next
        print(f"t = {(k + 1) * Ts:5.2f} s  ||x|| = {np.linalg.norm(x):9.4f}  max|S_k| = {np.max(np.abs(S[-1])):.3f}")
    err = float(np.linalg.norm(x))
    print(f"{d + args.steps} samples in {time.perf_counter() - t0:.1f} s; ||x||: {err0:.4f} -> {err:.4f}; "
          f"model vs plant over one sample: {gap / scale:.1e} relative (to max |x| of the run)")
    ok = gap <= 1e-8 * scale and err < err0
    if not ok:
        print("FAILED: the model does not predict the plant, or the MPC did not reduce the error", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
