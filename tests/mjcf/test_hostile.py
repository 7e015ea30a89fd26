"""Malformed and hostile MJCF: one-line `KinchainError`s naming the file and line, never a
traceback, nothing read but the include files the model names."""

from __future__ import annotations

import re

import pytest

import kinchain
import kinchain.mjcf as km
from kinchain import KinchainError, cli

G = '<geom size="0.05"/>'


def _err(tmp_path, text, name="bad.xml", **kw) -> str:
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(KinchainError) as exc:
        km.parse_mjcf(p, **kw)
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def _at(msg: str, path, line: int) -> None:
    # model errors read "FILE:LINE: error: ELEMENT: ...", XML errors "FILE:LINE: malformed XML: ..."
    assert msg.startswith((f"{path}:{line}: error: ", f"{path}:{line}: malformed XML")), msg


def body(inner: str) -> str:
    return f'<mujoco>\n<worldbody>\n<body name="a">{G}\n{inner}\n</body>\n</worldbody>\n</mujoco>\n'


@pytest.mark.parametrize(
    ("inner", "match"),
    [
        (
            '<joint name="j" type="spherical"/>',
            r"joint 'j': type=\"spherical\": expected one of \['hinge', 'slide', 'ball', 'free'\]",
        ),
        ('<joint name="j" axis="0 0"/>', r'axis="0 0": expected 3 numbers, got 2'),
        ('<joint name="j" axis="0 0 0"/>', r"axis: the vector \[0.0, 0.0, 0.0\] is too small"),
        ('<joint name="j" range="1 x"/>', r"'x' is not a number"),
        ('<joint name="j" range="nan 1"/>', r"expected finite numbers"),
        ('<joint name="j" limited="true" range="1 -1"/>', r"lower limit 1 is not below the upper limit -1"),
        ('<joint name="j" limited="yes" range="0 1"/>', r'limited="yes": expected one of'),
        ('<joint name="j" limited="true"/>', r"lower limit 0 is not below"),
        ('<joint name="j" class="nope"/>', r"unknown default class 'nope'"),
        ('<site name="s" quat="1 0 0"/>', r'quat="1 0 0": expected 4 numbers, got 3'),
        ('<site name="s" quat="1 0 0 0 0"/>', r"expected 4 numbers, got more"),
        ('<site name="s" quat="0 0 0 0"/>', r"zero quaternion"),
        ('<site name="s" quat="1 0 0 0" euler="0 0 1"/>', r"several orientations given \(quat, euler\)"),
        ('<site name="s" axisangle="0 0 0 1"/>', r"axisangle: the vector .* is too small"),
        ('<site name="s" xyaxes="1 0 0 2 0 0"/>', r"xyaxes \(y, orthogonal to x\)"),
        ('<site name="s" zaxis="0 0 0"/>', r"zaxis: the vector"),
        ('<site name="s" pos="1 2 3x"/>', r"'3x' is not a number"),
        ('<joint name="j"/><joint name="j"/>', r"joint 'j': repeated joint name"),
        ('<body name="a">' + G + "</body>", r"body 'a': repeated body name"),
        ("<freejoint/>" + '<joint name="h"/>', r"free joint must be its body's only joint"),
        ('<body name="b">' + G + "<freejoint/></body>", r"free joint can only be used on a top-level body"),
        ("<wheel/>", r"<wheel>: unknown element in <body>"),
        ('<replicate count="3"/>', r"<replicate> is not supported"),
        ('<body name="b" class="x"/>', r"takes `childclass`, not `class`"),
    ],
)
def test_bad_elements_name_file_line_and_element(tmp_path, inner, match):
    msg = _err(tmp_path, body(inner))
    _at(msg, tmp_path / "bad.xml", 4)
    assert re.search(match, msg), msg


@pytest.mark.parametrize(
    ("text", "line", "match"),
    [
        ("<robot name='r'/>", 1, r"root element is not <mujoco>"),
        ("<mujoco>\n<worldbody>\n<body name='a'>\n</worldbody></mujoco>", 4, r"malformed XML: mismatched tag"),
        ('<mujoco>\n<compiler angle="grad"/></mujoco>', 2, r'angle="grad": expected one of \[\'degree\', \'radian\'\]'),
        ('<mujoco>\n<compiler eulerseq="xyw"/></mujoco>', 2, r"eulerseq"),
        ('<mujoco>\n<compiler coordinate="global"/></mujoco>', 2, r"only local coordinates"),
        ('<mujoco>\n<compiler autolimits="false"/><worldbody><body name="a"><joint range="0 1"/></body>'
         "</worldbody></mujoco>", 2,
         r"a `range` without `limited`"),
        ("<mujoco>\n<bogus/></mujoco>", 2, r"<bogus>: unknown element in <mujoco>"),
        ("<mujoco>\n<default><default><joint/></default></default></mujoco>", 2, r"nested <default> needs a `class`"),
        ('<mujoco>\n<default class="foo"/></mujoco>', 2, r"top-level default class is 'main', it cannot be renamed"),
        ('<mujoco>\n<default><default class="a"/><default class="a"/></default></mujoco>', 2,
         r"repeated default class 'a'"),
        ('<mujoco>\n<worldbody><body name="a" childclass="z"/></worldbody></mujoco>', 2,
         r"unknown default class 'z' in childclass"),
        ('<mujoco>\n<worldbody><joint name="j"/></worldbody></mujoco>', 2, r"a joint in the world body"),
        ('<mujoco>\n<worldbody><body name="world"/></worldbody></mujoco>', 2, r"the name 'world' is the world body's"),
        ('<mujoco><worldbody><body name="a"><joint name="x"/></body></worldbody>\n<equality>'
         '<joint joint1="x" joint2="q"/></equality></mujoco>',
         2, r"unknown joint 'q'"),
        ('<mujoco><worldbody><body name="a"><joint name="x"/></body></worldbody>\n<equality>'
         '<joint joint2="x"/></equality></mujoco>',
         2, r"missing the attribute `joint1`"),
        ('<mujoco><worldbody><body name="a"><joint name="x"/><joint name="y"/></body></worldbody>\n<equality>'
         '<joint joint1="x" joint2="y"/><joint joint1="y" joint2="x"/></equality></mujoco>', 2,
         r"joint couplings form a loop"),
    ],
)
def test_bad_models(tmp_path, text, line, match):
    msg = _err(tmp_path, text)
    _at(msg, tmp_path / "bad.xml", line)
    assert re.search(match, msg), msg


def test_dtd_and_entities_are_refused(tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("TOP SECRET")
    laughs = (
        '<?xml version="1.0"?>\n<!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;&lol;&lol;">]>\n'
        '<mujoco model="&lol2;"/>'
    )
    ext = f'<?xml version="1.0"?>\n<!DOCTYPE m [<!ENTITY s SYSTEM "file://{secret}">]>\n<mujoco model="&s;"/>'
    for text in (laughs, ext):
        msg = _err(tmp_path, text)
        assert "document type declarations are refused in MJCF" in msg and "SECRET" not in msg
        assert msg.startswith(f"{tmp_path / 'bad.xml'}:2: ")


def test_size_limit_counts_included_files(tmp_path):
    big = "<mujoco>" + "<!-- padding -->" * 70 + "</mujoco>"
    msg = _err(tmp_path, big, max_bytes=1000)
    assert "larger than the limit of 1000 bytes" in msg
    (tmp_path / "part.xml").write_text(big)
    msg = _err(tmp_path, '<mujoco>\n<include file="part.xml"/></mujoco>', max_bytes=1000)
    _at(msg, tmp_path / "bad.xml", 2)
    assert "larger than the limit of 1000 bytes (max_bytes), included files counted" in msg


def test_a_file_over_16_mib_is_refused_before_parsing(tmp_path):
    p = tmp_path / "huge.xml"
    with open(p, "wb") as fh:
        fh.write(b"<mujoco>")
        fh.write(b" " * (16 * 1024 * 1024))
        fh.write(b"</mujoco>")
    msg = r"huge.xml: error: <mujoco>: the model is larger than the limit of 16777216"
    with pytest.raises(KinchainError, match=msg):
        km.parse_mjcf(p)


def test_include_loop_missing_include_and_depth(tmp_path):
    (tmp_path / "a.xml").write_text('<mujoco>\n<include file="b.xml"/></mujoco>')
    (tmp_path / "b.xml").write_text('<mujoco>\n\n<include file="a.xml"/></mujoco>')
    msg = _err(tmp_path, '<mujoco>\n<include file="a.xml"/></mujoco>', name="main.xml")
    _at(msg, tmp_path / "b.xml", 3)
    assert "include loop: main.xml -> a.xml -> b.xml -> a.xml" in msg
    msg = _err(tmp_path, '<mujoco>\n<worldbody>\n<include file="nope.xml"/></worldbody></mujoco>')
    _at(msg, tmp_path / "bad.xml", 3)
    assert "included file 'nope.xml' not found" in msg
    msg = _err(tmp_path, f'<mujoco>\n<include file="{"x" * 5000}.xml"/></mujoco>')
    assert "not found" in msg and len(msg) < 2000  # a name too long for the file system
    msg = _err(tmp_path, "<mujoco>\n<include/></mujoco>")
    assert "missing the attribute `file`" in msg
    msg = _err(tmp_path, f'<mujoco>\n<include file="{tmp_path}"/></mujoco>')
    assert "not found" in msg  # a folder is not a file
    for k in range(20):  # a chain of 20 files, each including the next
        (tmp_path / f"d{k}.xml").write_text(f'<mujoco><include file="d{k + 1}.xml"/></mujoco>')
    (tmp_path / "d20.xml").write_text("<mujoco/>")
    msg = _err(tmp_path, '<mujoco><include file="d0.xml"/></mujoco>')
    assert f"nested deeper than {km.MAX_INCLUDE_DEPTH} levels" in msg


def test_included_file_errors_name_the_included_file(tmp_path):
    (tmp_path / "arm.xml").write_text(f'<mujoco>\n<body name="b">{G}\n<joint type="twist"/></body></mujoco>')
    msg = _err(tmp_path, '<mujoco><worldbody>\n<include file="arm.xml"/></worldbody></mujoco>')
    _at(msg, tmp_path / "arm.xml", 3)
    (tmp_path / "broken.xml").write_text("<mujoco><body>")
    msg = _err(tmp_path, '<mujoco><worldbody>\n<include file="broken.xml"/></worldbody></mujoco>')
    assert msg.startswith(f"{tmp_path / 'broken.xml'}:1: malformed XML")


def test_text_input_cannot_include():
    msg = r"<string>:1: error: <include>: an include needs the model to be read from a file"
    with pytest.raises(KinchainError, match=msg):
        km.parse_mjcf('<mujoco><include file="/etc/passwd"/></mujoco>')


def test_chain_choice_errors(tmp_path):
    src = (
        f'<mujoco><worldbody><body name="a">{G}<joint name="j"/><body name="l">{G}</body>'
        f'<body name="r">{G}</body></body></worldbody></mujoco>'
    )
    model = km.parse_mjcf(src)
    with pytest.raises(KinchainError, match=r"2 tips below 'world'; choose one with tip=... \(--tip\): \['l', 'r'\]"):
        model.chain()
    with pytest.raises(KinchainError, match=r"no body or site 'x'; bodies are \['world', 'a', 'l', 'r'\]"):
        model.chain(tip="x")
    with pytest.raises(KinchainError, match=r"'r' is not below link 'l'"):
        model.chain(base="l", tip="r")
    with pytest.raises(KinchainError, match="unknown MJCF loader options"):
        km.load_mjcf(src, xacro_args={})


def test_cli_errors_are_one_line_without_traceback(tmp_path, capsys):
    p = tmp_path / "bad.xml"
    p.write_text(body('<joint name="j" type="spherical"/>'))
    for argv in (["info", str(p)], ["fk", str(p), "--q", "0"], ["dh", str(p)]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "Traceback" not in err[0], err
        assert f"{p}:4: error: joint 'j'" in err[0]
    assert cli.main(["info", str(tmp_path / "missing.xml")]) == 2
    assert "missing.xml: no such file" in capsys.readouterr().err


def test_loader_dispatch():
    with pytest.raises(KinchainError, match="no such file"):
        kinchain.load("nowhere/robot.xml")
