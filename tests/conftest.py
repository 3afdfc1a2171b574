"""Shared fixtures: small plants for fast tests."""
import os

# One BLAS thread: the controllers' small matrix exponentials slow down by 100x when
# multi-threaded OpenBLAS competes for the two cores with other work.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import matplotlib
import pytest

matplotlib.use("Agg")
os.environ.setdefault("TOOLKIT_QUICK", "1")


@pytest.fixture
def rng():
    import numpy as np
    return np.random.default_rng(12345)
