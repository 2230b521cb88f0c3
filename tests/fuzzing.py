"""Random design files for the fuzz tests (tests/test_fuzz.py): trees of the schema's keys with
random types and values (huge, tiny, negative, non-finite, strings, dates, lists, nested tables),
missing and extra keys, written as TOML text.

Most examples start from a small valid design (`BASE`: 11 x 8 agents, 0.1 s of simulated time) and
change a few keys, so that many stay valid and the commands run them cheaply; the rest are broken
in every way the generator knows.  `cheap(doc)` says whether a document is small enough to run
the expensive commands in full."""

from __future__ import annotations

import datetime
import json
import math

from hypothesis import strategies as st

#: A valid, cheap design: lam' = 13.9 (one unstable mode), D = 0.2 = 20 Ts, K = 20 (aligned).
BASE = {
    "name": "fuzz",
    "delay": {"true": 0.2, "lower": 0.1, "upper": 0.4, "initial_estimate": 0.3},
    "adaptation": {"rho": 0.05, "estimate": "shared"},
    "u": {"lam": 14, "beta": 0.5, "f": {"1": 1}, "g": {"1": 1},
          "initial": {"lam": 10, "beta": 0, "f": {"1": -1, "-2": 1}, "g": {"1": 1, "-2": -1}}},
    "z": {"lam": 12, "beta": 0.5, "f": {}, "g": {"0": 1.3},
          "initial": {"lam": 10, "beta": 0, "f": {"0": -1.9}, "g": {"0": 1.9}}},
    "grid": {"M": 11, "N": 8, "tolerance": 1e-12, "actuator_nodes": 21},
    "simulation": {"t_end": 0.1, "sample_time": 0.01},
}

_WEIRD_FLOATS = [0.0, -0.0, 5e-324, 1e-300, 1e-9, -1.0, 1e9, 1e300, 1.7976931348623157e308, 2.0**53,
                 math.inf, -math.inf, math.nan]
_WEIRD_INTS = [0, -1, 1, 2, 3, 4, 5, 2**31, 2**53, 10**6, 10**9, 2**63 - 1, -(2**63), 10**30]
_WEIRD_STRINGS = ["", " ", "1", "-1", "1+2j", "j", "2j", "nan", "inf", "1e400", "shared", "separate", "x" * 40,
                  "1-0.5j", "(1+2j)", "1+-j", "+3", "0x10", "1_0"]

floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(_WEIRD_FLOATS))
ints = st.one_of(st.integers(-10, 60), st.sampled_from(_WEIRD_INTS), st.integers(-(2**70), 2**70))
strings = st.one_of(st.sampled_from(_WEIRD_STRINGS), st.text(max_size=10))
dates = st.one_of(st.dates(), st.times(), st.datetimes())
keys = st.one_of(st.sampled_from(["M", "N", "lam", "x", "0", "-1", "1", "initial", "true", ""]), st.text(max_size=6))
scalars = st.one_of(floats, ints, strings, st.booleans(), dates)
anything = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                         st.dictionaries(keys, inner, max_size=3)), max_leaves=4)


def _fourier(real: bool):
    modes = st.integers(-3, 3).map(str) | st.sampled_from(["+1", "1.0", "a", "99", "-99", " 1"])
    value = st.floats(-3, 3) | st.sampled_from(["1+0.5j", "0.5-1j", "j"]) if not real else st.floats(-3, 3)
    return st.dictionaries(modes, value, max_size=3)


def _either(narrow, wide):
    """Mostly a sound value, sometimes one of the right type far outside the sound range."""
    return st.one_of(narrow, narrow, wide)


#: Values of the right type for each key (dotted path; the fields share theirs): a plausible size
#: mostly, sometimes extreme (huge, tiny, near the bounds of the validation).
_PLAUSIBLE = {
    "name": st.text(min_size=1, max_size=8),
    "delay.true": _either(st.floats(0.05, 0.6), st.floats(1e-6, 1e6)),
    "delay.lower": _either(st.floats(0.01, 0.3), st.floats(1e-300, 1e3)),
    "delay.upper": _either(st.floats(0.1, 1.0), st.floats(0.1, 1e300)),
    "delay.initial_estimate": _either(st.floats(0.05, 0.6), st.floats(1e-6, 1e6)),
    "adaptation.rho": _either(st.floats(0.0, 1.0), st.sampled_from([5e-324, 1e-300, 1e-12, 1 - 1e-16])),
    "adaptation.estimate": st.sampled_from(["shared", "separate", "both"]),
    "adaptation.law": st.sampled_from(["normalized", "paper", "printed", ""]),
    "adaptation.functional": st.sampled_from(["L2", "H2", "H1"]),
    "adaptation.scaling": st.sampled_from(["V/Dh", "V", "Dh"]),
    "control.implementation": st.sampled_from(["safe", "paper", "fast"]),
    "control.kappa": _either(st.floats(0.05, 2.0), st.floats(1e-300, 1e300) | st.sampled_from([0.0, -1.0, math.inf])),
    "lam": _either(st.floats(-30, 45) | st.sampled_from(["14+1j", "10-2j"]),
                   st.floats(-1e7, 1e7) | st.sampled_from(["14+1e6j", "1e5-3j", "-1e6+1e6j"])),
    "beta": _either(st.floats(-3, 3), st.floats(-1e3, 1e3) | st.sampled_from(["1+1j", "0.5j"])),
    "grid.M": _either(st.integers(3, 16), st.sampled_from([2**20, 10**6, 10**9, 2**63 - 1])),
    "grid.N": _either(st.integers(2, 10), st.sampled_from([2**20, 10**6, 10**9, 2**63 - 1])),
    "grid.actuator_nodes": _either(st.integers(2, 30), st.sampled_from([10**6, 10**12, 2**63 - 1])),
    "grid.tolerance": _either(st.floats(1e-14, 1e-2), st.sampled_from([5e-324, 1e-300, 1e-3])),
    "simulation.t_end": _either(st.floats(0.005, 0.3), st.floats(0.3, 1e12)),
    "simulation.sample_time": _either(st.floats(0.002, 0.05), st.floats(1e-300, 1e-3)),
    "conditions.L1": _either(st.floats(0.5, 1e6), st.floats(5e-324, 1e308)),
    "conditions.R1": _either(st.floats(0.5, 1e6), st.floats(5e-324, 1e308)),
    "conditions.R2": _either(st.floats(0.5, 1e6), st.floats(5e-324, 1e308)),
}


def _plausible(path: str):
    leaf = path.rsplit(".", 1)[-1]
    if leaf in ("f", "g"):
        return _fourier(path.startswith("z"))
    if leaf in ("lam", "beta"):
        return _PLAUSIBLE[leaf]
    return _PLAUSIBLE.get(path, anything)


def _paths(node: dict, prefix: str = "") -> list[str]:
    out = []
    for k, v in node.items():
        path = f"{prefix}.{k}" if prefix else k
        out.append(path)
        if isinstance(v, dict) and not path.endswith((".f", ".g")):
            out += _paths(v, path)
    return out


#: Every key of BASE, tables included, and where the optional ones go.
PATHS = _paths(BASE) + ["conditions", "conditions.L1", "conditions.R2", "adaptation.law", "adaptation.functional",
                        "adaptation.scaling", "control", "control.implementation", "control.kappa"]


@st.composite
def _mutated(draw, mutations: int) -> dict:
    """BASE with `mutations` keys removed, replaced (by a plausible value or anything) or added."""
    doc = json.loads(json.dumps(BASE))
    for _ in range(mutations):
        path = draw(st.sampled_from(PATHS))
        *parents, leaf = path.split(".")
        node = doc
        for k in parents:
            if not isinstance(node.get(k), dict):
                node[k] = {}
            node = node[k]
        action = draw(st.sampled_from(["plausible", "plausible", "plausible", "anything", "delete", "extra"]))
        if action == "delete":
            node.pop(leaf, None)
        elif action == "extra":
            target = node.get(leaf) if isinstance(node.get(leaf), dict) else node
            target[draw(keys)] = draw(anything)
        elif action == "anything":
            node[leaf] = draw(anything)
        else:
            node[leaf] = draw(_plausible(path))
    return doc


#: A design document: BASE with 0-4 changes, or any table at all (339 of the loader test's 3000
#: texts load: 11 %, a quarter of the texts being arbitrary text).
documents = st.one_of(
    st.integers(0, 4).flatmap(_mutated), st.integers(0, 4).flatmap(_mutated), st.integers(0, 4).flatmap(_mutated),
    st.dictionaries(keys, anything, max_size=4),
)
#: For the commands: BASE with 1 or 2 changes half of the time (15-40 % valid: 22 of check's 150,
#: 12 of simulate's 30 ran).
command_documents = st.one_of(st.integers(1, 2).flatmap(_mutated), documents)


def toml_string(s: str) -> str:
    """A TOML basic string: quotation mark, backslash and the control characters escaped."""
    out = []
    for ch in s:
        code = ord(ch)
        if ch in '"\\':
            out.append("\\" + ch)
        elif code < 0x20 or code == 0x7F:
            out.append(f"\\u{code:04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def toml_value(v) -> str:
    """A TOML literal for a value the generator makes."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return toml_string(v)
    if isinstance(v, (datetime.date, datetime.time)):
        return v.isoformat()
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{toml_string(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def toml_text(doc: dict) -> str:
    """The document as TOML: one `"key" = value` line per top-level key (tables inline)."""
    return "".join(f"{toml_string(k)} = {toml_value(v)}\n" for k, v in doc.items())


#: TOML text: mostly documents, sometimes arbitrary text (malformed TOML).
texts = st.one_of(documents.map(toml_text), documents.map(toml_text), documents.map(toml_text), st.text(max_size=40))


def cheap(doc: dict) -> bool:
    """Small enough to simulate or generate in well under a second (11 x 8 agents or fewer, a few
    dozen samples); the fuzz tests run the others against a tiny memory limit (refused cheaply)."""
    try:
        g, s = doc["grid"], doc["simulation"]
        M, N, K = int(g["M"]), int(g["N"]), int(g.get("actuator_nodes", g["M"]))
        return M * N <= 120 and K <= 30 and float(s["t_end"]) / float(s["sample_time"]) <= 60
    except (KeyError, TypeError, ValueError, OverflowError, ZeroDivisionError):
        return True  # it does not load: the command stops at the loader
