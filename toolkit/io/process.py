"""Child processes that do not outlive an interrupted run (docs/reliability.md).

A compiler driver (gcc) forks its passes (cc1, as) and waits for them.  `subprocess.run` stops only
the process it started, with SIGKILL, when the caller is interrupted: the driver dies and cc1 is
left compiling, orphaned, for as long as the file takes (found by a SIGTERM sent to `formation
codegen` mid-compile: the command exited 143 and cc1 ran on for seconds, a child of init).
`run_group` starts the child in a process group of its own and, on any exception while it runs
(SIGINT; SIGTERM as `Interrupted`), sends the whole group SIGTERM (the driver removes its
temporary files), then SIGKILL if it has not gone within the grace period.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess

__all__ = ["run_group"]


def _stop_group(proc: subprocess.Popen, grace: float) -> None:
    """SIGTERM to proc's group, SIGKILL after `grace` s; proc is reaped (its pid, the group's id,
    is not reused before that, so the signals cannot reach another group)."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, sig)
        try:
            proc.wait(timeout=grace)
            return
        except subprocess.TimeoutExpired:
            continue
    proc.wait()


def run_group(cmd: list[str], cwd=None, grace: float = 5.0) -> subprocess.CompletedProcess:
    """Run cmd to completion in a new session (its own process group), capturing its output as
    text; if the caller is interrupted or fails meanwhile, the whole group is stopped first.

    Parameters
    ----------
    cmd : list of str
        The command and its arguments.
    cwd : str or os.PathLike, optional
        Its working directory.
    grace : float
        Seconds between SIGTERM and SIGKILL to the group when the caller is interrupted.

    Returns
    -------
    subprocess.CompletedProcess
        returncode, stdout and stderr (text).
    """
    proc = subprocess.Popen(cmd, cwd=cwd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = proc.communicate()
    except BaseException:
        _stop_group(proc, grace)
        raise
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)
