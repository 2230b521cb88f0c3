"""The simulation layer: the agent network as the plant (`plant`: exact per-mode stepping, CVODES,
scipy BDF), the unknown delay's line and hold (`delay`), the sampled-data adaptive loop (`loop`,
with its `options`, the controller step it calls, `stepper`, and its `result`), and the files and
figures of a run (`outputs`, `plots`).  Runs the compiled controller from toolkit.codegen.

The method-of-lines model as CasADi objects for other tools (docs/export.md): the state and input
layout (`layout`, shared with the whole-network backends), the ODE and its CVODES integrator
(`mol`), the exact discretisation (`discrete`) and the files of `formation export` (`export`)."""

from .delay import kink_fraction
from .discrete import mol_discrete
from .export import ExportResult, export_model
from .layout import MolLayout
from .loop import SNAPSHOT_TIMES, TRACKED_RINGS, mass_matrices, run_scenario, simulate
from .mol import SampleHold, mol_integrator, mol_layout, mol_model
from .options import SimulationOptions, prepare_design
from .result import SimulationResult

__all__ = [
    "ExportResult",
    "MolLayout",
    "SampleHold",
    "export_model",
    "kink_fraction",
    "mol_discrete",
    "mol_integrator",
    "mol_layout",
    "mol_model",
    "SNAPSHOT_TIMES",
    "TRACKED_RINGS",
    "SimulationOptions",
    "SimulationResult",
    "mass_matrices",
    "prepare_design",
    "run_scenario",
    "simulate",
]
