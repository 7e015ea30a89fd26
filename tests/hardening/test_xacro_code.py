"""xacro files run code: refused without the opt-in, and contained with it (restricted
evaluator in a resource-limited subprocess). The first exploit is the real one (plain xacro
runs it: `test_the_check_is_not_vacuous`); the others take the other escape routes that the
restricted evaluator closes (attributes by string, frames)."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

import kinchain
import kinchain.urdf as ku
import kinchain.urdf.parse as kparse
from kinchain import KinchainError
from kinchain.cli import main

ARM = Path(__file__).parent.parent / "urdf" / "data" / "arm.urdf.xacro"

HEAD = '<?xml version="1.0"?>\n<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="r">\n'
TAIL = (
    '<link name="a"/><link name="b"/>'
    '<joint name="j" type="continuous"><parent link="a"/><child link="b"/>'
    '<axis xyz="0 0 1"/></joint>\n</robot>\n'
)

EXPLOITS = {
    # names inside a comprehension are not checked by xacro (nested code object)
    "comprehension": "${{[f.__self__.__import__('os').system('touch {m}') for f in [len]][0]}}",
    # vars() reaches attributes by string, so no name starts with "__"
    "vars": "${{python.vars(python.vars(len)['_' + '_self_' + '_'])['_' + '_import_' + '_']('os')"
    ".system('touch {m}')}}",
    # a generator's frame leads to the globals of xacro's module
    "frame": "${{[g.gi_frame.f_back.f_globals['os'].system('touch {m}') for g in [(x for x in [1])]][0]}}",
}


def _xacro(tmp_path: Path, expr: str, name: str = "evil.urdf.xacro") -> tuple[Path, Path]:
    marker = tmp_path / "PWNED"
    p = tmp_path / name
    p.write_text(HEAD + f'<xacro:property name="x" value="{expr.format(m=marker)}"/>\n'
                 '<link name="c${x}"/>' + TAIL)
    return p, marker


@pytest.fixture(autouse=True)
def _xacro_installed():
    pytest.importorskip("xacro")


@pytest.mark.parametrize("kind", sorted(EXPLOITS))
def test_no_code_runs_without_the_opt_in(tmp_path, kind, capsys):
    p, marker = _xacro(tmp_path, EXPLOITS[kind])
    with pytest.raises(KinchainError, match="allow_xacro=True") as exc:
        kinchain.load(p)
    assert "\n" not in str(exc.value) and "can run code" in str(exc.value)
    with pytest.raises(KinchainError, match="allow_xacro"):
        ku.parse_urdf(p)
    (problem,) = ku.check_urdf(p)
    assert problem.severity == "error" and "allow_xacro" in problem.message
    out_path = str(tmp_path / "o.urdf")
    cmds = [
        ["check", str(p)],
        ["info", str(p)],
        ["fk", str(p), "--q", "0"],
        ["export", str(p), "--tree", "-o", out_path],
    ]
    for cmd in cmds:
        rc = main(cmd)
        out, err = capsys.readouterr()  # check lists its problems on stdout
        assert rc != 0 and "--allow-xacro" in out + err, (cmd, out, err)
    assert not marker.exists()


@pytest.mark.parametrize("kind", sorted(EXPLOITS))
def test_no_code_runs_even_with_the_opt_in(tmp_path, kind):
    p, marker = _xacro(tmp_path, EXPLOITS[kind])
    with pytest.warns(ku.XacroWarning, match="runs the Python expressions"):
        with pytest.raises(KinchainError, match=r"xacro failed: .*(not allowed|name 'vars' is not defined)") as exc:
            kinchain.load(p, allow_xacro=True)
    assert "\n" not in str(exc.value)
    assert not marker.exists()


def test_the_check_is_not_vacuous(tmp_path):
    """The comprehension exploit does run under plain xacro (so the tests above test
    something): xacro's own evaluator, in this process, creates the marker."""
    xacro = pytest.importorskip("xacro")
    p, marker = _xacro(tmp_path, EXPLOITS["comprehension"])
    xacro.process_file(str(p))
    assert marker.exists()


def test_opt_in_expands_real_files_and_says_so(capsys):
    with pytest.warns(ku.XacroWarning, match="runs the Python expressions in the file"):
        chain = kinchain.load(ARM, allow_xacro=True, xacro_args={"upper": "1.25"})
    assert chain.dof == 2
    rc = main(["info", str(ARM), "--allow-xacro"])
    out, err = capsys.readouterr()
    assert rc == 0 and "xarm2" in out
    assert err.count("\n") == 1 and "expanding xacro runs the Python expressions" in err


def test_memory_and_output_are_bounded(tmp_path):
    p, _ = _xacro(tmp_path, "${{'x' * 10**10}}", "big.urdf.xacro")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ku.XacroWarning)
        with pytest.raises(KinchainError, match="memory limit"):
            kinchain.load(p, allow_xacro=True)
        q, _ = _xacro(tmp_path, "${{'x' * 10**6}}", "wide.urdf.xacro")
        with pytest.raises(KinchainError, match="larger than 100000 bytes"):
            ku.parse_urdf(q, allow_xacro=True, max_bytes=100_000)


def test_time_is_bounded(tmp_path, monkeypatch):
    monkeypatch.setattr(kparse, "XACRO_TIMEOUT_S", 1)
    p = tmp_path / "slow.urdf.xacro"
    # 2^25 macro calls: minutes of expansion
    p.write_text(
        HEAD + '<xacro:macro name="m" params="d"><xacro:if value="${d > 0}">'
        '<xacro:m d="${d-1}"/><xacro:m d="${d-1}"/></xacro:if></xacro:macro>'
        '<xacro:m d="25"/>' + TAIL
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ku.XacroWarning)
        with pytest.raises(KinchainError, match="took longer than 1 s"):
            kinchain.load(p, allow_xacro=True)


def test_environment_is_not_visible(tmp_path, monkeypatch):
    monkeypatch.setenv("KINCHAIN_TEST_SECRET", "hunter2")
    p = tmp_path / "env.urdf.xacro"
    p.write_text(HEAD + '<link name="$(optenv KINCHAIN_TEST_SECRET none)"/></robot>\n')
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ku.XacroWarning)
        robot = ku.parse_urdf(p, allow_xacro=True)
    assert robot.links[0].name == "none"


def test_sandbox_checker_refuses_escapes_and_allows_arithmetic():
    from kinchain.urdf._xacro_sandbox import RefusedExpression, check_expression

    for bad in ("().__class__", "[x.__self__ for x in [len]]", "(g.gi_frame for g in [1])",
                "'{0.x}'.format(1)", "__import__('os')", "f'{len.__self__}'", "x.f_globals"):
        with pytest.raises(RefusedExpression):
            check_expression(bad)
    assert eval(check_expression("2 * pi_ + len([1, 2])"), {"pi_": 1.5, "len": len}) == 5.0
