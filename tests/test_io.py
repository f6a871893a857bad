import numpy as np
import pytest

from liveteach.io import load_demo, save_demo_csv, save_arrays, load_arrays, ModelFileError


def test_csv_round_trip(tmp_path):
    X = np.c_[np.linspace(0, 1, 5), np.arange(5.0)]
    save_demo_csv(tmp_path / "d.csv", X, ["t", "y"])
    Y, cols = load_demo(tmp_path / "d.csv")
    np.testing.assert_allclose(Y, X)
    assert cols == ["t", "y"]


@pytest.mark.parametrize("text, match", [
    ("t,y\n0,1\n1,nan\n", "line 3, column 1 \\(y\\): non-finite"),
    ("t,y\n0,1\n1,2,3\n", "line 3 has 3 columns"),
    ("t,y\n0,abc\n", "line 2, column 1 \\(y\\): 'abc' is not a number"),
    ("", "empty file"),
    ("t,y\n", "no data rows"),
    ("0,1\n2,3\n", "first row must name the columns"),
])
def test_csv_bad_input(tmp_path, text, match):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(ValueError, match=match):
        load_demo(p)


def test_npz_demo(tmp_path):
    np.savez(tmp_path / "d.npz", X=np.ones((4, 3)))
    X, cols = load_demo(tmp_path / "d.npz")
    assert X.shape == (4, 3) and cols == ["x0", "x1", "x2"]


def test_model_file_checks(tmp_path):
    p = save_arrays(tmp_path / "m", "Thing", {"a": np.arange(3.0)}, {"note": "x"})
    header, arrays = load_arrays(p, "Thing", ("a",))
    assert header["note"] == "x" and header["format_version"] == 1
    with pytest.raises(ModelFileError, match="expected 'Other'"):
        load_arrays(p, "Other")
    with pytest.raises(ModelFileError, match="missing arrays"):
        load_arrays(p, "Thing", ("b",))
    np.savez(tmp_path / "v.npz", header=np.array(
        '{"format": "liveteach-model", "format_version": 99, "class": "Thing"}'))
    with pytest.raises(ModelFileError, match="format version 99"):
        load_arrays(tmp_path / "v.npz")
