"""liveteach: teach a robot while it works.

Motion models (GMM/GMR over a phase, the mini-batched partial-demonstration update, HMMs with
Gaussian-mixture emissions), shared-control laws, and MuJoCo worlds for the experiments of the
teleoperation paper and the SAPHARI report. See the README for a tour.
"""
from liveteach.models.gmm import GMM
from liveteach.models.hmm import HMM
from liveteach.control.observer import MomentumObserver, contact_wrench
from liveteach.models.partial import direct_update, partial_update, refit_update
from liveteach.numerics.phase import DiscretePhase, RhythmicPhase, wrap, wrap_centered
from liveteach.control.transition import (Task, TaskTransitionController, damped_pinv,
                                          prioritized_solution)

# Worlds and scenarios (liveteach.sim, liveteach.scenarios) import MuJoCo and are not imported here.

__version__ = "0.1.0"

__all__ = ["GMM", "HMM", "partial_update", "refit_update", "direct_update", "RhythmicPhase",
           "DiscretePhase", "wrap", "wrap_centered", "MomentumObserver", "contact_wrench",
           "Task", "TaskTransitionController", "damped_pinv", "prioritized_solution",
           "__version__"]
