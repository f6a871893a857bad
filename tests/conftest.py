"""Shared fixtures: small seeded rhythmic demonstrations; the hypothesis profiles."""
import os

import numpy as np
import pytest
from hypothesis import settings

os.environ.setdefault("MPLBACKEND", "Agg")

# Hypothesis profiles, chosen with --hypothesis-profile=NAME:
# - "dev" (the default of `make test` on a developer's machine): random examples, a new draw on
#   every run; a failure prints the seed (`--hypothesis-seed=N` replays the run) and the
#   @reproduce_failure blob.
# - "ci" (the default where the environment says CI=true, as the project's CI runs `make test`):
#   derandomized, the same examples on every run and machine, so a landing is reproducible.
# - "long": random, 10x the examples (1000 where a test sets no count), for long runs.
settings.register_profile("dev", deadline=None, print_blob=True)
settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True, database=None)
settings.register_profile("long", deadline=None, print_blob=True, max_examples=1000)
LONG_FACTOR = 10


def pytest_configure(config):
    # Here, not at import: this hook sees the command line whatever order the plugins load in.
    settings.load_profile(config.getoption("hypothesis_profile", None) or _default_profile())


def _default_profile() -> str:
    return "ci" if os.environ.get("CI", "").lower() in ("true", "1") else "dev"


def pytest_collection_modifyitems(config, items):
    """Under "long", multiply the example count that a test's own @settings fixes (a test's
    settings override the profile's)."""
    if (config.getoption("hypothesis_profile", None) or _default_profile()) != "long":
        return
    for item in items:
        fn = getattr(item, "obj", None)
        own = getattr(fn, "_hypothesis_internal_use_settings", None)
        if getattr(fn, "is_hypothesis_test", False) and own is not None:
            fn._hypothesis_internal_use_settings = settings(
                own, max_examples=LONG_FACTOR * own.max_examples)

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


def capture_figures(monkeypatch, *modules) -> list:
    """The figures the plot ``modules`` save through ``liveteach.plots.style.save_figure``, in
    order (each still written to its file)."""
    from liveteach.plots import style
    figs = []

    def keep(fig, path, *a, **k):
        figs.append(fig)
        return style.save_figure(fig, path, *a, **k)

    for mod in modules:
        monkeypatch.setattr(mod, "save_figure", keep)
    return figs
