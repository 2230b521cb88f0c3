"""`export_model(design, out_dir)`: the method-of-lines model as files other CasADi tools load
(`formation export`, docs/export.md).

The directory receives ode.casadi, integrator.casadi, discrete.casadi and pack.casadi /
unpack.casadi (`Function.save`: `casadi.Function.load` reads them back, no toolkit needed),
layout.json (the state and input blocks, units, the held input, the design's digest), ode.c / ode.h
(`Function.generate` of the right-hand side, for users who integrate in C), discrete.c /
discrete.h (the discrete model, its products as the code generator's C loops) and a README on how
to load and call them.  Everything is written into a staging directory beside it and swapped into
place whole (toolkit.io.output_directory, the directory locked meanwhile): an interrupted or failed
export leaves the previous export, or nothing, never a mix; a directory that holds other files (no
layout.json) is refused rather than replaced.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import jinja2

from ..codegen.key import toolkit_version
from ..exceptions import SimulationError
from ..io import output_directory
from ..model.agents import initial_positions
from ..model.design import Design
from .delay import kink_fraction
from .discrete import mol_discrete
from .mol import INTEGRATOR_OPTIONS, SampleHold, layout_functions, mol_integrator, mol_model, with_c_loops

__all__ = ["FORMAT", "LAYOUT", "ExportResult", "export_model"]

FORMAT = 1
LAYOUT = "layout.json"
TEMPLATES = Path(__file__).parent / "templates" / "export"

_UNITS = {
    "L": "the design's unit of length: that of the leaders' positions f and g",
    "t": "s",
    "x": "L",
    "U": "L",
    "xdot": "L/s",
}
_STATE = {
    "agents": "positions of the follower rings 1..M-2: ring by ring, a block per part (u: re = x, im = y; "
              "z: re = z), each of the N agents j = 0..N-1 at theta_j = -pi + 2 pi j/N",
    "modes": "angular Fourier coefficients v_n of the error e = u - ubar about the target formation "
             "(e(theta_j) = sum_n v_n exp(j n theta_j)): mode by mode, a block per part (re, im), each of "
             "the m = M-2 follower rings; u keeps every n in numpy FFT order, z (real, v_-n = conj v_n) "
             "n = 0..floor(N/2) without the zero imaginary parts of n = 0 and n = -N/2",
    "eigen": "coefficients of the network's exact modes: the blocks of the modes coordinates (field, part, "
             "angular mode n, in the same order), each holding the sine coefficients xi_l = 2 h sum_q "
             "sin(l pi q h) r^q v_q of the weighted error r^q v_q over the follower rings q = 1..M-2, sine "
             "modes l = 1..M-2 (h = 1/(M-1), r = sqrt(a/b) (principal root) of the chain, a = 1/h^2 + "
             "beta/(2h), b = 1/h^2 - beta/(2h); "
             "inverse v_q = r^-q sum_l sin(l pi q h) xi_l); xi' = (sigma_l - mu_n) xi + b_l r^(M-1) U_n with "
             "nu = b r, sigma_l = lam - 2/h^2 + 2 nu cos(l pi h), mu_n = (2 - 2 cos(n h_theta))/h_theta^2 "
             "(h_theta = 2 pi/N), b_l = 2 h nu sin(l pi (1 - h))",
}
_INPUT = ("the command at the leaders of ring M-1 as the plant receives it (after the delay; the ring's "
          "position is g + U), per agent: [Re U_u (N), Im U_u (N), U_z (N)]")


@dataclass(frozen=True)
class ExportResult:
    """What `export_model` wrote."""

    out_dir: Path
    coordinates: str
    state_size: int
    input_size: int
    sample: dict
    files: dict = field(default_factory=dict)  # name -> bytes
    seconds: float = 0.0

    def to_dict(self) -> dict:
        """Plain-data form.

        Returns
        -------
        dict
            out_dir, coordinates, state_size, input_size, sample, files, seconds.
        """
        return {"out_dir": str(self.out_dir), "coordinates": self.coordinates, "state_size": self.state_size,
                "input_size": self.input_size, "sample": self.sample, "files": self.files, "seconds": self.seconds}


def _io(fn: ca.Function) -> dict:
    return {
        "inputs": [{"name": fn.name_in(i), "shape": list(fn.size_in(i))} for i in range(fn.n_in())],
        "outputs": [{"name": fn.name_out(i), "shape": list(fn.size_out(i))} for i in range(fn.n_out())],
    }


def export_model(design: Design, out_dir, coordinates: str = "modes", sample_time: float | None = None,
                 hold: str = "foh", delay: float | None = None, lock: bool = True) -> ExportResult:
    """Write the model's CasADi files, layout.json, the C of the ODE and a README into out_dir.

    Parameters
    ----------
    design : Design
        The design.
    out_dir : str or Path
        The directory (created if missing; an earlier export there is replaced whole; a directory
        holding other files is refused with `OutputError`).
    coordinates : {"modes", "agents", "eigen"}
        The state's coordinates (toolkit.sim.layout).
    sample_time : float, optional
        Ts [s] of the integrator and the discrete model (default: the design's simulation.sample_time).
    hold : {"foh", "zoh"}
        The held input of one sample.
    delay : float, optional
        The plant's input delay D [s]: when D/Ts is not a whole number, each sample is split at the
        delayed hold's kink a = frac(D/Ts) (inputs U0, Ukink, U1).  None: one piece.
    lock : bool
        Hold out_dir's lock while writing (toolkit.io.exclusive_lock): a second export into it
        meanwhile refuses.

    Returns
    -------
    ExportResult
        The files and their sizes.
    """
    t0 = time.perf_counter()
    Ts = design.simulation.sample_time if sample_time is None else sample_time
    if delay is not None and not (math.isfinite(delay) and delay > 0):
        raise SimulationError("delay", f"must be a positive number, got {delay}")
    kink = None if delay is None else kink_fraction(delay, Ts) if Ts > 0 else None
    sh = SampleHold(Ts, hold, kink)  # validates Ts and hold
    ode, layout = mol_model(design, coordinates)
    pack, unpack = layout_functions(layout)
    functions = {
        "ode": ode,
        "integrator": mol_integrator(design, Ts, hold, coordinates, kink),
        "discrete": mol_discrete(design, Ts, hold, coordinates, kink),
        "pack": pack,
        "unpack": unpack,
    }
    out = Path(out_dir)
    with output_directory(out, key="--out", marker=LAYOUT, lock=lock) as staged:
        tmp = staged.path
        for name, fn in functions.items():
            fn.save(str(tmp / f"{name}.casadi"))
        for name, fn in (("ode", ode), ("discrete", with_c_loops(functions["discrete"]))):
            cg = ca.CodeGenerator(f"{name}.c", {"with_header": True})
            cg.add(fn)
            cg.generate(str(tmp) + os.sep)
        doc = {
            "format": FORMAT,
            "design": design.name,
            "design_digest": design.digest(),
            "toolkit_version": toolkit_version(),
            "casadi_version": ca.__version__,
            **layout.to_dict(),
            "state": _STATE[coordinates],
            "input": _INPUT,
            "units": _UNITS,
            "sample": {**sh.to_dict(), "delay": delay},
            "integrator_options": {"plugin": "cvodes", **INTEGRATOR_OPTIONS, "max_num_steps": 1_000_000},
            "functions": {name: {"file": f"{name}.casadi", **_io(fn)} for name, fn in functions.items()},
            # where the paper's scenario starts: the network steady state of the initial parameters
            "initial_state": layout.pack(initial_positions(design)).tolist(),
        }
        (tmp / LAYOUT).write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
        env = jinja2.Environment(loader=jinja2.FileSystemLoader(TEMPLATES), keep_trailing_newline=True,
                                 undefined=jinja2.StrictUndefined)
        readme = env.get_template("README.md.j2").render(doc=doc, layout=layout, sample=sh, functions=functions)
        (tmp / "README.md").write_text(readme, encoding="utf-8")
        files = {p.name: p.stat().st_size for p in sorted(tmp.iterdir())}
    return ExportResult(out, coordinates, layout.size, layout.input_size, doc["sample"], files,
                        time.perf_counter() - t0)
