"""Write the tables of docs/robustness.md from the certificate (every number computed, none typed).

    OPENBLAS_NUM_THREADS=1 python scripts/robustness_tables.py [--only NAME[,NAME]] [--check]

Each table sits in docs/robustness.md between `<!-- table:NAME -->` and `<!-- /table:NAME -->`
and is replaced in place.  About ten minutes on the 2-core machine; `--only designs` redoes one.
The filter variants compared in `variants` are built here from their formulas (the chosen one is
checked against toolkit.control.command_filter); everything else is the toolkit's public API.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import math
import re
import sys
import time
from pathlib import Path

import numpy as np
import scipy.linalg as sla

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from toolkit.analysis.certificate import excited_modes, sampled_loop_certificate
from toolkit.analysis.loopmodel import CommandFilterModel, DesignLoops
from toolkit.analysis.margins import mode_margins
from toolkit.analysis.robustness import robustness_map
from toolkit.control.command_filter import ALIGNMENT_WIDTH, filter_matrices
from toolkit.model.design import GridSpec
from toolkit.model.loader import load_design
from toolkit.sim.loop import simulate
from toolkit.sim.options import SimulationOptions

DOC = ROOT / "docs" / "robustness.md"
#: The designs table holds every file of designs/ (the first four are the studies' designs; the last
#: three came with the normalised update law: docs/verification.md section 6).
SHIPPED = ("lam12-delay05", "lam10-delay2", "complex-spiral", "lam14-delay1", "paper",
           "lam12-delay05-ts009", "lam11-delay04-dhi", "lam12-delay03-dhi")
SAFE_FOR = ("lam12-delay05", "lam10-delay2", "complex-spiral")
#: p = D/(K Ts) of the scans: 1 to 3 in steps of 0.1 (the weak spot is just above 1), then up to 20
SCAN = tuple(np.round(np.concatenate([np.arange(1.0, 3.0001, 0.1), [1.02, 1.05, 20 / 7, 3.5, 5, 7.3, 10, 15, 20]]), 6))
SCAN = tuple(sorted(set(SCAN)))


def design(name: str):
    return load_design(ROOT / "designs" / f"{name}.toml")


def f(x, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}f}"


# ---------------------------------------------------------------------------- filter variants


def _zoh_lowpass(x: float) -> tuple[np.ndarray, np.ndarray]:
    """(Ad, Bd) of (w/(s + w))^2 for a ZOH input, x = w Ts, by expm (independent of the closed form)."""
    Ac = np.array([[-1.0, 0.0], [1.0, -1.0]]) * x
    Z = np.zeros((3, 3))
    Z[:2, :2], Z[:2, 2] = Ac, [x, 0.0]
    E = sla.expm(Z)
    return E[:2, :2], E[:2, 2:]


def variant_filter(kind: str, dhat: float, Ts: float, K: int, kappa: float = 0.5, gamma: float = ALIGNMENT_WIDTH):
    """switch: the prototype's, no feedthrough (c_k = q2_k), off exactly at p = 1; plain: the
    feedthrough form (c_k = q2_{k+1}) always on; blend: the feedthrough form with the bandwidth
    boost kappa K/Dh (1 + gamma/|p - 1|) (the toolkit's at gamma = ALIGNMENT_WIDTH)."""
    p = dhat / (K * Ts)
    if kind == "switch":
        if abs(p - 1) < 1e-9:
            return None
        Ad, Bd = _zoh_lowpass(kappa / p)
        return CommandFilterModel(Ad, Bd, np.array([[0.0, 1.0]]), 0.0)
    if kind == "plain":
        x = kappa / p
    else:
        x = math.inf if p == 1 else kappa / p * (1 + gamma / abs(p - 1))
    if x > 745:  # exp(-x) underflows: the identity, as the toolkit's
        return CommandFilterModel(np.zeros((2, 2)), np.ones((2, 1)), np.zeros((1, 2)), 1.0)
    Ad, Bd = _zoh_lowpass(x)
    return CommandFilterModel(Ad, Bd, Ad[1:2, :].copy(), float(Bd[1, 0]))


def _rate(d, loops, Ts, filt=None, dhat=None, impl="safe") -> float:
    return sampled_loop_certificate(d, dhat=dhat, sample_time=Ts, implementation=impl, loops=loops, rtol=1e-6,
                                    command_filter=filt).decay_rate


# ---------------------------------------------------------------------------- tables


def table_designs() -> str:
    rows = [("| design | Ts (own) | D/(K Ts) | paper: rate at own Ts | safe: rate at own Ts | sampling verdict (safe) | "
             "paper / safe at D/(2K) | paper / safe at D/Ts = 1000/7 | paper / safe at D/(10K) | worst at D/(10K), safe | "
             "r error |"),
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in SHIPPED:
        d = design(name)
        D, K, Ts = d.delay.true, d.grid.actuator_nodes - 1, d.simulation.sample_time
        loops = DesignLoops(d)
        def cert(ts, impl, d=d, loops=loops):
            return sampled_loop_certificate(d, sample_time=ts, implementation=impl, loops=loops)

        own = {i: cert(Ts, i) for i in ("paper", "safe")}
        cells = []
        for ts in (D / (2 * K), 0.007 * D / 1.0, D / (10 * K)):
            if ts > d.delay.lower or D / K < ts:
                cells.append("n/a")
                continue
            cells.append(f"{f(cert(ts, 'paper').decay_rate, 2)} / {f(cert(ts, 'safe').decay_rate, 2)}")
        w = cert(D / (10 * K), "safe")
        verdict = ("stable" if own["safe"].stable else "unstable") if own["safe"].resolved else "not resolved"
        rows.append(f"| {name} | {Ts:g} | {D / (K * Ts):.3g} | {f(own['paper'].decay_rate)} | {f(own['safe'].decay_rate)} | "
                    f"{verdict} | {' | '.join(cells)} | {w.worst[0]}, n = {w.worst[1]} | {own['safe'].radius_error:.1e} |")
    return "\n".join(rows)


def table_mechanism() -> str:
    rows = [("| design | 2 pi/h = 2 pi K/D [rad/s] | dominant eigenvalue at D/(10K), paper: rate [1/s], frequency [rad/s] | "
             "open-loop growth of u, n = 0 [1/s] | sum_k \\|W_k\\| of u, n = 0 | attenuation the filter gives there, "
             "(kappa/2 pi)^2 |"),
            "|---|---|---|---|---|---|"]
    for name in SHIPPED[:4]:
        d = design(name)
        D, K = d.delay.true, d.grid.actuator_nodes - 1
        loops = DesignLoops(d)
        c = sampled_loop_certificate(d, sample_time=D / (10 * K), implementation="paper", loops=loops)
        fl = loops.field("u", D)
        a = float(np.max(np.real(fl.sine[0] - fl.mu(0))))
        W = float(np.sum(np.abs(fl.history(0))))
        rows.append(f"| {name} | {2 * math.pi * K / D:.1f} | {f(c.decay_rate)}, {f(c.frequency, 1)} | {f(a)} | {W:.1f} | "
                    f"1/{1 / (d.control.kappa / (2 * math.pi)) ** 2:.0f} |")
    return "\n".join(rows)


VARIANTS = {"paper": None, "switch (prototype)": ("switch", {}), "always on (gamma = 0)": ("plain", {}),
            "gamma = 0.01": ("blend", {"gamma": 0.01}), f"gamma = {ALIGNMENT_WIDTH} (chosen)": ("blend", {}),
            "gamma = 0.1": ("blend", {"gamma": 0.1})}


def table_variants() -> str:
    names = SAFE_FOR + ("lam14-delay1",)
    head = ["| variant | continuous in Dh, Ts | at alignment |"] + [f" {n}: min rate (at p), rate at p = 1, at Dh = 1.005 D |" for n in names]
    rows = ["".join(head), "|---|---|---|" + "---|" * len(names)]
    # the chosen variant is the toolkit's filter
    for p in (0.5, 1.0, 1.3, 4.0):
        got, ref = variant_filter("blend", p * 0.5, 0.01, 50), CommandFilterModel(*filter_matrices(p * 0.5, 0.01, 50, 0.5))
        assert np.allclose(got.Af, ref.Af, atol=1e-14) and np.allclose(got.Cf, ref.Cf, atol=1e-14)
    for label, spec in VARIANTS.items():
        cells = []
        for name in names:
            d = design(name)
            D, K = d.delay.true, d.grid.actuator_nodes - 1
            loops = DesignLoops(d)
            def filt(dh, ts, spec=spec, K=K):
                return None if spec is None else variant_filter(spec[0], dh, ts, K, **spec[1])

            impl = "paper" if spec is None else "safe"
            rates = [_rate(d, loops, D / (K * p), filt(D, D / (K * p)), impl=impl) for p in SCAN]
            i = int(np.argmin(rates))
            mis = _rate(d, loops, D / K, filt(1.005 * D, D / K), dhat=1.005 * D, impl=impl)
            unstable = sum(r <= 0 for r in rates)
            cells.append(f" {f(rates[i], 2)} (p = {SCAN[i]:.3g}){', ' + str(unstable) + ' unstable' if unstable else ''}, "
                         f"{f(rates[0], 2)}, {f(mis, 2)} |")
        cont = "yes" if spec is None or spec[0] != "switch" else "no (jump at p = 1)"
        at1 = "the paper's law" if spec is None or spec[0] in ("switch", "blend") else "a filter"
        rows.append(f"| {label} | {cont} | {at1} |" + "".join(cells))
    return "\n".join(rows) + f"\n\n{len(SCAN)} sample times: p = D/(K Ts) in {{{', '.join(f'{p:.3g}' for p in SCAN)}}}."


def table_kappa() -> str:
    rows = ["| kappa | " + " | ".join(f"{n}: min rate over the scan (at p)" for n in SAFE_FOR) + " |",
            "|---|" + "---|" * len(SAFE_FOR)]
    for kappa in (0.25, 0.35, 0.5, 0.75, 1.0):
        cells = []
        for name in SAFE_FOR:
            d = design(name)
            D, K = d.delay.true, d.grid.actuator_nodes - 1
            loops = DesignLoops(d)
            rates = [_rate(d, loops, D / (K * p), CommandFilterModel(*filter_matrices(D, D / (K * p), K, kappa))) for p in SCAN]
            i = int(np.argmin(rates))
            cells.append(f"{f(rates[i], 2)} (p = {SCAN[i]:.3g})")
        rows.append(f"| {kappa} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def table_maps() -> str:
    d = design("lam12-delay05")
    K = d.grid.actuator_nodes - 1
    rows = ["| Ts | law | stable points | seconds | true D stabilised by Dh = 0.325, 0.5, 0.775, 1.0 |", "|---|---|---|---|---|"]
    for Ts in (d.delay.lower / K, d.simulation.sample_time):
        for impl in ("paper", "safe"):
            spans = []
            m = robustness_map(d, points=21, sample_time=Ts, implementation=impl)
            for dh in (0.325, 0.5, 0.775, 1.0):
                m1 = robustness_map(d, delays=m.delays, estimates=[dh], sample_time=Ts, implementation=impl, dhat=dh)
                spans.append(", ".join(f"[{lo:.3f}, {hi:.3f}]" for lo, hi in m1.stable_delays) or "none")
            ok = int(np.isfinite(m.spectral_radius).sum())
            rows.append(f"| {Ts:g} | {impl} | {int(m.stable.sum())} / {ok} | {m.seconds:.1f} | {'; '.join(spans)} |")
    return "\n".join(rows)


def table_margins() -> str:
    rows = [("| design | law | worst mode | gain margins (lower, upper) | phase margin [deg] | disk alpha | loop-delay "
             "margin [samples] | true-delay margin [samples] |"), "|---|---|---|---|---|---|---|---|"]
    for name in SHIPPED[:4]:
        d = design(name)
        for impl in ("paper", "safe"):
            c = sampled_loop_certificate(d, implementation=impl, fields=("u",))
            m = mode_margins(d, "u", c.worst[1], implementation=impl)
            rows.append(f"| {name} | {impl} (Ts = D/K) | u, n = {m.mode} | {f(m.gain_margin_lower)}, {f(m.gain_margin_upper)} | "
                        f"{f(m.phase_margin, 1)} | {f(m.disk_margin)} | {f(m.loop_delay_margin, 2)} | +{m.delay_margin_samples} |")
    return "\n".join(rows)


def table_nodes() -> str:
    base = design("lam12-delay05")
    rows = ["| K (lam-12 on 21 x 8) | kappa K/D [rad/s] | safe: rate at D/K, D/(2K), Ts = 3.5 ms, 1 ms | paper: the same |",
            "|---|---|---|---|"]
    for K in (10, 25, 50):
        d = base.replace(grid=GridSpec(21, 8, 1e-12, K + 1))
        loops = DesignLoops(d)
        out = {}
        for impl in ("safe", "paper"):
            out[impl] = ", ".join(f(_rate(d, loops, ts, impl=impl), 2) for ts in (0.5 / K, 0.25 / K, 0.0035, 0.001))
        rows.append(f"| {K} | {0.5 * K / 0.5:.0f} | {out['safe']} | {out['paper']} |")
    return "\n".join(rows)


RATE_CASES = [  # design, Ts, Dh, implementation, t_end, fit window (late, above the round-off floor)
    ("lam12-delay05", 0.01, 0.5, "paper", 3.0, (1.5, 3.0)),
    ("lam12-delay05", 0.01, 0.45, "paper", 6.0, (3.0, 6.0)),
    ("lam12-delay05", 0.005, 0.5, "paper", 8.0, (4.0, 8.0)),
    ("lam10-delay2", 0.04, 2.0, "paper", 5.0, (3.0, 5.0)),
    ("lam12-delay05", 0.005, 0.5, "safe", 4.5, (1.5, 4.5)),
    ("complex-spiral", 0.005, 0.5, "safe", 4.5, (1.5, 4.5)),
]


def table_rates() -> str:
    rows = [("| design | Ts | Dh | law | r (excited modes) | rate, certificate [1/s] | rate, simulated L2 [1/s] | "
             "difference | window [s] |"), "|---|---|---|---|---|---|---|---|---|"]
    for name, Ts, dh, impl, t_end, (t0, t1) in RATE_CASES:
        d = design(name)
        c = sampled_loop_certificate(d, dhat=dh, sample_time=Ts, implementation=impl, all_modes=True, rtol=1e-9)
        r = c.radius_over(excited_modes(d))  # the classes the start excites
        res = simulate(d, SimulationOptions(adapt=False, dhat=dh, sample_time=Ts, t_end=t_end, compiled=False,
                                            output_interval=t_end, divergence_factor=1e30, implementation=impl))
        t, e = res.t, res.error_total
        ok = (t >= t0) & (t <= t1) & (e > 1e-12 * e[0])
        sim = -float(np.polyfit(t[ok], np.log(e[ok]), 1)[0])
        pred = -math.log(r) / Ts
        rows.append(f"| {name} | {Ts:g} | {dh:g} | {impl} | {r:.8f} | {pred:.3f} | {sim:.3f} | "
                    f"{100 * abs(sim - pred) / abs(pred):.1f} % | {t0:g}-{t1:g} |")
    return "\n".join(rows)


def _windows(d, impl: str, loops, points: int = 61, steps: int = 30) -> list[tuple[float, float]]:
    """The fixed estimates Dh in [D_lo, D_hi] whose loop at the true delay and the design's own Ts is
    stable: the stable runs of a grid of `points`, each end bisected `steps` times on the sign of
    the certificate's decay rate."""
    rate = lambda x: sampled_loop_certificate(d, dhat=float(x), implementation=impl, loops=loops).decay_rate
    grid = np.linspace(d.delay.lower, d.delay.upper, points)
    ok = [rate(x) > 0 for x in grid]
    out = []
    for i in range(points):
        if ok[i] and (i == 0 or not ok[i - 1]):
            j = i
            while j + 1 < points and ok[j + 1]:
                j += 1
            ends = []
            for inside, outside in ((grid[i], grid[i - 1] if i else None), (grid[j], grid[j + 1] if j + 1 < points else None)):
                if outside is None:
                    ends.append(inside)
                    continue
                a, b = inside, outside
                for _ in range(steps):
                    m = 0.5 * (a + b)
                    a, b = (m, b) if rate(m) > 0 else (a, m)
                ends.append(a)
            out.append((min(ends), max(ends)))
    return out


def table_windows() -> str:
    """The stabilising window in Dh of each sound design at its true delay and own Ts, both
    implementations: where an adaptive estimate must end up (docs/verification.md section 6.1)."""
    rows = [("| design | D | Dh(0) | stabilising Dh, paper | stabilising Dh, safe | rate at Dh(0), paper / safe [1/s] |"),
            "|---|---|---|---|---|---|"]
    for name in (n for n in SHIPPED if n != "paper"):
        d = design(name)
        loops = DesignLoops(d)
        spans = {impl: "; ".join(f"[{lo:.3f}, {hi:.3f}]" for lo, hi in _windows(d, impl, loops)) or "none"
                 for impl in ("paper", "safe")}
        dh0 = d.delay.initial_estimate
        r0 = [sampled_loop_certificate(d, dhat=dh0, implementation=i, loops=loops).decay_rate for i in ("paper", "safe")]
        rows.append(f"| {name} | {d.delay.true:g} | {dh0:g} | {spans['paper']} | {spans['safe']} | "
                    f"{f(r0[0], 2)} / {f(r0[1], 2)} |")
    return "\n".join(rows)


TABLES = {"rates": table_rates, "designs": table_designs, "mechanism": table_mechanism, "variants": table_variants, "kappa": table_kappa,
          "maps": table_maps, "margins": table_margins, "nodes": table_nodes, "windows": table_windows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=None)
    args = ap.parse_args()
    text = DOC.read_text(encoding="utf-8")
    for name in (args.only.split(",") if args.only else TABLES):
        t0 = time.perf_counter()
        table = TABLES[name]()
        pattern = re.compile(rf"(<!-- table:{name} -->\n)(.*?\n)?(<!-- /table:{name} -->)", re.DOTALL)
        if not pattern.search(text):
            raise SystemExit(f"docs/robustness.md has no table:{name} markers")
        text = pattern.sub(lambda m, table=table: m.group(1) + table + "\n" + m.group(3), text)
        DOC.write_text(text, encoding="utf-8")
        print(f"table {name}: {time.perf_counter() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()
