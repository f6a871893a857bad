"""The peg-in-hole experiment's DAD deadbands and coupling gain as options: their defaults are the
scenario's constants (the same run as before they were options), other values reach the DAD and
the coupling, bad values are refused before anything runs."""
import inspect
import json

import numpy as np
import pytest

from liveteach import cli
from liveteach.control.authority import dominance
from liveteach.control.coupling import DEFAULT_GAIN
from liveteach.control.safety import limit_display_force
from liveteach.models.gmm import GMM
from liveteach.scenarios import peg_in_hole as P
from liveteach.scenarios.peg_in_hole.config import (OUTFLOW_DEADBAND, POWER_DEADBAND,
                                                    PegInHoleConfig)
from liveteach.sim.operator import TaskPlan
from liveteach.sim.rig import MASTER_MAX_FORCE

pytestmark = pytest.mark.xdist_group("test_peg_in_hole_options")

#: a short run (0.3 of the task's durations, 10 components: the fits are most of a run's time)
SHORT = dict(time_scale=0.3, cycles=3, n_components=10, workload=False, figures=False,
             progress=False)
NAMES = ("power_deadband", "outflow_deadband", "coupling_gain")
DEFAULTS = (POWER_DEADBAND, OUTFLOW_DEADBAND, DEFAULT_GAIN)
#: the dominance at the counter's floor and ceiling (+-N_MAX, 0.138 and 0.862)
FLOOR, CEILING = dominance(-P.N_MAX), dominance(P.N_MAX)


def _deterministic(summary: dict) -> dict:
    """The summary without what the wall clock measures."""
    s = json.loads(json.dumps(summary))
    del s["timing"], s["update_ms"]
    for fit in s["demonstration"]["fit"].values():
        del fit["fit_s"]
    for lat in s["latency"].values():
        del lat["idle_s"], lat["total_s"]
    for v in s["update_versions"]:
        del v["update_ms"]
    return s


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The runs with one BLAS thread: with two, OpenBLAS's sums can differ in the last digits
    between two calls of the same run (see test_sweep's ``in_process``)."""
    from threadpoolctl import threadpool_limits
    d = tmp_path_factory.mktemp("options")
    with threadpool_limits(limits=1, user_api="blas"):
        out = {"implicit": P.run_peg_in_hole(d / "implicit", **SHORT),
               "explicit": P.run_peg_in_hole(d / "explicit", **SHORT,
                                             **dict(zip(NAMES, DEFAULTS))),
               "no_dad": P.run_peg_in_hole(d / "no_dad", **SHORT, power_deadband=1.0,
                                           outflow_deadband=1e-3, coupling_gain=0.0)}
    return d, out


def test_the_defaults_are_the_constants():
    cfg = PegInHoleConfig()
    assert (cfg.power_deadband, cfg.outflow_deadband, cfg.coupling_gain) == DEFAULTS
    for fn in (P.run_peg_in_hole, P.supervise, P.run_workload):
        params = inspect.signature(fn).parameters
        assert tuple(params[n].default for n in NAMES) == DEFAULTS, fn.__name__


def test_the_defaults_give_the_run_as_before(runs):
    """Not giving the options and giving the constants are the same run, number for number; and
    the constants are what the run records (``summary.json`` and ``session.json``)."""
    d, s = runs
    assert _deterministic(s["implicit"]) == _deterministic(s["explicit"])
    assert s["implicit"]["updates"] >= 1
    assert s["implicit"]["dominance_max"]["per_cycle"][1] == CEILING
    c = s["implicit"]["config"]
    assert (c["power_deadband_W"], c["outflow_deadband_W"], c["coupling_gain_N_s_per_m"]) == \
        DEFAULTS
    session = json.loads((d / "implicit" / "session.json").read_text())["config"]
    assert tuple(session[n] for n in NAMES) == DEFAULTS


def test_a_wide_power_deadband_keeps_the_agent_in_authority(runs):
    """With a 1 W inflow deadband no push counts: the dominance stays at the counter's floor in
    every cycle and nothing is learned (with the default 0.5 mW the correcting cycle reaches
    the ceiling, 0.862, and the run learns)."""
    d, s = runs
    n = s["no_dad"]
    assert n["dominance_max"]["per_cycle"] == [FLOOR] * 3
    assert n["updates"] == 0 and n["locality_rms_mm"] == 0.0
    assert (n["config"]["power_deadband_W"], n["config"]["outflow_deadband_W"],
            n["config"]["coupling_gain_N_s_per_m"]) == (1.0, 1e-3, 0.0)
    session = json.loads((d / "no_dad" / "session.json").read_text())["config"]
    assert tuple(session[n] for n in NAMES) == (1.0, 1e-3, 0.0)
    resumed = PegInHoleConfig.from_session(session)
    assert (resumed.power_deadband, resumed.outflow_deadband, resumed.coupling_gain) == \
        (1.0, 1e-3, 0.0)


def test_the_coupling_gain_reaches_the_display_force(runs):
    """With gain 0 the master displays only the interaction-force term, ``gamma F_s`` (the law
    of ``coupling=False``), tick for tick; with the default gain the coupling term adds to it."""
    d, s = runs
    models = [GMM.load(d / "implicit" / "models" / f"original_{a}.npz") for a in "xyz"]
    period = s["implicit"]["config"]["period_s"]
    plan = TaskPlan().scaled(SHORT["time_scale"])
    diff = {}
    for gain in (0.0, DEFAULT_GAIN):
        log = P.supervise(models, period, cycles=1, blocked=(1,), cap_time=0.0, plan=plan,
                          seed=0, coupling_gain=gain)
        law = np.array([limit_display_force(g * f, MASTER_MAX_FORCE)
                        for g, f in zip(log.gamma, log.contact)])
        diff[gain] = float(np.abs(log.display - law).max())
        # the person pushed at the capped hole (measured 0.68 and 0.86) against the cap (the
        # display reaches 1.2 and 1.8 N): the term gamma F_s is not zero
        assert log.gamma[:, 1].max() > 0.5 and np.abs(log.display).max() > 1.0
    assert diff[0.0] == 0.0
    assert diff[DEFAULT_GAIN] > 1.0  # N (measured 2.56)


@pytest.mark.parametrize("name, value, match", [
    ("power_deadband", -1e-4, r"power_deadband must be a finite number >= 0 \(W\), got -0.0001"),
    ("outflow_deadband", float("nan"), r"outflow_deadband must be a finite number >= 0 \(W\)"),
    ("coupling_gain", float("inf"), r"coupling_gain must be a finite number >= 0 \(N s/m\)"),
    ("coupling_gain", "30", r"coupling_gain must be a finite number >= 0 \(N s/m\)"),
])
def test_bad_values_fail_before_anything_runs(tmp_path, name, value, match):
    with pytest.raises(ValueError, match=match):
        PegInHoleConfig(**{name: value})
    out = tmp_path / "never"
    with pytest.raises(ValueError, match=match):
        P.run_peg_in_hole(out, progress=False, **{name: value})
    assert not out.exists()


def test_the_cli_takes_the_options(tmp_path, capsys):
    args = cli.build_parser().parse_args(["peg-in-hole", "--out", "x"])
    assert (args.power_deadband, args.outflow_deadband, args.coupling_gain) == (None,) * 3
    args = cli.build_parser().parse_args(["peg-in-hole", "--out", "x", "--power-deadband", "1e-3",
                                          "--outflow-deadband", "2e-4", "--coupling-gain", "45"])
    assert (args.power_deadband, args.outflow_deadband, args.coupling_gain) == (1e-3, 2e-4, 45.0)
    out = tmp_path / "never"
    assert cli.main(["peg-in-hole", "--coupling-gain", "-1", "--out", str(out)]) == 2
    assert "coupling_gain must be a finite number >= 0 (N s/m), got -1.0" in \
        capsys.readouterr().err
    assert not out.exists()
