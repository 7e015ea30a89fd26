"""Workspace voxel maps reduced over partitions (`kinchain.scale.maps`, ``kinchain workspace
--map-out``): equal to the one-shot map of all samples, to numpy's own histogram of the tips,
to the map of the same samples from a ``kinchain sample`` dataset, and the same for 1 and 2
workers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kinchain import KinchainError
from kinchain.cli import main
from kinchain.loader import load
from kinchain.scale import maps as maps_mod
from kinchain.scale import open_executor
from kinchain.scale.maps import VoxelGrid, VoxelMap, grid_for, voxel_map, workspace_map
from kinchain.scale.sample import SampleSpec, manipulability, partition_configurations

CHAIN = load("ur5")


@pytest.fixture(scope="module")
def spec() -> SampleSpec:
    return SampleSpec(CHAIN, 30_000, partition_size=7_000, seed=5)


def all_q(spec: SampleSpec) -> np.ndarray:
    return np.concatenate([partition_configurations(spec, p)[0] for p in range(spec.partitions)])


def test_chunks_equal_one_shot_map(spec: SampleSpec, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(maps_mod, "SUB_CHUNK", 3_000)  # pieces inside a partition as well
    grid = grid_for(spec, cells=24)
    chunked = workspace_map(spec, grid, dexterity=True)
    one = voxel_map(CHAIN, grid, all_q(spec), dexterity=True)
    assert chunked.samples == one.samples == 30_000
    assert np.array_equal(chunked.counts, one.counts) and chunked.counts.sum() == 30_000 - one.outside
    assert np.array_equal(chunked.w_max, one.w_max)
    np.testing.assert_allclose(chunked.w_sum, one.w_sum, rtol=1e-12, atol=0)


def test_counts_equal_numpy_histogram(spec: SampleSpec) -> None:
    grid = grid_for(spec, cells=20)
    m = workspace_map(spec, grid)
    P = CHAIN.fk(all_q(spec))[:, :3, 3]
    edges = [grid.lower[k] + grid.voxel * np.arange(grid.shape[k] + 1) for k in range(3)]
    hist, _ = np.histogramdd(P, bins=edges)
    assert np.array_equal(m.counts, hist.astype(np.int64))
    assert m.outside == 0 and m.w_sum is None


def test_dexterity_statistics(spec: SampleSpec) -> None:
    """Mean and largest w per voxel against a loop over the voxels of an independent binning."""
    grid = grid_for(spec, cells=10)
    m = workspace_map(spec, grid, dexterity=True)
    Q = all_q(spec)
    P = CHAIN.fk(Q)[:, :3, 3]
    w = manipulability(CHAIN, Q)
    ijk = np.floor((P - grid.lower) / grid.voxel).astype(int)
    for cell in {tuple(c) for c in ijk[:200]}:
        sel = np.all(ijk == cell, axis=1)
        assert m.counts[cell] == sel.sum()
        assert m.w_max[cell] == w[sel].max()
        np.testing.assert_allclose(m.w_mean[cell], w[sel].mean(), rtol=1e-12)
    assert np.isnan(m.w_mean[~m.reached]).all()
    J = CHAIN.jacobian(Q[:20])
    np.testing.assert_allclose(w[:20], np.prod(np.linalg.svd(J, compute_uv=False), axis=1), rtol=1e-9)


def test_two_workers_same_map(spec: SampleSpec) -> None:
    grid = grid_for(spec, cells=24)
    one = workspace_map(spec, grid, dexterity=True)
    with open_executor("process", workers=2) as ex:
        two = workspace_map(spec, grid, dexterity=True, executor=ex)
    for a, b in ((one.counts, two.counts), (one.w_sum, two.w_sum), (one.w_max, two.w_max)):
        assert a.tobytes() == b.tobytes()


def test_map_of_the_dataset(spec: SampleSpec, tmp_path: Path) -> None:
    """The map's samples are those of `kinchain sample` with the same spec."""
    pq = pytest.importorskip("pyarrow.parquet")
    from kinchain.scale import sample_dataset

    sample_dataset(spec, tmp_path)
    t = pq.read_table(tmp_path, columns=["x", "y", "z"])
    P = np.column_stack([t.column(c).to_numpy() for c in "xyz"])
    grid = grid_for(spec, cells=16)
    idx, _ = grid.flat_index(P)
    counts = np.bincount(idx, minlength=grid.size).reshape(grid.shape)
    assert np.array_equal(workspace_map(spec, grid).counts, counts)


def test_grid_checks() -> None:
    with pytest.raises(KinchainError, match="positive voxel size"):
        VoxelGrid(np.zeros(3), 0.0, (2, 2, 2))
    with pytest.raises(KinchainError, match="choose a larger voxel size"):
        VoxelGrid(np.zeros(3), 0.01, (1000, 1000, 1000))


def test_cli_map_out(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "m.npz"
    argv = ["workspace", "ur5", "--map-out", str(out), "--map-samples", "2e4", "--partition-size", "6e3",
            "--dexterity", "--seed", "5"]
    assert main([*argv, "--workers", "2"]) == 0
    assert "map of 20,000 samples" in capsys.readouterr().err
    m = VoxelMap.load(out)
    assert m.samples == 20_000 and m.meta["n"] == 20_000 and m.w_max is not None
    spec = SampleSpec(CHAIN, 20_000, partition_size=6_000, seed=5)
    ref = workspace_map(spec, grid_for(spec), dexterity=True)
    assert np.array_equal(m.counts, ref.counts) and np.array_equal(m.w_sum, ref.w_sum)
    assert main(["workspace", "ur5"]) == 2
    assert "-o FILE (the picture), --map-out FILE.npz" in capsys.readouterr().err
    assert main(["workspace", "ur5", "--map-out", str(tmp_path / "m.txt")]) == 2
    assert "ending in .npz" in capsys.readouterr().err


def test_cli_picture_and_map_together(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    argv = ["workspace", "ur5", "-n", "2000", "-o", str(tmp_path / "w.png"), "--map-out", str(tmp_path / "m.npz"),
            "--map-samples", "5e3", "--workers", "1", "--layout", "cloud"]
    assert main(argv) == 0
    assert (tmp_path / "w.png").stat().st_size > 1000 and VoxelMap.load(tmp_path / "m.npz").samples == 5000


def _peak(fn: object) -> int:
    import tracemalloc

    tracemalloc.start()
    try:
        fn()  # type: ignore[operator]
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_memory_bounded_by_the_map_not_the_samples() -> None:
    """Four times the samples (in partitions of the same size): the same peak memory, far
    below what holding the samples would take (numpy reports its buffers to tracemalloc)."""
    small = SampleSpec(CHAIN, 40_000, partition_size=10_000, seed=1)
    large = SampleSpec(CHAIN, 160_000, partition_size=10_000, seed=1)
    grid = grid_for(small, cells=32)
    p_small = _peak(lambda: workspace_map(small, grid, dexterity=True))
    p_large = _peak(lambda: workspace_map(large, grid, dexterity=True))
    held = 160_000 * (CHAIN.dof + 16 + 36) * 8  # q, T and J of every sample
    assert p_large < 1.25 * p_small and p_large < held / 4


def test_dataset_memory_bounded(tmp_path: Path) -> None:
    pytest.importorskip("pyarrow")
    from kinchain.scale import sample_dataset

    def run(n: int, out: Path) -> None:
        sample_dataset(SampleSpec(CHAIN, n, partition_size=10_000, seed=1), out)

    p_small = _peak(lambda: run(30_000, tmp_path / "a"))
    p_large = _peak(lambda: run(120_000, tmp_path / "b"))
    assert p_large < 1.25 * p_small and p_large < 120_000 * 13 * 8 / 2
