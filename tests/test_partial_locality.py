"""What each variant of ``partial_update`` does to the rest of the skill (issue 14; the numbers
are the README's).

A correction over part of the input, one update at the seed's alpha = 10, measured as the change
of the GMR reproduction outside the corrected range:

- rhythmic, the README's tour (peg up over phase 0.3..1.3 rad): "seed" 26 mm at phase 1.86,
  "keep" 0.12 mm;
- point-to-point, time as the input, the case's handwritten demonstrations (y raised 5 mm over
  t = 0.33..0.67): "keep" about half of "seed" beyond the corrected range;
- point-to-point, a DiscretePhase as the input, simulated kinesthetic demonstrations whose
  components straddle the corrected range: "keep" moves the rest MORE than "seed" (a component
  keeps its phase extent, and the line refitted to the part the batch covers is extrapolated
  over the rest of it); "local", the default, which also weighs the batch against each
  component's own data outside the corrected range, moves it least.
"""
from pathlib import Path

import numpy as np
import pytest

import liveteach as lt
from liveteach.models.datasets import kinesthetic_demos
from liveteach.numerics.phase import DiscretePhase

DATA = Path(__file__).parent / "data"
TWO_PI = 2 * np.pi


def _changes(model, batch, grid, outside):
    """Largest and rms change (mm) of the reproduction on ``grid[outside]``, per variant."""
    before = model.predict(grid)
    out = {}
    for variant in ("seed", "keep", "local"):
        new = lt.partial_update(model, batch, alpha=10.0, input_marginal=variant)
        d = np.linalg.norm(new.predict(grid) - before, axis=1)[outside] * 1e3
        out[variant] = (d.max(), np.sqrt(np.mean(d ** 2)), new)
    return out


def test_rhythmic_tour_keep_is_local():
    # the README's tour, as written there
    t = np.arange(0, 10, 1e-3)
    X = np.c_[lt.RhythmicPhase(period=10.0)(t),
              0.03 - 0.04 * np.exp(-0.5 * ((t % 2.5 - 1.25) / 0.35) ** 4)]
    model = lt.GMM(15, periodic={0: TWO_PI}).fit(X)
    s = np.random.default_rng(0).uniform(0.3, 1.3, 3000)
    batch = np.c_[s, np.full_like(s, 0.03)]
    g = np.linspace(0, TWO_PI, 2000, endpoint=False)
    at = np.array([1.86])
    c = _changes(model, batch, g, (g < 0.0) | (g > 1.6))  # 0.3 rad past the corrected range
    seed_at = abs(c["seed"][2].predict(at)[0, 0] - model.predict(at)[0, 0]) * 1e3
    keep_at = abs(c["keep"][2].predict(at)[0, 0] - model.predict(at)[0, 0]) * 1e3
    assert 25.0 < seed_at < 27.5  # measured 26.2 mm
    assert keep_at < 0.2  # measured 0.12 mm
    local_at = abs(c["local"][2].predict(at)[0, 0] - model.predict(at)[0, 0]) * 1e3
    assert local_at < 0.05  # measured 0.006 mm
    assert c["seed"][0] > 25.0 and c["keep"][0] < 0.25  # measured 26.3 and 0.17 mm
    assert c["local"][0] < 0.15  # measured 0.11 mm
    # both learn the correction: the peg stays up (30 mm) over the corrected range
    inside = np.linspace(0.5, 1.1, 50)
    for variant in ("seed", "keep", "local"):
        assert np.all(c[variant][2].predict(inside)[:, 0] > 0.025)


def test_point_to_point_time_input_keep_is_more_local():
    model = lt.GMM.load(DATA / "keep_unreached_model.npz")  # input: time, 0..1
    batch = np.load(DATA / "keep_unreached_batch.npy")  # y raised 5 mm over t = 0.33..0.67
    g = np.linspace(0, 1, 1001)
    near = _changes(model, batch, g, (g < 0.28) | (g > 0.72))
    far = _changes(model, batch, g, (g < 0.23) | (g > 0.77))
    # measured: rms 0.786 / 0.455 mm beyond 0.05, max 0.697 / 0.316 mm beyond 0.1
    assert near["seed"][1] > 0.7 and near["keep"][1] < 0.52
    assert far["seed"][0] > 0.6 and far["keep"][0] < 0.36
    # "local": rms 0.075 mm beyond 0.05, max 0.150 mm beyond 0.1
    assert near["local"][1] < 0.12 and far["local"][0] < 0.2
    t = np.linspace(0.4, 0.6, 50)
    for variant in ("seed", "keep", "local"):  # measured 4.77, 4.63 and 4.77 mm
        dy = near[variant][2].predict(t)[:, 1] - model.predict(t)[:, 1]
        assert 0.0044 < dy.mean() < 0.0050


@pytest.fixture(scope="module")
def discrete_model():
    demos = kinesthetic_demos(5, seed=0)
    X = np.vstack([np.c_[DiscretePhase(d[-1, 0])(d[:, 0]), d[:, 1:]] for d in demos])
    return lt.GMM(8, random_state=0).fit(X), X


def test_point_to_point_discrete_phase_local_where_keep_is_not(
        discrete_model):
    """The limit of "keep": a correction of z by 10 mm over phase 0.10..0.25 of a skill whose
    components are wide (8 over the whole motion; one at 0.30 +- 0.08 is half covered)."""
    model, X = discrete_model
    rng = np.random.default_rng(0)
    s = rng.uniform(0.10, 0.25, 3000)
    batch = np.c_[s, model.predict(s) + [0.0, 0.0, 0.01]]
    g = np.linspace(X[:, 0].min(), 1.0, 1000)
    c = _changes(model, batch, g, (g < 0.10) | (g > 0.25))
    # measured: max 29.8 mm (seed) and 53.4 mm (keep) outside the corrected range
    assert 25.0 < c["seed"][0] < 35.0
    assert 45.0 < c["keep"][0] < 60.0
    # "local" weighs the batch against each component's own data outside it: 5.5 mm at most,
    # next to the corrected range, 2.6 mm beyond 0.05 of it
    assert c["local"][0] < 7.0
    far = _changes(model, batch, g, (g < 0.05) | (g > 0.30))
    assert far["local"][0] < 3.5 and far["seed"][0] > 20.0
    inside = np.linspace(0.13, 0.22, 50)
    for variant in ("seed", "keep", "local"):  # all learn the 10 mm inside (9.8 to 10.6 mm)
        dz = c[variant][2].predict(inside)[:, 2] - model.predict(inside)[:, 2]
        assert 0.0085 < dz.mean() < 0.011
