"""Thread counts around a piece of work: set by whoever runs it, restored after.

Two pools matter. Torch's (the neural planner's batched tensors) is set per controller;
BLAS's (numpy and scipy: every LQR design, ``expm``, Kalman update, ARX fit and the linear
MPC's data) is held at one thread around a rollout (:data:`ROLLOUT_BLAS_THREADS`,
:func:`blas_threads`). The toolkit's linear algebra is small (4×4 to a few hundred rows): a
second BLAS thread buys nothing there and, on a busy machine, makes every call wait for a
core (an ``lqr`` decision beside two busy loops on a 2-core machine: 15 ms median with
OpenBLAS's two threads, 1 ms on one; ``benchmarks/blas_threads.py``).

Controllers change no process-wide state. One that wants a thread count for its
computations says so in its ``threads`` attribute (``mbrl`` and ``mbrl-dagger``: the option
``threads``, 2 by default, the target laptop's cores), and the code that runs it applies
the request around the work: :func:`toolkit.rollout` around its loop, a benchmark around
what it times.

>>> import torch
>>> from toolkit.threads import torch_threads
>>> before = torch.get_num_threads()
>>> with torch_threads(1):
...     torch.get_num_threads()
1
>>> torch.get_num_threads() == before
True
"""
from __future__ import annotations

import contextlib
from typing import Iterator

from plants import checks

__all__ = ["torch_threads", "blas_threads", "ROLLOUT_BLAS_THREADS"]

#: BLAS threads inside :func:`toolkit.rollout` (numpy's and scipy's OpenBLAS or MKL).
ROLLOUT_BLAS_THREADS = 1


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """``torch.set_num_threads(n)`` inside the block; the previous count is restored after,
    also when the block raises.

    Parameters
    ----------
    n : int or None
        Threads of torch's intra-op pool in the block; ``None`` changes nothing (and does not
        import torch), e.g. for a controller that asks for no thread count
        (``getattr(controller, "threads", None)``).

    Raises
    ------
    ValueError
        If ``n`` is not a positive integer.
    """
    if n is None:
        yield
        return
    n = checks.count(n, "a thread count")
    import torch
    previous = torch.get_num_threads()
    torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(previous)


@contextlib.contextmanager
def blas_threads(n: int | None) -> Iterator[None]:
    """At most ``n`` threads in every BLAS library loaded (numpy's, scipy's) inside the
    block, through :mod:`threadpoolctl`; the previous limits are restored after, also when
    the block raises. Torch's own pool is not touched (:func:`torch_threads`).

    Parameters
    ----------
    n : int or None
        Thread limit; ``None`` changes nothing.

    Raises
    ------
    ValueError
        If ``n`` is not a positive integer.
    """
    if n is None:
        yield
        return
    n = checks.count(n, "a thread count")
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=n, user_api="blas"):
        yield
