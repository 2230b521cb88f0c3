"""The table of docs/certification.md "The shipped designs": one row per design of a batch's
index.json and its certificates (`formation certify designs/ --out reports`).

    python docs/scripts/certify_table.py reports
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def _yes(x) -> str:
    return "yes" if x else "**no**"


def main(out: Path) -> None:
    index = json.loads((out / "index.json").read_text())
    print("| design | verdict | double precision | loop defined on [D_lo, D_hi] | known-delay r (where defined) "
          "| adaptive run to t_end | empirical radius |")
    print("|---|---|---|---|---|---|---|")
    for row in index["designs"]:
        if not row["certificate"]:
            print(f"| {row['name']} | {row['verdict']} | {'; '.join(row['reasons'])} | | | | |")
            continue
        c = json.loads((out / row["certificate"]).read_text())
        rows = c["sampled_loop"].get("known_delay", [])
        radii = [r["spectral_radius"] for r in rows if r.get("admissible")]
        defined = f"{_yes(len(radii) == len(rows))} ({len(radii)} of {len(rows)} delays)"
        rr = f"{min(radii):.4f} to {max(radii):.4f}" + ("" if max(radii) < 1 else " (**> 1**)") if radii else "-"
        sims = c["simulations"]
        ad = sims.get(sims.get("verdict_run", ""), {})
        run = f"**diverged** at {ad['diverged_at']:.3g} s" if ad.get("diverged") else f"error ratio {ad['error_ratio']:.2g}"
        roa = c["roa"].get("radius")
        radius = "-" if roa is None else (f"{roa:.3g}" if roa >= 1 else f"**{roa:.3g}**")
        print(f"| {row['name']} | {row['verdict']} | {_yes(c['conditioning']['passed'])} | {defined} | {rr} | {run} "
              f"| {radius} |")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "reports"))
