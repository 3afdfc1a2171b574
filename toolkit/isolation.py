"""Run rollouts in child processes, one process per rollout, so that one that dies fails alone.

A rollout can kill the process it runs in: a segfault in a compiled library, ``os._exit`` in
user code, the out-of-memory killer. In a ``ProcessPoolExecutor`` that breaks the pool and
fails every rollout still in flight or pending, all with the same ``BrokenProcessPool`` that
names nobody. Here each rollout gets its own process (forked, or whatever the platform's
default start method is), at most ``jobs`` at a time, and reports back over a pipe: its
outcome, its exception, or ticks of progress. A process that ends without reporting fails
only its own rollout, with a :class:`RolloutProcessDied` that says how the process ended.

Starting a process costs milliseconds (a fork) against rollouts of seconds to hours, which
is why every rollout gets a fresh one rather than a reused worker.
"""
from __future__ import annotations

import multiprocessing
import os
import time
import traceback
from multiprocessing.connection import wait
from typing import Any, Callable

from plants import child_process
from plants.child_process import how_it_ended

from .rollout import RolloutError

__all__ = ["RolloutProcessDied", "run_in_processes"]

#: Wall time between two progress messages from a child, s (fewer, larger ticks).
_TICK_EVERY_S = 0.2


class RolloutProcessDied(RolloutError):
    """The process of one rollout ended without reporting a result or an exception."""


class _Ticker:
    """The child's progress callback: forwards finished steps to the parent, batched."""

    def __init__(self, conn):
        self.conn = conn
        self.pending = 0
        self.last = 0.0

    def __call__(self, steps: int) -> None:
        self.pending += steps
        now = time.monotonic()
        if now - self.last >= _TICK_EVERY_S:
            self.flush()
            self.last = now

    def flush(self) -> None:
        if self.pending:
            self.conn.send(("steps", self.pending))
            self.pending = 0


def _child(conn, work: Callable, task, ticks: bool, poll_pipes: bool = True) -> None:
    """Body of a rollout's process: run ``work(task[, progress])`` and report what happened.

    ``poll_pipes=False`` turns off a simulator child's brief polling of its pipe
    (:data:`plants.child_process.SPIN_S`): with more rollouts than half the cores, polling
    would take cores the other rollouts need.
    """
    if not poll_pipes:
        child_process.SPIN_S = 0.0
    ticker = _Ticker(conn) if ticks else None
    try:
        outcome = work(task, ticker) if ticks else work(task)
        message = ("done", outcome)
    except BaseException as exc:       # everything is this rollout's failure, reported back
        message = ("error", exc, traceback.format_exc())
    if ticker is not None:
        ticker.flush()
    try:
        conn.send(message)
    except Exception as exc:           # an unpicklable outcome or exception
        conn.send(("error", RolloutError(f"the rollout's result could not be sent back to the "
                                         f"parent process: {type(exc).__name__}: {exc}"),
                   traceback.format_exc()))
    conn.close()


def run_in_processes(tasks: list, work: Callable, jobs: int,
                     on_done: Callable[[int, Any, BaseException | None], Any],
                     describe: Callable[[Any], str],
                     step_progress: Callable[[int], Any] | None = None) -> None:
    """Run ``work(task)`` for every task, each in a fresh child process, ``jobs`` at a time.

    Parameters
    ----------
    tasks : list
        Passed to the children (pickled under the spawn or forkserver start method).
    work : callable
        Module-level ``work(task)`` returning a picklable outcome; with ``step_progress``
        it is called as ``work(task, progress)`` and may call ``progress(steps)``.
    jobs : int
        Processes at a time, at least 1.
    on_done : callable
        ``on_done(index, outcome, None)`` after a success, ``on_done(index, None, error)``
        after a failure (the rollout's exception, or :class:`RolloutProcessDied`); called in
        this process in completion order.
    describe : callable
        ``describe(task)``: the words that name a task in a :class:`RolloutProcessDied`.
    step_progress : callable, optional
        Called in this process with the steps the children report.

    Notes
    -----
    On ``KeyboardInterrupt`` or ``SystemExit`` in this process (Ctrl-C, or SIGTERM turned
    into ``SystemExit`` by the ``toolkit`` command) the children still running are
    terminated and waited for, so their own clean-up (temporary folders) runs.
    """
    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    context = multiprocessing.get_context()
    # a rollout on a simulator in a process of its own keeps two processes busy in turn
    poll_pipes = 2 * min(jobs, len(tasks)) <= (os.cpu_count() or 1)
    waiting = list(range(len(tasks)))[::-1]
    running: dict[int, tuple] = {}            # index -> (process, connection)
    try:
        while waiting or running:
            while waiting and len(running) < jobs:
                i = waiting.pop()
                receive, send = context.Pipe(duplex=False)
                process = context.Process(target=_child, name=f"rollout-{i}",
                                          args=(send, work, tasks[i], step_progress is not None,
                                                poll_pipes))
                # Not a daemon: a daemonic process may not start processes, and a plant may
                # run its simulator in one (EnergyPlus does).
                process.start()
                send.close()                  # the child holds the only sending end now
                running[i] = (process, receive)
            ready = wait([conn for _, conn in running.values()]
                         + [proc.sentinel for proc, _ in running.values()])
            for i in [i for i, (proc, conn) in running.items()
                      if conn in ready or proc.sentinel in ready]:
                _collect(i, running, tasks, on_done, describe, step_progress)
    finally:
        for process, conn in running.values():
            process.terminate()
        for process, conn in running.values():
            process.join(5)
            if process.is_alive():
                process.kill()
                process.join()
            conn.close()


def _reap(process, grace_s: float = 10.0) -> None:
    """Wait for a child that has reported; kill one that lingers (a thread left running)."""
    process.join(grace_s)
    if process.is_alive():
        process.kill()
        process.join()


def _collect(i, running, tasks, on_done, describe, step_progress) -> None:
    """Read what child ``i`` sent; when it has finished or died, report it and forget it."""
    process, conn = running[i]
    while True:
        try:
            if not conn.poll():
                if process.is_alive():
                    return                     # only ticks so far; it is still working
                process.join()
                # The pipe may still hold a last message written just before exiting.
                if not conn.poll():
                    raise EOFError
            message = conn.recv()
        except (EOFError, OSError):
            process.join()
            del running[i]
            conn.close()
            ended = how_it_ended(process.exitcode)
            if process.exitcode is not None and process.exitcode >= 0:
                ended += " without reporting a result (os._exit or sys.exit in the rollout)"
            on_done(i, None, RolloutProcessDied(
                f"the process of {describe(tasks[i])} {ended}; the other rollouts are not "
                "affected"))
            return
        if message[0] == "steps":
            if step_progress is not None:
                step_progress(message[1])
            continue
        _reap(process)
        del running[i]
        conn.close()
        if message[0] == "done":
            on_done(i, message[1], None)
        else:
            on_done(i, None, message[1])
        return
