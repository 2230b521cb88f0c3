"""The constants of the rate bound |Dh'| <= rho C per design (docs/adaptation.md section 2):
b1, b2 (the gains optimum), L1 (gains layer) and the network's L_net, C(Dh) with L1 and with
L_net, the exact C_net(Dh), on a grid of Dh; and, from a normalised run of each design, the
largest |Dh'| and |tau|/V met.  Writes docs/data/rate_constants.json.

    python docs/scripts/rate_constants.py [--points 5]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from toolkit.model.loader import load_design
from toolkit.proof.ratebound import rate_bound
from toolkit.sim.loop import simulate
from toolkit.sim.options import SimulationOptions

ROOT = Path(__file__).resolve().parents[2]
DESIGNS = ("lam10-delay2", "lam14-delay1", "complex-spiral", "lam12-delay05", "lam11-delay04-dhi", "lam12-delay03-dhi")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=5)
    args = ap.parse_args()
    out = []
    for name in DESIGNS:
        d = load_design(ROOT / "designs" / f"{name}.toml")
        rb = rate_bound(d, args.points).to_dict()
        res = simulate(d, SimulationOptions(law="normalized", output_interval=d.simulation.t_end))
        V, tau = res.V.sum(axis=1), np.abs(res.tau.sum(axis=1))
        ok = np.isfinite(V) & (V > 0)
        rb.update(run_max_rate=float(np.max(np.abs(res.dhat_dot[:, 0]))), run_max_tau_over_V=float(np.max(tau[ok] / V[ok])),
                  C_L1_net_over_C_net=[a / b for a, b in zip(rb["C_L1_net"], rb["C_net"])])
        out.append(rb)
        print(json.dumps({k: v for k, v in rb.items() if k != "dhat"}, default=float), flush=True)
    (ROOT / "docs" / "data" / "rate_constants.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
