"""Columnar tables: Parquet and Arrow IPC (Feather v2) files, and directories of Parquet
files (a partitioned dataset), read and written in row groups (extra ``kinchain[parquet]``).

The format comes from the name: ``.parquet``/``.pq`` is Parquet, ``.arrow``/``.feather``/
``.ipc`` is Arrow IPC; a directory is a dataset of the Parquet files under it (sorted by their
relative path, files whose name starts with ``.`` or ``_`` left out: temporary files and
metadata). Columns are read by name, in the units the caller converts (as a CSV file's); every
value must be a finite number (integers and booleans are read as floats), and an error names
the file, the row (counted from 1 over the whole input) and the column.

`iter_columns` streams ``(first row, values (rows, k))`` batches of the named columns, holding
one row group (batch) at a time; `read_table` gives ``(header, values (rows, columns))`` of a
whole file, for readers that take a table at once (the calibration tables); `ColumnarWriter`
writes batches to a new file completely or not at all (`kinchain._atomic`). pyarrow is
imported only when one of them runs.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from kinchain._atomic import atomic_output
from kinchain._optional import require
from kinchain._validation import FloatArray, KinchainError

__all__ = [
    "SUFFIXES",
    "ColumnarWriter",
    "columnar_format",
    "dataset_files",
    "is_columnar",
    "iter_columns",
    "read_header",
    "read_table",
    "text_lines",
]

#: File name endings of the columnar formats.
SUFFIXES = {".parquet": "parquet", ".pq": "parquet", ".arrow": "arrow", ".feather": "arrow", ".ipc": "arrow"}
#: Rows per batch when reading (Parquet row groups are split into batches of this size).
BATCH_ROWS = 65536


def _pa() -> Any:
    return require("pyarrow", "parquet", "reading and writing Parquet/Arrow files")


def columnar_format(path: str | os.PathLike[str]) -> str | None:
    """"parquet", "arrow", "dataset" (a directory) or None (a text table) for `path`."""
    p = Path(path)
    if str(path) != "-" and p.is_dir():
        return "dataset"
    return SUFFIXES.get(p.suffix.lower())


def is_columnar(path: str | os.PathLike[str] | None) -> bool:
    """Whether `path` names a Parquet or Arrow file or a dataset directory."""
    return path is not None and columnar_format(path) is not None


def dataset_files(path: str | os.PathLike[str]) -> list[Path]:
    """The Parquet files of a dataset directory, sorted by their path relative to it."""
    root = Path(path)
    files = sorted(
        (f for f in root.rglob("*") if f.is_file() and f.suffix.lower() in (".parquet", ".pq")
         and not any(part.startswith((".", "_")) for part in f.relative_to(root).parts)),
        key=lambda f: f.relative_to(root).as_posix(),
    )
    if not files:
        raise KinchainError(f"{path}: a directory without Parquet files (expected a partitioned dataset)")
    return files


def _sources(path: str | os.PathLike[str]) -> list[tuple[Path, str]]:
    fmt = columnar_format(path)
    if fmt is None:
        raise KinchainError(f"{path}: not a Parquet/Arrow file (expected {', '.join(SUFFIXES)}) or a dataset directory")
    if fmt == "dataset":
        return [(f, "parquet") for f in dataset_files(path)]
    p = Path(path)
    if not p.is_file():
        raise KinchainError(f"{path}: no such file")
    return [(p, fmt)]


def _open(path: Path, fmt: str) -> tuple[list[str], Iterator[Any]]:
    """(column names, iterator of record batches) of one file."""
    pa = _pa()
    try:
        if fmt == "parquet":
            import pyarrow.parquet as pq

            pf = pq.ParquetFile(path)
            names = list(pf.schema_arrow.names)
            return names, pf.iter_batches(batch_size=BATCH_ROWS)
        source = pa.memory_map(str(path), "r")
        try:
            reader = pa.ipc.open_file(source)
            return list(reader.schema.names), (reader.get_batch(i) for i in range(reader.num_record_batches))
        except pa.ArrowInvalid:
            source.seek(0)
            stream = pa.ipc.open_stream(source)
            return list(stream.schema.names), iter(stream)
    except (pa.ArrowInvalid, OSError) as exc:
        raise KinchainError(f"{path}: not a readable {fmt} file ({exc})") from None


def read_header(path: str | os.PathLike[str]) -> list[str]:
    """The column names of a columnar file (of the first file of a dataset)."""
    src, fmt = _sources(path)[0]
    names, _ = _open(src, fmt)
    return names


def _as_floats(batch: Any, names: Sequence[str], where: Path, row0: int) -> FloatArray:
    pa = _pa()
    out = np.empty((batch.num_rows, len(names)))
    for k, name in enumerate(names):
        col = batch.column(name)
        t = col.type
        if not (pa.types.is_floating(t) or pa.types.is_integer(t) or pa.types.is_boolean(t)):
            raise KinchainError(f"{where}: column {name!r}: expected numbers, got type {t}")
        if col.null_count:
            i = int(np.flatnonzero(np.asarray(col.is_null()))[0])
            raise KinchainError(f"{where}: row {row0 + i + 1}, column {name!r}: empty (null), expected a number")
        v = np.asarray(col.to_numpy(zero_copy_only=False), dtype=float)
        bad = ~np.isfinite(v)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise KinchainError(f"{where}: row {row0 + i + 1}, column {name!r}: expected a finite number, got {v[i]}")
        out[:, k] = v
    return out


def iter_columns(
    path: str | os.PathLike[str], columns: Sequence[str]
) -> Iterator[tuple[int, FloatArray]]:
    """``(first row of the batch, values (rows, len(columns)))`` of the named columns, one
    batch at a time (rows counted from 0 over the whole input; a dataset's files in order).

    A file of a dataset without one of the columns raises naming the file and the column.
    """
    row = 0
    for src, fmt in _sources(path):
        names, batches = _open(src, fmt)
        missing = [c for c in columns if c not in names]
        if missing:
            raise KinchainError(f"{src}: missing column(s) {missing} (it has {', '.join(names)})")
        for batch in batches:
            if batch.num_rows == 0:
                continue
            yield row, _as_floats(batch, columns, src, row)
            row += batch.num_rows


def text_lines(path: str | os.PathLike[str]) -> Iterator[tuple[int, str]]:
    """The table as the lines of a comma-separated text table, one batch at a time: ``(0,
    header)``, then ``(k, row k)`` for the data rows k = 1, 2, … (numbers written exactly as
    ``repr``, text as it is, quoted where it holds a comma or a quote; null as an empty
    field), so that the text-table reader of calibration reads Parquet/Arrow unchanged."""
    import csv
    import io

    header = read_header(path)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="")

    def line(fields: Sequence[Any]) -> str:
        buf.seek(0)
        buf.truncate()
        w.writerow(fields)
        return buf.getvalue()

    yield 0, line(header)
    row = 0
    for src, fmt in _sources(path):
        names, batches = _open(src, fmt)
        if names != header:
            raise KinchainError(f"{src}: columns {names} differ from the dataset's first file ({header})")
        for batch in batches:
            cols = [batch.column(i).to_pylist() for i in range(batch.num_columns)]
            for vals in zip(*cols, strict=True):
                row += 1
                yield row, line(["" if v is None else repr(v) if isinstance(v, float) else str(v) for v in vals])


def read_table(path: str | os.PathLike[str], columns: Sequence[str] | None = None) -> tuple[list[str], FloatArray]:
    """``(header, values (rows, len(header)))`` of a Parquet/Arrow file or dataset: every
    column (or those named), as floats; what a reader of text tables gets from a CSV file."""
    header = list(columns) if columns is not None else read_header(path)
    parts = [v for _, v in iter_columns(path, header)]
    values = np.concatenate(parts) if parts else np.empty((0, len(header)))
    return header, values


class ColumnarWriter:
    """Write batches of rows to a new Parquet or Arrow IPC file, completely or not at all.

    ``with ColumnarWriter(path, names, types) as w: w.write(values)``; `types` per column:
    "float64" (default), "bool" or "int64". The file appears at `path` when the block ends
    without an error (temporary file and rename, `kinchain._atomic.atomic_output`);
    `metadata` goes to the schema (key-value strings).
    """

    def __init__(self, path: str | os.PathLike[str], names: Sequence[str], types: Sequence[str] | None = None,
                 *, metadata: dict[str, str] | None = None, fmt: str | None = None) -> None:
        pa = _pa()
        self.path = Path(path)
        self.fmt = fmt or SUFFIXES.get(self.path.suffix.lower())
        if self.fmt not in ("parquet", "arrow"):
            raise KinchainError(f"{path}: expected a name ending in {', '.join(SUFFIXES)}")
        self.names = list(names)
        self.types = list(types) if types is not None else ["float64"] * len(self.names)
        fields = [pa.field(n, {"float64": pa.float64(), "bool": pa.bool_(), "int64": pa.int64()}[t], nullable=False)
                  for n, t in zip(self.names, self.types, strict=True)]
        self.schema = pa.schema(fields, metadata=metadata)
        self.rows = 0
        self._ctx: Any = None
        self._writer: Any = None

    def __enter__(self) -> ColumnarWriter:
        pa = _pa()
        self._ctx = atomic_output(self.path, suffix=".tmp" + self.path.suffix)
        tmp = self._ctx.__enter__()
        try:
            if self.fmt == "parquet":
                import pyarrow.parquet as pq

                self._writer = pq.ParquetWriter(str(tmp), self.schema, compression="zstd")
            else:
                self._writer = pa.ipc.new_file(str(tmp), self.schema)
        except BaseException:
            self._ctx.__exit__(None, None, None)
            raise
        return self

    def write(self, values: Any, extra: dict[str, Any] | None = None) -> None:
        """Append rows: `values` (rows, columns) in the column order (or a dict name -> column)."""
        pa = _pa()
        if isinstance(values, dict):
            cols = [values[n] for n in self.names]
        else:
            arr = np.asarray(values)
            if arr.ndim != 2 or arr.shape[1] != len(self.names):
                raise KinchainError(f"expected rows of {len(self.names)} values, got shape {arr.shape}")
            cols = [arr[:, k] for k in range(arr.shape[1])]
        arrays = [pa.array(np.asarray(c, dtype={"float64": float, "bool": bool, "int64": np.int64}[t]))
                  for c, t in zip(cols, self.types, strict=True)]
        batch = pa.RecordBatch.from_arrays(arrays, schema=self.schema)
        if self.fmt == "parquet":
            self._writer.write_table(pa.Table.from_batches([batch]))
        else:
            self._writer.write_batch(batch)
        self.rows += batch.num_rows

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        try:
            self._writer.close()
        except BaseException as err:  # an unfinished file is removed, never renamed into place
            if kind is None:
                self._ctx.__exit__(type(err), err, err.__traceback__)
            raise
        self._ctx.__exit__(kind, exc, tb)
