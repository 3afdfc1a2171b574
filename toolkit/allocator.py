"""The C allocator around a rollout: freed memory kept for reuse where a worker is set to return it.

dask's nanny starts every worker process with ``MALLOC_TRIM_THRESHOLD_=65536``
(``distributed.nanny.pre-spawn-environ``), so that glibc gives freed memory back to the
system at once. Setting that threshold also freezes glibc's mmap threshold at 128 kB (it
otherwise grows to the sizes a program frees), so every array or tensor of 128 kB or more
is then a fresh ``mmap`` whose pages fault in, zeroed, when first touched, and an
``munmap`` when freed. A learner allocates such arrays all the time: the planner's
candidates and predictions, the training batches' LSTM gates. Measured on a 2-core
machine with that variable set (``benchmarks/worker_allocator.py``, one process, medians):
an epoch of ``mbrl``'s training at the paper's size took 1.9–2.2× as long as in a plain
process, and a planning decision 1.2×; two such workers side by side ran a city's year at
about 109 ms a step.

:func:`toolkit.rollout` therefore runs inside :func:`memory_kept`: where the environment
sets ``MALLOC_TRIM_THRESHOLD_`` and the C library is glibc, the trim threshold is raised
to :data:`KEPT_TRIM_BYTES` and the mmap threshold to :data:`KEPT_MMAP_BYTES` for the
rollout, and both are set back to the environment's values after it, so the worker
returns the memory as its configuration intends once the rollout is over. Elsewhere (no
such variable, another C library, another system) nothing changes.
"""
from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import sys
from typing import Iterator, Mapping

__all__ = ["memory_kept", "KEPT_TRIM_BYTES", "KEPT_MMAP_BYTES"]

# glibc's mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
#: Trim threshold during a rollout: freed memory up to this much stays in the process.
KEPT_TRIM_BYTES = 256 << 20
#: mmap threshold during a rollout: glibc's largest (32 MiB on 64-bit systems); smaller
#: blocks come from the heap and are reused.
KEPT_MMAP_BYTES = 32 << 20
_GLIBC_MMAP_DEFAULT = 128 << 10


@functools.cache
def _mallopt():
    """glibc's ``mallopt``, or None where the C library is not glibc (looked up once)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None)
        libc.gnu_get_libc_version            # glibc only (musl has no mallopt to speak of)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return None
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return mallopt


def _bytes(environ: Mapping[str, str], name: str, default: int | None) -> int | None:
    """The environment's byte count ``name`` as glibc reads it, or ``default``."""
    try:
        return int(environ[name])
    except (KeyError, ValueError):
        return default


@contextlib.contextmanager
def memory_kept(environ: Mapping[str, str] | None = None) -> Iterator[bool]:
    """Keep freed memory for reuse inside the block where ``MALLOC_TRIM_THRESHOLD_`` is set.

    Parameters
    ----------
    environ : mapping, optional
        The environment to read (default ``os.environ``; the one glibc read at start-up).

    Yields
    ------
    bool
        Whether the allocator's thresholds were changed for the block (False without the
        variable, or where the C library is not glibc).
    """
    environ = os.environ if environ is None else environ
    trim = _bytes(environ, "MALLOC_TRIM_THRESHOLD_", None)
    mallopt = _mallopt() if trim is not None else None
    if mallopt is None:
        yield False
        return
    mmap = _bytes(environ, "MALLOC_MMAP_THRESHOLD_", _GLIBC_MMAP_DEFAULT)
    changed = bool(mallopt(_M_TRIM_THRESHOLD, KEPT_TRIM_BYTES)
                   and mallopt(_M_MMAP_THRESHOLD, KEPT_MMAP_BYTES))
    try:
        yield changed
    finally:
        mallopt(_M_MMAP_THRESHOLD, mmap)
        mallopt(_M_TRIM_THRESHOLD, trim)
