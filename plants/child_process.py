"""A simulator in a child process, and the pipe between it and its plant.

A simulator that crashes (a segfault in compiled code, ``os._exit``, the out-of-memory killer)
takes only its own process with it: the plant's wait for an answer also watches the child, so
a child that dies is an error that says how it ended, never a hang.

The protocol is deliberately small: every message is one ``bytes`` object
(framed as ``Connection.send_bytes`` frames it, written and read with one system call by
:class:`_Channel`; raw numbers, not pickles, so that a step costs tens of µs), the
empty message asks the child to stop, and the child treats a closed pipe (its parent is gone)
the same way, noting that it was orphaned so it can clean up after itself.

Each side polls the pipe for up to :data:`SPIN_S` before it blocks: waking a blocked process
costs about as much as EnergyPlus's whole 15-minute step on the 2-core development machine,
and the other side usually answers within a millisecond. A month of the data center through
the gymnasium API took 3.0–3.5 s blocking at once and 1.8–2.0 s with the millisecond's
polling on both sides (EnergyPlus alone: 1.1 s; polling on one side only gained nothing).
The polling spends at most that millisecond of CPU per message; set ``SPIN_S = 0`` on a
machine whose cores other work needs more.

Start method: ``fork`` on Linux, ``spawn`` elsewhere. Measured on the 2-core development
machine (Python 3.11; ``benchmarks/eplus_speed.py`` prints it again): a forked child answers
its first message after ~4 ms, a spawned one after ~0.25 s (a fresh interpreter importing
numpy, the plant package and pyenergyplus), nearly EnergyPlus's own start of a 1-day episode
(~0.3 s). ``forkserver`` (15 ms a child) breaks in any process forked after it started its
server (``ChildProcessError`` in Python 3.11), which is how sweeps run rollouts.
Fork is unsafe when the child needs a lock that another of the parent's threads held at the
fork (torch, BLAS and logging threads); the child here needs none: it runs EnergyPlus (no
threads or OpenMP of its own: it links only libstdc++, libm and libc), numpy on a few numbers
and the pipe, and it ends with ``os._exit`` so as not to flush the parent's stdio.
"""
from __future__ import annotations

import multiprocessing
import os
import select
import signal
import struct
import sys
import time
import traceback
from multiprocessing.connection import wait
from typing import Callable

__all__ = ["START_METHOD", "SPIN_S", "ProcessDied", "ParentLink", "ChildLink",
           "how_it_ended"]

#: How the child is started (see the module's docstring for why).
START_METHOD = "fork" if sys.platform.startswith("linux") else "spawn"

#: Message that asks the child to stop.
STOP = b""

#: How long a side polls the pipe before blocking on it, s (see the module's docstring);
#: read at each wait, and inherited by a forked child.
SPIN_S = 1e-3


_HEADER = struct.Struct("!i")     # multiprocessing's own framing: a big-endian length


class _Channel:
    """Framed messages over a connection's descriptor, one system call each where it can.

    The framing is ``Connection.send_bytes``' own (a 4-byte big-endian length, then the
    bytes), so either end may be a plain ``Connection``. What differs is the cost: a
    ``send_bytes``/``recv_bytes`` pair runs about 10 µs of Python a message, and
    ``Connection.poll(0)`` builds a selector on every call (about 15 µs), each of which is
    latency on every step; here one ``os.write``, one ``os.read`` into a buffer and one
    ``select.poll`` object registered once. Where the descriptor cannot be used so (Windows),
    the ``Connection``'s own methods.
    """

    def __init__(self, conn):
        self.conn = conn
        self._buffer = b""
        try:
            self._fd = conn.fileno()
            self._poller = select.poll()
            self._poller.register(self._fd, select.POLLIN)
            self._native = sys.platform != "win32"
        except (AttributeError, OSError, ValueError):
            self._native = False

    def readable(self) -> bool:
        """Whether :meth:`receive` has something to read (a closed pipe counts: the read
        reports it)."""
        if not self._native:
            return self.conn.poll(0)
        return self._whole_message() or bool(self._poller.poll(0))

    def send(self, message: bytes) -> None:
        """Send one message (``OSError`` when the other end is gone)."""
        if not self._native:
            self.conn.send_bytes(message)
            return
        data = memoryview(_HEADER.pack(len(message)) + message)
        while data:
            data = data[os.write(self._fd, data):]

    def receive(self) -> bytes:
        """The next message, blocking until it is whole (``EOFError`` when the pipe closed)."""
        if not self._native:
            return self.conn.recv_bytes()
        while not self._whole_message():
            chunk = os.read(self._fd, 1 << 16)
            if not chunk:
                raise EOFError("the pipe is closed")
            self._buffer += chunk
        end = _HEADER.size + _HEADER.unpack_from(self._buffer)[0]
        message, self._buffer = self._buffer[_HEADER.size:end], self._buffer[end:]
        return message

    def _whole_message(self) -> bool:
        buffer = self._buffer
        return (len(buffer) >= _HEADER.size
                and len(buffer) >= _HEADER.size + _HEADER.unpack_from(buffer)[0])


def _poll_briefly(ready: Callable[[], bool]) -> bool:
    """Poll with ``ready`` for up to :data:`SPIN_S`; whether something came to read."""
    if ready():
        return True
    if SPIN_S <= 0:
        return False
    deadline = time.perf_counter() + SPIN_S
    while not ready():
        if time.perf_counter() >= deadline:
            return False
    return True


class ProcessDied(RuntimeError):
    """The child process ended without answering; the message says how it ended."""


#: What usually sends a signal that kills a child, for the message.
_USUAL_CAUSE = {"SIGSEGV": "a crash in compiled code", "SIGBUS": "a crash in compiled code",
                "SIGABRT": "an abort in compiled code",
                "SIGKILL": "the out-of-memory killer or a kill -9",
                "SIGTERM": "someone stopped it"}


def how_it_ended(exitcode: int | None) -> str:
    """Words for a child's ``exitcode``, e.g. "was killed by signal 11 (SIGSEGV: a crash in
    compiled code)".

    Parameters
    ----------
    exitcode : int or None
        ``multiprocessing.Process.exitcode``: negative for a signal, None while it runs.
    """
    if exitcode is None:
        return "stopped answering"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = "an unknown signal"
        cause = _USUAL_CAUSE.get(name)
        return f"was killed by signal {-exitcode} ({name}{': ' + cause if cause else ''})"
    return f"exited with status {exitcode}"


class ParentLink:
    """The plant's end: starts the child, sends it messages, waits for its answers.

    Parameters
    ----------
    target : callable
        ``target(link, *args)``, run in the child with a :class:`ChildLink`; module level
        (it is pickled under ``spawn``).
    args : tuple
        Its arguments (picklable under ``spawn``).
    name : str
        The child's process name, and how messages name the simulator.
    """

    def __init__(self, target: Callable, args: tuple, name: str):
        if multiprocessing.current_process().daemon:
            raise RuntimeError(
                f"{name} cannot start its process inside a daemonic process (a "
                "multiprocessing.Pool worker, or a dask worker by default); use a "
                "concurrent.futures.ProcessPoolExecutor, or start dask workers with "
                "distributed.worker.daemon: False (environment variable "
                "DASK_DISTRIBUTED__WORKER__DAEMON=False)")
        context = multiprocessing.get_context(START_METHOD)
        self.name = name
        self.conn, self._child_end = context.Pipe()
        self._channel = _Channel(self.conn)
        # A daemon: multiprocessing terminates it when this process exits without closing it.
        self.process = context.Process(target=_bootstrap, name=name, daemon=True,
                                       args=(self._child_end, self.conn, target, args))
        self._closed = False

    def start(self) -> None:
        """Start the child (forked or spawned: :data:`START_METHOD`)."""
        self.process.start()
        self._child_end.close()         # the child holds the only other end now

    def send(self, message: bytes) -> None:
        """Send one message; a child already gone is noticed by the next :meth:`receive`."""
        try:
            self._channel.send(message)
        except OSError:
            pass

    def receive(self, timeout: float | None) -> bytes:
        """The child's next message, waiting at most ``timeout`` s (None: no limit).

        Raises
        ------
        TimeoutError
            Nothing came within ``timeout`` and the child still runs.
        ProcessDied
            The child ended without a message (its message says how).
        """
        try:
            arrived = _poll_briefly(self._channel.readable)
        except (EOFError, OSError):
            arrived = False             # a closed pipe: the wait below says why
        ready = [self.conn] if arrived else wait([self.conn, self.process.sentinel], timeout)
        if not ready:
            raise TimeoutError(f"{self.name} did not answer within {timeout:g} s")
        # A message written just before the child exited is still read.
        if self.conn in ready or self._channel.readable():
            try:
                return self._channel.receive()
            except (EOFError, OSError):
                pass
        self.process.join(5)            # the sentinel fires at exit; the status follows
        raise ProcessDied(how_it_ended(self.process.exitcode))

    def close(self, grace: float = 10.0) -> None:
        """Ask the child to stop, wait ``grace`` s, then terminate it (kill if need be).

        Idempotent; safe after an interrupted :meth:`start`.
        """
        if self._closed:
            return
        self._closed = True
        started = self.process.pid is not None
        if started:
            self.send(STOP)
        self.conn.close()
        self._child_end.close()
        if not started:
            return
        self.process.join(grace)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(5)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.process.close()


class ChildLink:
    """The child's end: receives the parent's messages and answers them.

    ``orphaned`` becomes True when the pipe turns out closed (the parent is gone, or closed
    it without asking to stop): the child should then clean up after itself.
    """

    def __init__(self, conn):
        self.conn = conn
        self.orphaned = False
        self._channel = _Channel(conn)

    def receive(self) -> bytes | None:
        """The parent's next message; None when it asks to stop or is gone."""
        try:
            _poll_briefly(self._channel.readable)
            message = self._channel.receive()
        except (EOFError, OSError):
            self.orphaned = True
            return None
        return None if message == STOP else message

    def send(self, message: bytes) -> None:
        """Send one message; a parent that is gone makes the child orphaned."""
        try:
            self._channel.send(message)
        except OSError:
            self.orphaned = True


def _bootstrap(conn, parent_end, target: Callable, args: tuple) -> None:
    """Body of the child process: run ``target`` on the pipe, then leave with ``os._exit``."""
    code = 1
    try:
        parent_end.close()      # else this process itself would keep its pipe open
        # Ctrl-C reaches the whole process group: the parent handles it and stops us.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        # The parent's own SIGTERM handler (one raising SystemExit) would be swallowed in a
        # simulator's callback; terminate() must end the child.
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        target(ChildLink(conn), *args)
        code = 0
    except BaseException:
        traceback.print_exc()
    finally:
        os._exit(code)
