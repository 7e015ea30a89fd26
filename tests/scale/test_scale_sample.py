"""Seeded, partitioned datasets (`kinchain.scale.sample`, ``kinchain sample``): the same bytes
for 1 and 2 workers and for the process pool and a Dask local cluster, resume after an
interrupted run, a worker killed in the middle of a run, and the columns against pyarrow's
own reading and an independent computation (FK, IK residuals)."""

from __future__ import annotations

import functools
import json
import os
import signal
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

from kinchain.loader import load  # noqa: E402
from kinchain.scale import SampleSpec, open_executor, run_tasks, sample_dataset  # noqa: E402
from kinchain.scale.sample import partition_rng  # noqa: E402

N, K = 20_000, 4_000


@pytest.fixture(scope="module")
def spec() -> SampleSpec:
    return SampleSpec(load("ur5"), N, partition_size=K, seed=7, ik=True, jacobian=True)


@pytest.fixture(scope="module")
def serial(spec: SampleSpec, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("serial")
    sample_dataset(spec, out)
    return out


@pytest.fixture(scope="module")
def dask_executor() -> Any:
    pytest.importorskip("distributed")
    with open_executor("dask", workers=2) as ex:
        yield ex


def files_of(d: Path) -> dict[str, bytes]:
    return {f.name: f.read_bytes() for f in sorted(d.iterdir()) if not f.name.startswith(".")}


def test_serial_dataset_content(spec: SampleSpec, serial: Path) -> None:
    """The columns as pyarrow reads them: n rows, q within the limits, the pose equals FK of
    q (independent call), unit quaternions, IK residuals recomputed from ik_q."""
    manifest = json.loads((serial / "_manifest.json").read_text())
    assert manifest["complete"] and manifest["counts"]["rows"] == N and manifest["partitions"] == 5
    assert manifest["robot"]["sha256"] and manifest["kinchain_version"]
    table = pq.read_table(serial)  # pyarrow's own reader of the dataset directory
    assert table.num_rows == N
    chain = spec.chain
    names = list(chain.coordinate_names)
    assert table.column_names[: chain.dof] == names
    q = np.column_stack([table.column(n).to_numpy() for n in names])
    assert len(np.unique(q, axis=0)) == N
    lim = spec.ranges
    assert np.all(q >= lim[:, 0]) and np.all(q <= lim[:, 1])
    T = chain.fk(q)
    np.testing.assert_allclose(np.column_stack([table.column(c).to_numpy() for c in "xyz"]), T[:, :3, 3], atol=1e-12)
    quat = np.column_stack([table.column(c).to_numpy() for c in ("qw", "qx", "qy", "qz")])
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-12)
    from kinchain.lie import coords

    np.testing.assert_allclose(coords.matrix_from_quat(quat), T[:, :3, :3], atol=1e-12)
    ok = table.column("ik_success").to_numpy()
    assert table.schema.field("ik_success").type == pa.bool_()
    assert 0.5 < ok.mean() < 1.0  # another seed: most are reached, some are not
    qik = np.column_stack([table.column(f"ik_{n}").to_numpy() for n in names])
    err = np.linalg.norm(chain.fk(qik[ok])[:, :3, 3] - T[ok, :3, 3], axis=1)
    assert err.max() < 1e-9
    assert manifest["counts"]["ik_success"] == int(ok.sum())
    w = table.column("manipulability").to_numpy()
    J = chain.jacobian(q[:50])
    np.testing.assert_allclose(w[:50], np.sqrt(np.linalg.det(J @ np.swapaxes(J, 1, 2))), rtol=1e-8, atol=1e-14)


def test_partition_seed_is_spawned_child(spec: SampleSpec, serial: Path) -> None:
    """Partition p's stream is SeedSequence(seed).spawn(...)[p] (keyed by the index)."""
    child = np.random.SeedSequence(7).spawn(3)[2]
    a = np.random.default_rng(child).random(5)
    b = partition_rng(7, 2).random(5)
    assert np.array_equal(a, b)
    t = pq.read_table(serial / "part-000002.parquet")
    r = spec.ranges
    q0 = r[:, 0] + (r[:, 1] - r[:, 0]) * np.random.default_rng(child).random((K, 6))
    assert np.array_equal(t.column(spec.chain.coordinate_names[0]).to_numpy(), q0[:, 0])


def test_two_processes_bit_for_bit(spec: SampleSpec, serial: Path, tmp_path: Path) -> None:
    with open_executor("process", workers=2) as ex:
        sample_dataset(spec, tmp_path, executor=ex)
    assert files_of(tmp_path) == files_of(serial)


def test_dask_local_cluster_bit_for_bit(spec: SampleSpec, serial: Path, tmp_path: Path, dask_executor: Any) -> None:
    sample_dataset(spec, tmp_path, executor=dask_executor)
    assert files_of(tmp_path) == files_of(serial)


def _http_hosts(dask_worker: Any) -> list[str]:
    server = dask_worker.http_server
    return [sock.getsockname()[0] for sock in server._sockets.values()]


def test_local_cluster_binds_to_loopback(dask_executor: Any) -> None:
    """Scheduler, workers, nannies and their HTTP servers listen on 127.0.0.1 only."""
    client = dask_executor._client
    assert client.scheduler.address.startswith("tcp://127.0.0.1:")
    workers = client.scheduler_info()["workers"]
    assert len(workers) == 2 and all(w.startswith("tcp://127.0.0.1:") for w in workers)
    assert all(info["nthreads"] == 1 for info in workers.values())
    assert all(info["nanny"].startswith("tcp://127.0.0.1:") for info in workers.values())
    scheduler = client.cluster.scheduler
    hosts = [sock.getsockname()[0] for sock in scheduler.http_server._sockets.values()]
    assert hosts and set(hosts) == {"127.0.0.1"}
    assert {h for hs in client.run(_http_hosts).values() for h in hs} == {"127.0.0.1"}


def test_resume_after_interruption(spec: SampleSpec, serial: Path, tmp_path: Path) -> None:
    """A deleted partition, a truncated one and a stale temporary file: the rerun writes the
    two again, keeps the others (same inode and bytes) and ends with the serial dataset."""
    sample_dataset(spec, tmp_path)
    (tmp_path / "part-000001.parquet").unlink()
    p3 = tmp_path / "part-000003.parquet"
    p3.write_bytes(p3.read_bytes()[:1000])
    (tmp_path / ".part-000004.parquet.abc.tmp.parquet").write_bytes(b"partial")
    manifest = json.loads((tmp_path / "_manifest.json").read_text())
    manifest["complete"] = False
    (tmp_path / "_manifest.json").write_text(json.dumps(manifest))
    kept = os.stat(tmp_path / "part-000000.parquet").st_ino
    res = sample_dataset(spec, tmp_path)
    assert res["written_now"] == 2 and res["complete"]
    assert os.stat(tmp_path / "part-000000.parquet").st_ino == kept
    assert files_of(tmp_path) == files_of(serial)


def test_other_spec_refused(spec: SampleSpec, serial: Path, tmp_path: Path) -> None:
    from kinchain import KinchainError

    sample_dataset(spec, tmp_path)
    other = SampleSpec(spec.chain, N, partition_size=K, seed=8, ik=True, jacobian=True)
    with pytest.raises(KinchainError, match="another dataset"):
        sample_dataset(other, tmp_path)
    # a non-empty folder without a manifest is not taken over
    (tmp_path / "y").mkdir()
    (tmp_path / "y" / "notes.txt").write_text("mine")
    with pytest.raises(KinchainError, match="without a manifest"):
        sample_dataset(other, tmp_path / "y")


def _die_once(marker: str, fn: Any, item: int) -> Any:
    """Kill this worker process the first time partition 2 comes (a marker file remembers)."""
    if item == 2:
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            pass
        else:
            os.close(fd)
            os.kill(os.getpid(), signal.SIGKILL)
    return fn(item)


class KillOnce(Executor):
    """An executor whose task for partition 2 kills its worker process once."""

    def __init__(self, inner: Any, marker: Path) -> None:
        self.inner = inner
        self.marker = str(marker)
        self.workers = getattr(inner, "workers", 2)

    def submit(self, fn: Any, /, *args: Any, **kwargs: Any) -> Any:
        return self.inner.submit(functools.partial(_die_once, self.marker, fn), *args, **kwargs)

    def renew(self) -> None:
        self.inner.renew()


@pytest.mark.parametrize("engine", ["process", "dask"])
def test_killed_worker_run_completes(engine: str, spec: SampleSpec, serial: Path, tmp_path: Path,
                                     request: pytest.FixtureRequest) -> None:
    out = tmp_path / "data"
    marker = tmp_path / "killed"
    if engine == "dask":
        sample_dataset(spec, out, executor=KillOnce(request.getfixturevalue("dask_executor"), marker))
    else:
        with open_executor("process", workers=2) as ex:
            sample_dataset(spec, out, executor=KillOnce(ex, marker))
            assert ex.renewals == 1
    assert marker.exists()  # a worker was killed
    assert files_of(out) == files_of(serial)
    assert pq.read_table(out).num_rows == N


def test_run_tasks_order_and_window() -> None:
    with open_executor("process", workers=2) as ex:
        got = list(run_tasks(abs, range(-30, 0), ex, window=3))
    assert got == [(i, -i) for i in range(-30, 0)]


def test_cli_sample_resume_and_workers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from kinchain.cli import main

    argv = ["sample", "ur5", "--n", "1.2e4", "--partition-size", "5e3", "--jacobian", "--seed", "3"]
    assert main([*argv, "--out", str(tmp_path / "a"), "--workers", "2"]) == 0
    assert "12,000 samples in 3 partitions (0 kept" in capsys.readouterr().err
    assert main([*argv, "--out", str(tmp_path / "b"), "--workers", "1"]) == 0
    assert files_of(tmp_path / "a") == files_of(tmp_path / "b")
    assert main([*argv, "--out", str(tmp_path / "a"), "--workers", "1"]) == 0
    assert "(3 kept from an earlier run)" in capsys.readouterr().err
    assert main([*argv[:3], "1.5", "--out", str(tmp_path / "c")]) == 2
    assert "--n: expected a positive whole number" in capsys.readouterr().err


def _threads(_: int) -> tuple[str | None, str | None]:
    return os.environ.get("KINCHAIN_NUM_THREADS"), os.environ.get("OPENBLAS_NUM_THREADS")


def test_workers_run_one_thread_each(dask_executor: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """The workers share the cores: each one's compiled kernels and BLAS run one thread; the
    variables of this process are what they were once the pool is closed."""
    monkeypatch.delenv("KINCHAIN_NUM_THREADS", raising=False)
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    with open_executor("process", workers=2) as ex:
        assert {r for _, r in run_tasks(_threads, range(4), ex)} == {("1", "1")}
    assert "KINCHAIN_NUM_THREADS" not in os.environ and "OPENBLAS_NUM_THREADS" not in os.environ
    assert {r for _, r in run_tasks(_threads, range(4), dask_executor)} == {("1", "1")}


def test_scheduler_by_address(spec: SampleSpec, serial: Path, tmp_path: Path, dask_executor: Any) -> None:
    """--scheduler ADDR: a client of a running scheduler (here the module's local cluster)."""
    address = dask_executor._client.scheduler.address
    with open_executor(scheduler=address) as ex:
        assert ex._client.scheduler.address == address
        sample_dataset(spec, tmp_path, executor=ex)
    assert files_of(tmp_path) == files_of(serial)


def test_bad_scheduler_address_refused(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    from kinchain.cli import main

    assert main(["sample", "ur5", "--n", "10", "--out", str(tmp_path / "d"), "--scheduler", "host:8786"]) == 2
    assert "expected an address such as tcp://host:8786" in capsys.readouterr().err
    assert main(["sample", "ur5", "--n", "10", "--out", str(tmp_path / "d"), "--workers", "0"]) == 2
    assert "--workers: expected a positive integer" in capsys.readouterr().err
