"""The `formation` command: thin over the toolkit, one module per subcommand (docs/cli.md).

Exit codes: 0 success (an ill-conditioned but valid design included), 2 bad input (design file,
arguments, a budget above the memory limit, an unwritable or busy --out: one line on stderr naming
the key, no traceback), 3 a run that diverged, 70 an internal error, 130/143 interrupted
(`common.guarded`, on every command).
"""

from __future__ import annotations

import click

from .certify import certify
from .check import check
from .codegen import codegen
from .export import export
from .gains import gains
from .roa import roa
from .robustness import robustness
from .simulate import simulate

__all__ = ["main"]


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="formation-toolkit")
def main():
    """Delay-adaptive PDE-backstepping control of 3-D multi-agent formations."""


for _command in (certify, check, gains, simulate, codegen, export, roa, robustness):
    main.add_command(_command)
