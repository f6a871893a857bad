"""Kinesthetic coupling force, eq. (2) of the seed with the gain K_c."""
import numpy as np
import pytest

from liveteach.control.coupling import KinestheticCoupling, coupling_force


def test_coupling_force_by_hand():
    g = np.array([0.0, 0.5, 0.9])
    va = np.array([0.1, -0.02, 0.0])
    vo = np.array([0.0, 0.02, 0.01])
    fs = np.array([1.0, 2.0, -3.0])
    f = coupling_force(g, va, vo, fs, gain=30.0)
    # axis by axis: K_c (va - vo)(1 - g) + g fs
    expected = [30 * 0.1 * 1.0 + 0.0, 30 * (-0.04) * 0.5 + 0.5 * 2.0, 30 * (-0.01) * 0.1 - 0.9 * 3.0]
    np.testing.assert_allclose(f, expected)
    W = np.diag(g)
    np.testing.assert_allclose(f, 30.0 * (np.eye(3) - W) @ (va - vo) + W @ fs)


def test_coupling_off_keeps_only_interaction_force():
    g = np.array([0.2, 0.8, 0.0])
    fs = np.array([1.0, -1.0, 5.0])
    f = KinestheticCoupling(30.0, enabled=False)(g, np.ones(3), np.zeros(3), fs)
    np.testing.assert_allclose(f, g * fs)


def test_full_authority_extremes():
    fs = np.array([0.3, 0.4, 0.5])
    va, vo = np.array([1.0, 2.0, 3.0]), np.zeros(3)
    np.testing.assert_allclose(coupling_force(np.ones(3), va, vo, fs, 10.0), fs)
    np.testing.assert_allclose(coupling_force(np.zeros(3), va, vo, fs, 10.0), 10.0 * va)


def test_bad_gain():
    with pytest.raises(ValueError, match="gain"):
        KinestheticCoupling(-1.0)
