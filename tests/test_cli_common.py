"""`kinchain.cli._common`: the output checks and writers that every command shares."""

from __future__ import annotations

import contextlib
from pathlib import Path

import pytest

from kinchain import KinchainError
from kinchain.cli import main
from kinchain.cli._common import check_description_output, split_names, write_output


def test_write_output_file_or_stdout(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "a.txt"
    assert write_output(str(target), "one\n") is True
    assert target.read_text() == "one\n"
    assert write_output("-", "two\n") is False
    assert capsys.readouterr().out == "two\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]  # no temporary file left


def test_write_output_failure_leaves_the_old_file(tmp_path: Path) -> None:
    with pytest.raises(KinchainError, match=r"missing.*cannot write"):
        write_output(str(tmp_path / "missing" / "a.txt"), "x")
    with pytest.raises(KinchainError, match="is a directory"):
        write_output(str(tmp_path), "x")


def test_check_description_output(tmp_path: Path) -> None:
    src = tmp_path / "robot.toml"
    src.write_text("")
    for ok in ("new.toml", "new.YAML", "new.yml"):
        check_description_output(str(tmp_path / ok), [str(src)])
    with pytest.raises(KinchainError, match=r"out\.txt: expected a description file ending in \.toml"):
        check_description_output(str(tmp_path / "out.txt"))
    with pytest.raises(KinchainError, match=r"is the input file .*use --force"):
        check_description_output(str(src), ["ur5", str(src)])
    check_description_output(str(src), [str(src)], force=True)


def test_split_names() -> None:
    assert split_names(["base.*,tool.r?", "d2", " a3 , b4 "]) == ["base.*", "tool.r?", "d2", "a3", "b4"]
    assert split_names([]) == []


def test_simulate_refuses_a_bad_true_model_before_writing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    meas = tmp_path / "m.csv"
    code = main(["simulate", "planar3r", "-n", "5", "-o", str(meas), "--true-model", str(tmp_path / "t.txt")])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "t.txt: expected a description file" in err[0]
    assert not meas.exists()


def test_plan_poses_dash_is_stdout(tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["plan-poses", "planar3r", "-k", "10", "--candidates", "30", "-o", "-"]) == 0
    assert capsys.readouterr().out.splitlines()[2] == "joint1,joint2,joint3"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["calibrate", "ur5", "m.csv", "--sigma-pos", "0"], "--sigma-pos: expected a positive number, got '0'"),
        (["calibrate", "ur5", "m.csv", "--f-scale", "nan"], "--f-scale: expected a finite number, got 'nan'"),
        (["simulate", "ur5", "-o", "m.csv", "--angle-dev", "-1"], "--angle-dev: expected a number >= 0, got '-1'"),
        (["simulate", "ur5", "-o", "m.csv", "--sigma-rot", "x"], "--sigma-rot: expected a finite number, got 'x'"),
    ],
)
def test_number_options_are_checked_by_the_parser(
    argv: list[str], expected: str, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch
) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert capsys.readouterr().err.strip().splitlines() == [f"kinchain: error: argument {expected}"]
    assert list(tmp_path.iterdir()) == []


def test_simulate_zero_noise_is_allowed(tmp_path: Path) -> None:
    out = tmp_path / "m.csv"
    assert main(["simulate", "planar3r", "-n", "3", "-o", str(out), "--sigma-pos", "0", "--sigma-rot", "0"]) == 0
    assert out.read_text().count("\n") >= 4


def test_json_ready_gives_plain_data_with_null_for_non_finite() -> None:
    import json

    import numpy as np

    from kinchain._jsonout import json_ready

    data = {1: np.float64(np.nan), "a": np.arange(2), "t": (np.int64(3), np.float32(0.5)), "s": "x", "i": -np.inf}
    out = json_ready(data)
    assert out == {"1": None, "a": [0, 1], "t": [3, 0.5], "s": "x", "i": None}
    assert type(out["t"][0]) is int and type(out["t"][1]) is float
    assert json.loads(json.dumps(out, allow_nan=False)) == out


def test_calibration_commands_run_with_one_blas_thread(monkeypatch):
    """calibrate and the other linear-algebra commands limit BLAS to one thread (threadpoolctl)
    unless the user set a thread count; fk and the others are left alone (start-up)."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    from kinchain.cli import blas_limit

    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        monkeypatch.delenv(var, raising=False)
    import numpy as np

    np.linalg.svd(np.ones((3, 3)))  # numpy's BLAS loaded
    with blas_limit("calibrate"):
        blas = [i for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]
        assert blas and all(i["num_threads"] == 1 for i in blas)
    assert isinstance(blas_limit("fk"), contextlib.nullcontext)
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    assert isinstance(blas_limit("calibrate"), contextlib.nullcontext)
