"""Every class and function takes and refuses the same kinds of numbers (liveteach.numerics.validation):
booleans are not numbers, numpy integers are integers, floats are not integers; one message
shape, naming the parameter and its range."""
import re

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import liveteach as lt
from liveteach.control.authority import DynamicAuthority
from liveteach.learning.learner import OnlineLearner, check_learning_params
from liveteach.models.partial import direct_update
from liveteach.storage.session import SessionError
from liveteach.numerics.validation import InvalidParameterError, check_choice, check_int, check_real

from conftest import TWO_PI, rhythmic_demo

#: "<name> must be an integer[ >= a | <= b | in [a, b]][ or None][ (note)], got <value>"
INT_MESSAGE = (r"^{name} must be an integer( (>=|<=) -?\d+| in \[-?\d+, -?\d+\])?( or None)?"
               r"( \([^)]*\))?, got ")
#: "<name> must be a [finite ]number[ range][ or None][ (note)], got <value>"
REAL_MESSAGE = (r"^{name} must be a (finite )?number( (>=|>|<=|<) [-\d.e]+"
                r"| in [\[(][-\d.e]+, [-\d.e]+[\])])?( or None)?( \([^)]*\))?, got ")


@pytest.fixture(scope="module")
def small_model():
    return lt.GMM(3, periodic={0: TWO_PI}, max_iter=20).fit(rhythmic_demo(n=200))


def _peg(**kw):
    # A fault spec that is not a string fails after the parameter checks and before anything
    # is written: an accepted value reaches it, a refused one does not.
    return lt_run_peg("/nonexistent/liveteach-out", faults=[0], **kw)


def lt_run_peg(*args, **kw):
    from liveteach.scenarios.peg_in_hole import run_peg_in_hole
    return run_peg_in_hole(*args, **kw)


def _resume(cycles):
    from liveteach.scenarios.peg_in_hole.resume import resume_session
    return resume_session("/nonexistent/liveteach-session", cycles=cycles)


#: (what, call(value), a valid value, the error an accepted value runs into next or None)
INT_PARAMS = {
    "GMM.n_components": (lambda v: lt.GMM(v), 3, None),
    "GMM.max_iter": (lambda v: lt.GMM(3, max_iter=v), 5, None),
    "GMM.init_dim": (lambda v: lt.GMM(3, init_dim=v), 0, None),
    "HMM.n_states": (lambda v: lt.HMM(v), 3, None),
    "HMM.n_mix": (lambda v: lt.HMM(3, n_mix=v), 2, None),
    "HMM.max_iter": (lambda v: lt.HMM(3, max_iter=v), 5, None),
    "HMM.time_dim": (lambda v: lt.HMM(3, time_dim=v), 0, None),
    "check_learning_params.batch_size": (lambda v: check_learning_params(v, 10.0, 0.7), 3000,
                                         None),
    "check_learning_params.n_components": (lambda v: check_learning_params(3000, 10.0, 0.7, v),
                                           12, None),
    "run_peg_in_hole.cycles": (lambda v: _peg(cycles=v), 3, "fault spec must be a string"),
    "run_peg_in_hole.batch_size": (lambda v: _peg(batch_size=v), 3000,
                                   "fault spec must be a string"),
    "run_peg_in_hole.workload_operators": (lambda v: _peg(workload_operators=v), 3,
                                           "fault spec must be a string"),
    "run_peg_in_hole.workload_cycles": (lambda v: _peg(workload_cycles=v), 3,
                                        "fault spec must be a string"),
    "resume_session.cycles": (_resume, 2, "session settings"),
}


def _name(what: str) -> str:
    return what.split(".")[-1]


def _accepts(call, value, then):
    if then is None:
        call(value)
    else:  # accepted: the call goes on and fails on the next, unrelated, check
        with pytest.raises(ValueError, match=then):
            call(value)


not_integers = st.one_of(
    st.booleans(),
    st.floats(allow_nan=True, allow_infinity=True),  # 2.0 as well as 2.5: a float is not a count
    st.builds(np.float64, st.floats(-1e6, 1e6)),
    st.sampled_from([np.bool_(True), "3", None, [3], np.array([3])]),
)


@pytest.mark.parametrize("what", sorted(INT_PARAMS))
@settings(max_examples=25)
@given(value=not_integers)
def test_integer_parameters_refuse_bools_and_floats(what, value):
    call, valid, _ = INT_PARAMS[what]
    if value is None and what in ("HMM.time_dim", "resume_session.cycles"):
        return  # None is a valid value there
    with pytest.raises(InvalidParameterError, match=INT_MESSAGE.format(name=_name(what))):
        call(value)


@pytest.mark.parametrize("what", sorted(INT_PARAMS))
@pytest.mark.parametrize("kind", [int, np.int64, np.int32, np.uint16])
def test_integer_parameters_accept_numpy_integers(what, kind):
    call, valid, then = INT_PARAMS[what]
    _accepts(call, kind(valid), then)


def test_integers_keep_their_values():
    m = lt.GMM(np.int64(4), max_iter=np.int64(7), init_dim=np.int32(0))
    assert (m.n_components, m.max_iter, m.init_dim) == (4, 7, 0)
    assert all(type(v) is int for v in (m.n_components, m.max_iter, m.init_dim))
    h = lt.HMM(np.int64(3), n_mix=np.int64(2), max_iter=np.int16(9), time_dim=np.int64(0))
    assert (h.n_states, h.n_mix, h.max_iter, h.time_dim) == (3, 2, 9, 0)
    assert lt.HMM(3, time_dim=None).time_dim is None


@pytest.mark.parametrize("what, below", [("GMM.n_components", 0), ("GMM.max_iter", 0),
                                         ("GMM.init_dim", -1), ("HMM.n_states", 0),
                                         ("HMM.n_mix", 0), ("HMM.max_iter", 0),
                                         ("HMM.time_dim", -1), ("run_peg_in_hole.cycles", 2),
                                         ("run_peg_in_hole.workload_cycles", 0),
                                         ("resume_session.cycles", 0)])
def test_integer_parameters_name_their_range(what, below):
    call, _, _ = INT_PARAMS[what]
    with pytest.raises(InvalidParameterError, match=INT_MESSAGE.format(name=_name(what))) as e:
        call(below)
    assert re.search(r"(>=|in \[)", str(e.value)), str(e.value)


def test_messages_keep_their_words():
    with pytest.raises(ValueError, match=r"^cycles must be an integer >= 3 \(original, "
                                         r"correction, learned\), got 2$"):
        _peg(cycles=2)
    with pytest.raises(ValueError, match=r"^threshold must lie in \(0\.1, 0\.9\), the range of "
                                         r"the dominance, got 0\.95$"):
        check_learning_params(3000, 10.0, 0.95)
    with pytest.raises(ValueError, match=r"^threshold must lie in .* got True$"):
        check_learning_params(3000, 10.0, True)
    with pytest.raises(ValueError, match=r"^power_deadband must be a finite number >= 0 \(W\), "
                                         r"got -1$"):
        DynamicAuthority(power_deadband=-1)
    with pytest.raises(ValueError, match=r"^topology must be one of \('left-right', 'cyclic', "
                                         r"'ergodic'\), got 'bakis'$"):
        lt.HMM(3, topology="bakis")
    with pytest.raises(ValueError, match=r"^batch_size=3 is below the number of model "
                                         r"components \(12\)"):
        check_learning_params(3, 10.0, 0.7, 12)


def test_online_learner_checks_batch_size(small_model):
    models = {"y": small_model}
    for bad in (True, 3000.0, 2.5):
        with pytest.raises(InvalidParameterError, match=INT_MESSAGE.format(name="batch_size")):
            OnlineLearner(models, batch_size=bad)
    assert OnlineLearner(models, batch_size=np.int64(300)).batch_size == 300


def test_direct_update_checks_max_iter(small_model):
    X = rhythmic_demo(n=50, seed=1)
    for bad in (True, 2.5, 3.0, -1):
        with pytest.raises(InvalidParameterError, match=INT_MESSAGE.format(name="max_iter")):
            direct_update(small_model, X, max_iter=bad)
    assert direct_update(small_model, X, max_iter=np.int64(0)).n_iter_ == 0


# ---------------------------------------------------------------- real parameters
def _partial(model, **kw):
    return lt.partial_update(model, rhythmic_demo(n=50, seed=2), **kw)


#: (what, call(value) given the small model, a valid value)
REAL_PARAMS = {
    "GMM.reg_covar": (lambda m, v: lt.GMM(3, reg_covar=v), 1e-6),
    "GMM.tol": (lambda m, v: lt.GMM(3, tol=v), 1e-5),
    "HMM.reg_covar": (lambda m, v: lt.HMM(3, reg_covar=v), 1e-6),
    "HMM.tol": (lambda m, v: lt.HMM(3, tol=v), 1e-4),
    "partial_update.alpha": (lambda m, v: _partial(m, alpha=v), 10.0),
    "partial_update.reg_covar": (lambda m, v: _partial(m, reg_covar=v), 1e-6),
    "check_learning_params.alpha": (lambda m, v: check_learning_params(3000, v, 0.7), 10.0),
    "check_learning_params.threshold": (lambda m, v: check_learning_params(3000, 10.0, v), 0.7),
    "DynamicAuthority.dt": (lambda m, v: DynamicAuthority(dt=v), 0.001),
    "DynamicAuthority.step": (lambda m, v: DynamicAuthority(step=v), 0.01),
    "DynamicAuthority.n_max": (lambda m, v: DynamicAuthority(n_max=v), 2.0),
    "DynamicAuthority.power_deadband": (lambda m, v: DynamicAuthority(power_deadband=v), 0.0),
    "DynamicAuthority.outflow_deadband": (lambda m, v: DynamicAuthority(outflow_deadband=v),
                                          0.0),
}


@pytest.mark.parametrize("what", sorted(REAL_PARAMS))
@pytest.mark.parametrize("value", [True, False, np.bool_(True), "1.0", float("nan"), [1.0]])
def test_real_parameters_refuse_bools_strings_and_nan(small_model, what, value):
    call, _ = REAL_PARAMS[what]
    # threshold keeps its own words ("threshold must lie in (0.1, 0.9), ..."): tests match them
    shape = (r"^threshold must lie in \(0\.1, 0\.9\)" if what.endswith("threshold")
             else REAL_MESSAGE.format(name=_name(what)))
    with pytest.raises(InvalidParameterError, match=shape):
        call(small_model, value)


@pytest.mark.parametrize("what", sorted(REAL_PARAMS))
@pytest.mark.parametrize("kind", [float, np.float64, np.float32, np.asarray])
def test_real_parameters_accept_numpy_numbers(small_model, what, kind):
    call, valid = REAL_PARAMS[what]
    call(small_model, kind(valid))


def test_real_parameters_accept_integers():
    assert DynamicAuthority(dt=np.int64(1), n_max=2).dt == 1.0
    assert lt.GMM(3, reg_covar=0).reg_covar == 0.0 and lt.GMM(3, tol=np.int64(0)).tol == 0.0


# ---------------------------------------------------------------- the helpers themselves
@given(st.integers(-50, 50), st.integers(-50, 50), st.integers(-50, 50))
def test_check_int_range(v, lo, hi):
    inside = lo <= v <= hi
    if inside:
        assert check_int("n", np.int64(v), min=lo, max=hi) == v
    else:
        with pytest.raises(InvalidParameterError, match=rf"^n must be an integer in \[{lo}, "
                                                         rf"{hi}\], got "):
            check_int("n", v, min=lo, max=hi)


@given(st.floats(-10, 10), st.booleans(), st.booleans())
def test_check_real_bounds_open_and_closed(v, lo_in, hi_in):
    lo, hi = -1.0, 2.0
    inside = (v >= lo if lo_in else v > lo) and (v <= hi if hi_in else v < hi)
    if inside:
        assert check_real("x", v, lo, hi, (lo_in, hi_in)) == v
    else:
        expected = (f"x must be a finite number in {'[' if lo_in else '('}-1.0, 2.0"
                    f"{']' if hi_in else ')'}, got {v!r}")
        with pytest.raises(InvalidParameterError, match=f"^{re.escape(expected)}$"):
            check_real("x", v, lo, hi, (lo_in, hi_in))


def test_check_real_infinity_and_none():
    assert check_real("tol", float("inf"), min=0, finite=False) == float("inf")
    with pytest.raises(InvalidParameterError, match="^alpha must be a finite number >= 0"):
        check_real("alpha", float("inf"), min=0)
    assert check_real("n", None, allow_none=True) is None
    with pytest.raises(InvalidParameterError, match="^n must be a finite number or None, got"):
        check_real("n", "x", allow_none=True)


def test_check_choice():
    assert check_choice("init", np.str_("phase"), ("phase", "kmeans++")) == "phase"
    for bad in ("Phase", None, 1, np.array(["phase", "phase"])):
        with pytest.raises(InvalidParameterError,
                           match=r"^init must be one of \('phase', 'kmeans\+\+'\), got "):
            check_choice("init", bad, ("phase", "kmeans++"))


def test_invalid_parameter_error_is_a_value_error_and_a_type_error():
    # ValueError: the package's kind of bad input; TypeError: what float(None) raised before
    assert issubclass(InvalidParameterError, ValueError)
    assert issubclass(InvalidParameterError, TypeError)
    assert issubclass(SessionError, ValueError)


def test_the_command_line_names_what_is_wrong(tmp_path, capsys):
    """Found by a new user's walk through the README: each refused with one line that says what
    to do instead, before anything runs."""
    from liveteach import cli
    afile = tmp_path / "afile"
    afile.write_text("")
    cases = [
        (["teach", "peg-in-hole", "--out", str(tmp_path / "t"), "--rt-priority", "200"],
         "rt_priority must be 0 (normal priority) or 1-99 (SCHED_FIFO), got 200"),
        (["peg-in-hole", "--out", str(afile), "--no-workload"],
         f"{afile} is a file, not a folder"),
        (["sweep", "report", str(tmp_path / "nothere.parquet")], "no such file"),
        (["peg-in-hole", "--out", str(tmp_path / "x"), "--fault", "stale:0,2"],
         "'2' is a number, not a kind: write decimals with a point (stale:0.2)"),
    ]
    for argv, message in cases:
        assert cli.main(argv) == 2
        assert message in capsys.readouterr().err
    for argv, message in [
        (["resume", str(tmp_path), "--cycles", "-1"], "--cycles: must be an integer >= 1, got -1"),
    ]:
        with pytest.raises(SystemExit) as e:
            cli.main(argv)
        assert e.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "x").exists() and not (tmp_path / "t").exists()
