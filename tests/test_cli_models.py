"""The `liveteach` command on a user's own files: fit, update, plot, demo."""
import json

import numpy as np
import pytest

import liveteach as lt
from liveteach.cli import main
from liveteach.io import save_demo_csv

from conftest import TWO_PI, rhythmic_demo


def test_fit_update_plot(tmp_path, capsys):
    demo = rhythmic_demo(2000)
    t = demo[:, 0] / TWO_PI * 4.0  # a 4 s period, given as time
    save_demo_csv(tmp_path / "demo.csv", np.c_[t, demo[:, 1]], ["t", "y"])
    assert main(["fit", str(tmp_path / "demo.csv"), "--components", "10", "--period", "4",
                 "-o", str(tmp_path / "m.npz")]) == 0
    m = lt.GMM.load(tmp_path / "m.npz")
    assert m.periodic == {0: TWO_PI}
    rms = np.sqrt(np.mean((m.predict(demo[:, 0])[:, 0] - demo[:, 1]) ** 2))
    assert rms < 1e-3
    batch = np.c_[np.linspace(1.0, 1.6, 600), np.full(600, 0.07)]
    save_demo_csv(tmp_path / "batch.csv", batch, ["phase", "y"])
    assert main(["update", str(tmp_path / "m.npz"), str(tmp_path / "batch.csv"), "--alpha", "10",
                 "-o", str(tmp_path / "new.npz")]) == 0
    new = lt.GMM.load(tmp_path / "new.npz")
    ref = lt.partial_update(m, batch, alpha=10)
    np.testing.assert_allclose(new.means, ref.means, rtol=1e-7)  # CSV keeps 10 digits
    assert main(["plot", str(tmp_path / "new.npz"), "--data", str(tmp_path / "batch.csv"),
                 "-o", str(tmp_path / "p.png")]) == 0
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"


def test_bad_input_is_one_line(tmp_path, capsys):
    (tmp_path / "bad.csv").write_text("t,y\n0,1\n1,nan\n")
    assert main(["fit", str(tmp_path / "bad.csv"), "-k", "2", "-o", str(tmp_path / "m.npz")]) == 2
    err = capsys.readouterr().err
    assert "line 3, column 1 (y)" in err and "Traceback" not in err
    assert main(["update", str(tmp_path / "missing.npz"), str(tmp_path / "bad.csv"),
                 "-o", str(tmp_path / "x.npz")]) == 2


def test_model_demo_job(tmp_path):
    from liveteach.scenarios.model_demo import run_model_demo
    summary = run_model_demo(tmp_path)
    assert json.loads((tmp_path / "model_demo.json").read_text())["n_components"] == 15
    assert summary["replay_rms_mm"] < 3.0
    assert summary["updates"]["update"]["mean_change_inside_mm"] > 10
    assert summary["updates"]["keep"]["rms_change_outside_mm"] < 1.0
