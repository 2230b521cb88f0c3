"""`check_budget(design, command)`: a command's estimated peak memory and work, enforced before
anything is allocated (toolkit.model.budget; docs/reliability.md).

Each command's accounting lives with the command: toolkit.proof.budget (check, gains),
toolkit.codegen.budget (codegen), toolkit.sim.budget (simulate, roa, export),
toolkit.analysis.budget (robustness, and check's sampling verdict).  `formation check` computes
its sampling verdict (one certificate of the implemented loop) only when it fits with the rest of
the check: otherwise the check's budget leaves it out (`adjustments["sampling"] = False`, with a
note naming the key), and the check still reports every command's estimate.
"""

from __future__ import annotations

from ..analysis.budget import robustness_budget_of, sampling_budget_of
from ..codegen.budget import codegen_budget_of
from ..exceptions import ToolkitError
from ..model.budget import Budget, MemoryItem, design_budget
from ..proof.budget import check_budget_of, gains_budget_of
from ..sim.budget import export_budget_of, roa_budget_of, simulation_budget

__all__ = ["COMMANDS", "check_budget", "command_budget", "command_budgets"]

#: The commands that have a budget, in the order `formation check` reports them.
COMMANDS = ("check", "gains", "simulate", "codegen", "robustness", "roa", "export")


def _check(design, max_memory) -> Budget:
    """check_design's budget, with the sampling verdict's when both fit (module docstring)."""
    core = check_budget_of(design, max_memory)
    sampling = sampling_budget_of(design, max_memory)
    verdict = tuple(MemoryItem(it.what + " (sampling verdict)", it.key, it.cause, it.nbytes, "sampling")
                    for it in sampling.items)
    both = Budget("check", core.items + verdict, core.limit, core.flops, core.seconds + sampling.seconds)
    if both.fits:
        return both
    if not core.fits:
        return core
    note = f"the sampling verdict is left out: {sampling.driver.key}: {sampling.message()}"
    return Budget("check", core.items, core.limit, core.flops, core.seconds, adjustments={"sampling": False},
                  notes=(note,))


def command_budget(design, command: str, max_memory=None, **settings) -> Budget:
    """The estimated peak memory and work of one command on a design (nothing is allocated).

    Parameters
    ----------
    design : Design
        The design.
    command : {"check", "gains", "simulate", "codegen", "robustness", "roa", "export"}
        The command.
    max_memory : str or float, optional
        The limit: bytes or a size such as "16G" (default: a third of this machine's memory).
    **settings
        The command's options, as its accounting takes them: simulate `options`
        (SimulationOptions), `compare`, `figures`; codegen `build`; robustness `delay`,
        `with_map`, `points`, `figures`, `sample_time`; roa `laws`, `delays`, `workers`, `t_end`,
        `compiled`; export `coordinates`.  Another keyword is a TypeError.

    Returns
    -------
    Budget
        Whether it fits is `Budget.fits`; the load-level items (the agent grid) are included.
    """
    if command == "check":
        b = _check(design, max_memory, **settings)
    elif command == "gains":
        return gains_budget_of(design, max_memory, **settings)
    elif command == "simulate":
        b = simulation_budget(design, max_memory=max_memory, **settings)
    elif command == "codegen":
        b = codegen_budget_of(design, max_memory=max_memory, **settings)
    elif command == "robustness":
        b = robustness_budget_of(design, max_memory, **settings)
    elif command == "roa":
        b = roa_budget_of(design, max_memory, **settings)
    elif command == "export":
        b = export_budget_of(design, max_memory, **settings)
    else:
        raise ValueError(f"command must be one of {COMMANDS}, got {command!r}")
    load = design_budget(design, max_memory)
    if load.peak > b.peak:
        return Budget(command, b.items + load.items, b.limit, b.flops, b.seconds, b.samples, b.modes,
                      b.adjustments, b.notes)
    return b


def check_budget(design, command: str, max_memory=None, **settings) -> Budget:
    """`command_budget`, enforced: the budget if the command fits the limit, else `BudgetError`
    (a `DesignError`) naming the key that drives the estimate, with the estimate and the limit,
    e.g. ``grid.M: 100000 rings need about 298 GiB for ...``.  Every command calls it before it
    allocates; so will the batch.

    Parameters
    ----------
    design : Design
        The design.
    command : {"check", "gains", "simulate", "codegen", "robustness", "roa", "export"}
        The command.
    max_memory : str or float, optional
        The limit (default: a third of this machine's memory).
    **settings
        The command's options (`command_budget`).

    Returns
    -------
    Budget
        The budget that fits (run with `Budget.adjustments` applied: simulate's output_interval,
        roa's workers, check's sampling verdict left out).
    """
    return command_budget(design, command, max_memory, **settings).enforce()


def command_budgets(design, max_memory=None) -> dict:
    """Every command's budget with its default options (what `formation check` reports).

    Parameters
    ----------
    design : Design
        The design.
    max_memory : str or float, optional
        The limit.

    Returns
    -------
    dict
        command -> Budget, or the `ToolkitError` that stops the command before it allocates
        (e.g. a simulation whose actuator grid does not fit its sample time).
    """
    out = {}
    for c in COMMANDS:
        try:
            out[c] = command_budget(design, c, max_memory)
        except ToolkitError as exc:
            out[c] = exc
    return out
