"""The centred design of a partial update's batch (``quadratic.Design(centre_arc=True)``): framed
on the shortest arc holding the phases and sorted along it, by slices for a recorded batch
(sorted, or sorted but for wraps at 2 pi), against a plain wrap and stable sort."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from liveteach.numerics.phase import shortest_arc, wrap_centered
from liveteach.numerics.quadratic import Design, _arc_frame

TWO_PI = 2 * np.pi


def _reference(X, c):
    """The phases wrapped about c into [-pi, pi), and the stable order that sorts them."""
    z = X[:, 0] - c
    z -= TWO_PI * np.floor(z / TWO_PI + 0.5)
    return z, np.argsort(z, kind="stable")


@settings(max_examples=150, deadline=None)
@given(start=st.floats(0.0, TWO_PI), width=st.floats(0.0, TWO_PI * 0.999),
       n=st.integers(1, 300), roll=st.integers(0, 299), seed=st.integers(0, 5))
def test_recorded_batch_is_framed_and_sorted(start, width, n, roll, seed):
    rng = np.random.default_rng(seed)
    s = np.sort(rng.uniform(start, start + width, n)) % TWO_PI  # a recording, across 0 or not
    s = np.roll(s, roll % n)  # one that starts anywhere in the arc
    X = np.c_[s, rng.standard_normal(n)]
    d = Design(X, {0: TWO_PI}, centre_arc=True)
    c = d.centre[0]
    z, order = _reference(X, c)
    assert d.sorted_dim == 0
    np.testing.assert_array_equal(d.Z[:, 0], z[order])  # (equal phases in any order)
    # the frame's order maps back to the rows of X, each row whole
    np.testing.assert_array_equal(d.unsort(d.Z.T), np.c_[z, X[:, 1] - d.centre[1]].T)
    # centred on the shortest arc: no wider than the arc the phases came from
    assert float(z.max() - z.min()) <= width + 1e-9
    # the quadratic rows are the products of the linear ones
    np.testing.assert_array_equal(d.Phi[1 + 2], d.Z[:, 0] * d.Z[:, 0])
    np.testing.assert_array_equal(d.Phi[0], 1.0)


def test_unsorted_batch_falls_back_to_a_sort():
    rng = np.random.default_rng(0)
    s = rng.uniform(1.0, 2.0, 200)  # not a recording: shuffled phases
    X = np.c_[s, s ** 2]
    d = Design(X, {0: TWO_PI}, centre_arc=True)
    z, order = _reference(X, d.centre[0])
    np.testing.assert_array_equal(d.Z[:, 0], z[order])
    assert abs(d.centre[0] - 0.5 * (s.min() + s.max())) < 1e-12


@settings(max_examples=150, deadline=None)
@given(start=st.floats(0.0, TWO_PI), width=st.floats(0.0, TWO_PI * 0.999),
       n=st.integers(1, 300), roll=st.integers(0, 299), seed=st.integers(0, 5),
       shuffle=st.booleans())
def test_arc_frame_is_the_reference_shortest_arc(start, width, n, roll, seed, shuffle):
    """The design's fast frame (on slices, for recorded batches) centres the data on the middle
    of :func:`liveteach.numerics.phase.shortest_arc`, the reference, for recorded and shuffled phases."""
    rng = np.random.default_rng(seed)
    s = np.roll(np.sort(rng.uniform(start, start + width, n)) % TWO_PI, roll % n)
    if shuffle:
        s = rng.permutation(s)
    a, b = shortest_arc(s)
    c, order, _ = _arc_frame(s.copy(), TWO_PI)
    assert 0.0 <= c < TWO_PI
    assert abs(wrap_centered(c - 0.5 * (a + b))) <= 1e-12
    if order is not None:  # framed: the values about c span the reference arc's length
        v = s.copy()
        _arc_frame(v, TWO_PI)
        assert float(v.max() - v.min()) == pytest.approx(b - a, abs=1e-12)
