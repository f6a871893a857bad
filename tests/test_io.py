import numpy as np
import pytest

from liveteach.storage.files import load_demo, save_demo_csv, save_arrays, load_arrays, ModelFileError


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


def test_hand_written_npz_reads_back_as_numpy_writes_it(tmp_path):
    """save_arrays writes the zip itself (no zipfile per member, see io._npz_buffers): every
    dtype and shape a model or a log chunk uses reads back exactly, through np.load and zipfile,
    member for member identical to np.savez's .npy bytes."""
    import io as stdio
    import zipfile

    from liveteach.storage import files as lio
    rng = np.random.default_rng(0)
    arrays = {"f8": rng.random((100, 3)), "i8": np.arange(5), "empty": np.zeros((0, 3)),
              "scalar": np.array(3.5), "fortran": rng.random((4, 3)).T, "bool": np.array([1, 0],
                                                                                          bool),
              "text": np.array(["ab", "c"]), "big_endian": np.arange(6, dtype=">i4"),
              "f4_3d": rng.random((2, 3, 4)).astype(np.float32)}
    path = lio.save_arrays(tmp_path / "x", "Thing", arrays, meta={"note": "é", "n": [1, 2]})
    assert path.name == "x.npz" and not list(tmp_path.glob(".*tmp"))
    header, back = lio.load_arrays(path, "Thing")
    assert header["note"] == "é" and header["n"] == [1, 2]
    for k, a in arrays.items():
        assert back[k].dtype == a.dtype and back[k].shape == a.shape
        np.testing.assert_array_equal(back[k], a)
    with zipfile.ZipFile(path) as z:
        assert z.testzip() is None  # every CRC right
        for k, a in arrays.items():
            ref = stdio.BytesIO()
            # (a Fortran-ordered array is written in C order: same values, other bytes)
            np.lib.format.write_array(ref, a.copy(order="C"), allow_pickle=False)
            assert z.read(k + ".npy") == ref.getvalue(), k


def test_text_file_named_npz_is_refused_without_pickle_advice(tmp_path):
    """Issue 14, item 8: numpy takes a file that is not a zip for a pickle and advises
    ``allow_pickle``; a model or demonstration file that is not an archive is refused first."""
    from liveteach.storage.files import model_path
    fake = tmp_path / "demo.npz"
    fake.write_text("t,x\n0,1\n1,2\n")
    with pytest.raises(ModelFileError) as e:
        load_arrays(fake)
    assert "not a liveteach model file" in str(e.value) and "CSV" in str(e.value)
    assert "pickle" not in str(e.value).lower()
    with pytest.raises(ValueError) as e:
        load_demo(fake)
    assert "not an .npz archive" in str(e.value) and "pickle" not in str(e.value).lower()
    fake.write_bytes(bytes(range(256)))
    with pytest.raises(ModelFileError, match="not a zip archive"):
        load_arrays(fake)
    assert model_path(tmp_path / "m") == tmp_path / "m.npz"
    assert model_path(tmp_path / "m.bin") == tmp_path / "m.bin"


def test_malformed_time_base_is_a_model_file_error(tmp_path):
    import liveteach as lt
    m = lt.GMM.from_params([1.0], [[1.0, 0.0]], [np.eye(2)], periodic={0: 2 * np.pi})
    arrays, meta = m.to_arrays()
    save_arrays(tmp_path / "m.npz", "GMM", arrays,
                {**meta, "columns": ["t", "x"], "time_base": {"column": "t", "period": -1}})
    with pytest.raises(ModelFileError, match="period"):
        lt.GMM.load(tmp_path / "m.npz")
