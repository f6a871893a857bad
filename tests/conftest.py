"""Shared fixtures: small seeded rhythmic demonstrations."""
import os

import numpy as np
import pytest
from hypothesis import settings

os.environ.setdefault("MPLBACKEND", "Agg")

# Property tests are seeded like every other test: the same examples on every run and machine.
settings.register_profile("liveteach", derandomize=True, deadline=None, print_blob=True)
settings.load_profile("liveteach")

TWO_PI = 2 * np.pi


def rhythmic_demo(n=1000, noise=1e-4, seed=0, amplitude=0.05):
    """One cycle of a rhythmic 1-D motion at n samples: columns (phase, y in metres)."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0, TWO_PI, n, endpoint=False)
    y = amplitude * np.sin(s) + 0.3 * amplitude * np.sin(3 * s) + noise * rng.standard_normal(n)
    return np.c_[s, y]


@pytest.fixture
def demo():
    return rhythmic_demo()


@pytest.fixture
def rhythmic_model(demo):
    import liveteach as lt
    return lt.GMM(12, periodic={0: TWO_PI}).fit(demo)
