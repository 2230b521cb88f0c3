"""What every `formation` command shares: one line on stderr and exit code 2 for bad input
(`fail`, `read_design`), never a traceback; the memory budget checked before anything is
allocated (`max_memory_option`, `enforce_budget`); the last line of defence (`guarded`); and plain
JSON for reports (`jsonable`).

Exit codes (docs/cli.md): 0 success; 2 bad input, a design over the memory budget, an output
directory that cannot be written, or a numerical failure or MemoryError met on the way (one line
naming the key); 3 a simulation that diverged; 70 an internal error (a bug: one line with the
exception's class; FORMATION_DEBUG=1 shows the traceback); 130 SIGINT and 143 SIGTERM (the
previous output left as it was).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import signal
import sys
import warnings

import click
import numpy as np

from ..exceptions import Interrupted, ToolkitError
from ..io import interruptible
from ..model.design import IMPLEMENTATIONS, Design
from ..model.loader import load_design

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_DIVERGED",
    "EXIT_INTERNAL",
    "enforce_budget",
    "fail",
    "guarded",
    "jsonable",
    "max_memory_option",
    "read_design",
    "with_implementation",
]

EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3
EXIT_INTERNAL = 70  # sysexits.h EX_SOFTWARE


def fail(message: str, code: int = EXIT_BAD_INPUT) -> None:
    """One line on stderr and a non-zero exit, never a traceback."""
    click.echo(f"error: {' '.join(str(message).split())}", err=True)
    sys.exit(code)


def read_design(path: str, max_memory=None) -> Design:
    """The design in path; on any toolkit error, its one line (naming the key) and exit 2."""
    try:
        return load_design(path, max_memory=max_memory)
    except ToolkitError as exc:
        fail(f"{path}: {exc}")


def max_memory_option(fn):
    """The --max-memory SIZE option of every command that allocates (all of them)."""
    return click.option(
        "--max-memory",
        default=None,
        metavar="SIZE",
        help="Memory the command may plan for, e.g. 16G or 500M (default: a third of this machine's "
        "memory); a design estimated above it is refused before anything is allocated.",
    )(fn)


def enforce_budget(design: Design, command: str, path: str, max_memory=None, **settings):
    """`toolkit.check_budget` for a command: the budget that fits, or one line naming the key and exit 2
    (the budget's notes, e.g. thinned frames or fewer workers, are printed on stderr by the command).

    Parameters
    ----------
    design : Design
        The design.
    command : str
        The command (`toolkit.budget.COMMANDS`).
    path : str
        The design file (the message's first word).
    max_memory : str, optional
        --max-memory.
    **settings
        The command's settings of `toolkit.budget.command_budget` (simulate: options, compare,
        figures; codegen: build; robustness: delay, with_map, points, figures, sample_time; roa:
        laws, delays, workers, t_end; export: coordinates); another keyword is a TypeError there.

    Returns
    -------
    Budget
    """
    from ..budget import check_budget

    try:
        return check_budget(design, command, max_memory, **settings)
    except ToolkitError as exc:
        fail(f"{path}: {exc}")


def guarded(fn):
    """Run a command's body with SIGTERM unwinding like SIGINT (toolkit.io.interruptible) and numpy's
    overflow warnings in toolkit code raised, and turn what escapes into one line and an exit code
    (module docstring): toolkit errors, MemoryError and numerical failures exit 2; an interruption
    128 + the signal; anything else is an internal error, exit 70, re-raised with its traceback
    when FORMATION_DEBUG is set."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        where = kwargs.get("design") or kwargs.get("design_path") or ""
        prefix = f"{where}: " if where else ""
        try:
            with interruptible(), warnings.catch_warnings():
                # an overflow numpy only warns about is a failure, never a NaN passed on (the tests
                # run the same way: pyproject's filterwarnings)
                warnings.filterwarnings("error", category=RuntimeWarning, module=r"toolkit(\.|$)")
                return fn(*args, **kwargs)
        except ToolkitError as exc:
            fail(f"{prefix}{exc}")
        except MemoryError:
            fail(f"{prefix}out of memory (MemoryError) although the budget allowed the design: "
                 "lower --max-memory to refuse it, or report the design")
        except (ArithmeticError, np.linalg.LinAlgError, RuntimeWarning) as exc:
            fail(f"{prefix}numerical failure ({type(exc).__name__}: {exc})")
        except (click.exceptions.Exit, click.ClickException, click.Abort):
            raise
        except KeyboardInterrupt as exc:
            signum = exc.signum if isinstance(exc, Interrupted) else signal.SIGINT
            name = signal.Signals(signum).name
            click.echo(f"interrupted ({name}): nothing written, previous output kept", err=True)
            sys.exit(128 + signum)
        except Exception as exc:
            if os.environ.get("FORMATION_DEBUG"):
                raise
            fail(f"internal error ({type(exc).__name__}: {exc}); a bug: FORMATION_DEBUG=1 shows the traceback",
                 EXIT_INTERNAL)

    return wrapper


def with_implementation(design: Design, implementation: str | None) -> Design:
    """The design with `--implementation` applied (None: unchanged); one line and exit 2 when it
    is neither "paper" nor "safe"."""
    if implementation is None:
        return design
    if implementation not in IMPLEMENTATIONS:
        fail(f"--implementation: must be one of {', '.join(IMPLEMENTATIONS)}, got {implementation!r}")
    return design.replace(control=dataclasses.replace(design.control, implementation=implementation))


def jsonable(x, path: str = ""):
    """Plain JSON data: inf -> "inf" / "-inf", tuples -> lists; NaN raises (naming the key)."""
    if isinstance(x, (float, np.floating)):
        x = float(x)
        if math.isnan(x):
            raise ValueError(f"{path or 'value'}: NaN in the report")
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return x
    if isinstance(x, dict):
        return {str(k): jsonable(v, f"{path}.{k}" if path else str(k)) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v, f"{path}[{i}]") for i, v in enumerate(x)]
    return x
