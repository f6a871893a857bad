"""The `liveteach` command on a user's own files: fit, update, plot, demo (issue 14's items on
them: what a new user hits)."""
import json
import re
from pathlib import Path

import numpy as np
import pytest

import liveteach as lt
from liveteach.cli import build_parser, main
from liveteach.storage.files import load_arrays, save_demo_csv

from conftest import TWO_PI, rhythmic_demo

PERIOD = 10.0


def _one_line_error(err: str, *parts: str) -> None:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err and "error:" in lines[0], err
    for p in parts:
        assert p in lines[0], (p, lines[0])


@pytest.fixture(scope="module")
def tour(tmp_path_factory):
    """The README's CLI tour: a demonstration with time (s) in its first column, fitted with
    --period 10, and a batch taken 12-14 s into the run (phase 1.26-2.51 rad) that keeps the
    position at 50 mm."""
    d = tmp_path_factory.mktemp("tour")
    t = np.arange(0, PERIOD, 5e-3)
    s = TWO_PI * t / PERIOD
    x = 0.05 * np.sin(s) + 0.015 * np.sin(3 * s) + 1e-4
    save_demo_csv(d / "demo.csv", np.c_[t, x], ["t", "x"])
    tb = np.sort(np.random.default_rng(0).uniform(12, 14, 1500))
    batch = np.c_[tb, np.full_like(tb, 0.05)]
    save_demo_csv(d / "batch.csv", batch, ["t", "x"])
    assert main(["fit", str(d / "demo.csv"), "--components", "12", "--period", "10",
                 "-o", str(d / "model.npz")]) == 0
    return d, lt.GMM.load(d / "model.npz"), batch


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
    save_demo_csv(tmp_path / "batch.csv", batch, ["phase", "y"])  # a phase column, by name
    assert main(["update", str(tmp_path / "m.npz"), str(tmp_path / "batch.csv"), "--alpha", "10",
                 "-o", str(tmp_path / "new.npz")]) == 0
    new = lt.GMM.load(tmp_path / "new.npz")
    ref = lt.partial_update(m, batch, alpha=10, input_marginal="local")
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


# ---------------------------------------------------------------- item 1: the stored time base
def test_update_reads_time_with_the_stored_period(tour, tmp_path, capsys):
    """Issue 14, item 1: the README's `update` without --period read 12-14 s as radians and
    moved x at phase 0 from 0.1 to ~50 mm. The model file now stores the period and the time
    base; the batch lands at 1.26-2.51 rad and phase 0 stays."""
    d, m, batch = tour
    header, _ = load_arrays(d / "model.npz", "GMM")
    assert header["columns"] == ["t", "x"]
    assert header["time_base"] == {"column": "t", "unit": "s", "period": 10.0, "t0": 0.0}
    assert header["format_version"] == 1  # added fields only
    assert main(["update", str(d / "model.npz"), str(d / "batch.csv"), "--alpha", "10",
                 "-o", str(tmp_path / "new.npz")]) == 0
    new = lt.GMM.load(tmp_path / "new.npz")
    assert new.data_info == m.data_info
    phased = np.c_[lt.RhythmicPhase(PERIOD)(batch[:, 0]), batch[:, 1]]
    ref = lt.partial_update(m, phased, alpha=10, input_marginal="local")
    np.testing.assert_allclose(new.means, ref.means, rtol=1e-7, atol=1e-12)
    x0_before, x0_after = m.predict(0.0)[0], new.predict(0.0)[0]
    assert abs(x0_before) < 1e-3
    assert abs(x0_after - x0_before) < 1e-4  # 0.1 mm
    assert new.predict(1.9)[0] == pytest.approx(0.05, abs=2e-3)  # the correction is there
    # the old reading (12-14 as rad: 5.7..1.4 across phase 0) is what moved phase 0
    wrong = lt.partial_update(m, batch, alpha=10, input_marginal="local")
    assert wrong.predict(0.0)[0] - x0_before > 0.03


def test_period_disagreeing_with_the_stored_one_is_refused(tour, tmp_path, capsys):
    d, _, _ = tour
    assert main(["update", str(d / "model.npz"), str(d / "batch.csv"), "--period", "5",
                 "-o", str(tmp_path / "x.npz")]) == 2
    _one_line_error(capsys.readouterr().err, "--period 5", "10 s", "model.npz")
    assert not (tmp_path / "x.npz").exists()
    # the same period given explicitly is accepted and gives the same model
    assert main(["update", str(d / "model.npz"), str(d / "batch.csv"), "--period", "10",
                 "-o", str(tmp_path / "a.npz")]) == 0
    assert main(["update", str(d / "model.npz"), str(d / "batch.csv"),
                 "-o", str(tmp_path / "b.npz")]) == 0
    np.testing.assert_array_equal(lt.GMM.load(tmp_path / "a.npz").means,
                                  lt.GMM.load(tmp_path / "b.npz").means)


def test_time_column_without_a_period_is_refused_not_guessed(tour, tmp_path, capsys):
    """A model file from before the time base (no period stored) and a batch whose first column
    runs 12-14: refused, and accepted once --period says it is time."""
    d, m, batch = tour
    old = lt.GMM.from_params(m.priors, m.means, m.covariances, periodic=m.periodic)
    old.save(tmp_path / "old.npz")
    header, _ = load_arrays(tmp_path / "old.npz")
    assert "time_base" not in header and "columns" not in header  # as older files are
    assert lt.GMM.load(tmp_path / "old.npz").data_info is None
    assert main(["update", str(tmp_path / "old.npz"), str(d / "batch.csv"),
                 "-o", str(tmp_path / "x.npz")]) == 2
    _one_line_error(capsys.readouterr().err, "batch.csv", "'t'", "12..14", "[0, 2*pi)",
                    "stores no period", "--period")
    assert main(["update", str(tmp_path / "old.npz"), str(d / "batch.csv"), "--period", "10",
                 "-o", str(tmp_path / "y.npz")]) == 0
    # a column of another name than the stored time column or 'phase' is refused too
    save_demo_csv(tmp_path / "time.csv", batch, ["time", "x"])
    assert main(["update", str(d / "model.npz"), str(tmp_path / "time.csv"),
                 "-o", str(tmp_path / "z.npz")]) == 2
    _one_line_error(capsys.readouterr().err, "time.csv", "'time'", "'t'", "'phase'")
    # fit --rhythmic on a time column: refused with the same fix
    assert main(["fit", str(d / "demo.csv"), "-k", "3", "--rhythmic",
                 "-o", str(tmp_path / "r.npz")]) == 2
    _one_line_error(capsys.readouterr().err, "demo.csv", "--period")


def test_data_info_survives_every_derived_model(tour, tmp_path):
    _, m, batch = tour
    info = m.data_info
    assert info == lt.models.gmm.DataInfo(("t", "x"), 10.0, 0.0)
    phased = np.c_[lt.RhythmicPhase(PERIOD)(batch[:, 0]), batch[:, 1]]
    derived = [m.em_step(phased), lt.partial_update(m, phased, input_marginal="keep"),
               lt.partial_update(m, phased, input_marginal="update"),
               lt.partial_update(m, phased, covariance="shifted")]
    assert all(g.data_info is info for g in derived)
    derived[1].save(tmp_path / "d.npz")
    assert lt.GMM.load(tmp_path / "d.npz").data_info == info
    with pytest.raises(ValueError, match="period"):
        lt.models.gmm.DataInfo(("t",), period=0.0)
    assert info.phase_of(np.array([0.0, 2.5, 12.0])) == pytest.approx([0.0, np.pi / 2,
                                                                       0.4 * np.pi])


def test_plot_data_on_the_model_axis(tour, tmp_path, monkeypatch):
    """Items 1 and 18: `plot --data demo.csv` converts the time column with the stored period
    and draws model and data over the phase (rad), time (s) on the top axis, units on the
    labels."""
    import liveteach.plots.gmm as pg
    d, m, _ = tour
    figs = []
    real_save = pg.save_figure
    monkeypatch.setattr(pg, "save_figure", lambda fig, path: (figs.append(fig),
                                                             real_save(fig, path))[1])
    # keep the figure alive after save_figure closes it: its artists stay readable
    assert main(["plot", str(d / "model.npz"), "--data", str(d / "demo.csv"),
                 "-o", str(tmp_path / "p.png")]) == 0
    (ax,) = [a for a in figs[0].axes if a.get_xlabel() == "phase [rad]"]
    assert ax.get_ylabel() == "x [m]"
    assert ax.get_xlim() == pytest.approx((0, TWO_PI))
    data_line = [ln for ln in ax.get_lines() if ln.get_label() == "data"][0]
    xs = data_line.get_xdata()
    assert xs.min() >= 0 and xs.max() < TWO_PI  # the time column (0-10 s) as phase
    t, _ = np.loadtxt(d / "demo.csv", delimiter=",", skiprows=1).T
    np.testing.assert_allclose(xs[:5], TWO_PI * t[:5] / PERIOD, atol=1e-12)
    tops = [a.get_xlabel() for a in ax.child_axes]  # (the secondary axis on top)
    assert any(lbl.startswith("t [s]") and "period 10 s" in lbl for lbl in tops), tops


def test_axis_label_units():
    from liveteach.plots.gmm import axis_label
    assert [axis_label(n) for n in ("t", "phase", "x", "z_m", "y [m]", "phase (rad)", "force")] \
        == ["t [s]", "phase [rad]", "x [m]", "z_m [m]", "y [m]", "phase (rad)", "force"]


# ---------------------------------------------------------------- item 2 (CLI side)
def test_input_marginal_option_reaches_partial_update(tour, tmp_path, monkeypatch):
    import liveteach.models.partial as lp
    d, m, batch = tour
    seen = []
    real = lp.partial_update
    monkeypatch.setattr(lp, "partial_update",
                        lambda *a, **k: (seen.append(k.get("input_marginal")), real(*a, **k))[1])
    assert main(["update", str(d / "model.npz"), str(d / "batch.csv"),
                 "-o", str(tmp_path / "k.npz")]) == 0
    assert seen == ["local"]  # the CLI's default is the local correction, as the library's
    monkeypatch.undo()
    assert main(["update", str(d / "model.npz"), str(d / "batch.csv"), "--input-marginal", "seed",
                 "-o", str(tmp_path / "s.npz")]) == 0
    phased = np.c_[lt.RhythmicPhase(PERIOD)(batch[:, 0]), batch[:, 1]]
    ref = lt.partial_update(m, phased, alpha=10, input_marginal="seed")  # the seed's M-step
    np.testing.assert_allclose(lt.GMM.load(tmp_path / "s.npz").means, ref.means, rtol=1e-7,
                               atol=1e-12)
    assert not np.allclose(lt.GMM.load(tmp_path / "k.npz").means, ref.means)


# ---------------------------------------------------------------- item 3
def test_printed_path_is_the_written_one(tour, tmp_path, capsys):
    d, _, _ = tour
    out = tmp_path / "m_noext"
    assert main(["fit", str(d / "demo.csv"), "-k", "4", "--period", "10", "-o", str(out)]) == 0
    assert capsys.readouterr().out.rstrip().endswith(f"wrote {out}.npz")
    assert main(["update", f"{out}.npz", str(d / "batch.csv"), "-o", str(tmp_path / "u")]) == 0
    assert capsys.readouterr().out.rstrip().endswith(f"wrote {tmp_path / 'u'}.npz")
    assert (tmp_path / "u.npz").exists() and not (tmp_path / "u").exists()


def test_hmm_commands_print_the_written_path(tmp_path, capsys):
    t = np.linspace(0, 1, 60)
    for i in range(2):
        save_demo_csv(tmp_path / f"d{i}.csv", np.c_[t, t + 0.01 * i, t ** 2], ["t", "x", "y"])
    assert main(["hmm-fit", str(tmp_path / "d0.csv"), str(tmp_path / "d1.csv"), "-s", "3",
                 "-o", str(tmp_path / "h")]) == 0
    assert capsys.readouterr().out.rstrip().endswith(f"wrote {tmp_path / 'h'}.npz")
    assert main(["hmm-refine", str(tmp_path / "h.npz"), str(tmp_path / "d1.csv"),
                 "-o", str(tmp_path / "h2")]) == 0
    assert capsys.readouterr().out.rstrip().endswith(f"wrote {tmp_path / 'h2'}.npz")


# ---------------------------------------------------------------- item 7
def test_plot_column_mismatch_and_single_column_model(tour, tmp_path, capsys):
    d, m, _ = tour
    t = np.linspace(0, 9, 50)
    save_demo_csv(tmp_path / "xyz.csv", np.c_[t, t, t], ["t", "x", "y"])
    assert main(["plot", str(d / "model.npz"), "--data", str(tmp_path / "xyz.csv"),
                 "-o", str(tmp_path / "p.png")]) == 2
    _one_line_error(capsys.readouterr().err, "xyz.csv", "3 column(s) (t, x, y)", "model.npz",
                    "2 (t, x)", "model's columns")
    one = lt.GMM(2, periodic={0: TWO_PI}).fit(np.linspace(0, 6, 100)[:, None])
    one.save(tmp_path / "one.npz")
    assert main(["plot", str(tmp_path / "one.npz"), "-o", str(tmp_path / "q.png")]) == 2
    _one_line_error(capsys.readouterr().err, "one.npz", "single column", "position column")
    assert main(["update", str(tmp_path / "one.npz"), str(tmp_path / "xyz.csv"),
                 "-o", str(tmp_path / "u.npz")]) == 2
    _one_line_error(capsys.readouterr().err, "one.npz", "single column", "position column")
    assert not (tmp_path / "p.png").exists() and not (tmp_path / "q.png").exists()
    save_demo_csv(tmp_path / "t.csv", t[:, None], ["t"])
    assert main(["fit", str(tmp_path / "t.csv"), "-k", "2", "--period", "10",
                 "-o", str(tmp_path / "o.npz")]) == 2
    _one_line_error(capsys.readouterr().err, "t.csv", "one column (t)", "position column")


# ---------------------------------------------------------------- item 8
def test_a_csv_named_npz_is_not_a_model_and_never_unpickled(tour, tmp_path, capsys):
    d, _, _ = tour
    fake = tmp_path / "fake.npz"
    fake.write_bytes((d / "demo.csv").read_bytes())
    for argv in (["update", str(fake), str(d / "batch.csv"), "-o", str(tmp_path / "x.npz")],
                 ["plot", str(fake), "-o", str(tmp_path / "x.png")],
                 ["hmm-refine", str(fake), str(d / "batch.csv"), "-o", str(tmp_path / "x.npz")],
                 ["fit", str(fake), "-k", "2", "-o", str(tmp_path / "x.npz")]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        _one_line_error(err, "fake.npz", "CSV")
        assert "pickle" not in err.lower(), err
    fake.write_bytes(b"")
    assert main(["update", str(fake), str(d / "batch.csv"), "-o", str(tmp_path / "x.npz")]) == 2
    _one_line_error(capsys.readouterr().err, "fake.npz", "not a liveteach model file", "empty")


# ---------------------------------------------------------------- items 9 and 10
def test_errors_in_the_cli_words(tour, tmp_path, capsys):
    d, _, _ = tour
    assert main(["fit", str(d / "demo.csv"), "--components", "100000", "--period", "10",
                 "-o", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    _one_line_error(err, "--components 100000", "2000 samples", "demo.csv")
    assert "n_components" not in err
    t = np.linspace(0, 9, 50)
    save_demo_csv(tmp_path / "xyz.csv", np.c_[t, t, t], ["t", "x", "y"])
    assert main(["update", str(d / "model.npz"), str(tmp_path / "xyz.csv"),
                 "-o", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    _one_line_error(err, "xyz.csv", "3 column(s)", "model.npz", "2 (t, x)")
    assert "X_batch" not in err
    with pytest.raises(SystemExit, match="2"):  # (argparse's own exit code for bad options)
        main(["fit", str(d / "demo.csv"), "-k", "0", "-o", str(tmp_path / "x.npz")])
    assert "argument --components/-k: must be an integer >= 1" in capsys.readouterr().err


def test_few_samples_per_component_warns(tour, tmp_path, capsys):
    d, _, _ = tour
    assert main(["fit", str(d / "demo.csv"), "-k", "400", "--period", "10", "--max-iter", "3",
                 "-o", str(tmp_path / "m.npz")]) == 0
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "warning:" in lines[0] and "error" not in lines[0]
    assert "--components 400" in lines[0] and "5 per component" in lines[0]
    assert (tmp_path / "m.npz").exists()
    assert main(["fit", str(d / "demo.csv"), "-k", "200", "--period", "10", "--max-iter", "3",
                 "-o", str(tmp_path / "m.npz")]) == 0
    assert capsys.readouterr().err == ""  # 10 per component: no warning


# ---------------------------------------------------------------- items 12 and 13
def _subparser(name):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    return sub.choices[name]


def test_help_texts_show_the_defaults():
    fit = _subparser("fit").format_help()
    for opt, default in (("--reg-covar", "1e-06"), ("--tol", "1e-05"), ("--max-iter", "500")):
        assert re.search(re.escape(opt) + r".*?\(default: " + re.escape(default) + r"\)", fit,
                         flags=re.S), opt
    hmm_fit = _subparser("hmm-fit").format_help()
    for opt, default in (("--reg-covar", "1e-06"), ("--tol", "0.0001"), ("--max-iter", "100")):
        assert re.search(re.escape(opt) + r".*?\(default: " + re.escape(default) + r"\)",
                         hmm_fit, flags=re.S), opt
    upd = " ".join(_subparser("update").format_help().split())
    assert "(default: 10)" in upd and "--input-marginal {local,keep,seed}" in upd
    assert "local correction" in upd and "paper's exact M-step" in upd
    assert _subparser("plot").description and _subparser("hmm-plot").description


def test_readme_says_csv_files_need_a_header_row():
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = text.split("The same on your own files, without Python", 1)[1].split("\n## ", 1)[0]
    assert "header row" in section
    assert "--input-marginal" in section


def test_model_demo_job(tmp_path):
    from liveteach.scenarios.model_demo import run_model_demo
    summary = run_model_demo(tmp_path)
    assert json.loads((tmp_path / "model_demo.json").read_text())["n_components"] == 15
    assert summary["replay_rms_mm"] < 3.0
    assert summary["updates"]["update"]["mean_change_inside_mm"] > 10
    assert summary["updates"]["keep"]["rms_change_outside_mm"] < 1.0


def test_demo_refuses_an_earlier_session_unless_forced(tmp_path, capsys):
    """`make demo` twice: the second run moves the first aside (--force), never over it."""
    from liveteach.storage.session import write_config
    out = tmp_path / "results"
    write_config(out, {"scenario": "peg-in-hole"})
    assert main(["demo", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "--force" in err and str(out) in err and (out / "session.json").exists()
    assert build_parser().parse_args(["demo", "--force"]).force
    assert "--force" in open(Path(__file__).parents[1] / "Makefile").read().split("demo:")[1]


def test_output_is_never_a_file_of_a_recorded_session(tmp_path, capsys):
    """fit/update -o into a session's folder or its models/ would change a recorded version
    without a trace in its history: refused, the file untouched."""
    from liveteach.cli import main
    from liveteach.storage.session import write_config
    session = tmp_path / "s"
    write_config(session, {"scenario": "peg-in-hole"})
    (session / "models").mkdir()
    target = session / "models" / "v0001_axis1.npz"
    target.write_bytes(b"recorded")
    demo = tmp_path / "demo.csv"
    s = np.linspace(0, 10, 400, endpoint=False)
    np.savetxt(demo, np.c_[s, 0.05 * np.sin(2 * np.pi * s / 10)], delimiter=",", header="t,x",
               comments="")
    for out in (target, session / "mine.npz"):
        assert main(["fit", str(demo), "--components", "3", "--period", "10", "-o",
                     str(out)]) == 2
        assert "is inside the session in" in capsys.readouterr().err
    assert target.read_bytes() == b"recorded" and not (session / "mine.npz").exists()
    assert main(["fit", str(demo), "--components", "3", "--period", "10", "-o",
                 str(tmp_path / "ok.npz")]) == 0
