"""The teleoperation paper's experiment: rhythmic peg-in-hole with online correction.

Modules: :mod:`~.config` (the options, :class:`PegInHoleConfig`, and the constants),
:mod:`~.experiment` (the stages; builds the :class:`liveteach.runtime.teleop.TeleopLoop`),
:mod:`~.measures`, :mod:`~.report` (figures, Table I, ``summary.json``), :mod:`~.criteria`
(what a run must meet), :mod:`~.faults` (the fault table) and :mod:`~.resume` (continuing a
recorded session). The names below are the ones tests, benchmarks and the CLI use.
"""
from liveteach.scenarios.peg_in_hole.config import (AXES, CONDITIONS, CONTROL_RADIUS_MM, DAD_AXIS,
                                                    FIT_TOL, FLUSH_ON_RELEASE, HANDLE_START_Y,
                                                    MERGE_GAP_S, N_COMPONENTS, N_MAX, OUTFLOW_DEADBAND,
                                                    POWER_DEADBAND, SETTLE_TICKS, PegInHoleConfig,
                                                    parse_blocked)
from liveteach.scenarios.peg_in_hole.experiment import (PegInHoleWorld,
                                                        cap_time_after_last_insertion, fit_models,
                                                        progress_bar, record_demonstration,
                                                        run_config, run_peg_in_hole, run_workload,
                                                        supervise)
from liveteach.scenarios.peg_in_hole.measures import (RunLog, hole_depths_mm, measure_latency,
                                                      measure_run, workload_measures)
from liveteach.scenarios.peg_in_hole.report import table1_markdown

__all__ = ["AXES", "CONDITIONS", "CONTROL_RADIUS_MM", "DAD_AXIS", "FIT_TOL", "FLUSH_ON_RELEASE",
           "HANDLE_START_Y", "MERGE_GAP_S", "N_COMPONENTS", "N_MAX", "OUTFLOW_DEADBAND", "POWER_DEADBAND",
           "SETTLE_TICKS", "PegInHoleConfig", "PegInHoleWorld", "RunLog",
           "cap_time_after_last_insertion", "fit_models", "hole_depths_mm", "measure_latency",
           "measure_run", "parse_blocked", "progress_bar", "record_demonstration", "run_config",
           "run_peg_in_hole", "run_workload", "supervise", "table1_markdown",
           "workload_measures"]
