"""A sweep's table: one row per finished cell, in a Parquet file with a CSV beside it, both
rewritten (atomically) as each cell finishes, so that an interrupted sweep loses no finished
cell and resumes where it stopped.

Columns: ``cell_id``, ``experiment``, ``params`` (the cell's parameters as JSON), one column per
parameter (a list such as ``blocked`` as text, ``"1,3"``), ``success``, ``reasons`` (the failed
criteria, ``"; "``-joined), ``error`` and ``traceback`` (a cell that raised), ``wall_s``,
``worker``, ``finished_at`` (UTC, ISO 8601), then the experiment's measures.
"""
from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from liveteach.storage.files import atomic_write_bytes

#: columns every row has, first in the files
KEY_COLUMNS = ("cell_id", "experiment", "params", "success", "reasons", "error", "traceback",
               "wall_s", "worker", "finished_at")


class TableError(ValueError):
    """A table file that is not a sweep table."""


def csv_path(path) -> Path:
    """The CSV written beside the Parquet table ``path``."""
    return Path(path).with_suffix(".csv")


def param_text(v) -> object:
    """A parameter value as a table column holds it: lists as ``"1,3"``."""
    return ",".join(str(x) for x in v) if isinstance(v, (list, tuple)) else v


class SweepTable:
    """The rows of a sweep, kept in memory and on disk.

    Parameters
    ----------
    path : path of the Parquet file (``.parquet`` appended if it has no suffix). An existing
        table is read (its rows are kept: ``resume``); a file that is not one is refused.
    """

    def __init__(self, path):
        path = Path(path)
        self.path = path.with_suffix(".parquet") if path.suffix == "" else path
        self.rows: list[dict] = []
        if self.path.exists():
            self.rows = read_rows(self.path)

    def ids(self, errors: bool = True) -> set[str]:
        """Ids of the cells in the table (with ``errors=False``: only those that did not raise)."""
        return {r["cell_id"] for r in self.rows if errors or not r.get("error")}

    def add(self, row: dict) -> None:
        """Add (or, for a cell run again, replace) one row and rewrite both files."""
        self.rows = [r for r in self.rows if r["cell_id"] != row["cell_id"]] + [row]
        self.write()

    def arrow(self) -> pa.Table:
        names = list(KEY_COLUMNS)
        for r in self.rows:
            names += [k for k in r if k not in names]
        return pa.Table.from_pylist([{k: r.get(k) for k in names} for r in self.rows])

    def write(self) -> None:
        table = self.arrow()
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink)
        atomic_write_bytes(self.path, sink.getvalue().to_pybytes())
        sink = pa.BufferOutputStream()
        pacsv.write_csv(table.drop_columns(["traceback"]), sink)
        atomic_write_bytes(csv_path(self.path), sink.getvalue().to_pybytes())


def read_rows(path) -> list[dict]:
    """The rows of a table written by :class:`SweepTable` (a list of dicts)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file (a sweep table is the --out of "
                                "`liveteach sweep`)")
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as e:
        raise TableError(f"{path}: not a sweep table ({e})") from None
    missing = [c for c in ("cell_id", "experiment", "params", "success")
               if c not in table.column_names]
    if missing:
        raise TableError(f"{path}: not a sweep table (no column {missing[0]!r})")
    return table.to_pylist()


def cell_params(row: dict) -> dict:
    """The parameters of a row's cell, as the cell had them."""
    return json.loads(row["params"])
