"""formation-toolkit: delay-adaptive PDE-backstepping control of 3-D multi-agent formations.

The public entry points, in the order data flows through them (docs/architecture.md)::

    design = toolkit.load_design("designs/paper.toml")        # frozen, validated (model)
    report = toolkit.check_design(design)                     # conditioning (proof)
    kern = toolkit.NetworkKernels(design.u.lam_prime, 51, 50, beta=design.u.target.beta)
    w = toolkit.normalizer_weights(design)                    # b1, b2 of the normalised law (proof)
    ctrl = toolkit.Controller(design, weights=w)              # control law + update law (control)
    run = toolkit.simulate(design)                            # the closed loop (sim)
    toolkit.generate(design, "out/")                          # C of the controller step (codegen)
    ode, layout = toolkit.mol_model(design)                   # the plant as CasADi objects (sim)
    cert = toolkit.sampled_loop_certificate(design)           # the implemented loop's spectrum (analysis)
    toolkit.check_budget(design, "simulate")                  # memory and time, before allocating

Every command checks its budget first (toolkit.budget; docs/reliability.md) and writes its
output directory whole or not at all (toolkit.io).

Every error the toolkit raises on purpose derives from `ToolkitError` (toolkit.exceptions).
"""

from .analysis import (
    ModeMargins,
    RobustnessMap,
    SampledLoopCertificate,
    mode_margins,
    robustness_map,
    sampled_loop_certificate,
)
from .budget import check_budget, command_budget
from .codegen import BuildResult, GenerateResult, build, compiled_controller, generate, load
from .control import FUNCTIONS, Controller, FieldEvaluation, NormalizerWeights, StepOutput
from .exceptions import (
    AnalysisError,
    BudgetError,
    CodegenError,
    CompilerNotFound,
    CompilerWarning,
    ConditionError,
    DelayError,
    DesignError,
    Interrupted,
    KernelError,
    NormError,
    NumericalOverflow,
    OutputError,
    SimulationError,
    ToolkitError,
)
from .kernels import Kernels, NetworkKernels
from .model import Design, load_design, parse_design
from .model.budget import Budget
from .proof import CheckReport, GainsReport, check_design, gains_report, normalizer_weights
from .sim import (
    ExportResult,
    MolLayout,
    SampleHold,
    SimulationOptions,
    SimulationResult,
    export_model,
    kink_fraction,
    mol_discrete,
    mol_integrator,
    mol_layout,
    mol_model,
    run_scenario,
    simulate,
)
from .sim.outputs import run_fingerprint

__all__ = [
    "load_design",
    "parse_design",
    "Design",
    "check_design",
    "CheckReport",
    "gains_report",
    "GainsReport",
    "normalizer_weights",
    "NormalizerWeights",
    "Kernels",
    "NetworkKernels",
    "Controller",
    "FUNCTIONS",
    "StepOutput",
    "FieldEvaluation",
    "simulate",
    "run_scenario",
    "SimulationOptions",
    "SimulationResult",
    "mol_model",
    "mol_integrator",
    "mol_discrete",
    "mol_layout",
    "MolLayout",
    "SampleHold",
    "kink_fraction",
    "export_model",
    "ExportResult",
    "sampled_loop_certificate",
    "SampledLoopCertificate",
    "mode_margins",
    "ModeMargins",
    "robustness_map",
    "RobustnessMap",
    "run_fingerprint",
    "check_budget",
    "command_budget",
    "Budget",
    "generate",
    "build",
    "load",
    "compiled_controller",
    "GenerateResult",
    "BuildResult",
    "ToolkitError",
    "DesignError",
    "SimulationError",
    "AnalysisError",
    "KernelError",
    "ConditionError",
    "NormError",
    "DelayError",
    "NumericalOverflow",
    "BudgetError",
    "OutputError",
    "Interrupted",
    "CodegenError",
    "CompilerNotFound",
    "CompilerWarning",
]
__version__ = "0.1.0"
