"""Both update laws on every shipped design: the table of docs/verification.md section 6.

For each design in designs/: `simulate` with law = "paper" and law = "normalized" (the design's
own start, t_end and Ts), and the empirical radius of `formation roa` at the design's own delay
(`empirical_roa(design, delays=1)`); for lam12-delay05 also the normalised law's variants
(functional "H2", scaling "V") of docs/adaptation.md.  Writes docs/data/laws.json and the
markdown table between the markers of docs/verification.md.  The law is implemented as printed
(`--implementation paper`, the default here: section 6 was measured so); `--implementation safe`
runs both laws through the safe command filter (the toolkit's default implementation) and writes
docs/data/laws_safe.json and the table of section 6.1 (the radii with --roa).

    python docs/scripts/laws_table.py [--designs a,b,...] [--no-roa] [--implementation paper|safe [--roa]]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from toolkit.model.loader import load_design
from toolkit.sim.loop import simulate
from toolkit.sim.options import SimulationOptions
from toolkit.sim.roa import empirical_roa

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "verification.md"
#: Per implementation: the data file and the markers of its table in docs/verification.md.
OUTPUTS = {
    "paper": (ROOT / "docs" / "data" / "laws.json",
              "<!-- laws-table: begin (docs/scripts/laws_table.py) -->", "<!-- laws-table: end -->"),
    "safe": (ROOT / "docs" / "data" / "laws_safe.json",
             "<!-- laws-safe-table: begin (docs/scripts/laws_table.py --implementation safe) -->",
             "<!-- laws-safe-table: end -->"),
}

def _design(path, implementation: str):
    d = load_design(path)
    return d.replace(control=dataclasses.replace(d.control, implementation=implementation))


def _run(args) -> dict:
    path, law, changes, implementation = args
    d = _design(path, implementation)
    if changes:
        d = d.replace(adaptation=dataclasses.replace(d.adaptation, **changes))
    res = simulate(d, SimulationOptions(law=law))
    s = res.to_dict()
    e = res.error_total
    below = np.flatnonzero(e <= 1e-3 * e[0])
    peak = max(float(np.max(np.abs(res.U[f]))) for f in ("u", "z"))
    return {"design": d.name, "law": law, "variant": changes or None, "D": s["D_true"], "dhat_initial": s["dhat_initial"],
            "diverged": s["diverged"], "diverged_at": s["diverged_at"], "error_ratio": s["error_ratio"],
            "dhat_final": s["dhat_final"], "t_1e-3": float(res.t[below[0]]) if below.size else None,
            "peak_command": peak, "t_end": s["t_last"], "V_initial": s["V_initial"], "V_final": s["V_final"],
            "dhat_dot_max": s["dhat_dot_max"], "dhat_min": s["dhat_min"], "dhat_max": s["dhat_max"],
            "wall_s": s["wall_time_s"]}


def _fmt(x, digits=2):
    return "-" if x is None else f"{x:.{digits}g}" if abs(x) < 1e4 or digits < 2 else f"{x:.{digits}e}"


def _table(doc: dict) -> str:
    head = ("| design (D, Dh(0)) | law | diverged at | error ratio at t_end | Dh(t_end) | t to 1e-3 [s] | peak command "
            "| empirical radius at D |\n|---|---|---|---|---|---|---|---|\n")
    rows = []
    for r in doc["runs"]:
        name = r["design"] + (" " + ", ".join(f"{k} = {v}" for k, v in r["variant"].items()) if r["variant"] else "")
        roa = doc["radius"].get(r["design"], {}).get(r["law"]) if not r["variant"] else None
        radius = "-" if roa is None or roa["radius"] is None else (
            f">= {roa['radius']:.3g} (capped)" if roa["capped"] else f"{roa['radius']:.3g}" if roa["radius"] > 0 else "< 0.01")
        rows.append(
            f"| {name} ({_fmt(r['D'], 3)}, {_fmt(r['dhat_initial'], 3)}) | {r['law']} "
            f"| {_fmt(r['diverged_at'], 3) + ' s' if r['diverged'] else 'no'} "
            f"| {'-' if r['diverged'] else _fmt(r['error_ratio'])} | {_fmt(r['dhat_final'], 3)} "
            f"| {_fmt(r['t_1e-3'], 3)} | {_fmt(r['peak_command'])} | {radius} |"
        )
    return head + "\n".join(rows) + "\n"


def _merge(new: dict, data: Path) -> dict:
    """new merged into the recorded data (docs/data/laws.json or laws_safe.json; runs by design,
    law and variant; radii by design), written back."""
    old = json.loads(data.read_text()) if data.exists() else {"runs": [], "radius": {}, "wall_s": 0.0}
    key = lambda r: (r["design"], r["law"], json.dumps(r["variant"]))
    done = {key(r) for r in new["runs"]}
    runs = [r for r in old["runs"] if key(r) not in done] + new["runs"]
    doc = {"runs": sorted(runs, key=lambda r: (r["design"], r["variant"] is not None, json.dumps(r["variant"]), r["law"])),
           "radius": old["radius"] | new["radius"], "wall_s": old["wall_s"] + new["wall_s"]}
    data.write_text(json.dumps(doc, indent=1) + "\n")
    return doc


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--designs", default=None)
    ap.add_argument("--no-roa", action="store_true")
    ap.add_argument("--roa-only", action="store_true", help="with --designs: only the radii again")
    ap.add_argument("--implementation", choices=sorted(OUTPUTS), default="paper")
    ap.add_argument("--roa", action="store_true", help="with --implementation safe: the radii too")
    args = ap.parse_args()
    impl = args.implementation
    data, begin, end = OUTPUTS[impl]
    no_roa = args.no_roa or (impl == "safe" and not args.roa)
    paths = sorted((ROOT / "designs").glob("*.toml"))
    if args.designs:
        paths = [p for p in paths if p.stem in args.designs.split(",")]
    t0 = time.perf_counter()
    tasks = [(str(p), law, None, impl) for p in paths for law in ("paper", "normalized")]
    if any(p.stem == "lam12-delay05" for p in paths) and impl == "paper":
        tasks += [(str(ROOT / "designs" / "lam12-delay05.toml"), "normalized", c, impl)
                  for c in ({"functional": "H2"}, {"scaling": "V"})]
    with ProcessPoolExecutor(2) as pool:
        runs = list(pool.map(_run, tasks)) if not args.roa_only else []
    if runs:
        _merge({"runs": runs, "radius": {}, "wall_s": time.perf_counter() - t0}, data)
    radius = {}
    if not no_roa:
        for p in paths:
            rep = empirical_roa(_design(p, impl), delays=1).to_dict()
            radius[rep["design"]] = {law: {k: e[k] for k in ("radius", "capped", "delay", "omega0", "log10_omega0_over_M1")}
                                     for law, e in rep["empirical"].items()}
            radius[rep["design"]]["known_delay"] = rep["delays"][0]
            print(rep["design"], {k: v for k, v in radius[rep["design"]].items()}, flush=True)
            _merge({"runs": [], "radius": {rep["design"]: radius[rep["design"]]}, "wall_s": 0.0}, data)
    doc = _merge({"runs": [], "radius": {}, "wall_s": 0.0}, data)
    text = DOC.read_text()
    block = f"{begin}\n{_table(doc)}{end}"
    DOC.write_text(re.sub(re.escape(begin) + ".*?" + re.escape(end), lambda _: block, text, flags=re.DOTALL)
                   if begin in text else text + "\n" + block + "\n")
    print(_table(doc))


if __name__ == "__main__":
    main()
