"""The smallness condition on rho that the normalised law brings into the proof (docs/adaptation.md
section 3): rho C L <~ kappa1 / (22 Dbar), Dbar = D_hi, evaluated with the gains layer's L1 and
C(L1), and with the network's L_net and C_net (docs/data/rate_constants.json), kappa1 at the gains
optimum.  Prints and writes docs/data/rho_needed.json.

    python docs/scripts/rho_needed.py
"""

from __future__ import annotations

import json
from pathlib import Path

from toolkit.model.loader import load_design
from toolkit.proof.normalizer import certified_optimum

ROOT = Path(__file__).resolve().parents[2]


def main() -> None:
    out = []
    for rb in json.loads((ROOT / "docs" / "data" / "rate_constants.json").read_text()):
        d = load_design(ROOT / "designs" / f"{rb['design']}.toml")
        kappa1 = certified_optimum(d).constants.kappa1
        dbar = d.delay.upper
        row = {"design": rb["design"], "kappa1": kappa1,
               "rho_L1": kappa1 / (22 * dbar * max(rb["C_L1"]) * rb["L1"]),
               "rho_net": kappa1 / (22 * dbar * max(rb["C_net"]) * rb["L1_net"]), "rho_design": d.adaptation.rho}
        out.append(row)
        print(row)
    (ROOT / "docs" / "data" / "rho_needed.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
