"""The three mutants of issue 19 ("Done when"), each applied to a copy of the package and run
against the tests that must kill it.

    python benchmarks/named_mutants.py [--keep]

* halved-step: the update law's step is Ts rho Proj{tau} / 2 (toolkit/control/update.py);
* no-projection: the update law without its projection, Dh' = rho tau (toolkit/control/update.py;
  the clip alone still keeps Dh inside the bounds);
* inflated-148x: L1, R1 and R2 each 148 times too large (toolkit/proof/norms.py).

Each mutant is a textual replacement that must match the source exactly once, in a copy of the
repository's package, tests and data (run from there and first on PYTHONPATH, so that it, not
the editable install, is imported); the named tests run with -x.  A
mutant is killed when pytest fails.  Prints one line per mutant and exits 1 if one survives.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LOG148 = repr(math.log(148.0))

MUTANTS = [
    (
        "halved-step",
        "toolkit/control/update.py",
        "    step = estimate_rate(dhat, drive, rho, lower, upper) * sample_time\n",
        "    step = 0.5 * estimate_rate(dhat, drive, rho, lower, upper) * sample_time\n",
        ["tests/test_update_step.py"],
    ),
    (
        "no-projection",
        "toolkit/control/update.py",
        "    return rho * projection(dhat, drive, lower, upper)\n",
        "    return rho * drive\n",
        ["tests/test_update_step.py"],
    ),
    (
        "inflated-148x",
        "toolkit/proof/norms.py",
        '    return {"R1": r1, "R2": r2, "L1": max(0.0, p1, p2), "P1": p1, "P2": p2}\n',
        f'    return {{"R1": r1 + {LOG148}, "R2": r2 + {LOG148}, "L1": max(0.0, p1, p2) + {LOG148}, "P1": p1, "P2": p2}}\n',
        ["tests/test_norms.py"],
    ),
]


def run(name: str, path: str, old: str, new: str, tests: list[str], keep: bool) -> bool:
    """Apply one mutant in a copy of toolkit/ and run its tests; True when they fail (killed)."""
    work = Path(tempfile.mkdtemp(prefix=f"mutant-{name}-"))
    try:
        skip = shutil.ignore_patterns("__pycache__")
        for d in ("toolkit", "tests", "designs", "docs"):
            shutil.copytree(ROOT / d, work / d, ignore=skip)
        for f in ("pyproject.toml", "README.md"):
            shutil.copy(ROOT / f, work / f)
        target = work / path
        text = target.read_text(encoding="utf-8")
        if text.count(old) != 1:
            raise SystemExit(f"{name}: the mutated line is not in {path} exactly once; update this script")
        target.write_text(text.replace(old, new), encoding="utf-8")
        env = {**os.environ, "PYTHONPATH": f"{work}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
        check = subprocess.run(
            [sys.executable, "-c", "import toolkit, sys; print(toolkit.__file__)"],
            env=env, capture_output=True, text=True, check=True, cwd=work,
        )
        if not check.stdout.strip().startswith(str(work)):
            raise SystemExit(f"{name}: the copy is not the one imported ({check.stdout.strip()})")
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
            env=env, capture_output=True, text=True, check=False, cwd=work,
        )
        killed = proc.returncode == 1
        failed = [ln for ln in proc.stdout.splitlines() if ln.startswith("FAILED")]
        verdict = "killed" if killed else f"SURVIVED (pytest exit {proc.returncode})"
        print(f"{name:14s} {verdict:9s} {time.perf_counter() - t0:6.1f} s  {failed[0] if failed else ''}")
        return killed
    finally:
        if not keep:
            shutil.rmtree(work, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", action="store_true", help="keep the mutated copies (printed paths)")
    args = ap.parse_args()
    results = [run(*m, keep=args.keep) for m in MUTANTS]
    return 0 if all(results) else 1


if __name__ == "__main__":
    sys.exit(main())
