"""Torch's thread count around a piece of work: set by whoever runs it, restored after.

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

__all__ = ["torch_threads"]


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
