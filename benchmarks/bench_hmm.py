"""Benchmark: one Baum-Welch iteration (E-step + M-step) of liveteach.HMM against hmmlearn.

Setting (issue 3): 10 states, one Gaussian per state, full covariances, two sequences of
1000 x 3, identical data and parameters for both libraries. hmmlearn is timed on its own E- and
M-step (``_do_estep`` + ``_do_mstep``, its compiled forward-backward), without the k-means that
its ``fit`` reruns. Run ``python benchmarks/bench_hmm.py`` for a table.
"""
from __future__ import annotations

import time
import warnings

import numpy as np


def _problem(n_states=10, n_dims=3, n_frames=1000, n_seq=2, seed=0):
    """Random left-right parameters and sequences sampled from them."""
    from liveteach.models.hmm import HMM

    rng = np.random.default_rng(seed)
    S, D = n_states, n_dims
    stay = rng.uniform(0.97, 0.995, S)
    A = np.diag(stay)
    A[np.arange(S - 1), np.arange(1, S)] = 1 - stay[:-1]
    A[S - 1, S - 1] = 1.0
    pi = np.eye(S)[0]
    w = np.ones((S, 1))
    mu = np.cumsum(rng.normal(size=(S, 1, D)), axis=0)
    L = rng.normal(size=(S, 1, D, D)) * 0.3
    cov = L @ np.swapaxes(L, -1, -2) + 0.2 * np.eye(D)
    model = HMM.from_params(pi, A, w, mu, cov, topology="left-right", time_dim=None)
    seqs = [model.sample(n_frames, random_state=seed + 1 + i)[0] for i in range(n_seq)]
    return model, seqs, (pi, A, w, mu, cov)


def _median_spread(fn, repeats):
    fn()  # warm-up
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    ts = np.array(ts) * 1e3
    q1, q3 = np.percentile(ts, [25, 75])
    return float(np.median(ts)), float(q3 - q1)


def run(repeats: int = 20) -> list[dict]:
    """Time one Baum-Welch iteration, ours vs hmmlearn.

    Parameters
    ----------
    repeats : int
        Timed repetitions (after one warm-up each).

    Returns
    -------
    list of dict with keys ``name``, ``ours_ms_median``, ``ours_ms_spread`` (inter-quartile
    range), ``peer``, ``peer_ms_median``, ``ratio`` (ours / peer; < 1 means faster), ``note``.
    """
    from hmmlearn.hmm import GMMHMM

    model, seqs, params = _problem()
    X = np.concatenate(seqs)
    lengths = [len(s) for s in seqs]
    S = model.n_states
    ref = GMMHMM(S, 1, covariance_type="full", init_params="", params="stmcw", n_iter=1,
                 implementation="log")
    ref.startprob_, ref.transmat_, ref.weights_, ref.means_, ref.covars_ = [
        np.array(a, copy=True) for a in params]
    ref.n_features = X.shape[1]
    ref._check()

    def peer_step():
        for name, a in zip(("startprob_", "transmat_", "weights_", "means_", "covars_"), params):
            setattr(ref, name, np.array(a, copy=True))
        stats, _ = ref._do_estep(X, lengths)
        ref._do_mstep(stats)

    def ours_step():
        model.weighted_em_step(seqs, [1.0, 1.0])

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ours_med, ours_spread = _median_spread(ours_step, repeats)
        peer_med, _ = _median_spread(peer_step, repeats)
    rows = [{"name": "HMM Baum-Welch iteration (S=10, full cov, 2 x 1000 x 3)",
             "ours_ms_median": ours_med, "ours_ms_spread": ours_spread,
             "peer": "hmmlearn GMMHMM _do_estep+_do_mstep", "peer_ms_median": peer_med,
             "ratio": ours_med / peer_med,
             "note": "same data and parameters; updates agree to 1e-8 (tests/test_hmm.py)"}]

    # The recursion alone, on the same emission log-likelihoods: ours (numpy, scaled) against
    # hmmlearn's C++ log-domain forward, backward and xi sum (its default implementation).
    from hmmlearn import _hmmc
    from liveteach.numerics.forward_backward import forward_backward_batch

    log_b = [ref._compute_log_likelihood(s) for s in seqs]
    pi, A = params[0], params[1]

    def ours_fb():
        forward_backward_batch(log_b, pi, A)  # both sequences in one pass, as the E-step does

    def peer_fb():
        for lb in log_b:
            _, fwd = _hmmc.forward_log(pi, A, lb)
            bwd = _hmmc.backward_log(pi, A, lb)
            _hmmc.compute_log_xi_sum(fwd, A, bwd, lb)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        o_med, o_spread = _median_spread(ours_fb, repeats)
        p_med, _ = _median_spread(peer_fb, repeats)
    rows.append({"name": "HMM forward-backward + xi only (S=10, 2 x 1000)",
                 "ours_ms_median": o_med, "ours_ms_spread": o_spread,
                 "peer": "hmmlearn _hmmc forward_log+backward_log+xi (C++)",
                 "peer_ms_median": p_med, "ratio": o_med / p_med,
                 "note": "numpy loop over frames, both sequences per step, rescaled every 16"})
    return rows


if __name__ == "__main__":
    for row in run():
        print(f"{row['name']}: ours {row['ours_ms_median']:.2f} ms "
              f"(IQR {row['ours_ms_spread']:.2f}) | {row['peer']} {row['peer_ms_median']:.2f} ms "
              f"| ratio {row['ratio']:.2f}")
