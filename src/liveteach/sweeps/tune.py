"""Metaparameter tuning with Optuna (the teleoperation paper's future work): a multi-objective
study over the metaparameters of DAD and learning, each trial a small sweep (seeds x blocked-hole
sets) run on the same Dask cluster as ``liveteach sweep``.

Objectives, in order: the success rate over the trial's cells (maximised), the operator's time in
control (mean over the cells, s; minimised: the person's work) and the change of the skill outside
the corrected region (mean ``locality_rms_mm``; minimised). The Pareto front is the study's
``best_trials``.

The study lives in an Optuna storage: an SQLite file by default, any RDB URL (PostgreSQL) for many
machines. It can be stopped at any time and resumed: a trial left running by an interrupted
study is marked failed when the study is opened again, and the next trials go on from the ones
stored.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

from liveteach.sweeps.grid import Cell

OBJECTIVES = ("success_rate", "operator_time_s", "locality_rms_mm")
DIRECTIONS = ("maximize", "minimize", "minimize")


@dataclass(frozen=True)
class Space:
    """One metaparameter's range: ``kind`` "float" (``log`` for a log scale, which needs
    ``low > 0``), "int" (``step``); a range Optuna would refuse at the first trial is refused when
    it is written (``ValueError`` naming the parameter)."""

    name: str
    kind: str
    low: float
    high: float
    log: bool = False
    step: int = 1

    def __post_init__(self):
        if self.kind not in ("float", "int"):
            raise ValueError(f"{self.name}: kind must be 'float' or 'int', got {self.kind!r}")
        if not self.low <= self.high:
            raise ValueError(f"{self.name}: low {self.low!r} is above high {self.high!r}")
        if self.log and not self.low > 0:  # Optuna would refuse it only at the first trial
            raise ValueError(f"{self.name}: a log range needs low > 0, got {self.low!r}")

    def suggest(self, trial):
        if self.kind == "int":
            return trial.suggest_int(self.name, int(self.low), int(self.high), step=self.step)
        return trial.suggest_float(self.name, self.low, self.high, log=self.log)


#: The search space of peg-in-hole's metaparameters (the seed's values inside each range:
#: alpha 10, batch 3000, threshold 0.7, 20 components; the scenario's deadbands 0.5 and 0.3 mW and
#: coupling gain 30 N s/m). The deadbands on a log scale, each default near the range's geometric
#: centre: the inflow deadband from 0.1 mW (tremor on a still handle reaches ~0.2 mW) to 3 mW
#: (above a hand yielding to the pull, ~1 mW, still below deliberate pushes, ~10 mW); the outflow
#: deadband from 0.05 mW (below a hand holding against the drag, ~0.1 mW) to 1.5 mW (above the
#: ~0.6 mW a yielding hand absorbs), so both ends include the failures the defaults were chosen
#: to avoid (``config.POWER_DEADBAND``, ``config.OUTFLOW_DEADBAND``). The coupling gain on a
#: linear scale (a log scale cannot hold 0) from 0 (no coupling force: the interaction-force term
#: only) to 80 N s/m, where 60 mm/s of disagreement already asks 4.8 N, beyond the master's 3.3 N
#: limit.
PEG_IN_HOLE_SPACE = (Space("alpha", "float", 1.0, 100.0, log=True),
                     Space("batch_size", "int", 1000, 5000, step=500),
                     Space("threshold", "float", 0.55, 0.85),
                     Space("n_components", "int", 10, 30, step=2),
                     Space("power_deadband", "float", 1e-4, 3e-3, log=True),
                     Space("outflow_deadband", "float", 5e-5, 1.5e-3, log=True),
                     Space("coupling_gain", "float", 0.0, 80.0))


def storage_url(storage: str | Path) -> str:
    """An RDB URL as Optuna takes it: a plain path means an SQLite file."""
    s = str(storage)
    return s if "://" in s else f"sqlite:///{Path(s).absolute()}"


def open_study(storage, study_name: str, seed: int = 0):
    """The study (created, or loaded to resume), with trials an interrupted run left running
    marked failed."""
    import optuna
    from optuna.trial import TrialState

    optuna.logging.set_verbosity(optuna.logging.WARNING)  # our own progress bar says it
    study = optuna.create_study(storage=storage_url(storage), study_name=study_name,
                                directions=list(DIRECTIONS), load_if_exists=True,
                                sampler=optuna.samplers.TPESampler(seed=seed))
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        study.tell(t.number, state=TrialState.FAIL)
    study.set_user_attr("objectives", dict(zip(OBJECTIVES, DIRECTIONS)))
    return study


def trial_values(rows: list[dict]) -> tuple[float, float, float]:
    """The objectives of one trial from its cells' rows (NaN measures and crashed cells count as
    failures; a measure no cell has is +inf, the worst)."""
    n = len(rows)
    rate = sum(bool(r["success"]) for r in rows) / n if n else 0.0

    def mean(key):
        v = [r[key] for r in rows if r.get(key) is not None and math.isfinite(r[key])]
        return sum(v) / len(v) if v else math.inf

    return rate, mean("operator_time_s"), mean("locality_rms_mm")


def tune(experiment: str, base_axes: dict[str, list], *, storage, study_name: str,
         n_trials: int, run_cells: Callable[[Sequence[Cell]], list[dict]],
         space: Sequence[Space] = PEG_IN_HOLE_SPACE, seed: int = 0,
         progress: bool = True):
    """Run ``n_trials`` more trials of the study; returns the study.

    Parameters
    ----------
    experiment : the experiment every cell runs (a name of :mod:`liveteach.sweeps.grid`)
    base_axes : the cells of every trial (e.g. ``{"seed": [0, 1, 2], "blocked": [[1], [2, 4]]}``);
        it may not fix a parameter that ``space`` searches
    storage : the study's storage: a path (an SQLite file) or an RDB URL (:func:`storage_url`)
    study_name : the study's name in the storage; an existing one is resumed
    n_trials : how many more trials to run
    run_cells : runs a list of cells and returns their rows (the sweep's runner, on Dask)
    space : the metaparameters searched and their ranges
    seed : the TPE sampler's seed
    progress : a tqdm bar on stderr (trials done)
    """
    from tqdm import tqdm

    from liveteach.sweeps.grid import GridError, expand

    searched = [s for s in space if s.name in base_axes]
    if searched:  # each trial would set it: a fixed value would be dropped without a word
        raise GridError("; ".join(
            f"{s.name} is what tune searches ({s.low:g} to {s.high:g}"
            f"{', log' if s.log else ''}): drop the fixed value, or use `liveteach sweep` "
            f"with --param {s.name}=V" for s in searched))
    study = open_study(storage, study_name, seed)
    with tqdm(total=n_trials, unit="trial", disable=not progress, desc="tune") as bar:
        for _ in range(n_trials):
            trial = study.ask()
            params = {s.name: s.suggest(trial) for s in space}
            axes = dict(base_axes)
            axes.update({k: [v] for k, v in params.items()})
            cells = expand(experiment, axes)
            try:
                rows = run_cells(cells)
            except BaseException:
                study.tell(trial, state=_fail())
                raise
            values = trial_values(rows)
            trial.set_user_attr("cells", len(rows))
            trial.set_user_attr("errors", sum(bool(r.get("error")) for r in rows))
            study.tell(trial, list(values))
            bar.set_postfix(success=f"{values[0]:.2f}", refresh=False)
            bar.update()
    return study


def _fail():
    from optuna.trial import TrialState
    return TrialState.FAIL


def pareto_rows(study) -> list[dict]:
    """The Pareto front: one dict per best trial (number, the objectives, the parameters)."""
    return [{"trial": t.number, **dict(zip(OBJECTIVES, t.values)), **t.params}
            for t in sorted(study.best_trials, key=lambda t: -t.values[0])]


def importances(study) -> dict[str, dict[str, float]]:
    """Each objective's parameter importances (PED-ANOVA, Optuna's own, no extra library);
    empty while the study has too few complete trials."""
    import optuna
    from optuna.trial import TrialState

    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if len(done) < 4:
        return {}
    out = {}
    with warnings.catch_warnings():  # it warns that a target is minimised: ours are signed so
        warnings.simplefilter("ignore")
        for i, name in enumerate(OBJECTIVES):
            vals = [t.values[i] for t in done]
            if len(set(vals)) < 2 or not all(math.isfinite(v) for v in vals):
                continue
            out[name] = optuna.importance.get_param_importances(
                study, evaluator=optuna.importance.PedAnovaImportanceEvaluator(),
                target=lambda t, i=i: -t.values[i] if DIRECTIONS[i] == "maximize" else
                t.values[i])
    return out


def write_tuning_report(study, out_dir) -> dict:
    """``pareto.json``, ``importances.json``, ``pareto.png`` and ``importances.png`` in
    ``out_dir``; returns ``{"trials", "complete", "pareto", "importances"}``."""
    from optuna.trial import TrialState

    from liveteach.plots.sweep import plot_importances, plot_pareto
    from liveteach.storage.files import write_json

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    front = {t.number for t in study.best_trials}
    imp = importances(study)
    report = {"study": study.study_name, "trials": len(study.trials), "complete": len(done),
              "objectives": dict(zip(OBJECTIVES, DIRECTIONS)), "pareto": pareto_rows(study),
              "importances": imp}
    write_json(out / "pareto.json", report)
    plot_pareto([t.values for t in done], [i for i, t in enumerate(done) if t.number in front],
                OBJECTIVES, out / "pareto.png", title=study.study_name)
    plot_importances(imp, out / "importances.png", title=study.study_name)
    return report


def tune_in_folder(experiment: str, base_axes: dict[str, list], out_dir, *, storage=None,
                   study_name: str, n_trials: int, scheduler=None, n_workers: int | None = None,
                   seed: int = 0, progress: bool = True) -> dict:
    """:func:`tune` with its cells on a Dask cluster (a local one unless ``scheduler`` names one;
    ``"in-process"`` for none) and every cell's row in ``out_dir/cells.parquet`` (a cell that an
    earlier trial ran is not run again), then :func:`write_tuning_report` into ``out_dir``.
    ``storage`` defaults to ``out_dir/study.db``. Returns the report with ``folder`` and
    ``cells`` (the table's path)."""
    from liveteach.sweeps.run import local_cluster, run_sweep
    from liveteach.sweeps.table import SweepTable

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    table = SweepTable(out / "cells.parquet")
    client = cluster = None
    if scheduler != "in-process":
        from distributed import Client
        if scheduler is None:
            cluster = local_cluster(n_workers)
        client = Client(cluster if cluster is not None else scheduler)

    def run_cells(cells):
        run_sweep(cells, table, runs_dir=out / "runs", scheduler=client or "in-process",
                  resume=True, progress=False)
        ids = {c.id for c in cells}
        return [r for r in table.rows if r["cell_id"] in ids]

    try:
        study = tune(experiment, base_axes, storage=storage or out / "study.db",
                     study_name=study_name, n_trials=n_trials, run_cells=run_cells, seed=seed,
                     progress=progress)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    report = write_tuning_report(study, out)
    report.update(folder=str(out), cells=str(table.path))
    return report
