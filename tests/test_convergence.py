"""The one stopping rule of every EM loop (liveteach.numerics.convergence), checked on the monitor and on
each loop against the same loop written out with the public one-step functions."""
import numpy as np
import pytest
from hypothesis import given, strategies as st

import liveteach as lt
from liveteach.numerics.convergence import ConvergenceMonitor
from liveteach.models.datasets import kinesthetic_demos
from liveteach.models.partial import direct_update

from conftest import TWO_PI, rhythmic_demo


def _drive(values, tol, n_iter):
    """The loop shape of GMM.fit / HMM.fit / direct_update over a list of E-step values."""
    mon = ConvergenceMonitor(tol, n_iter)
    evaluated = 0
    while mon.running:
        v = values[evaluated]
        evaluated += 1
        if mon.report(v):
            break
    return mon, evaluated


@given(st.lists(st.floats(-100, 100), min_size=1, max_size=30), st.floats(0, 5),
       st.integers(-2, 40))
def test_monitor_stops_at_the_first_small_change(values, tol, n_iter):
    values = values + [values[-1]] * 2  # a constant tail: always converges if reached
    n_iter = min(n_iter, len(values) - 1)
    mon, evaluated = _drive(values, tol, n_iter)
    small = [i for i in range(1, len(values)) if abs(values[i] - values[i - 1]) < tol]
    first = small[0] if small else None
    if first is not None and first < n_iter:
        # converged at the first small change, after `first` M-steps, without the budget
        assert mon.converged and mon.iter == first and evaluated == first + 1
    else:
        # the budget ran out: n_iter M-steps, their result never evaluated
        assert not mon.converged and mon.iter == max(n_iter, 0) == evaluated
    assert mon.history == [float(v) for v in values[:evaluated]]


def test_monitor_rule_is_the_absolute_change():
    mon = ConvergenceMonitor(0.1, 10)
    assert not mon.report(-5.0)           # the first report never converges
    assert not mon.report(-4.0)           # +1 > tol
    assert not mon.report(-4.5)           # a decrease of 0.5 > tol: still moving, not converged
    assert mon.report(-4.45)              # |+0.05| < tol
    assert mon.converged and mon.iter == 3 and mon.history == [-5.0, -4.0, -4.5, -4.45]
    nan = ConvergenceMonitor(1.0, 5)
    assert not nan.report(float("nan")) and not nan.report(float("nan"))
    assert not ConvergenceMonitor(1.0, 0).running


# ---------------------------------------------------------------- the loops
@pytest.fixture(scope="module")
def gmm_data():
    return rhythmic_demo(n=400, noise=3e-3, seed=3)


def test_gmm_fit_is_em_steps_until_the_rule(gmm_data):
    X = gmm_data
    fit = lt.GMM(4, periodic={0: TWO_PI}).fit(X)
    n = fit.n_iter_
    assert fit.converged_ and 2 <= n < fit.max_iter
    # the same loop by hand: one M-step from the initialisation, then em_step
    models = [lt.GMM(4, periodic={0: TWO_PI}, max_iter=1).fit(X)]
    while len(models) < n:
        models.append(models[-1].em_step(X))
    ll = [m.score(X) for m in models]  # ll[j - 1]: after j M-steps
    for j in range(1, n - 1):
        assert abs(ll[j] - ll[j - 1]) >= fit.tol
    assert abs(ll[n - 1] - ll[n - 2]) < fit.tol
    np.testing.assert_allclose(fit.means, models[n - 1].means, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(fit.covariances, models[n - 1].covariances, rtol=1e-12,
                               atol=1e-18)
    # a budget below n: exactly that many M-steps, not converged
    short = lt.GMM(4, periodic={0: TWO_PI}, max_iter=n - 1).fit(X)
    assert (short.n_iter_, short.converged_) == (n - 1, False)
    np.testing.assert_allclose(short.means, models[n - 2].means, rtol=1e-12, atol=1e-15)


def test_direct_update_counts_its_m_steps(gmm_data):
    model = lt.GMM(4, periodic={0: TWO_PI}).fit(gmm_data)
    batch = rhythmic_demo(n=150, noise=3e-3, seed=4, amplitude=0.06)
    full = direct_update(model, batch)
    n = full.n_iter_
    assert n >= 2
    ll = [model.score(batch)] + [direct_update(model, batch, max_iter=j).score(batch)
                                 for j in range(1, n + 1)]
    for j in range(1, n):
        assert abs(ll[j] - ll[j - 1]) >= model.tol
    assert abs(ll[n] - ll[n - 1]) < model.tol  # stopped after n M-steps, by the rule
    same = direct_update(model, batch, max_iter=n)
    np.testing.assert_array_equal(same.means, full.means)
    assert same.n_iter_ == n and direct_update(model, batch, max_iter=n - 1).n_iter_ == n - 1


@pytest.fixture(scope="module")
def demos():
    return kinesthetic_demos(3, seed=1)


def test_hmm_fit_is_baum_welch_steps_until_the_rule(demos):
    fit = lt.HMM(5).fit(demos)
    n = fit.n_iter_
    assert fit.converged_ and 2 <= n < fit.max_iter
    n_frames = sum(len(d) for d in demos)
    models = [lt.HMM(5, max_iter=1).fit(demos)]
    while len(models) < n:
        models.append(models[-1].weighted_em_step(demos, np.ones(len(demos))))
    ll = [sum(m.score(d) for d in demos) / n_frames for m in models]
    for j in range(1, n - 1):
        assert abs(ll[j] - ll[j - 1]) >= fit.tol
        # the HMM's likelihood rose at every step here, so the signed rule it had before
        # (ll - prev < tol) stops at the same iteration
        assert ll[j] - ll[j - 1] > -fit.tol
    assert abs(ll[n - 1] - ll[n - 2]) < fit.tol
    np.testing.assert_allclose(fit.means, models[n - 1].means, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(fit.transmat, models[n - 1].transmat, rtol=1e-10, atol=1e-13)


def test_direct_update_never_changes_the_model_it_is_given(gmm_data):
    """Models are values: with no M-step to run (max_iter=0) the result is still a new model,
    and the input keeps its own sample count."""
    model = lt.GMM(3, random_state=0).fit(gmm_data[:200])
    n0 = model.n_samples_
    out = direct_update(model, gmm_data[200:260], max_iter=0)
    assert out is not model and model.n_samples_ == n0 and out.n_samples_ == n0 + 60
    np.testing.assert_array_equal(out.means, model.means)
    assert out.n_iter_ == 0
