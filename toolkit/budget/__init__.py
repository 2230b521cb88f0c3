"""The one entry point of the resource budgets: every command's estimate, and `check_budget`, which
every command (and the coming certification batch) calls before it allocates anything
(docs/reliability.md).  A layer of its own, above the simulator and the analysis: it sees every
command's accounting (toolkit.proof.budget, codegen.budget, sim.budget, analysis.budget) and the
shared pieces beneath them (toolkit.model.budget)."""

from .commands import COMMANDS, check_budget, command_budget, command_budgets

__all__ = ["COMMANDS", "check_budget", "command_budget", "command_budgets"]
