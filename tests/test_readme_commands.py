"""Commands of the README run as written (in a scratch folder), so that the docs say what the
code does: a documented command that fails is a defect of the code or of the docs."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from kinchain.cli import main

README = Path(__file__).parents[1] / "README.md"


def documented_commands(text: str, marker: str) -> list[list[str]]:
    """The ``kinchain`` commands (argv without the program name) of the line of a ```bash block
    of `text` that contains `marker`, in order (``a && b`` is two commands; comments dropped)."""
    blocks = re.findall(r"```bash\n(.*?)```", text, flags=re.S)
    lines = [ln for b in blocks for ln in b.replace("\\\n", " ").splitlines() if marker in ln]
    assert len(lines) == 1, f"expected one documented line with {marker!r}, got {lines}"
    words = shlex.split(lines[0], comments=True)
    commands: list[list[str]] = [[]]
    for w in words:
        if w == "&&":
            commands.append([])
        else:
            commands[-1].append(w)
    assert all(c and c[0] == "kinchain" for c in commands), commands
    return [c[1:] for c in commands]


def test_documented_commands_parse_as_shell_does() -> None:
    text = "```bash\nkinchain a -o x.csv && kinchain b x.csv   # note\n```\n"
    assert documented_commands(text, "a -o") == [["a", "-o", "x.csv"], ["b", "x.csv"]]
    with pytest.raises(AssertionError):
        documented_commands(text, "not there")


def test_readme_accuracy_example_runs_as_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # `kinchain accuracy rep.csv --robot ur5` exited 2: the file gives the commanded poses
    monkeypatch.chdir(tmp_path)
    commands = documented_commands(README.read_text(encoding="utf-8"), "--repeat 30")
    assert [c[0] for c in commands] == ["simulate", "accuracy"]
    for argv in commands:
        assert main(argv) == 0, (argv, capsys.readouterr().err)
    out = capsys.readouterr().out
    rows = [ln.split() for ln in out.splitlines() if re.fullmatch(r" *\d+ +30 .*", ln)]
    assert [r[0] for r in rows] == [str(k) for k in range(1, 11)]  # -n 10 poses, 30 times each
    assert "worst: AP_p" in out
