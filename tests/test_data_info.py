"""GMM.data_info (liveteach.models.gmm.DataInfo): the model file's column names and time base."""
import json

import numpy as np
from hypothesis import given, settings, strategies as st

from liveteach.models.gmm import DataInfo
from liveteach.numerics.phase import RhythmicPhase

names = st.lists(st.text(min_size=1, max_size=8), min_size=1, max_size=4)
periods = st.floats(1e-3, 1e4)
t0s = st.floats(-1e3, 1e3)


@settings(max_examples=60, deadline=None)
@given(names, st.none() | periods, t0s)
def test_header_round_trip(cols, period, t0):
    info = DataInfo(tuple(cols), period, t0 if period is not None else 0.0)
    header = json.loads(json.dumps(info.to_header()))  # as the file's JSON header holds it
    assert DataInfo.from_header(header) == info
    assert DataInfo.from_header({"periodic": {}}) is None  # an older file


@settings(max_examples=60, deadline=None)
@given(periods, t0s, st.lists(st.floats(-1e4, 1e4), min_size=1, max_size=20))
def test_phase_of_is_the_rhythmic_phase_of_time_since_t0(period, t0, ts):
    info = DataInfo(("t", "x"), period, t0)
    t = np.array(ts)
    s = info.phase_of(t)
    assert np.all((s >= 0) & (s < 2 * np.pi))
    np.testing.assert_array_equal(s, RhythmicPhase(period)(t - t0))  # the one home of the phase
    # and the phase itself, independently: the same point on the circle as 2 pi (t - t0) / P
    # (to within the float 2 pi's own error times the number of turns)
    a = 2 * np.pi * (t - t0) / period
    tol = 1e-15 * (1.0 + np.abs(a).max())
    np.testing.assert_allclose(np.cos(s), np.cos(a), atol=tol)
    np.testing.assert_allclose(np.sin(s), np.sin(a), atol=tol)
    if t0 == 0.0:  # what fit --period did before the time base was stored
        np.testing.assert_array_equal(s, RhythmicPhase(period)(t))
