"""Why the normalised law fails on lam14-delay1 (docs/adaptation.md section 6): the stabilising
window of the estimate, from the exact spectrum of the sampled loop with Dh frozen, and the two
rates it imposes on any rate-bounded gradient update.

For D/K = q Ts (q integer) and Dh frozen, each angular mode of the sampled loop is linear
time-invariant in (follower errors, the last qK commands): e_{k+1} = E e_k + g0 U_{k-qK} +
g1 U_{k-qK+1} (the plant's exact FOH step, `ExactBackend.discretisation`), Phi_k = cg G1w . e_k
+ sum_j W[j] Phi_{k-q(K-j)} (the law's gains at Dh, `fixed_gains`), U = Phi / w_M.  sigma(Dh) =
max over the modes of ln(spectral radius)/Ts.  The window is the interval around D where
sigma < 0.  Budget: the error grows by exp(sigma(Dh0) D) before the first command acts; a sweep
from Dh0 to the window's edge at a rate r multiplies it by exp(int sigma dDh / r); staying below
a growth of 1e6 needs r >= r_min = int sigma dDh / (ln 1e6 - sigma(Dh0) D).  tau sees a change
of Dh only through the actuator line, one delay later: to stop inside a window of width w the
estimate must cross it slower than w / D.  Also measured along the normalised run: the mean
|Dh'| while Dh is inside the window and the share of samples on which Dh' points at D.

    python docs/scripts/frozen_window.py   -> docs/data/frozen_window.json
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from scipy.integrate import quad
from scipy.optimize import brentq

from toolkit.control.arrays import kernel_arrays_numpy
from toolkit.control.controller import Controller
from toolkit.control.law import fixed_gains
from toolkit.model.agents import field_networks
from toolkit.model.loader import load_design
from toolkit.sim.loop import simulate
from toolkit.sim.options import SimulationOptions
from toolkit.sim.plant import ExactBackend

ROOT = Path(__file__).resolve().parents[2]
DESIGNS = ("lam14-delay1", "lam12-delay05", "complex-spiral", "lam11-delay04-dhi", "lam12-delay03-dhi", "lam10-delay2")


class FrozenLoop:
    """The sampled loop with Dh frozen, per angular mode (module docstring)."""

    def __init__(self, design):
        self.K = design.grid.actuator_nodes - 1
        self.Ts, self.D = design.simulation.sample_time, design.delay.true
        q = self.D / self.K / self.Ts
        self.q = round(q)
        if abs(q - self.q) > 1e-9:
            raise ValueError(f"D/K = {self.D / self.K} is not a multiple of Ts = {self.Ts}")
        self.laws = Controller(design).laws
        plant = ExactBackend(field_networks(design))
        self.disc = {name: plant.discretisation(name, self.Ts) for name in self.laws}

    def _matrix(self, name, gains, col) -> np.ndarray:
        law = self.laws[name]
        E, g0, g1 = (x[int(law.used_modes[col])] for x in self.disc[name])
        m, H = law.M - 2, self.q * self.K
        A = np.zeros((m + H, m + H), dtype=complex)
        A[:m, :m] = E
        A[:m, m], A[:m, m + 1] = g0 / law.weights[-1], g1 / law.weights[-1]
        A[m : m + H - 1, m + 1 : m + H] = np.eye(H - 1)
        A[m + H - 1, :m] = gains["cg"][col] * gains["G1w"][1:-1]
        for j in range(self.K):
            A[m + H - 1, m + self.q * j] += gains["W"][j, col]
        return A

    def sigma(self, dhat: float) -> float:
        """max over fields and angular classes of ln(spectral radius)/Ts at Dh."""
        worst = -np.inf
        for name, law in self.laws.items():
            gains = fixed_gains(law, kernel_arrays_numpy(law, dhat), dhat)
            for col in law.class_modes:
                worst = max(worst, float(np.log(np.max(np.abs(np.linalg.eigvals(self._matrix(name, gains, col)))))))
        return worst / self.Ts


def analyse(name: str, points: int = 41) -> dict:
    d = load_design(ROOT / "designs" / f"{name}.toml")
    loop = FrozenLoop(d)
    dl = d.delay
    grid = np.linspace(dl.lower, dl.upper, points)
    sig = np.array([loop.sigma(float(x)) for x in grid])
    D, dh0 = dl.true, dl.initial_estimate
    out = {"design": name, "D": D, "dhat0": dh0, "grid": grid.tolist(), "sigma": sig.tolist(),
           "sigma_D": loop.sigma(D), "sigma_dhat0": loop.sigma(dh0)}
    if out["sigma_D"] >= 0:
        return out | {"window": None}
    left, right = grid[(grid < D) & (sig > 0)], grid[(grid > D) & (sig > 0)]
    lo = brentq(loop.sigma, left.max(), D, xtol=1e-6) if left.size else dl.lower
    hi = brentq(loop.sigma, D, right.min(), xtol=1e-6) if right.size else dl.upper
    edge = hi if dh0 > D else lo
    growth = abs(quad(lambda x: max(loop.sigma(x), 0.0), min(edge, dh0), max(edge, dh0), limit=20, epsabs=1e-3)[0])
    budget = math.log(1e6) - max(out["sigma_dhat0"], 0.0) * D
    out.update(window=[lo, hi], width=hi - lo, growth_integral=growth, r_min=growth / budget if budget > 0 else math.inf,
               w_over_D=(hi - lo) / D)
    res = simulate(d, SimulationOptions(law="normalized"))
    dh, rate = res.dhat[:, 0], res.dhat_dot[:, 0]
    inside = (dh >= lo) & (dh <= hi) & (rate != 0)
    moving = rate != 0
    out.update(run_diverged=res.diverged, run_diverged_at=res.diverged_at,
               mean_rate_inside=float(np.mean(np.abs(rate[inside]))) if inside.any() else None,
               towards_D=float(np.mean(np.sign(rate[moving]) == np.sign(D - dh[moving]))) if moving.any() else None,
               max_step=float(np.max(np.abs(np.diff(dh)))), crossings=int(np.sum(np.diff(((dh >= lo) & (dh <= hi)).astype(int)) == 1)))
    return out


def main() -> None:
    results = []
    for name in DESIGNS:
        r = analyse(name)
        results.append(r)
        show = {k: v for k, v in r.items() if k not in ("grid", "sigma")}
        print(json.dumps(show, default=float), flush=True)
    (ROOT / "docs" / "data" / "frozen_window.json").write_text(json.dumps(results, indent=1, default=float) + "\n")


if __name__ == "__main__":
    main()
