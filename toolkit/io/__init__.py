"""Files the toolkit writes: whole directories swapped into place, a lock per output, signals that
unwind cleanly, child processes stopped with their run (docs/reliability.md).  The bottom layer
beside numerics: it imports nothing of the toolkit but its errors, so that the simulator, the code
generator and the commands share it."""

from .atomic import (
    OutputDirectory,
    check_destination,
    exclusive_lock,
    interruptible,
    output_directory,
    replace_directory,
    signals_deferred,
    umask,
    write_atomic,
)
from .paths import default_cache_dir
from .process import run_group

__all__ = [
    "OutputDirectory",
    "check_destination",
    "default_cache_dir",
    "exclusive_lock",
    "interruptible",
    "output_directory",
    "replace_directory",
    "run_group",
    "signals_deferred",
    "umask",
    "write_atomic",
]
