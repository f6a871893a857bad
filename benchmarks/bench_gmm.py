"""Benchmarks of the GMM side against scikit-learn and gmr, on identical data in one run.

Rows: the mini-batch partial update (N=3000, K=15, D=2 and D=4; a batch over a fifth of the cycle,
as an operator's correction is, and a batch over the whole cycle; each call on a model with nothing
computed on it yet, as the learner's are) against scikit-learn's E-step + M-step from the same
parameters (``_e_step`` + ``_m_step`` themselves, as bench_hmm times hmmlearn's; its ``fit(max_iter=1)``,
which adds input checks and a second E-step, is given in the note); the full fit of a 30 s
demonstration at 1 kHz (K=15) against scikit-learn ``GaussianMixture`` and gmr ``from_samples``,
with iterations and scores; one scalar GMR query against gmr's ``predict``.
"""
from __future__ import annotations

import time
import warnings

import numpy as np

TWO_PI = 2 * np.pi


def median_spread(fn, repeats: int, number: int = 1):
    """Median and inter-quartile range of the time of ``fn`` in ms (``number`` calls per sample)."""
    fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        ts.append((time.perf_counter() - t0) / number * 1e3)
    q1, med, q3 = np.percentile(ts, [25, 50, 75])
    return float(med), float(q3 - q1)


def _row(name, ours, peer_name, peer, note=""):
    return {"name": name, "ours_ms_median": ours[0], "ours_ms_spread": ours[1], "peer": peer_name,
            "peer_ms_median": peer[0] if peer else None,
            "ratio": ours[0] / peer[0] if peer else None, "note": note}


def demonstration(seconds: float = 30.0, period: float = 10.0, D: int = 2, seed: int = 0):
    """A rhythmic demonstration at 1 kHz: (phase, D-1 positions in m)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, seconds, 1e-3)
    s = (TWO_PI * t / period) % TWO_PI
    cols = [s]
    for j in range(D - 1):
        y = 0.03 * np.ones_like(t)
        for c in (0.125, 0.375, 0.625, 0.875):
            y -= 0.04 * np.exp(-0.5 * ((s / TWO_PI - c + 0.02 * j) / 0.035) ** 4)
        cols.append(y + 5e-4 * rng.standard_normal(len(t)))
    return np.c_[tuple(cols)]


def machine_rates(repeats: int = 5) -> tuple[float, float]:
    """This machine's dgemm rate (FLOP/s, 600 x 600 products) and numpy exp rate (exp/s)."""
    a = np.random.default_rng(0).random((600, 600))
    gemm_ms, _ = median_spread(lambda: a @ a, repeats)
    x = -np.random.default_rng(1).random(1_000_000) * 50
    exp_ms, _ = median_spread(lambda: np.exp(x), repeats)
    return 2 * 600 ** 3 / (gemm_ms * 1e-3), 1e6 / (exp_ms * 1e-3)


def partial_update_work(N: int, K: int, D: int) -> tuple[float, float]:
    """Floating-point operations and exps one partial update must do (N points, K components).

    The two log-density sets (joint and phase marginal) over F = 1 + D + D(D+1)/2 quadratic
    features: 2 * (2K) * F * N; the weighted moments: 2 * K * F * N; about 6 passes of 2K * N
    for clipping, normalising and summing. Exps: one per (component, point) per set, 2 K N.
    """
    F = 1 + D + D * (D + 1) // 2
    flops = 2 * (2 * K) * F * N + 2 * K * F * N + 6 * 2 * K * N
    return float(flops), float(2 * K * N)


def fresh_models(model, n: int):
    """An iterator over n copies of ``model`` with nothing computed on them yet (made here,
    outside the timed calls)."""
    return iter([model.updated(model.means, model.covariances) for _ in range(n)])


def sklearn_em_step(model, batch):
    """scikit-learn's EM step on ``batch`` from ``model``'s parameters, two ways to time it.

    Returns ``(step, fit)``: ``step()`` runs ``GaussianMixture._e_step`` + ``_m_step`` (sklearn
    1.3-1.9 names; the parameters are reset first, a reassignment of three arrays), the peer's E-
    and M-step themselves, as bench_hmm times hmmlearn's ``_do_estep`` + ``_do_mstep``;
    ``fit()`` runs ``fit(max_iter=1)``, which adds the input validation, the initialisation from
    the given parameters and a final E-step (about twice the step's time). Both give the same
    parameters (checked here).
    """
    from sklearn.mixture import GaussianMixture
    from sklearn.mixture._gaussian_mixture import _compute_precision_cholesky
    precisions = np.linalg.inv(model.covariances)
    sk = GaussianMixture(len(model.priors), covariance_type="full", reg_covar=model.reg_covar,
                         max_iter=1, tol=0, weights_init=model.priors, means_init=model.means,
                         precisions_init=precisions)

    def fit():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sk.fit(batch)
    fit()
    after_fit = (sk.weights_.copy(), sk.means_.copy(), sk.covariances_.copy())
    start = (np.asarray(model.priors, dtype=float), np.asarray(model.means, dtype=float),
             _compute_precision_cholesky(np.asarray(model.covariances, dtype=float), "full"))

    def step():
        sk.weights_, sk.means_, sk.precisions_cholesky_ = start
        _, log_resp = sk._e_step(batch)
        sk._m_step(batch, log_resp)
    step()
    for a, b in zip(after_fit, (sk.weights_, sk.means_, sk.covariances_)):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-15)
    return step, fit


def partial_rows(repeats: int) -> list[dict]:
    import liveteach as lt
    from liveteach.models import partial_estep
    from liveteach.numerics.quadratic import Design
    rows = []
    gemm_rate, exp_rate = machine_rates()
    for D in (2, 4):
        X = demonstration(10.0, D=D)
        model = lt.GMM(15, periodic={0: TWO_PI}).fit(X)
        rng = np.random.default_rng(1)
        for label, lo, hi in (("fifth of the cycle", 0.5, 0.5 + TWO_PI / 5),
                              ("whole cycle", 0.0, TWO_PI),
                              ("fifth of the cycle across phase 0", -TWO_PI / 10, TWO_PI / 10)):
            s = np.sort(rng.uniform(lo, hi, 3000)) % TWO_PI
            batch = np.c_[s, model.predict(s) + 0.01]

            # as in the learner: every update starts from the model the last one made, with
            # nothing computed on it yet (its per-model terms are part of the update)
            fresh = fresh_models(model, 2 * (1 + repeats * 5))

            def ours():
                lt.partial_update(next(fresh), batch, alpha=10.0, input_marginal="seed")
            t_ours = median_spread(ours, repeats, 5)

            def ours_default():  # the library's default, input_marginal="local"
                lt.partial_update(next(fresh), batch, alpha=10.0)
            t_local = median_spread(ours_default, repeats, 5)
            res = partial_estep.pruned_moments(
                model, Design(batch, model.periodic, centre_arc=True), 0, 10.0)
            kept = 15 if res is None or res.keep is None else len(res.keep)
            peer, peer_fit = sklearn_em_step(model, batch)
            floors = []
            for K in (15, kept):
                flops, exps = partial_update_work(3000, K, D)
                floors.append((flops, exps, (flops / gemm_rate + exps / exp_rate) * 1e3))
            (flops, exps, floor_ms), (_, _, floor_kept) = floors
            t_peer = median_spread(peer, repeats)
            t_peer_fit = median_spread(peer_fit, repeats)
            rows.append(_row(f"partial_update N=3000 K=15 D={D}, batch over {label}", t_ours,
                             "sklearn GaussianMixture _e_step + _m_step from the same "
                             "parameters", t_peer,
                             note=f"input_marginal='seed' (the learner's); the library's "
                                  f"default input_marginal='local' {t_local[0]:.3f} ms; "
                                  f"sklearn fit(max_iter=1) "
                                  f"{t_peer_fit[0]:.3f} ms (input checks and a second E-step "
                                  f"added); {kept} of 15 components reach the "
                                  f"batch; floor {floor_ms:.3f} ms "
                                  f"for all 15 ({flops / 1e6:.2f} MFLOP at "
                                  f"{gemm_rate / 1e9:.0f} GFLOP/s + {exps / 1e3:.0f}k exp at "
                                  f"{exp_rate / 1e9:.2f} G/s), {floor_kept:.3f} ms for the "
                                  f"{kept}: {100 * floor_kept / t_ours[0]:.0f}% of this "
                                  f"machine's rate"))
    return rows


def fit_rows(repeats: int) -> list[dict]:
    import liveteach as lt
    from sklearn.mixture import GaussianMixture
    from gmr import GMM as GmrGMM
    X = demonstration(30.0)
    tol = 1e-3
    rows = []
    res = {}

    def ours_fit(periodic):
        m = lt.GMM(15, periodic=periodic, tol=tol).fit(X)
        res[bool(periodic)] = m
    for periodic, label in (({}, "linear phase (as the peers)"), ({0: TWO_PI}, "periodic phase")):
        t = median_spread(lambda: ours_fit(periodic), max(3, repeats // 4))
        m = res[bool(periodic)]
        res[label] = (t, m.n_iter_, m.score(X))

    def sk_fit():
        res["sk"] = GaussianMixture(15, covariance_type="full", tol=tol, reg_covar=1e-6,
                                    max_iter=500, random_state=0).fit(X)
    t_sk = median_spread(sk_fit, max(3, repeats // 4))
    sk = res["sk"]

    def gmr_fit():
        res["gmr"] = GmrGMM(15, random_state=0).from_samples(X, n_iter=500)
    t_gmr = median_spread(gmr_fit, 1)
    gmr_score = float(np.mean(np.log(np.maximum(res["gmr"].to_probability_density(X), 1e-300))))
    for label in ("linear phase (as the peers)", "periodic phase"):
        t, it, score = res[label]
        rows.append(_row(f"fit 30 s at 1 kHz (30000 x 2), K=15, tol={tol}, {label}", t,
                         "sklearn GaussianMixture (k-means init)", t_sk,
                         note=f"ours {it} iterations, score {score:.4f}; sklearn {sk.n_iter_} "
                              f"iterations, score {sk.score(X):.4f}"))
    t, it, score = res["linear phase (as the peers)"]
    rows.append(_row("fit 30 s at 1 kHz (30000 x 2), K=15, linear phase", t,
                     "gmr GMM.from_samples (its own stopping rule)", t_gmr,
                     note=f"gmr score {gmr_score:.4f}"))
    return rows


def gmr_rows(repeats: int) -> list[dict]:
    import liveteach as lt
    from gmr import GMM as GmrGMM
    X = demonstration(10.0)
    model = lt.GMM(15, periodic={0: TWO_PI}).fit(X)
    ref = GmrGMM(15, priors=model.priors, means=model.means, covariances=model.covariances)
    idx = np.array([0])
    q = np.array([[1.234]])
    ours = median_spread(lambda: model.predict(1.234), repeats, 2000)
    peer = median_spread(lambda: ref.predict(idx, q), repeats, 200)
    return [_row("one scalar GMR query (K=15, 1 -> 1)", ours, "gmr GMM.predict", peer)]


def run(repeats: int = 15) -> list[dict]:
    """All GMM rows: list of dicts with name, ours_ms_median, ours_ms_spread, peer,
    peer_ms_median, ratio (ours / peer, < 1 is faster), note."""
    return partial_rows(repeats) + fit_rows(repeats) + gmr_rows(repeats)
