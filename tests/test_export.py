"""The exported method-of-lines model (toolkit.sim.layout, mol, discrete, export; docs/export.md):
the layout's maps against a DFT written out, the ODE against (equ-disu) written out as a stencil,
the discrete model against the simulator's exact backend, the integrator against both, and the
saved files loaded in a fresh process that imports casadi and numpy only."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import re
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest
from click.testing import CliRunner
from support import design_path, load, on_grid

from toolkit.cli import main as cli
from toolkit.exceptions import SimulationError
from toolkit.model.agents import field_networks, initial_positions
from toolkit.model.loader import load_design
from toolkit.model.network import angular_eigenvalues, angular_modes
from toolkit.sim.delay import DelayLine, kink_fraction
from toolkit.sim.discrete import composed_discretisation, mol_discrete
from toolkit.sim.layout import EIGEN_CONDITION_LIMIT
from toolkit.sim.mol import SampleHold, mol_integrator, mol_layout, mol_model
from toolkit.sim.plant import ExactBackend

D, TS_ALIGNED, TS_KINKED = 0.5, 0.01, 0.03  # complex-spiral's delay: D/Ts = 50 and 16.67


def _small(M=11, N=8):
    return on_grid(load("complex-spiral"), M, N)


def _small_text(tmp_path, M=11, N=8):
    """complex-spiral's file on an M x N grid (its delay D = 0.5 s, Ts = 0.01 s)."""
    text = design_path("complex-spiral").read_text(encoding="utf-8")
    text = text.replace("M = 31", f"M = {M}").replace("N = 24", f"N = {N}")
    path = tmp_path / "small.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _random_positions(design, rng, scale=0.3):
    out = {}
    for net in field_networks(design):
        noise = rng.standard_normal((net.M, net.N))
        if net.complex_valued:
            noise = noise + 1j * rng.standard_normal((net.M, net.N))
        out[net.name] = net.formation + scale * noise
    return out


def _stencil(net, positions, U):
    """(equ-disu) written out on the M x N positions, ring M-1 at g + U: du/dt on rings 1..M-2."""
    p = np.array(positions, dtype=complex)
    p[0], p[-1] = net.leader0, net.leader1 + U
    lam, beta = net.params.lam, net.params.beta
    h, ht = 1.0 / (net.M - 1), 2 * np.pi / net.N
    c = p[1:-1]
    up, dn = p[2:], p[:-2]
    around = np.roll(c, -1, axis=1) - 2 * c + np.roll(c, 1, axis=1)
    return (up - 2 * c + dn) / h**2 + around / ht**2 + beta * (up - dn) / (2 * h) + lam * c


def _dft(values):
    """v_n, e(theta_j) = sum_n v_n exp(j n theta_j), theta_j = -pi + 2 pi j/N: the sum written out."""
    N = values.shape[-1]
    theta = -np.pi + 2 * np.pi * np.arange(N) / N
    return np.exp(-1j * np.outer(angular_modes(N), theta)) @ values.T / N  # (N modes, rings)


def _sine(net, v):
    """xi_l = 2 h sum_q sin(l pi q h) r^q v_q, r = sqrt(a/b) with a, b the chain's couplings
    1/h^2 +- beta/(2h) (equ-disu): the sums written out, (N modes, rings) -> (N modes, sine modes)."""
    h, beta = 1.0 / (net.M - 1), net.params.beta
    r = np.sqrt(complex(1 / h**2 + beta / (2 * h)) / complex(1 / h**2 - beta / (2 * h)))
    q = np.arange(1, net.M - 1)
    return 2 * h * v * r**q @ np.sin(np.pi * np.outer(q, q) * h).T


def _coefficients(net, values, coordinates):
    """The (N modes, inner) complex coefficients of per-ring values (rings 1..M-2) in modes or
    eigen coordinates, written out."""
    v = _dft(np.asarray(values))
    return _sine(net, v) if coordinates == "eigen" else v


def _state_of(lay, name, coeffs):
    """The field's share of x from (N modes, inner) coefficients, block by block (`state_blocks`)."""
    blocks = [b for b in lay.state_blocks if b.field == name]
    modes = list(angular_modes(lay.N))
    return np.concatenate([getattr(coeffs[modes.index(b.index)], "real" if b.part == "re" else "imag") for b in blocks])


# ------------------------------------------------------------------------------------ layout


@pytest.mark.parametrize("N", [8, 7])
@pytest.mark.parametrize("coordinates", ["modes", "agents", "eigen"])
def test_pack_and_unpack_are_inverses_and_the_blocks_say_what_they_hold(coordinates, N):
    d = _small(11, N)
    lay = mol_layout(d, coordinates)
    assert lay.size == 3 * lay.m * N and lay.input_size == 3 * N
    rng = np.random.default_rng(0)
    pos = _random_positions(d, rng)
    U = rng.standard_normal(lay.input_size)
    x = lay.pack(pos)
    back = lay.unpack(x, U)
    cmd = lay.unpack_input(U)
    assert np.allclose(lay.pack_input(cmd), U, rtol=0, atol=0)
    for net in field_networks(d):
        f = net.name
        assert np.max(np.abs(back[f][1:-1] - pos[f][1:-1])) <= 1e-14 * np.max(np.abs(pos[f]))
        assert np.array_equal(back[f][0], net.leader0) and np.allclose(back[f][-1], net.leader1 + cmd[f], rtol=0, atol=1e-15)
        assert np.isrealobj(back[f]) == (not net.complex_valued)
    y = rng.standard_normal(lay.size)
    assert np.max(np.abs(lay.pack(lay.unpack(y)) - y)) <= 1e-14 * np.max(np.abs(y))
    # every block, read against the positions directly (agents), a DFT written out (modes) or the
    # sine sums of its weighted rings after it (eigen)
    for b in lay.state_blocks:
        net = {n.name: n for n in field_networks(d)}[b.field]
        seg = x[b.offset : b.offset + b.length]
        assert b.inner == {"agents": "agent", "modes": "ring", "eigen": "sine"}[coordinates]
        if b.kind == "ring":
            want = pos[b.field][b.index]
        else:
            err = pos[b.field][1:-1] - net.formation[1:-1]
            want = _coefficients(net, err, coordinates)[list(angular_modes(N)).index(b.index)]
        want = want.real if b.part == "re" else want.imag
        assert np.max(np.abs(seg - want)) <= 1e-13, b
    assert sum(b.length for b in lay.state_blocks) == lay.size
    assert [b.offset for b in lay.state_blocks] == sorted(b.offset for b in lay.state_blocks)


# ------------------------------------------------------------------------------------ the ODE


def test_the_ode_is_the_stencil_in_both_coordinates_and_the_formation_is_its_steady_state():
    d = _small()
    rng = np.random.default_rng(1)
    pos = _random_positions(d, rng)
    nets = {n.name: n for n in field_networks(d)}
    cmd = {"u": rng.standard_normal(8) + 1j * rng.standard_normal(8), "z": rng.standard_normal(8)}
    for coordinates in ("agents", "modes", "eigen"):
        ode, lay = mol_model(d, coordinates)
        U = lay.pack_input(cmd)
        xdot = np.asarray(ode(lay.pack(pos), U)).ravel()
        for name in lay.fields:
            rate = _stencil(nets[name], pos[name], cmd[name])
            want = _rate_state(lay, nets[name], rate)
            got = xdot[lay.state_slice[name]]
            assert np.max(np.abs(got - want)) <= 1e-12 * np.max(np.abs(want)), (coordinates, name)
    ode, lay = mol_model(d, "agents")
    at_rest = np.asarray(ode(lay.pack({n: net.formation for n, net in nets.items()}), np.zeros(lay.input_size)))
    A, _, _ = lay.operator()
    scale = abs(A).max() * max(np.max(np.abs(net.formation)) for net in nets.values())
    assert np.max(np.abs(at_rest)) <= 1e-13 * scale


# ------------------------------------------------------------------------------------ discrete, integrator


def _rate_state(lay, net, rate):
    """A field's xdot from its rate on rings 1..M-2 (m x N), written out per coordinates."""
    if lay.coordinates == "agents":
        return lay.fields[net.name].to_real(rate).reshape(-1)
    return _state_of(lay, net.name, _coefficients(net, rate, lay.coordinates))


def test_the_eigen_ode_is_diagonal_with_the_chains_eigenvalues():
    """In eigen coordinates A couples a mode's re and im entries only, and its rates are the
    eigenvalues of the modes coordinates' chains A_n (numpy.linalg.eigvals)."""
    d = _small()
    _, lay = mol_model(d, "eigen")
    A, c, _ = lay.operator()
    assert not np.any(c)
    key = np.array([(b.field, b.index, i) for b in lay.state_blocks for i in range(b.length)], dtype=object)
    rows, cols = A.nonzero()
    assert all(tuple(key[r]) == tuple(key[k]) for r, k in zip(rows, cols))  # same field, n and l
    for net in field_networks(d):
        fl = lay.fields[net.name]
        for blk in (b for b in fl.blocks if b.part == "re"):
            sl, im = slice(blk.offset, blk.offset + blk.length), slice(blk.offset + blk.length, blk.offset + 2 * blk.length)
            got = A[sl, sl].diagonal() + (1j * A[im, sl].diagonal() if net.complex_valued else 0)
            want = np.linalg.eigvals(net.mode_matrices[list(angular_modes(net.N)).index(blk.index)])
            assert np.max(np.abs(np.sort_complex(got) - np.sort_complex(want))) <= 1e-11 * np.max(np.abs(want))


def test_the_fast_path_matrices_factor_through_mode_zero():
    """E_n = exp(-mu_n h) E_0 (A_n = A_0 - mu_n I): the discrete model stores E_0 once per field."""
    for net in field_networks(_small()):
        E, _, _ = net.mode_discretisation(0.03)
        mu = angular_eigenvalues(net.N)
        assert np.max(np.abs(E - np.exp(-mu * 0.03)[:, None, None] * E[0])) <= 1e-13 * np.max(np.abs(E))


def _exact_step(d, x_positions, knots, hold):
    """The exact backend from the given positions over one sample of pieces `hold.pieces`."""
    nets = field_networks(d)
    ex = ExactBackend(nets)
    for net in nets:
        ex.set_positions(net.name, x_positions[net.name][1:-1])
    for h, i0, i1 in hold.pieces:
        ex.advance(h, {f: (knots[i0][f], knots[i1][f]) for f in ("u", "z")})
    return {net.name: ex.positions(net.name) for net in nets}


@pytest.mark.parametrize("hold", ["foh", "zoh"])
@pytest.mark.parametrize("kink", [None, 0.3])
@pytest.mark.parametrize("coordinates", ["modes", "agents", "eigen"])
def test_discrete_and_integrator_agree_with_the_exact_backend(coordinates, kink, hold):
    d = _small()
    sh = SampleHold(TS_KINKED, hold, kink)
    lay = mol_layout(d, coordinates)
    rng = np.random.default_rng(2)
    pos = _random_positions(d, rng)
    knots = [{"u": rng.standard_normal(8) + 1j * rng.standard_normal(8), "z": rng.standard_normal(8)}
             for _ in sh.inputs]
    ref = lay.pack({f: np.vstack([p[:1], p, p[:1]]) for f, p in _exact_step(d, pos, knots, sh).items()})
    args = [lay.pack(pos), *[lay.pack_input(k) for k in knots]]
    F = mol_discrete(d, TS_KINKED, hold, coordinates, kink)
    assert F.name_in() == ["x", *sh.inputs]
    got = np.asarray(F(*args)).ravel()
    assert np.max(np.abs(got - ref)) <= 1e-12 * np.max(np.abs(ref))
    if hold == "foh":  # CVODES once per coordinates and piece count (the ZOH is the same code path)
        integ = mol_integrator(d, TS_KINKED, hold, coordinates, kink)
        got = np.asarray(integ(*args)).ravel()
        assert np.max(np.abs(got - ref)) <= 1e-9 * np.max(np.abs(ref))


@pytest.mark.parametrize("hold", ["foh", "zoh"])
@pytest.mark.parametrize("kink", [None, 0.3])
def test_the_eigen_and_modes_discrete_models_are_one_map(kink, hold):
    """x_next in eigen coordinates (diagonal steps) against the modes model (the chains' matrix
    exponentials), each state packed from the same positions: 1e-12 relative."""
    d = _small()
    lm, le = mol_layout(d, "modes"), mol_layout(d, "eigen")
    rng = np.random.default_rng(5)
    pos = _random_positions(d, rng)
    Us = [rng.standard_normal(lm.input_size) for _ in SampleHold(TS_KINKED, hold, kink).inputs]
    ym = np.asarray(mol_discrete(d, TS_KINKED, hold, "modes", kink)(lm.pack(pos), *Us)).ravel()
    ye = np.asarray(mol_discrete(d, TS_KINKED, hold, "eigen", kink)(le.pack(pos), *Us)).ravel()
    want = le.pack(lm.unpack(ym))
    assert np.max(np.abs(ye - want)) <= 1e-12 * np.max(np.abs(want))
    assert np.max(np.abs(lm.pack(le.unpack(ye)) - ym)) <= 1e-12 * np.max(np.abs(ym))


def _with_beta(design, beta):
    return design.replace(**{f.name: dataclasses.replace(f, target=dataclasses.replace(f.target, beta=beta))
                             for f in design.fields})


def test_eigen_coordinates_within_their_condition_limit_keep_1e_12_and_beyond_it_are_refused(tmp_path):
    """The ring transform's condition number is max/min |r^q| (its singular values, numerically);
    at beta = 13.9 on 11 rings it is just below EIGEN_CONDITION_LIMIT, and the round trip and the
    discrete step still agree with the modes coordinates to 1e-12; at 14.5 eigen is refused with
    one line naming --coordinates."""
    d = _with_beta(on_grid(load("paper"), 11, 8), 13.9)
    for net in field_networks(d):
        sv = np.linalg.svd(net.chain.eigen_transform, compute_uv=False)
        assert math.isclose(net.chain.eigen_condition, sv[0] / sv[-1], rel_tol=1e-9)
        assert 0.5 * EIGEN_CONDITION_LIMIT < net.chain.eigen_condition <= EIGEN_CONDITION_LIMIT
    lm, le = mol_layout(d, "modes"), mol_layout(d, "eigen")
    rng = np.random.default_rng(6)
    y = rng.standard_normal(lm.size)
    assert np.max(np.abs(lm.pack(le.unpack(le.pack(lm.unpack(y)))) - y)) <= 1e-12 * np.max(np.abs(y))
    Us = [rng.standard_normal(lm.input_size) for _ in range(2)]
    ym = np.asarray(mol_discrete(d, TS_ALIGNED, coordinates="modes")(y, *Us)).ravel()
    ye = np.asarray(mol_discrete(d, TS_ALIGNED, coordinates="eigen")(le.pack(lm.unpack(y)), *Us)).ravel()
    assert np.max(np.abs(lm.pack(le.unpack(ye)) - ym)) <= 1e-12 * np.max(np.abs(ym))
    with pytest.raises(SimulationError, match="coordinates") as err:
        mol_layout(_with_beta(d, 14.5), "eigen")
    assert err.value.key == "coordinates"
    path = _small_text(tmp_path).with_name("steep.toml")
    path.write_text(_small_text(tmp_path).read_text().replace('beta = "0.5-0.3j"', "beta = 14.5"))
    res = CliRunner().invoke(cli, ["export", str(path), "--out", str(tmp_path / "m"), "--coordinates", "eigen"])
    assert res.exit_code == 2 and res.output.startswith("error: --coordinates: eigen") and len(res.output.splitlines()) == 1
    assert not (tmp_path / "m").exists()


@pytest.mark.parametrize("name", ["paper", "complex-spiral", "lam14-delay1", "lam10-delay2"])
def test_the_shipped_designs_are_well_conditioned_in_eigen_coordinates(name):
    """On their own grids: max/min |r^q| within the limit, and positions -> eigen -> positions
    returns the modes state to 1e-13 (the initial formation, relative to its error)."""
    d = load(name)
    lm, le = mol_layout(d, "modes"), mol_layout(d, "eigen")
    assert all(fl.net.chain.eigen_condition <= EIGEN_CONDITION_LIMIT for fl in le.fields.values())
    pos = initial_positions(d)
    want = lm.pack(pos)
    assert np.max(np.abs(lm.pack(le.unpack(le.pack(pos))) - want)) <= 1e-13 * np.max(np.abs(want))


def test_a_sample_split_at_its_kink_is_the_two_pieces_composed():
    """composed_discretisation over (0.3 Ts, 0.7 Ts) equals the mode matrices' product written out."""
    net = field_networks(_small())[0]
    E, G = composed_discretisation(net, SampleHold(0.03, "foh", 0.3))
    E1, a0, a1 = net.mode_discretisation(0.009)
    E2, b0, b1 = net.mode_discretisation(0.021)
    n = 3
    assert np.allclose(E[n], E2[n] @ E1[n], rtol=1e-13, atol=0)
    for got, want in zip(G[:, n], (E2[n] @ a0[n], E2[n] @ a1[n] + b0[n], b1[n])):
        assert np.max(np.abs(got - want)) <= 1e-13 * np.max(np.abs(want))


def test_kink_fraction_is_where_the_delay_line_splits():
    assert kink_fraction(D, TS_ALIGNED) is None
    a = kink_fraction(D, TS_KINKED)
    assert math.isclose(a, D / TS_KINKED - math.floor(D / TS_KINKED), rel_tol=1e-12)
    line = DelayLine({"a": 1}, TS_KINKED, 40)
    for _ in range(30):
        line.push({"a": [0.0]})
    t = 20 * TS_KINKED
    cuts = line.breakpoints(t, t + TS_KINKED, D)
    assert len(cuts) == 3 and math.isclose((cuts[1] - t) / TS_KINKED, a, rel_tol=1e-9)


@pytest.mark.parametrize("hold", ["foh", "zoh"])
def test_the_knot_values_are_the_documented_blends_of_the_commands(hold):
    """docs/export.md's table: with D = (d + a) Ts, FOH U0 = a S_(k-d-1) + (1 - a) S_(k-d),
    Ukink = S_(k-d), U1 = a S_(k-d) + (1 - a) S_(k-d+1); ZOH U0 = S_(k-d-1), Ukink = S_(k-d):
    against the simulator's delay line (samples S_j = j^2 + 1, so that no two blends coincide)."""
    Ts, a = TS_KINKED, kink_fraction(D, TS_KINKED)
    d = math.floor(D / Ts)
    line = DelayLine({"a": 1}, Ts, 40, hold)
    for j in range(30):
        line.push({"a": [j * j + 1.0]})
    S = lambda j: j * j + 1.0
    k = 20
    t = k * Ts
    if hold == "foh":
        want = [a * S(k - d - 1) + (1 - a) * S(k - d), S(k - d), a * S(k - d) + (1 - a) * S(k - d + 1)]
        at = [t - D, t + a * Ts - D, t + Ts - D]
    else:  # the value on each piece, read inside it
        want, at = [S(k - d - 1), S(k - d)], [t + 0.5 * a * Ts - D, t + (a + 0.5 * (1 - a)) * Ts - D]
    got = [float(line.value("a", x)[0].real) for x in at]
    assert np.allclose(got, want, rtol=1e-12, atol=0), (got, want)


# ------------------------------------------------------------------------------------ the files, a fresh process

CHILD = r"""
import json, sys
import casadi as ca, numpy as np
out = sys.argv[1]
lay = json.load(open(out + "/layout.json"))
data = np.load(sys.argv[2])
fn = {k: ca.Function.load(out + "/" + k + ".casadi") for k in ("ode", "integrator", "discrete", "pack", "unpack")}
cmd = lambda k: np.concatenate([data["u" + k].real, data["u" + k].imag, data["z" + k]])  # README: the input
knots = [cmd(k) for k in lay["sample"]["inputs"]]
x0 = fn["pack"](data["px"], data["py"], data["pz"])
res = {"x0": x0, "xdot": fn["ode"](x0, knots[0])}
for k in ("discrete", "integrator"):
    res[k] = fn[k](x0, *knots)
    res[k + "_x"], res[k + "_y"], res[k + "_z"] = fn["unpack"](res[k], knots[-1])
assert not any(m.startswith("toolkit") for m in sys.modules), "the child imported the toolkit"
np.savez(sys.argv[3], **{k: np.asarray(v) for k, v in res.items()})
"""


@pytest.mark.parametrize("coordinates", ["modes", "agents", "eigen"])
@pytest.mark.parametrize("aligned", [True, False])
def test_saved_files_loaded_in_a_fresh_process_step_like_the_exact_backend(tmp_path, coordinates, aligned):
    """`formation export`, then a child process (casadi and numpy only) packs the initial formation,
    steps one sample with the held input of a command sequence S_j through the delay D, and unpacks:
    the exact backend, driven by the simulator's delay line over the same sample (split where the
    line says), agrees to 1e-12 (discrete) and 1e-9 (integrator), relative."""
    Ts = TS_ALIGNED if aligned else TS_KINKED
    design = _small_text(tmp_path)
    out = tmp_path / "model"
    args = [str(design), "--out", str(out), "--coordinates", coordinates, "--sample-time", str(Ts), "--delay", str(D)]
    res = CliRunner().invoke(cli, ["export", *args])
    assert res.exit_code == 0, res.output
    d = load_design(design)
    lay = json.loads((out / "layout.json").read_text())
    assert lay["design_digest"] == d.digest() and lay["coordinates"] == coordinates
    assert (lay["sample"]["kink"] is None) == aligned and lay["sample"]["inputs"][-1] == "U1"

    nets = field_networks(d)
    rng = np.random.default_rng(3)
    line = DelayLine({f: 8 for f in ("u", "z")}, Ts, 80)
    for _ in range(60):  # the command sequence S_0, S_1, ...
        line.push({"u": rng.standard_normal(8) + 1j * rng.standard_normal(8), "z": rng.standard_normal(8)})
    t = (math.floor(D / Ts) + 3) * Ts
    cuts = line.breakpoints(t, t + Ts, D)
    assert len(cuts) == (2 if aligned else 3)
    knots = {f: [line.value(f, c - D) for c in cuts] for f in ("u", "z")}
    init = initial_positions(d)
    ex = ExactBackend(nets)
    for net in nets:
        ex.set_positions(net.name, init[net.name][1:-1])
    for a, b in itertools.pairwise(cuts):
        ex.advance(b - a, {f: line.segment(f, a - D, b - D) for f in ("u", "z")})
    names = ["U0", "Ukink", "U1"] if not aligned else ["U0", "U1"]
    data = {"px": init["u"].real, "py": init["u"].imag, "pz": init["z"]}
    for f in ("u", "z"):
        data.update({f + nm: v.real if f == "z" else v for nm, v in zip(names, knots[f])})
    np.savez(tmp_path / "in.npz", **data)
    proc = subprocess.run([sys.executable, "-c", CHILD, str(out), str(tmp_path / "in.npz"), str(tmp_path / "out.npz")],
                          check=False, capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = np.load(tmp_path / "out.npz")

    lm = mol_layout(d, coordinates)
    ref_pos = {net.name: np.vstack([net.leader0, ex.positions(net.name), net.leader1]) for net in nets}
    ref = lm.pack(ref_pos)
    for kind, tol in (("discrete", 1e-12), ("integrator", 1e-9)):
        x1 = got[kind].ravel()
        assert np.max(np.abs(x1 - ref)) <= tol * np.max(np.abs(ref)), kind
        for f, p in (("u", got[kind + "_x"] + 1j * got[kind + "_y"]), ("z", got[kind + "_z"])):
            want = ref_pos[f][1:-1]
            assert np.max(np.abs(p[1:-1] - want)) <= tol * np.max(np.abs(want)), (kind, f)
            assert np.allclose(p[-1], {n.name: n for n in nets}[f].leader1 + knots[f][-1], rtol=0, atol=1e-14)
    assert np.max(np.abs(got["x0"].ravel() - lm.pack(init))) <= 1e-14 * max(1.0, np.max(np.abs(lm.pack(init))))
    rate = np.concatenate([_rate_state(lm, n, _stencil(n, init[n.name], knots[n.name][0])) for n in nets])
    assert np.max(np.abs(got["xdot"].ravel() - rate)) <= 1e-12 * np.max(np.abs(rate))


# ------------------------------------------------------------------------------------ CLI


def test_cli_bad_input_is_one_line_and_writes_nothing(tmp_path):
    design = _small_text(tmp_path)
    out = tmp_path / "model"
    for args, key in ((["--coordinates", "polar"], "--coordinates"), (["--hold", "cubic"], "--hold"),
                      (["--sample-time", "0"], "--sample-time"), (["--sample-time", "fast"], "--sample-time"),
                      (["--delay", "-1"], "--delay")):
        res = CliRunner().invoke(cli, ["export", str(design), "--out", str(out), *args])
        assert res.exit_code == 2, res.output
        lines = [ln for ln in res.output.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith(f"error: {key}:"), lines
        assert not out.exists()
    bad = tmp_path / "bad.toml"
    bad.write_text(design.read_text().replace("M = 11", "M = 3"))
    res = CliRunner().invoke(cli, ["export", str(bad), "--out", str(out)])
    assert res.exit_code == 2 and "grid.M" in res.output and len(res.output.strip().splitlines()) == 1
    (tmp_path / "file").write_text("")
    res = CliRunner().invoke(cli, ["export", str(design), "--out", str(tmp_path / "file" / "x")])
    assert res.exit_code == 2 and "--out" in res.output and len(res.output.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize("coordinates", ["agents", "eigen"])
def test_the_exported_c_computes_what_the_saved_functions_do(tmp_path, coordinates):
    """ode.c and discrete.c, compiled and loaded back: the saved Functions' results (the discrete
    model's C loops add in CasADi's order: the same bits with ISO C flags).  agents: the modes
    step between the angular transforms; eigen: the diagonal step."""
    from support import require_cc

    cc = require_cc()
    out = tmp_path / "model"
    res = CliRunner().invoke(cli, ["export", str(_small_text(tmp_path)), "--out", str(out), "--coordinates", coordinates])
    assert res.exit_code == 0, res.output
    rng = np.random.default_rng(4)
    for name in ("ode", "discrete"):
        lib = out / f"lib{name}.so"
        subprocess.run([*cc, "-std=c99", "-O3", "-shared", "-fPIC", str(out / f"{name}.c"), "-o", str(lib), "-lm"],
                       check=True, capture_output=True)
        ref, comp = ca.Function.load(str(out / f"{name}.casadi")), ca.external(name, str(lib))
        args = [rng.standard_normal(ref.nnz_in(i)) for i in range(ref.n_in())]
        a, b = np.asarray(ref(*args)).ravel(), np.asarray(comp(*args)).ravel()
        assert np.max(np.abs(a - b)) <= (0.0 if name == "discrete" else 1e-14 * np.max(np.abs(a))), name


def test_the_mpc_example_runs_and_regulates(root):
    """docs/examples/mpc_export.py (run as a user would): exit 0, the model predicts the plant
    (it checks 1e-8 itself) and the MPC takes the error below 1 % of its initial value."""
    proc = subprocess.run([sys.executable, str(root / "docs" / "examples" / "mpc_export.py")],
                          check=False, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    first, last = map(float, re.search(r"\|\|x\|\|: ([0-9.eE+-]+) -> ([0-9.eE+-]+)", proc.stdout).groups())
    assert last < 0.01 * first
