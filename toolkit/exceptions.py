"""Every error the toolkit raises on purpose, in one place (docs/architecture.md).

All derive from `ToolkitError`, which the `formation` command catches: one line on stderr naming
the key (design-file key, option or stage) at fault, exit code 2, no traceback.  Each also derives
from the built-in class a caller would catch without knowing the toolkit (`ValueError` for bad
input, `ArithmeticError` for a number that left double precision, `RuntimeError` for a failed
build), so ``except ValueError`` keeps working.

`Interrupted` is the one class here that is not a `ToolkitError`: it is how SIGTERM (and SIGINT)
unwinds a command while `toolkit.io.interruptible` is in force, a `KeyboardInterrupt` so that
``except Exception`` never swallows it.

Nothing here imports the rest of the toolkit: every layer may import this module.
"""

from __future__ import annotations

__all__ = [
    "AnalysisError",
    "BudgetError",
    "CodegenError",
    "CompilerNotFound",
    "CompilerWarning",
    "ConditionError",
    "DelayError",
    "DesignError",
    "Interrupted",
    "KernelError",
    "NormError",
    "NumericalOverflow",
    "OutputError",
    "SimulationError",
    "ToolkitError",
]


class ToolkitError(Exception):
    """Base of the toolkit's errors.  `key` names what is at fault (a design-file key such as
    ``grid.M``, a command-line option such as ``--out``, or a stage such as ``build``), or is None
    when the message itself says it."""

    key: str | None = None


class _KeyedError(ToolkitError):
    """An error about one key: ``str(exc)`` is ``"key: reason"``."""

    def __init__(self, key: str, reason: str):
        self.key = key
        self.reason = reason
        super().__init__(f"{key}: {reason}")

    def __reduce__(self):  # picklable across process pools (the default would pass one argument)
        return type(self), (self.key, self.reason)


class DesignError(_KeyedError, ValueError):
    """A design file (or a design derived from one) is invalid; `key` is the dotted TOML key."""


class BudgetError(DesignError):
    """A design (or an option) needs more memory than the limit allows, estimated before anything
    is allocated (toolkit.model.budget); `key` names what drives the estimate."""


class SimulationError(_KeyedError, ValueError):
    """An invalid simulation option; `key` names the option (``sample_time``, ``dhat``, ...)."""


class AnalysisError(_KeyedError, ValueError):
    """Bad input to the analysis of the implemented loop (toolkit.analysis); `key` names the
    option (``delay``, ``dhat``, ``sample_time``, ``implementation``, ``points``, ...)."""


class KernelError(ToolkitError, ValueError):
    """A kernel was asked for outside its domain or beyond what its series can give."""


class ConditionError(ToolkitError, ValueError):
    """Bad input to a gain-condition computation (the message names the argument)."""


class NormError(ToolkitError, ValueError):
    """A kernel norm could not be computed (overflow beyond logs, or bad input)."""


class DelayError(ToolkitError, ValueError):
    """A delay-line value was asked for that the causal loop cannot know (a simulator bug)."""


class NumericalOverflow(ToolkitError, ArithmeticError):
    """A controller or plant quantity is not finite: reported, never passed on as NaN."""


class CodegenError(_KeyedError, RuntimeError):
    """Code generation, build or load failed; `key` names the option or stage at fault."""


class CompilerNotFound(CodegenError):
    """No C compiler on this machine (or the one asked for does not exist)."""


class OutputError(_KeyedError, OSError):
    """An output directory cannot be written (not a directory, not writable, holding other files,
    or being written by another run); `key` names the option (``--out``) or argument."""


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived while `toolkit.io.interruptible` was in force: the run unwinds
    (staging directories are removed, the previous output stays).  `signum` is the signal."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(f"signal {self.signum}")

    def __reduce__(self):
        return type(self), (self.signum,)


class CompilerWarning(UserWarning):
    """The compiled controller is unavailable; the slower uncompiled Function is used."""
