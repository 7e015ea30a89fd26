"""Every failure is one bounded line on stderr with a non-zero status; names from files cannot
send terminal escape sequences or fake lines; JSON output is valid JSON."""

from __future__ import annotations

import argparse
import json

import pytest

from kinchain import KinchainError
from kinchain._validation import MAX_MESSAGE_CHARS, safe_text
from kinchain.cli import _run, main
from kinchain.cli._common import dumps_json


def test_safe_text_escapes_controls_and_cuts_the_middle():
    assert safe_text("a\nb\r\x1b[2J\u202e\x00") == "a\\nb\\r\\x1b[2J\\u202e\\x00"
    assert safe_text("tab\tand\nline", keep_lines=True) == "tab\tand\nline"
    long = safe_text("x" * 100_000 + "END")
    assert len(long) <= MAX_MESSAGE_CHARS and long.endswith("END") and "characters cut" in long


def test_kinchain_error_is_one_bounded_line():
    exc = KinchainError("bad name 'a\nb\x1b[31m'" + "y" * 10_000)
    assert "\n" not in str(exc) and "\x1b" not in str(exc) and len(str(exc)) <= MAX_MESSAGE_CHARS


@pytest.mark.parametrize(
    "error",
    [RecursionError("deep"), MemoryError(), TypeError("surprise"), OSError(5, "I/O error"), KeyError("k")],
)
def test_any_exception_is_one_line(error, capsys):
    def boom(args):
        raise error

    assert _run(argparse.Namespace(func=boom)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("kinchain: error: ") and "Traceback" not in err


def _clean(text: str) -> None:
    assert "\x1b" not in text and "\r" not in text and "\x07" not in text


def test_hostile_names_in_a_urdf_are_escaped(tmp_path, capsys):
    p = tmp_path / "names.urdf"
    # XML refuses ESC even as &#27;, but &#10; (newline) and &#13; (carriage return) survive
    # attribute normalisation
    p.write_text(
        '<robot name="r&#13;"><link name="base&#10;kinchain: error: fake"/><link name="b"/>'
        '<joint name="j&#13;x" type="revolute"><parent link="base&#10;kinchain: error: fake"/>'
        '<child link="b"/><axis xyz="0 0 1"/><limit lower="-1" upper="1"/></joint></robot>'
    )
    for cmd in (["info", str(p)], ["check", str(p)], ["fk", str(p), "--q", "0"]):
        assert main(cmd) == 0
        out, err = capsys.readouterr()
        _clean(out + err)
    assert main(["fk", str(p), "--q", "0", "--frame", "nowhere\x1b[2J"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "\x1b" not in err and "base\\nkinchain: error: fake" in err


def test_hostile_names_in_a_description_are_escaped(tmp_path, capsys):
    p = tmp_path / "names.toml"
    p.write_text(
        'kind = "poe"\nname = "arm\\u001b[2J\\u001b]0;pwned\\u0007"\n'
        "M = [[1, 0, 0, 1], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n"
        '[[joints]]\nname = "j1\\r\\u202eevil"\nscrew = [0, 0, 1, 0, 0, 0]\n'
    )
    for cmd in (["info", str(p)], ["fk", str(p), "--q", "0"], ["dh", str(p)]):
        assert main(cmd) == 0, cmd
        out, err = capsys.readouterr()
        _clean(out + err)
        assert "\u202e" not in out
    assert main(["fk", str(p), "--q", "0", "1"]) == 2
    err = capsys.readouterr().err
    _clean(err)
    assert err.count("\n") == 1


def test_dumps_json_refuses_non_finite():
    assert json.loads(dumps_json({"x": [1.0, 2.5]})) == {"x": [1.0, 2.5]}
    with pytest.raises(KinchainError, match="non-finite"):
        dumps_json({"T": [float("inf")]}, "the pose")


def test_dh_json_is_valid_json(capsys):
    assert main(["dh", "ur5", "--format", "json"]) == 0
    json.loads(capsys.readouterr().out)
