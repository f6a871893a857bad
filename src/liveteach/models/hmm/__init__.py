"""Hidden Markov model with Gaussian-mixture emissions: the SAPHARI report's motion primitive.

A skill is encoded as an HMM ``lambda = (pi, A, c, mu, Sigma)`` with emissions
``B_i(o) = sum_k c_ik N(o; mu_ik, Sigma_ik)`` (report, section 2), learned by Baum-Welch from
several kinesthetic demonstrations, replayed by Gaussian regression over time, and refined from a
new demonstration with a forgetting factor (report, section 3; DESIGN decisions 9 and 10).

Observation space and time
--------------------------
Every observation row is ``o_t`` of dimension D and, by default, **column** ``time_dim = 0`` **is
time** in seconds (demonstrations recorded as ``t, x, y, z``), like the phase column of the GMM.
With ``normalize_time=True`` (default) each sequence's time column is first mapped to its progress
``tau = (t - t_0) / (t_end - t_0)`` in [0, 1], so demonstrations of different durations align
start to start and end to end; the mean start time, end time and length of the demonstrations are
kept (``time_span``, ``n_samples``) to play the motion back in seconds. The HMM then treats the
time column as an ordinary observation dimension: each state's Gaussians learn where in the
motion they live. ``score``, ``posteriors``, ``fit`` and ``weighted_em_step`` are therefore plain
GMM-HMM computations on the (time-normalised) D columns; they match hmmlearn's ``GMMHMM`` with
full covariances on the same data (``tests/test_hmm.py``). :meth:`HMM.generate` returns rows in
the same space as a demonstration (time column in seconds), so :meth:`HMM.refine` feeds it
straight back into a re-estimation. With ``time_dim=None`` the observations carry no time and
nothing is converted; generation then propagates the state occupancy through ``A``.

Parameters have exactly the shapes of hmmlearn's ``GMMHMM(covariance_type="full")``:
``startprob (S,)``, ``transmat (S, S)``, ``weights (S, M)``, ``means (S, M, D)``,
``covariances (S, M, D, D)``.

Where things are
----------------
- :mod:`~liveteach.models.hmm.model`: the estimator :class:`HMM` (validation, ``fit`` loop,
  ``weighted_em_step``, ``generate``, ``refine``, ``to_arrays``/``from_arrays``/``save``/``load``);
- :mod:`~liveteach.models.hmm.baum_welch`: pure functions of arrays: emissions, the E-step
  statistics, the SAPHARI M-step, the K-bins initialisation;
- :mod:`~liveteach.models.hmm.generation`: Gaussian regression over time, the state occupancy,
  the forgetting-factor refinement;
- forward-backward itself: :mod:`liveteach.numerics.forward_backward`.
"""
from liveteach.models.hmm.model import HMM, TOPOLOGIES, topology_mask

__all__ = ["HMM", "TOPOLOGIES", "topology_mask"]
