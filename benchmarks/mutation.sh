#!/usr/bin/env bash
# Mutation testing of the update law and projection (toolkit/control/update.py), the norms
# (toolkit/proof/norms.py) and the Lyapunov chain (toolkit/proof/lyapunov.py), with mutmut
# (configured in pyproject.toml, [tool.mutmut]); then the three named mutants of issue 19.
#
#   bash benchmarks/mutation.sh [--max-children N] [MUTANT_NAME ...]
#
# Too slow for CI (about 2100 mutants; docs/testing.md has the last run's numbers and its
# survivors).  mutmut keeps its state in mutants/ and resumes an interrupted run; delete
# mutants/ for a fresh one.  Prints the kill rate per module at the end.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -f .venv/bin/activate ]; then . .venv/bin/activate; fi
export MPLBACKEND=Agg
export FORMATION_CACHE="${FORMATION_CACHE:-$PWD/.cache/formation}"
unset CI  # a mutant's test run is not a CI run
children=2
if [ "${1:-}" = "--max-children" ]; then children="$2"; shift 2; fi
mutmut run --max-children "$children" "$@" || true
mutmut results --all true > mutants/results.txt
python - <<'PY'
import collections, re
count = collections.defaultdict(collections.Counter)
for line in open("mutants/results.txt"):
    m = re.match(r"\s*(toolkit\.[\w.]+?)\.x.*__mutmut_\d+: (.+)", line)
    if m:
        count[m.group(1)][m.group(2).strip()] += 1
for module, c in sorted(count.items()):
    checked = sum(v for k, v in c.items() if k != "not checked")
    rate = c["killed"] / checked if checked else float("nan")
    print(f"{module:28s} {checked:5d} checked  {c['killed']:5d} killed  {rate:6.1%}  {dict(c)}")
PY
python benchmarks/named_mutants.py
