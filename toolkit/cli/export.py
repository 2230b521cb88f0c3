"""`formation export DESIGN --out DIR`: the method-of-lines model as CasADi files (docs/export.md).

The model is budgeted before it is built (toolkit.sim.budget.export_budget_of: its functions, C
and composed discretisation grow with the grid); DIR is locked and written through a staging
directory swapped into place whole (toolkit.sim.export, toolkit.io).  Exit codes: 0 success, 2 bad
input (design file, option, output directory, budget), one line on stderr and no traceback,
nothing written (docs/cli.md); 130/143 interrupted, DIR as it was.
"""

from __future__ import annotations

import math

import click

from ..exceptions import SimulationError, ToolkitError
from ..sim.export import export_model
from .common import enforce_budget, fail, guarded, max_memory_option, read_design

__all__ = ["export"]

_OPTIONS = {"coordinates": "--coordinates", "sample_time": "--sample-time", "hold": "--hold", "delay": "--delay"}


def _number(text: str | None, option: str) -> float | None:
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        fail(f"{option}: must be a number, got {text!r}")
    if not (math.isfinite(value) and value > 0):
        fail(f"{option}: must be a positive number, got {text}")
    return value


def _size(nbytes: int) -> str:
    return f"{nbytes / 1e6:.2f} MB" if nbytes >= 1e5 else f"{nbytes / 1e3:.1f} kB"


@click.command("export")
@click.argument("design_path", metavar="DESIGN")
@click.option("--out", "out_dir", required=True, metavar="DIR", help="Directory for the exported files.")
@click.option("--coordinates", default="modes", show_default=True,
              help="modes (angular Fourier coefficients of the error about the formation), agents "
                   "(positions of the follower rings) or eigen (the network's exact modes: the modes' "
                   "chains diagonalised, sine modes along s).")
@click.option("--sample-time", "sample_time", default=None, metavar="TS",
              help="Sample time [s] of the integrator and the discrete model (default: the design's).")
@click.option("--hold", default="foh", show_default=True, help="foh (first-order hold) or zoh (zero-order hold).")
@click.option("--delay", default=None, metavar="D",
              help="The input delay [s]: when D/TS is not a whole number, split each sample at the delayed "
                   "hold's kink frac(D/TS) (inputs U0, Ukink, U1).  Default: one piece.")
@max_memory_option
@guarded
def export(design_path, out_dir, coordinates, sample_time, hold, delay, max_memory):
    """Export DESIGN's agent network as CasADi functions into DIR.

    DIR receives ode.casadi, integrator.casadi, discrete.casadi, pack.casadi, unpack.casadi
    (Function.save; load with casadi.Function.load), layout.json (state and input blocks, units,
    design digest), the C of the ODE and of the discrete model, and README.md.
    """
    Ts = _number(sample_time, "--sample-time")
    D = _number(delay, "--delay")
    design = read_design(design_path, max_memory)
    enforce_budget(design, "export", design_path, max_memory, coordinates=coordinates)
    try:
        res = export_model(design, out_dir, coordinates=coordinates, sample_time=Ts, hold=hold, delay=D)
    except SimulationError as exc:
        fail(f"{_OPTIONS.get(exc.key, exc.key)}: {exc.reason}")
    except ToolkitError as exc:  # --out (CodegenError) or a design the model cannot take
        fail(str(exc) if exc.key == "--out" else f"{design_path}: {exc}")
    s = res.sample
    pieces = "one piece" if s["kink"] is None else f"split at {s['kink']:.6g} Ts (D = {s['delay']:g} s)"
    click.echo(
        f"exported {design_path} to {out_dir} in {res.seconds:.2f} s: {res.coordinates} coordinates, "
        f"{res.state_size} states, {res.input_size} inputs"
    )
    click.echo(f"sample: Ts = {s['sample_time']:g} s, {s['hold']}, {pieces}; inputs {', '.join(s['inputs'])}")
    click.echo("files: " + ", ".join(f"{name} ({_size(n)})" for name, n in res.files.items()))
    click.echo(f"load them: casadi.Function.load({str(res.out_dir / 'discrete.casadi')!r})")
