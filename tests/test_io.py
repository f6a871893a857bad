import numpy as np
import pytest

from liveteach.storage.files import (load_demo, save_demo_csv, save_arrays, load_arrays,
                                     ModelFileError)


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


def test_npz_reads_back_as_numpy_writes_it(tmp_path):
    """save_arrays writes the .npz as np.savez does (zipfile, np.lib.format.write_array), one
    member per step: every dtype and shape a model or a log chunk uses reads back exactly,
    through np.load and zipfile, member for member identical to np.savez's .npy bytes; the same
    arrays give the same file."""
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
    # in steps: the check, then one member (the header, each array) per step, then the buffers
    steps = list(lio.iter_encode_arrays("Thing", arrays, meta={"note": "é", "n": [1, 2]}))
    assert steps[:-1] == [None] * (len(arrays) + 2)
    assert b"".join(steps[-1]) == path.read_bytes()
    again = lio.save_arrays(tmp_path / "y", "Thing", arrays, meta={"note": "é", "n": [1, 2]})
    assert again.read_bytes() == path.read_bytes()
    with np.load(path, allow_pickle=False) as z:
        assert sorted(z.files) == sorted([*arrays, "header"])
        np.testing.assert_array_equal(z["f8"], arrays["f8"])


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


DATA = __import__("pathlib").Path(__file__).parent / "data"


def _old_encoder_arrays():
    """The arrays of ``tests/data/old_encoder_arrays.npz``, made again from the same seed."""
    rng = np.random.default_rng(0)
    return {"f8": rng.random((100, 3)), "i8": np.arange(5), "empty": np.zeros((0, 3)),
            "scalar": np.array(3.5), "fortran": rng.random((4, 3)).T,
            "bool": np.array([1, 0], bool), "text": np.array(["ab", "c"]),
            "big_endian": np.arange(6, dtype=">i4"),
            "f4_3d": rng.random((2, 3, 4)).astype(np.float32)}


def _old_encoder_gmm():
    import liveteach as lt
    return lt.GMM.from_params([0.25, 0.75], [[1.0, 0.5], [4.0, -0.25]],
                              [np.array([[0.3, 0.1], [0.1, 0.2]]),
                               np.array([[0.5, -0.2], [-0.2, 0.4]])], periodic={0: 2 * np.pi})


def _assert_bit_identical(a, b, name):
    assert a.dtype == b.dtype and a.shape == b.shape, name
    assert a.tobytes() == b.tobytes(), name  # (C order, whatever the layout)


def test_files_of_the_hand_written_encoder_still_load_bit_for_bit(tmp_path):
    """``tests/data/old_encoder_*`` were written (commit 85efcff) by the hand-written ``.npz``
    encoder that ``storage/files.py`` had before it used numpy's own writer: ``save_arrays``
    (every dtype and shape of the round-trip test above), ``GMM.save`` and a ``SessionLog`` chunk
    (20 rows of the Fig. 4 signals from ``default_rng(1)``, one event). They load bit for bit,
    and a file written now holds the same ``.npy`` members."""
    import zipfile

    import liveteach as lt
    from liveteach.storage.session import FIG4_SIGNALS, read_log

    arrays = _old_encoder_arrays()
    header, back = load_arrays(DATA / "old_encoder_arrays.npz", "Thing")
    assert header == {"format": "liveteach-model", "format_version": 1, "class": "Thing",
                      "note": "é", "n": [1, 2]}
    assert sorted(back) == sorted(arrays)
    for k, a in arrays.items():
        _assert_bit_identical(back[k], a, k)
    new = save_arrays(tmp_path / "new.npz", "Thing", arrays, meta={"note": "é", "n": [1, 2]})
    with zipfile.ZipFile(DATA / "old_encoder_arrays.npz") as old_z, zipfile.ZipFile(new) as new_z:
        assert old_z.namelist() == new_z.namelist()
        for name in old_z.namelist():
            assert old_z.read(name) == new_z.read(name), name

    m = _old_encoder_gmm()
    old = lt.GMM.load(DATA / "old_encoder_gmm.npz")
    ref, _ = m.to_arrays()
    got, _ = old.to_arrays()
    assert sorted(got) == sorted(ref)
    for k in ref:
        _assert_bit_identical(got[k], np.asarray(ref[k]), k)
    np.testing.assert_array_equal(old.predict(np.array([[0.5], [3.0]]), [0]),
                                  m.predict(np.array([[0.5], [3.0]]), [0]))

    log = read_log(DATA / "old_encoder_session")
    assert log.rows == 20 and log.chunks == 1
    rng = np.random.default_rng(1)
    rows = [[rng.standard_normal(w) for w in FIG4_SIGNALS.values()] for _ in range(20)]
    for j, (name, w) in enumerate(FIG4_SIGNALS.items()):
        want = np.array([r[j] for r in rows]).reshape(20, w)
        _assert_bit_identical(log[name], want[:, 0] if w == 1 else want, name)
    assert [(e["kind"], e["t"], e["version"], e["axis"]) for e in log.events] == \
        [("update", 0.5, 1, 0)]
