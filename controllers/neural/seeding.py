"""Seeding torch for one piece of work without touching anyone else's generators.

``torch.manual_seed`` seeds the CPU generator *and every GPU's*, and ``fork_rng`` restores
only the devices it is given: seeding inside ``fork_rng(devices=[])`` leaves every GPU
reseeded for the rest of the process. :func:`seeded` seeds exactly the generators the work
uses, the CPU's and the one device's, and restores exactly those.
"""
from __future__ import annotations

import contextlib

import torch

__all__ = ["seeded"]


@contextlib.contextmanager
def seeded(seed: int, device: str | torch.device | None = None):
    """Run the block with torch's CPU generator, and ``device``'s when it is a GPU, seeded
    with ``seed``; both are restored when the block ends.

    Parameters
    ----------
    seed : int
        The seed.
    device : str or torch.device, optional
        The device the work runs on; a CUDA device gets its own generator seeded too. Default
        (None, or a CPU device): the CPU generator only.
    """
    device = None if device is None else torch.device(device)
    cuda = device is not None and device.type == "cuda"
    with torch.random.fork_rng(devices=[device] if cuda else []):
        torch.default_generator.manual_seed(int(seed))
        if cuda:
            with torch.cuda.device(device):
                torch.cuda.manual_seed(int(seed))
        yield
