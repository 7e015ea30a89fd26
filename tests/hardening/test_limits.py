"""Bounded inputs: YAML alias bombs, deep nesting, huge integers, file sizes, sample counts,
linear tree analysis and description loading, the chunked numpy path, odd arrays."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

import kinchain
import kinchain.description as kd
import kinchain.kinematics._chunks as chunks
import kinchain.urdf as ku
from kinchain import KinchainError
from kinchain._validation import MAX_MESSAGE_CHARS
from kinchain.cli import main
from kinchain.description import loads_description

POE = """kind = "poe"
M = [[1, 0, 0, 1], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
[[joints]]
screw = [0, 0, 1, 0, 0, 0]
"""


def _one_line(exc: BaseException) -> str:
    msg = str(exc)
    assert "\n" not in msg and len(msg) <= MAX_MESSAGE_CHARS
    return msg


def _alias_bomb(levels: int = 9) -> str:
    lines = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, levels + 1)]
    return "\n".join(lines) + f"\nkind: poe\nname: *a{levels}\njoints: []\n"


def test_yaml_alias_bomb_is_refused_without_expanding_it():
    pytest.importorskip("yaml")
    text = _alias_bomb()
    assert len(text) < 1000
    tracemalloc.start()
    try:
        with pytest.raises(KinchainError, match="alias") as exc:
            loads_description(text, "bomb.yaml", fmt="yaml")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert "[1, 1" not in _one_line(exc.value)  # never an expanded value in the message
    assert peak < 50 * 2**20


def test_recursive_yaml_alias_is_refused():
    pytest.importorskip("yaml")
    with pytest.raises(KinchainError, match="alias"):
        loads_description("kind: &k [*k]\n", "rec.yaml", fmt="yaml")


def test_moderate_aliases_are_fine():
    text = kinchain.description.dumps_description(kinchain.load("ur5"), "yaml")
    yaml = pytest.importorskip("yaml")
    expanded, distinct = kd._expanded_nodes(yaml.compose(text), yaml)
    assert expanded == distinct < 1000
    shared = "limits: &l [-1, 1]\n" + "".join(f"x{i}: *l\n" for i in range(100))
    expanded, distinct = kd._expanded_nodes(yaml.compose(shared), yaml)
    assert (expanded, distinct) == (1 + 101 + 101 * 3, 1 + 101 + 3)  # root, keys, the shared [-1, 1]


@pytest.mark.parametrize("fmt", ["toml", "yaml"])
def test_deep_nesting_is_one_line(fmt):
    if fmt == "yaml":
        pytest.importorskip("yaml")
    text = ("kind = " if fmt == "toml" else "kind: ") + "[" * 5000 + "]" * 5000 + "\n"
    with pytest.raises(KinchainError, match=r"nest too deeply|nesting depth") as exc:
        loads_description(text, f"deep.{fmt}", fmt=fmt)
    _one_line(exc.value)


@pytest.mark.parametrize("digits", [400, 5000])
def test_huge_integers_are_one_line(digits):
    text = POE.replace("0, 0, 0, 1]]", "0, 0, 0, 1]]\nname = 'x'").replace("[1, 0, 0, 1]", f"[1, 0, 0, {'9' * digits}]")
    with pytest.raises(KinchainError) as exc:
        loads_description(text, "big.toml")
    assert "finite" in _one_line(exc.value) or "digits" in str(exc.value)


def test_description_size_limit(tmp_path, monkeypatch):
    monkeypatch.setattr(kd, "MAX_DESCRIPTION_BYTES", 1000)
    p = tmp_path / "big.toml"
    p.write_text(POE + "#" * 2000 + "\n")
    with pytest.raises(KinchainError, match="larger than the limit of 1000 bytes"):
        kinchain.load(p)


def test_long_list_message_is_bounded():
    text = POE.replace("screw = [0, 0, 1, 0, 0, 0]", "screw = [" + ", ".join(["1"] * 100_000) + "]")
    with pytest.raises(KinchainError) as exc:
        loads_description(text, "long.toml")
    assert "characters cut" in _one_line(exc.value)


def test_toml_description_loading_is_linear(monkeypatch):
    """Each field's line is looked up in one index of the file; the old per-field scan of the
    whole text (quadratic in the joints) must not be used."""
    def scan(*args, **kwargs):
        raise AssertionError("a whole-text scan per field")

    monkeypatch.setattr(kd, "_line", scan)
    n = 2000
    parts = ['kind = "poe"', f"M = [[1, 0, 0, {n}], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]"]
    parts += [f"[[joints]]\nname = 'j{i}'\naxis = [0, 0, 1]\npoint = [{i}, 0, 0]" for i in range(n)]
    chain = loads_description("\n".join(parts) + "\n", "long.toml")
    assert chain.dof == n
    bad = "\n".join(parts).replace("name = 'j1500'\naxis = [0, 0, 1]", "name = 'j1500'\naxis = [0, 0]")
    with pytest.raises(KinchainError, match=r"long.toml:\d+: joint 1501 \('j1500'\): field 'axis'"):
        loads_description(bad, "long.toml")


def _star(n: int) -> str:
    links = '<link name="base"/>' + "".join(f'<link name="l{i}"/>' for i in range(n))
    joints = "".join(
        f'<joint name="j{i}" type="fixed"><parent link="base"/><child link="l{i}"/></joint>' for i in range(n)
    )
    return f'<robot name="star">{links}{joints}</robot>'


def _deep(n: int) -> str:
    links = "".join(f'<link name="l{i}"/>' for i in range(n + 1))
    joints = "".join(
        f'<joint name="j{i}" type="revolute"><parent link="l{i}"/><child link="l{i + 1}"/>'
        '<origin xyz="0.01 0 0"/><axis xyz="0 0 1"/><limit lower="-1" upper="1"/></joint>'
        for i in range(n)
    )
    return f'<robot name="deep">{links}{joints}</robot>'


def test_tree_text_is_linear_in_the_tree():
    deep = ku.describe_tree(ku.parse_urdf(_deep(3000)))
    assert max(len(line) for line in deep.splitlines()) < 300  # indentation stops growing
    star = ku.describe_tree(ku.parse_urdf(_star(3000)))
    assert len(star) < 200 * 3000 and "more (one per leaf)" in star


def test_tree_queries_walk_once():
    robot = ku.parse_urdf(_deep(2000))
    calls = []
    original = type(robot).ancestors
    type(robot).ancestors = lambda self, link: calls.append(link) or original(self, link)
    try:
        assert robot.chains()[0][2] == 2000
        assert robot.leaves_below("l0") == ("l2000",)
    finally:
        type(robot).ancestors = original
    assert calls == []


def test_info_on_a_long_chain_and_a_wide_tree(tmp_path, capsys):
    p = tmp_path / "deep.urdf"
    p.write_text(_deep(2000))
    assert main(["info", str(p), "--samples", "20"]) == 0
    out = capsys.readouterr().out
    assert "2000 DOF" in out
    q = tmp_path / "star.urdf"
    q.write_text(_star(2000))
    assert main(["info", str(q)]) == 0
    assert "several tips" in capsys.readouterr().out


@pytest.mark.parametrize(
    "cmd",
    [
        ["info", "ur5", "--samples", "1000000000"],
        ["dh", "ur5", "--samples", "1000000000"],
        ["simulate", "ur5", "-n", "1000000000", "-o", "{tmp}/s.csv"],
        ["plan-poses", "ur5", "--candidates", "1000000000"],
        ["workspace", "ur5", "-n", "1000000000", "-o", "{tmp}/w.png"],
    ],
)
def test_sample_counts_are_checked_before_allocating(cmd, tmp_path, capsys):
    if cmd[0] == "workspace":
        pytest.importorskip("matplotlib")
    tracemalloc.start()
    try:
        rc = main([c.format(tmp=tmp_path) for c in cmd])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    err = capsys.readouterr().err
    assert rc == 2 and "at most" in err and err.count("\n") == 1
    assert peak < 200 * 2**20
    assert not any(tmp_path.iterdir())


def test_numpy_path_is_chunked_and_equals_the_loop(monkeypatch):
    monkeypatch.setattr(chunks, "CHUNK_BYTES", 40 * 16 * 8 * 8 * 7)  # 7 configurations a piece
    chain = kinchain.load("ur5")
    q = np.random.default_rng(0).uniform(-3, 3, (5, 9, 6))
    kinchain.set_backend("numpy")
    try:
        T, J, A = chain.fk(q), chain.jacobian(q, kind="body"), chain.fk_all(q)
        Tf = chain.fk(q, frame=3)
    finally:
        kinchain.set_backend("auto")
    for i in range(5):
        for k in range(9):
            np.testing.assert_allclose(T[i, k], chain.fk(q[i, k], backend="numpy"), atol=1e-14)
            np.testing.assert_allclose(J[i, k], chain.jacobian(q[i, k], kind="body", backend="numpy"), atol=1e-14)
            np.testing.assert_allclose(A[i, k], chain.fk_all(q[i, k], backend="numpy"), atol=1e-14)
            np.testing.assert_allclose(Tf[i, k], chain.fk(q[i, k], frame=3, backend="numpy"), atol=1e-14)


def test_numpy_path_peak_memory_is_a_small_multiple_of_the_output():
    chain = kinchain.load("ur5")
    q = np.random.default_rng(1).uniform(-3, 3, (300_000, 6))
    tracemalloc.start()
    try:
        T = chain.fk(q, backend="numpy")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1.5 * T.nbytes + chunks.CHUNK_BYTES * 3


def test_unaligned_and_byte_swapped_arrays():
    chain = kinchain.load("ur5")
    q = np.random.default_rng(2).uniform(-3, 3, (3, 6))
    buf = bytearray(q.nbytes + 1)
    odd = np.frombuffer(buf, dtype=np.float64, count=q.size, offset=1).reshape(3, 6)
    odd[...] = q
    assert not odd.flags.aligned
    np.testing.assert_allclose(chain.fk(odd), chain.fk(q), atol=0)
    np.testing.assert_allclose(chain.jacobian(odd[0]), chain.jacobian(q[0]), atol=0)
    np.testing.assert_allclose(chain.fk(q.astype(">f8")), chain.fk(q), atol=0)


def test_overflowing_axis_fails_check_with_file_and_line(tmp_path, capsys):
    p = tmp_path / "ax.urdf"
    p.write_text(
        '<robot name="r"><link name="a"/><link name="b"/>\n'
        '<joint name="j" type="revolute"><parent link="a"/><child link="b"/>\n'
        '<axis xyz="1e308 1e308 0"/><limit lower="-1" upper="1"/></joint></robot>'
    )
    assert main(["check", str(p)]) != 0
    assert f"{p}:3: error: joint 'j': the axis" in capsys.readouterr().out
    with pytest.raises(KinchainError, match=r"ax.urdf:3: .*non-finite"):
        kinchain.load(p)


def test_overflowing_origins_name_the_file():
    xml = (
        '<robot name="r"><link name="a"/><link name="b"/><link name="c"/>\n'
        '<joint name="j" type="fixed"><parent link="a"/><child link="b"/><origin xyz="1e308 0 0"/></joint>\n'
        '<joint name="k" type="fixed"><parent link="b"/><child link="c"/><origin xyz="1e308 0 0"/></joint>'
        "</robot>"
    )
    with pytest.raises(KinchainError, match=r"<string>:3: joint 'k': the pose of link 'c' overflows"):
        ku.load_urdf(xml)


@pytest.mark.parametrize("name", ["z.toml", "z.yaml", "z.urdf"])
def test_devices_and_fifos_are_not_read_as_robots(tmp_path, name, capsys):
    import os

    (tmp_path / name).symlink_to("/dev/zero")
    fifo = tmp_path / ("fifo" + name[1:])
    os.mkfifo(fifo)
    for p in (tmp_path / name, fifo):
        assert main(["info", str(p)]) == 2
        assert "not a regular file" in capsys.readouterr().err


def test_workspace_sampling_api_is_bounded():
    from kinchain.plot.workspace import sample_configurations

    with pytest.raises(KinchainError, match="at most"):
        sample_configurations(kinchain.load("ur5"), 10**12)
