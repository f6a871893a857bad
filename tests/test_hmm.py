"""Tests of liveteach.models.hmm: hmmlearn equivalence, generation, refinement, bad input, files.

The forward-backward recursions themselves: tests/test_forward_backward.py."""
import warnings

import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

from liveteach.models.datasets import DEFAULT_GOAL, DEFAULT_START, kinesthetic_demos
from liveteach.models.hmm import HMM, topology_mask
from liveteach.storage.files import ModelFileError

try:  # the peer of the equivalence tests; every other test here runs without it
    from hmmlearn import hmm as hmmlearn_hmm
except ImportError:
    hmmlearn_hmm = None
needs_hmmlearn = pytest.mark.skipif(hmmlearn_hmm is None,
                                    reason="hmmlearn is not installed (it is in the test extra)")


def random_params(rng, S, M, D, topology):
    mask = topology_mask(S, topology)
    A = rng.uniform(0.2, 1.0, (S, S)) * mask
    A /= A.sum(axis=1, keepdims=True)
    pi = rng.uniform(0.1, 1.0, S) if topology == "ergodic" else np.eye(S)[0]
    pi = pi / pi.sum()
    w = rng.uniform(0.2, 1.0, (S, M))
    w /= w.sum(axis=1, keepdims=True)
    mu = rng.normal(size=(S, M, D)) * 2.0
    L = rng.normal(size=(S, M, D, D)) * 0.5
    cov = L @ np.swapaxes(L, -1, -2) + 0.3 * np.eye(D)
    return pi, A, w, mu, cov


def peer(params, S, M):
    ref = hmmlearn_hmm.GMMHMM(S, M, covariance_type="full", init_params="", params="stmcw",
                              n_iter=1, tol=-np.inf, implementation="log")
    ref.startprob_, ref.transmat_, ref.weights_, ref.means_, ref.covars_ = [
        np.array(a, copy=True) for a in params]
    return ref


def ours_vs_peer_after_step(new, ref):
    pairs = zip((new.startprob, new.transmat, new.weights, new.means, new.covariances),
                (ref.startprob_, ref.transmat_, ref.weights_, ref.means_, ref.covars_))
    return [(a, b) for a, b in pairs]


@pytest.fixture(scope="module")
def demos():
    return kinesthetic_demos(5, seed=0)


@pytest.fixture(scope="module")
def fitted(demos):
    return HMM(10).fit(demos)


# ---------------------------------------------------------------- hmmlearn equivalence
@needs_hmmlearn
@pytest.mark.parametrize("topology,S,M", [("ergodic", 4, 2), ("left-right", 5, 3),
                                          ("left-right", 3, 1), ("cyclic", 4, 2)])
def test_score_equals_hmmlearn(topology, S, M):
    rng = np.random.default_rng(S * 10 + M)
    params = random_params(rng, S, M, 3, topology)
    ours = HMM.from_params(*params, topology=topology, reg_covar=0.0, time_dim=None)
    ref = peer(params, S, M)
    for seed in range(3):
        X, _ = ours.sample(200 + 50 * seed, random_state=seed)
        a, b = ours.score(X), ref.score(X)
        assert abs(a - b) <= 1e-8 * abs(b)
    # With a time column the model normalises time to progress first: hmmlearn on that data.
    timed = HMM.from_params(*params, topology=topology, reg_covar=0.0, time_dim=0)
    X, _ = ours.sample(120, random_state=5)
    X[:, 0] = np.linspace(0.3, 2.7, len(X))
    Xn = X.copy()
    Xn[:, 0] = np.linspace(0.0, 1.0, len(X))
    assert abs(timed.score(X) - ref.score(Xn)) <= 1e-8 * abs(ref.score(Xn))
    # A sequence far from every state (scaled recursion underflows) still matches.
    far = ours.sample(50, random_state=9)[0] + 40.0
    assert abs(ours.score(far) - ref.score(far)) <= 1e-8 * abs(ref.score(far))


@needs_hmmlearn
@pytest.mark.parametrize("topology,S,M,reg", [("ergodic", 4, 2, 0.0), ("left-right", 5, 2, 1e-3),
                                              ("left-right", 4, 1, 0.0)])
def test_weighted_em_step_one_sequence_equals_hmmlearn(topology, S, M, reg):
    rng = np.random.default_rng(7 + S)
    params = random_params(rng, S, M, 3, topology)
    ours = HMM.from_params(*params, topology=topology, reg_covar=reg, time_dim=None)
    X, _ = ours.sample(300, random_state=1)
    new = ours.weighted_em_step([X], [1.0])
    ref = peer(params, S, M)  # hmmlearn's default priors are flat: the plain ML update
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref.fit(X)
    ref.covars_ = ref.covars_ + reg * np.eye(3)
    for a, b in ours_vs_peer_after_step(new, ref):
        np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-11)
    # Structural zeros kept, and the old model unchanged (a value).
    assert np.all(new.transmat[~topology_mask(S, topology)] == 0)
    np.testing.assert_array_equal(ours.means, params[3])


@needs_hmmlearn
def test_step_functions_on_arrays_equal_hmmlearn_and_leave_their_input():
    """baum_welch's pure functions, called on plain (read-only) arrays: one hmmlearn iteration."""
    from liveteach.models.hmm import baum_welch as bw
    rng = np.random.default_rng(21)
    S, M = 4, 2
    params = random_params(rng, S, M, 3, "ergodic")
    X = HMM.from_params(*params, reg_covar=0.0, time_dim=None).sample(250, random_state=2)[0]
    frozen = [np.array(a) for a in params]
    for a in frozen:
        a.flags.writeable = False  # a write into an input would raise
    pi, A, w, mu, cov = frozen
    em = bw.emissions(X, np.log(w), mu, bw.emission_factors(cov))
    stats, log_lik = bw.e_step([em], [1.0], pi, A)
    new = bw.m_step(stats, *frozen, 0.0)
    ref = peer(params, S, M)
    assert log_lik == pytest.approx(ref.score(X), rel=1e-10)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref.fit(X)
    for a, b in zip(new, (ref.startprob_, ref.transmat_, ref.weights_, ref.means_, ref.covars_)):
        np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-11)
    for a, b in zip(frozen, params):
        np.testing.assert_array_equal(a, b)


@needs_hmmlearn
def test_weighted_em_step_weights_equal_repeated_sequences():
    """Integer weights (2, 1) are the same as the first sequence given twice (hmmlearn)."""
    rng = np.random.default_rng(3)
    S, M = 4, 2
    params = random_params(rng, S, M, 2, "left-right")
    ours = HMM.from_params(*params, topology="left-right", reg_covar=0.0, time_dim=None)
    X1 = ours.sample(150, random_state=1)[0]
    X2 = ours.sample(220, random_state=2)[0]
    new = ours.weighted_em_step([X1, X2], [2.0, 1.0])
    ref = peer(params, S, M)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref.fit(np.concatenate([X1, X1, X2]), lengths=[150, 150, 220])
    for a, b in ours_vs_peer_after_step(new, ref):
        np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-11)
    # Scaling every weight leaves the update unchanged.
    again = ours.weighted_em_step([X1, X2], [0.2, 0.1])
    np.testing.assert_allclose(again.covariances, new.covariances, rtol=1e-10)


@needs_hmmlearn
def test_time_aligned_step_equals_brute_force_with_hmmlearn_posteriors():
    """align="time": posteriors of the time-only HMM (hmmlearn), then the SAPHARI M-step."""
    from scipy.stats import norm
    rng = np.random.default_rng(11)
    S, M, D = 4, 2, 3
    params = random_params(rng, S, M, D, "left-right")
    ours = HMM.from_params(*params, topology="left-right", reg_covar=1e-4, time_dim=0,
                           normalize_time=False)
    seqs = [ours.sample(n, random_state=n)[0] for n in (120, 90)]
    for X in seqs:
        X[:, 0] = np.sort(X[:, 0])  # a time column must not decrease
    w = np.array([0.3, 0.7])
    new = ours.weighted_em_step(seqs, w, align="time")

    pi, A, c, mu, cov = params
    t_only = peer((pi, A, c, mu[:, :, :1], cov[:, :, :1, :1]), S, M)
    t_only.n_features = 1
    t_only._check()  # sets hmmlearn's (flat) prior arrays used by its E-step statistics
    start, trans = np.zeros(S), np.zeros((S, S))
    n_ik = np.zeros((S, M))
    sum_x = np.zeros((S, M, D))
    scatter = np.zeros((S, M, D, D))
    for X, wd in zip(seqs, w):
        stats, _ = t_only._do_estep(X[:, :1], None)
        gamma = t_only.predict_proba(X[:, :1])                        # (T, S)
        dens = c[None] * norm.pdf(X[:, None, None, 0], mu[None, :, :, 0],
                                  np.sqrt(cov[None, :, :, 0, 0]))     # (T, S, M)
        g_ik = gamma[:, :, None] * dens / dens.sum(axis=2, keepdims=True)
        start += wd * stats["start"]
        trans += wd * stats["trans"]
        n_ik += wd * g_ik.sum(axis=0)
        sum_x += wd * np.einsum("tsm,td->smd", g_ik, X)
        dev = X[:, None, None, :] - mu[None]                          # old means
        scatter += wd * np.einsum("tsm,tsmd,tsme->smde", g_ik, dev, dev)
    np.testing.assert_allclose(new.startprob, start / start.sum(), atol=1e-12)
    np.testing.assert_allclose(new.transmat, trans / trans.sum(axis=1, keepdims=True),
                               rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(new.weights, n_ik / n_ik.sum(axis=1, keepdims=True), rtol=1e-8)
    np.testing.assert_allclose(new.means, sum_x / n_ik[:, :, None], rtol=1e-8, atol=1e-10)
    expected = scatter / n_ik[:, :, None, None] + 1e-4 * np.eye(D)
    np.testing.assert_allclose(new.covariances, expected, rtol=1e-8, atol=1e-10)


def test_covariance_statistics_centred_on_old_means():
    """Sigma' = ML scatter about the new mean + (mu' - mu)(mu' - mu)^T (report's formula)."""
    rng = np.random.default_rng(5)
    params = random_params(rng, 1, 1, 2, "ergodic")
    ours = HMM.from_params(*params, reg_covar=0.0, time_dim=None)
    X = rng.normal(size=(400, 2)) + 3.0
    new = ours.weighted_em_step([X], [1.0])
    shift = new.means[0, 0] - params[3][0, 0]
    expected = np.cov(X.T, bias=True) + np.outer(shift, shift)
    np.testing.assert_allclose(new.means[0, 0], X.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(new.covariances[0, 0], expected, rtol=1e-10)


# ---------------------------------------------------------------- fit and generation
def test_fit_converges_and_keeps_topology(fitted, demos):
    assert fitted.converged_ and 1 <= fitted.n_iter_ < fitted.max_iter
    assert np.all(fitted.transmat[~topology_mask(10, "left-right")] == 0)
    np.testing.assert_array_equal(fitted.startprob, np.eye(10)[0])
    # Baum-Welch does not lower the likelihood of the demonstrations below the initialisation.
    init = HMM(10, max_iter=1).fit(demos)
    assert sum(fitted.score(d) for d in demos) > sum(init.score(d) for d in demos)
    durations = [d[-1, 0] - d[0, 0] for d in demos]
    assert fitted.time_span == pytest.approx((0.0, np.mean(durations)))
    assert fitted.n_samples == pytest.approx(np.mean([len(d) for d in demos]))


def _resampled(demos, n):
    """Demonstrations resampled to n points along their own progress, shape (n_demos, n, 3)."""
    tau = np.linspace(0.0, 1.0, n)
    return np.array([[np.interp(tau, np.linspace(0, 1, len(d)), d[:, j]) for j in (1, 2, 3)]
                     for d in demos]).transpose(0, 2, 1)


def test_generated_trajectory_within_spread_smooth_and_timed(fitted, demos):
    X, cov = fitted.generate(return_cov=True)
    durations = [d[-1, 0] for d in demos]
    assert X[-1, 0] - X[0, 0] == pytest.approx(np.mean(durations), rel=1e-12)
    assert len(X) == int(round(np.mean([len(d) for d in demos])))
    R = _resampled(demos, len(X))
    lo, hi = R.min(axis=0), R.max(axis=0)
    margin = 0.003  # 3 mm: six times the sensor noise (the end extrapolates the last state)
    assert np.all(X[:, 1:] >= lo - margin) and np.all(X[:, 1:] <= hi + margin)
    # Starts and ends where the demonstrations do (within 5 mm).
    assert np.linalg.norm(X[0, 1:] - np.mean([d[0, 1:] for d in demos], axis=0)) < 0.005
    assert np.linalg.norm(X[-1, 1:] - np.asarray(DEFAULT_GOAL)) < 0.005
    # Smooth: finite-difference jerk bounded. A 1 mm step at 100 Hz has a third difference of
    # 3e-3 m / (0.01 s)^3 = 3000 m/s^3; a noiseless minimum-jerk motion peaks near 3 m/s^3.
    dt = X[1, 0] - X[0, 0]
    jerk = np.diff(X[:, 1:], 3, axis=0) / dt ** 3
    assert np.abs(jerk).max() < 150.0
    # The 2-sigma band is a real covariance and covers most demonstration samples.
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    sd = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
    inside = np.abs(R - X[None, :, 1:]) <= 2 * sd[None] + 0.001
    assert inside.mean() > 0.9


def test_generation_equals_gmr_package(fitted):
    """The time-driven regression is GMR with priors w_i c_ik (peer: the gmr package)."""
    gmr = pytest.importorskip("gmr")
    S, M, D = fitted.means.shape
    priors = (fitted.state_weights()[:, None] * fitted.weights).reshape(-1)
    peer_gmm = gmr.GMM(S * M, priors=priors, means=fitted.means.reshape(-1, D),
                       covariances=fitted.covariances.reshape(-1, D, D))
    X, cov = fitted.generate(n_steps=41, return_cov=True)
    tau = np.linspace(0.0, 1.0, 41)
    np.testing.assert_allclose(X[:, 1:], peer_gmm.predict([0], tau[:, None]), rtol=1e-9,
                               atol=1e-12)
    for i in (0, 13, 27, 40):
        mvn = peer_gmm.condition([0], tau[i:i + 1]).to_mvn()
        np.testing.assert_allclose(cov[i], mvn.covariance, rtol=1e-7, atol=1e-14)
    # The state weights are the expected share of frames under the chain (brute force).
    n = int(round(fitted.n_samples))
    p, occ = fitted.startprob.copy(), np.zeros(S)
    for _ in range(n):
        occ += p / n
        p = p @ fitted.transmat
    np.testing.assert_allclose(fitted.state_weights(), occ, rtol=1e-12)


def test_generate_duration_and_rate(fitted):
    X = fitted.generate(duration=3.0, rate=50.0)
    assert X.shape == (151, 4) and X[-1, 0] - X[0, 0] == pytest.approx(3.0)
    Y = fitted.generate(n_steps=31)
    assert Y.shape == (31, 4)
    # The same motion, slower: positions at the same progress agree.
    Z = fitted.generate(n_steps=31, duration=4.0)
    np.testing.assert_allclose(Z[:, 1:], Y[:, 1:], atol=1e-12)
    with pytest.raises(ValueError, match="n_steps or rate"):
        fitted.generate(n_steps=10, rate=10.0)
    with pytest.raises(ValueError, match="duration"):
        fitted.generate(duration=-1.0)


def test_generate_without_time_dimension_by_occupancy():
    rng = np.random.default_rng(2)
    params = random_params(rng, 3, 2, 2, "left-right")
    h = HMM.from_params(*params, topology="left-right", time_dim=None, n_samples=60)
    X, cov = h.generate(return_cov=True)
    assert X.shape == (60, 2)
    # Brute force: x(t) = sum_i (pi A^t)_i sum_k c_ik mu_ik.
    p = params[0].copy()
    state_means = np.einsum("sm,smd->sd", params[2], params[3])
    for t in range(60):
        np.testing.assert_allclose(X[t], p @ state_means, rtol=1e-10, atol=1e-12)
        p = p @ params[1]
    assert np.all(np.linalg.eigvalsh(cov) > 0)


# ---------------------------------------------------------------- refinement
def test_refine_four_times_reaches_new_goal_and_keeps_start(fitted):
    new_goal = np.asarray(DEFAULT_GOAL) + np.array([0.0, 0.0, 0.100])
    X0 = fitted.generate()
    m = fitted
    errors = []
    for r in range(4):
        demo = kinesthetic_demos(1, goal=new_goal, seed=100 + r)[0]
        m = m.refine(demo, forgetting=0.5)
        G = m.generate()
        errors.append(np.linalg.norm(G[-1, 1:] - new_goal))
        assert np.linalg.norm(G[0, 1:] - X0[0, 1:]) < 0.002
    assert errors[-1] < 0.010
    # Each refinement halves the remaining offset, (1 - eta)^k of 100 mm, give or take the new
    # demonstrations' own scatter (measured 50.2, 24.9, 12.9, 7.3 mm: within 1.5 mm)
    expected = 0.100 * 0.5 ** np.arange(1, 5)
    np.testing.assert_allclose(errors, expected, atol=0.0015)
    # The original model is untouched (models are values).
    np.testing.assert_array_equal(fitted.generate(), X0)


def test_refine_joint_alignment_misses_the_far_goal(fitted):
    """Why refine aligns by time: the joint E-step leaves the end state where it was."""
    new_goal = np.asarray(DEFAULT_GOAL) + np.array([0.0, 0.0, 0.100])
    m = fitted
    for r in range(4):
        m = m.refine(kinesthetic_demos(1, goal=new_goal, seed=100 + r)[0], 0.5, align="joint")
    assert np.linalg.norm(m.generate()[-1, 1:] - new_goal) > 0.020


def test_fit_time_aligned_no_route_splitting_and_smooth_refinements(demos):
    plain = HMM(10).fit(demos)
    timed = HMM(10).fit(demos, align="time")
    assert timed.converged_
    one_frame = [int((np.array([h.posteriors(d).sum(0) for d in demos]) < 2).sum())
                 for h in (plain, timed)]
    assert one_frame[0] >= 5 and one_frame[1] == 0  # plain ML gives states to some demos only
    assert np.all(np.diff(timed.means[:, 0, 0]) > 0)  # states ordered in time
    new_goal = np.asarray(DEFAULT_GOAL) + np.array([0.0, 0.0, 0.100])
    m = timed
    for r in range(4):
        m = m.refine(kinesthetic_demos(1, goal=new_goal, seed=100 + r)[0], 0.5)
        G = m.generate()
        dt = G[1, 0] - G[0, 0]
        assert np.abs(np.diff(G[:, 1:], 3, axis=0)).max() / dt ** 3 < 150.0
    assert np.linalg.norm(G[-1, 1:] - new_goal) < 0.010


def test_commands_fit_refine_plot(tmp_path, demos):
    from liveteach.cli import main
    from liveteach.models.datasets import COLUMNS
    from liveteach.storage.files import save_demo_csv
    paths = []
    for i, d in enumerate(demos):
        paths.append(str(tmp_path / f"demo{i}.csv"))
        save_demo_csv(paths[-1], d, COLUMNS)
    new = tmp_path / "new.csv"
    save_demo_csv(new, kinesthetic_demos(1, goal=(0.55, 0.12, 0.35), seed=5)[0], COLUMNS)
    model, refined, png = tmp_path / "m.npz", tmp_path / "r.npz", tmp_path / "f.png"
    assert main(["hmm-fit", *paths, "--states", "6", "-o", str(model)]) == 0
    h = HMM.load(model)
    # The command fits exactly what the library fits (CSV keeps 10 significant digits).
    ref = HMM(6).fit([np.loadtxt(p, delimiter=",", skiprows=1) for p in paths])
    np.testing.assert_allclose(h.means, ref.means, rtol=1e-9, atol=1e-12)
    assert main(["hmm-refine", str(model), str(new), "--forgetting", "0.5", "-o",
                 str(refined)]) == 0
    r = HMM.load(refined)
    expected = h.refine(np.loadtxt(new, delimiter=",", skiprows=1), 0.5)
    np.testing.assert_allclose(r.means, expected.means, rtol=1e-9, atol=1e-12)
    assert main(["hmm-plot", str(refined), "--demos", *paths, "-o", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["hmm-refine", str(model), str(new), "--forgetting", "2", "-o",
                 str(refined)]) == 2


def test_refine_eta_one_copies_the_new_demo_statistics(fitted):
    demo = kinesthetic_demos(1, seed=42)[0]
    a = fitted.refine(demo, forgetting=1.0)
    b = fitted.weighted_em_step([demo], [1.0], align="time")
    np.testing.assert_allclose(a.means, b.means, rtol=1e-12)
    np.testing.assert_allclose(a.covariances, b.covariances, rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(a.transmat, b.transmat, rtol=1e-12, atol=1e-15)
    assert a.time_span == pytest.approx((0.0, demo[-1, 0]))


# ---------------------------------------------------------------- bad input
def test_bad_input_errors(fitted, demos):
    h = HMM(10)
    with pytest.raises(ValueError, match=r"sequences\[1\] has 5 frames, fewer than n_states"):
        h.fit([demos[0], demos[1][:5]])
    bad = demos[0].copy()
    bad[7, 2] = np.nan
    with pytest.raises(ValueError, match=r"sequences\[0\].*row 7, column 2"):
        h.fit([bad])
    bad[7, 2] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        fitted.refine(bad, 0.5)
    with pytest.raises(ValueError, match=r"sequences\[1\] has 3 columns, expected 4"):
        h.fit([demos[0], demos[1][:, :3]])
    with pytest.raises(ValueError, match="X has 3 columns"):
        fitted.score(demos[0][:, :3])
    for eta in (0.0, -0.1, 1.5, np.nan, "x"):
        with pytest.raises(ValueError, match="forgetting"):
            fitted.refine(demos[0], forgetting=eta)
    backwards = demos[0][::-1].copy()
    with pytest.raises(ValueError, match="time .* decreases at row 1"):
        h.fit([backwards])
    with pytest.raises(ValueError, match="weights"):
        fitted.weighted_em_step(demos[:2], [1.0, -1.0])
    with pytest.raises(ValueError, match="topology"):
        HMM(3, topology="bakis")


def test_from_params_validation():
    rng = np.random.default_rng(0)
    pi, A, w, mu, cov = random_params(rng, 3, 2, 2, "left-right")
    A_bad = A.copy()
    A_bad[1, 1] += 0.1
    with pytest.raises(ValueError, match="transmat row 1 sums to"):
        HMM.from_params(pi, A_bad, w, mu, cov)
    with pytest.raises(ValueError, match="startprob sums to"):
        HMM.from_params(pi * 0.5, A, w, mu, cov)
    with pytest.raises(ValueError, match="weights state 2 sums to"):
        HMM.from_params(pi, A, w * np.array([[1.0], [1.0], [0.5]]), mu, cov)
    A_cyc = A.copy()
    A_cyc[2] = [0.5, 0.0, 0.5]
    with pytest.raises(ValueError, match=r"transmat\[2, 0\].*left-right"):
        HMM.from_params(pi, A_cyc, w, mu, cov, topology="left-right")
    HMM.from_params(pi, A_cyc, w, mu, cov, topology="cyclic")  # allowed there
    cov_bad = cov.copy()
    cov_bad[1, 0] = -np.eye(2)
    with pytest.raises(ValueError, match="state 1, mixture 0 is not positive definite"):
        HMM.from_params(pi, A, w, mu, cov_bad)
    with pytest.raises(ValueError, match="means must have shape"):
        HMM.from_params(pi, A, w, mu[:, :1], cov)
    with pytest.raises(ValueError, match="no parameters"):
        HMM(3).score(np.zeros((4, 2)))


def test_degenerate_demos_robot_standing_still():
    t = np.arange(200) / 100.0
    still = [np.column_stack([t, np.tile([0.5, 0.1, 0.3], (200, 1))]) for _ in range(3)]
    h = HMM(5).fit(still)
    for a in (h.startprob, h.transmat, h.weights, h.means, h.covariances):
        assert np.all(np.isfinite(a))
    assert np.all(np.linalg.eigvalsh(h.covariances) > 0)
    X, cov = h.generate(return_cov=True)
    np.testing.assert_allclose(X[:, 1:] - [0.5, 0.1, 0.3], 0.0, atol=1e-9)
    assert np.isfinite(h.score(still[0]))
    assert np.all(np.isfinite(h.refine(still[0], 0.5).means))


# ---------------------------------------------------------------- invariants (hypothesis)
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), S=st.integers(1, 5), M=st.integers(1, 3),
       topology=st.sampled_from(["left-right", "cyclic", "ergodic"]),
       shift=st.floats(0.0, 30.0))
def test_posteriors_sum_to_one_and_covariances_stay_pd(seed, S, M, topology, shift):
    rng = np.random.default_rng(seed)
    params = random_params(rng, S, M, 2, topology)
    h = HMM.from_params(*params, topology=topology, reg_covar=1e-6, time_dim=None)
    X = h.sample(40, random_state=seed)[0] + shift
    gamma = h.posteriors(X)
    np.testing.assert_allclose(gamma.sum(axis=1), 1.0, atol=1e-10)
    assert np.all(gamma >= 0)
    new = h.weighted_em_step([X, X[:S + 3]], [0.7, 0.3])
    assert np.all(np.linalg.eigvalsh(new.covariances) > 0)
    np.testing.assert_allclose(new.transmat.sum(axis=1), 1.0, atol=1e-12)
    assert np.all(new.transmat[params[1] == 0] == 0)


@settings(max_examples=15, deadline=None)
@given(eta=st.floats(0.01, 1.0), seed=st.integers(0, 10_000),
       dz=st.floats(-0.1, 0.1))
# a demonstration that ends 8.2 mm from its nominal goal (the person's noise): the refinement
# goes where it was guided, not to the nominal goal (found by a random run)
@example(eta=1.0, seed=596, dz=0.0)
def test_refine_invariants(fitted, eta, seed, dz):
    goal = np.asarray(DEFAULT_GOAL) + np.array([0.0, 0.0, dz])
    demo = kinesthetic_demos(1, goal=goal, seed=seed)[0]
    new = fitted.refine(demo, forgetting=eta)
    assert np.all(np.linalg.eigvalsh(new.covariances) > 0)
    np.testing.assert_allclose(new.transmat.sum(axis=1), 1.0, atol=1e-12)
    assert np.all(new.transmat[~topology_mask(10, "left-right")] == 0)
    old_end, new_end = fitted.generate()[-1, 1:], new.generate()[-1, 1:]
    # The end point moves toward where the demonstration ended (the person's noise puts that up
    # to ~8 mm from the nominal goal), never past the old distance (+3 mm).
    demo_end = demo[-1, 1:]
    assert np.linalg.norm(new_end - demo_end) <= np.linalg.norm(old_end - demo_end) + 0.003


# ---------------------------------------------------------------- files
def test_save_load_round_trip(tmp_path, fitted):
    path = tmp_path / "model.npz"
    fitted.save(path)
    back = HMM.load(path)
    for a, b in zip((fitted.startprob, fitted.transmat, fitted.weights, fitted.means,
                     fitted.covariances),
                    (back.startprob, back.transmat, back.weights, back.means, back.covariances)):
        np.testing.assert_array_equal(a, b)
    assert back.time_span == fitted.time_span and back.n_samples == fitted.n_samples
    assert (back.topology, back.time_dim, back.normalize_time) == ("left-right", 0, True)
    np.testing.assert_array_equal(back.generate(), fitted.generate())
    with pytest.raises(ValueError):
        fitted.means[0, 0, 0] = 1.0  # read-only
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ModelFileError):
        HMM.load(tmp_path / "junk.npz")


def test_fitted_attributes_have_a_trailing_underscore_and_old_names_read_only(tmp_path, fitted,
                                                                              demos):
    durations = [d[-1, 0] - d[0, 0] for d in demos]
    assert fitted.time_span_ == pytest.approx((0.0, np.mean(durations)))
    assert fitted.n_samples_ == pytest.approx(np.mean([len(d) for d in demos]))
    # the names before scikit-learn's style stay, as read-only aliases
    assert fitted.time_span == fitted.time_span_ and fitted.n_samples == fitted.n_samples_
    with pytest.raises(AttributeError):
        fitted.n_samples = 3.0
    with pytest.raises(AttributeError):
        fitted.time_span = (0.0, 1.0)
    # the file keeps its keys (an interface): "time_span" and "n_samples"
    from liveteach.storage.files import load_arrays
    fitted.save(tmp_path / "m.npz")
    header, _ = load_arrays(tmp_path / "m.npz", "HMM", ("startprob",))
    assert header["time_span"] == list(fitted.time_span_)
    assert header["n_samples"] == fitted.n_samples_
    assert "time_span_" not in header and "n_samples_" not in header
    refined = fitted.refine(demos[0])  # every derived model has them too
    assert refined.time_span_ is not None and refined.n_samples == refined.n_samples_
    unfitted = HMM(3)
    assert unfitted.time_span_ is None and unfitted.n_samples is None


def test_refine_forgetting_weighs_the_new_demo_eta_and_the_model_one_minus_eta(fitted):
    """eta = 0.25: the same step as the new demonstration once and the model's generated
    trajectory three times, all weighted alike (weights scale the statistics of their sequence;
    the repeated-sequence equivalence itself is checked against hmmlearn above)."""
    demo = kinesthetic_demos(1, seed=42)[0]
    a = fitted.refine(demo, forgetting=0.25)
    gen = fitted.generate()
    b = fitted.weighted_em_step([demo, gen, gen, gen], [1.0, 1.0, 1.0, 1.0], align="time")
    np.testing.assert_allclose(a.means, b.means, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(a.covariances, b.covariances, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(a.transmat, b.transmat, rtol=1e-10, atol=1e-14)
