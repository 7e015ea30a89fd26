"""Parquet and Arrow IPC in and out of ``kinchain fk``/``ik``/``compensate`` (`kinchain._columnar`):
the same numbers as the CSV route, files written by pyarrow itself read back, outputs read
back by pyarrow, a dataset directory as one input, row groups streamed, errors naming the
file, the row and the column."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")
feather = pytest.importorskip("pyarrow.feather")

from kinchain import KinchainError  # noqa: E402
from kinchain._columnar import ColumnarWriter, iter_columns, read_table  # noqa: E402
from kinchain.cli import main  # noqa: E402
from kinchain.loader import load  # noqa: E402

CHAIN = load("ur5")
NAMES = list(CHAIN.coordinate_names)


def configs(m: int = 300, seed: int = 1) -> np.ndarray:
    lim = CHAIN.coordinate_limits
    return lim[:, 0] + (lim[:, 1] - lim[:, 0]) * np.random.default_rng(seed).random((m, CHAIN.dof))


def csv_table(path: Path) -> tuple[list[str], np.ndarray]:
    lines = path.read_text().splitlines()
    return lines[0].split(","), np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])


def arrow_values(table: object, names: list[str]) -> np.ndarray:
    return np.column_stack([np.asarray(table.column(n).to_numpy(), dtype=float) for n in names])  # type: ignore[attr-defined]


def write_q(path: Path, q: np.ndarray, order: list[int] | None = None, row_group: int = 64) -> None:
    """q by pyarrow itself: joint columns in another order, an extra column, small row groups."""
    order = order or list(range(CHAIN.dof))[::-1]
    cols = {NAMES[k]: q[:, k] for k in order}
    cols["label"] = np.arange(q.shape[0], dtype=np.int32)
    t = pa.table(cols)
    if path.suffix == ".parquet":
        pq.write_table(t, path, row_group_size=row_group)
    else:
        feather.write_feather(t, path, chunksize=row_group)


def fk_out(tmp: Path, q_file: Path, out_name: str, *extra: str) -> Path:
    out = tmp / out_name
    assert main(["fk", "ur5", "--q-file", str(q_file), "--out", str(out), *extra]) == 0
    return out


@pytest.mark.parametrize("fmt_in", [".parquet", ".arrow", ".feather"])
@pytest.mark.parametrize("fmt_out", [".parquet", ".arrow"])
def test_fk_columnar_equals_csv(tmp_path: Path, fmt_in: str, fmt_out: str) -> None:
    q = configs()
    np.savetxt(tmp_path / "q.csv", q, delimiter=",", fmt="%.17g", header=",".join(NAMES), comments="")
    write_q(tmp_path / f"q{fmt_in}", q)
    ref_names, ref = csv_table(fk_out(tmp_path, tmp_path / "q.csv", "p.csv"))
    out = fk_out(tmp_path, tmp_path / f"q{fmt_in}", f"p{fmt_out}")
    table = pq.read_table(out) if fmt_out == ".parquet" else feather.read_table(out)
    assert table.column_names == ref_names == ["x", "y", "z", "qw", "qx", "qy", "qz"]
    assert all(f.type == pa.float64() for f in table.schema)
    assert np.array_equal(arrow_values(table, ref_names), ref)  # CSV writes 17 digits: exact


def test_fk_units_and_matrix_columns(tmp_path: Path) -> None:
    q = configs(50)
    write_q(tmp_path / "deg.parquet", np.degrees(q))
    write_q(tmp_path / "rad.parquet", q)
    a = pq.read_table(fk_out(tmp_path, tmp_path / "deg.parquet", "a.parquet", "--angle-unit", "deg",
                             "--out-format", "matrix"))
    b = pq.read_table(fk_out(tmp_path, tmp_path / "rad.parquet", "b.parquet", "--out-format", "matrix"))
    assert a.column_names[:3] == ["r11", "r12", "r13"]
    np.testing.assert_allclose(arrow_values(a, a.column_names), arrow_values(b, b.column_names), atol=1e-13)
    T = CHAIN.fk(q)
    np.testing.assert_allclose(arrow_values(b, ["x", "y", "z"]), T[:, :3, 3], atol=1e-15)


def test_dataset_directory_is_one_input(tmp_path: Path) -> None:
    """A sample dataset (several Parquet files) in, poses out: equal to the dataset's own."""
    data = tmp_path / "data"
    assert main(["sample", "ur5", "--n", "2500", "--partition-size", "1000", "--out", str(data),
                 "--workers", "1"]) == 0
    out = fk_out(tmp_path, data, "p.parquet")
    got = pq.read_table(out)
    want = pq.read_table(data)
    assert got.num_rows == want.num_rows == 2500
    cols = ["x", "y", "z", "qw", "qx", "qy", "qz"]
    np.testing.assert_allclose(arrow_values(got, cols), arrow_values(want, cols), atol=1e-15)
    header, values = read_table(data)
    assert header == want.column_names and np.array_equal(values, arrow_values(want, header))


def test_ik_and_compensate_columnar(tmp_path: Path) -> None:
    q = configs(40, seed=3)
    T = CHAIN.fk(q)
    from kinchain.lie import coords

    poses = np.concatenate([T[:, :3, 3], coords.quat_from_matrix(T[:, :3, :3])], axis=1)
    cols = ["x", "y", "z", "qw", "qx", "qy", "qz"]
    pq.write_table(pa.table({c: poses[:, k] for k, c in enumerate(cols)}), tmp_path / "t.parquet", row_group_size=16)
    np.savetxt(tmp_path / "t.csv", poses, delimiter=",", fmt="%.17g", header=",".join(cols), comments="")
    rc_a = main(["ik", "ur5", "--poses-file", str(tmp_path / "t.parquet"), "-o", str(tmp_path / "s.parquet")])
    rc_b = main(["ik", "ur5", "--poses-file", str(tmp_path / "t.csv"), "-o", str(tmp_path / "s.csv")])
    assert rc_a == rc_b
    table = pq.read_table(tmp_path / "s.parquet")
    names, ref = csv_table(tmp_path / "s.csv")
    assert table.column_names == names
    assert table.schema.field("success").type == pa.bool_()
    d = CHAIN.dof
    assert np.array_equal(arrow_values(table, names[:d]), ref[:, :d])
    assert np.array_equal(table.column("success").to_numpy(), ref[:, d] == 1)
    # compensate reads commands from Parquet too (nominal = calibrated: no change)
    pq.write_table(pa.table({n: q[:, k] for k, n in enumerate(NAMES)}), tmp_path / "c.parquet")
    assert main(["compensate", "ur5", "--nominal", "ur5", str(tmp_path / "c.parquet"),
                 "-o", str(tmp_path / "c_out.arrow")]) == 0
    c = feather.read_table(tmp_path / "c_out.arrow")
    assert float(np.max(c.column("max_correction").to_numpy())) < 1e-9


def test_bad_columnar_inputs_name_file_row_column(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    q = configs(10)
    cols = {n: q[:, k] for k, n in enumerate(NAMES)}
    cases = {
        "missing.parquet": ({k: v for k, v in cols.items() if k != NAMES[2]},
                            f"missing joint column(s) ['{NAMES[2]}']"),
        "null.parquet": ({**cols, NAMES[1]: pa.array([*q[:6, 1], None, *q[7:, 1]])},
                         f"row 7, column '{NAMES[1]}': empty"),
        "nan.parquet": ({**cols, NAMES[0]: np.where(np.arange(10) == 4, np.nan, q[:, 0])},
                        f"row 5, column '{NAMES[0]}': expected a finite number"),
        "text.parquet": ({**cols, NAMES[3]: pa.array([str(v) for v in q[:, 3]])},
                         f"column '{NAMES[3]}': expected numbers"),
    }
    for name, (data, message) in cases.items():
        pq.write_table(pa.table(data), tmp_path / name)
        assert main(["fk", "ur5", "--q-file", str(tmp_path / name), "--out", str(tmp_path / "o.parquet")]) == 2
        err = capsys.readouterr().err
        assert message in err and name in err, err
        assert not (tmp_path / "o.parquet").exists()
    (tmp_path / "junk.parquet").write_bytes(b"not parquet at all")
    assert main(["fk", "ur5", "--q-file", str(tmp_path / "junk.parquet")]) == 2
    assert "not a readable parquet file" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["fk", "ur5", "--q-file", str(tmp_path / "empty")]) == 2
    assert "without Parquet files" in capsys.readouterr().err


def test_writer_is_atomic_and_streams_row_groups(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "w.parquet"
    with pytest.raises(RuntimeError), ColumnarWriter(out, ["a", "b"]) as w:
        w.write(np.ones((3, 2)))
        raise RuntimeError("interrupted")
    assert not out.exists() and list(tmp_path.iterdir()) == []
    with ColumnarWriter(out, ["a", "b"], ["float64", "int64"]) as w:
        for k in range(3):
            w.write(np.full((5, 2), k))
    f = pq.ParquetFile(out)
    assert f.metadata.num_row_groups == 3 and f.schema_arrow.field("b").type == pa.int64()
    import kinchain._columnar as columnar

    monkeypatch.setattr(columnar, "BATCH_ROWS", 4)  # batches of 4 rows at most: never the whole file
    batches = list(iter_columns(out, ["b", "a"]))
    assert [r for r, _ in batches] == [0, 4, 8, 12]
    assert max(v.shape[0] for _, v in batches) == 4
    assert np.array_equal(np.concatenate([v for _, v in batches])[:, 0], np.repeat([0.0, 1.0, 2.0], 5))
    with pytest.raises(KinchainError, match="expected a name ending in"):
        ColumnarWriter(tmp_path / "w.txt", ["a"])


def test_csv_fk_does_not_import_pyarrow(tmp_path: Path) -> None:
    np.savetxt(tmp_path / "q.csv", configs(5), delimiter=",")
    q_file, out = str(tmp_path / "q.csv"), str(tmp_path / "o.csv")
    code = ("import sys, contextlib, io\nfrom kinchain.cli import main\n"
            f"rc = main(['fk', 'ur5', '--q-file', {q_file!r}, '--out', {out!r}])\n"
            "print(json.dumps([rc, sorted(m for m in sys.modules\n"
            "    if m.split('.')[0] in ('pyarrow', 'dask', 'distributed'))]))")
    proc = subprocess.run([sys.executable, "-c", "import json\n" + code], capture_output=True, text=True, check=True)
    assert json.loads(proc.stdout.splitlines()[-1]) == [0, []]
