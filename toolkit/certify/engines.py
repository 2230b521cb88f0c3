"""The engines that run a batch's designs: a local pool of worker processes (the default), or an
existing Dask distributed cluster (`--scheduler tcp://HOST:PORT`, the optional extra `dask`).

Both run `task.certify_task` for each design and yield its index row as it completes; both give
the same rows (the certificate does not depend on where it ran).  The local pool starts one
worker process per design (spawned, at most `workers` at a time), so a worker that dies (a
segfault, the out-of-memory killer) takes down only its own design: that design's row is an
error naming the signal, and the others go on.  Dask's workers write into the batch directory,
which must be on a file system they share."""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import signal
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from ..exceptions import ToolkitError
from .section import CertifySettings
from .sweep import Member
from .task import certify_task, error_row

__all__ = ["Engine", "run_dask", "run_local"]


@dataclass(frozen=True)
class Engine:
    """Where a batch runs: kind "process-pool" with `workers`, or "dask" at `address`."""

    kind: str
    workers: int | None = None
    address: str | None = None

    def to_dict(self) -> dict:
        """index.json's engine entry.

        Returns
        -------
        dict
            kind, and workers or address.
        """
        return {"kind": self.kind, **({"workers": self.workers} if self.kind == "process-pool" else {"address": self.address})}


def _child(task, member, out_dir, settings, results, stages) -> None:
    """A worker process: one design, its row on the results queue, its stages on the other."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the workers
    os.setpgrp()  # a group of its own, with any process it starts (a compiler): stopped together
    row = task(member, out_dir, settings, lambda name, sec: stages.put((name, sec)))
    results.put((member.name, row))


def _stop_group(p) -> None:
    """SIGTERM to a worker's process group (it, and a compiler it runs for --codegen)."""
    try:
        os.killpg(p.pid, signal.SIGTERM)
    except (ProcessLookupError, PermissionError):
        p.terminate()


def _exit_reason(code: int | None) -> str:
    if code is not None and code < 0:
        try:
            return f"the worker process died (signal {signal.Signals(-code).name})"
        except ValueError:
            return f"the worker process died (signal {-code})"
    return f"the worker process exited with code {code} before writing its certificate"


def run_local(
    members: list[Member], out_dir: str, settings: CertifySettings, workers: int,
    task: Callable = certify_task, on_stage: Callable | None = None,
) -> Iterator[dict]:
    """Run the members on `workers` local processes; yield each design's row as it completes.

    Parameters
    ----------
    members : list of Member
        Valid members.
    out_dir : str
        The batch directory.
    settings : CertifySettings
    workers : int
        Processes at a time (>= 1).
    task : callable
        The per-design task (`task.certify_task`; tests pass a module-level stand-in).
    on_stage : callable, optional
        on_stage(design name, section name) as workers report their stages.

    Yields
    ------
    dict
        Index rows, in completion order.
    """
    if workers < 1:
        raise ToolkitError("--workers must be at least 1")
    ctx = mp.get_context("spawn")
    results, stages = ctx.Queue(), ctx.Queue()
    pending = list(members)
    running: dict[str, tuple] = {}
    try:
        while pending or running:
            while pending and len(running) < workers:
                m = pending.pop(0)
                p = ctx.Process(target=_child, args=(task, m, out_dir, settings, results, stages), daemon=True)
                p.start()
                running[m.name] = (p, m)
            try:
                name, row = results.get(timeout=0.2)
                p, _ = running.pop(name)
                p.join()
                yield row
            except queue.Empty:
                pass
            while on_stage is not None:
                try:
                    on_stage(*stages.get_nowait())
                except queue.Empty:
                    break
            for name, (p, m) in list(running.items()):
                if not p.is_alive() and p.exitcode is not None:
                    try:  # its row may have arrived just after the get() above timed out
                        got, row = results.get(timeout=0.5)
                        p2, _ = running.pop(got)
                        p2.join()
                        yield row
                        continue
                    except queue.Empty:
                        pass
                    running.pop(name)
                    yield error_row(m, _exit_reason(p.exitcode))
    finally:  # Ctrl-C, or the consumer stopped: no orphan workers
        for p, _ in running.values():
            if p.is_alive():
                _stop_group(p)
        for p, _ in running.values():
            p.join(timeout=10)


def run_dask(
    members: list[Member], out_dir: str, settings: CertifySettings, address: str, task: Callable = certify_task,
) -> Iterator[dict]:
    """Run the members on the Dask distributed cluster at address; yield rows as they complete.

    Parameters
    ----------
    members : list of Member
    out_dir : str
        The batch directory, on a file system the workers share.
    settings : CertifySettings
    address : str
        The scheduler, e.g. tcp://127.0.0.1:8786.
    task : callable
        The per-design task.

    Yields
    ------
    dict
        Index rows, in completion order; a task the cluster gives up on (a worker killed
        repeatedly) is an error row.
    """
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ToolkitError("--scheduler needs Dask distributed: pip install 'formation-toolkit[dask]'") from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise ToolkitError(f"--scheduler: cannot connect to {address} ({exc.__class__.__name__})") from None
    try:
        futures = {client.submit(task, m, out_dir, settings, pure=False, key=f"certify-{i}-{m.name}"): m for i, m in enumerate(members)}
        for fut in as_completed(futures):
            m = futures[fut]
            try:
                yield fut.result()
            except Exception as exc:  # noqa: BLE001 - KilledWorker and the like: the row says so
                yield error_row(m, f"the cluster gave up on it: {exc.__class__.__name__}: {exc}")
    finally:
        client.close()


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)
