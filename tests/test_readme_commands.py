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


DOCS = Path(__file__).parents[1] / "docs"


def _console_or_bash_lines(text: str, start: str) -> list[str]:
    """Lines of ```bash / ```console blocks of `text` that start with `start` (a ``$ `` prompt
    dropped)."""
    blocks = re.findall(r"```(?:bash|console)\n(.*?)```", text, flags=re.S)
    lines = [ln.removeprefix("$ ").strip() for b in blocks for ln in b.replace("\\\n", " ").splitlines()]
    return [ln for ln in lines if ln.startswith(start)]


def test_documented_tiago_urdf_location_exists() -> None:
    # docs/calibration.md says where example-robot-data put TIAGo's URDF; its command must name
    # an existing file (README's U=$(...) is the same command)
    import subprocess
    import sys

    from kc_helpers import example_robots_dir

    if example_robots_dir() is None:
        pytest.skip("example-robot-data (test extra) missing")
    (line,) = _console_or_bash_lines((DOCS / "calibration.md").read_text(encoding="utf-8"), "python -c")
    readme = README.read_text(encoding="utf-8")
    assert line.split(" ", 2)[2] in readme  # one command in both places
    argv = shlex.split(line)
    out = subprocess.run([sys.executable, *argv[1:]], capture_output=True, text=True, check=True).stdout
    path = Path(out.strip())
    assert path.name == "tiago.urdf" and path.is_file()


def test_deploy_md_ik_commands_run_and_exit_as_documented(capsys: pytest.CaptureFixture[str]) -> None:
    text = (DOCS / "deploy.md").read_text(encoding="utf-8")
    (pose,) = _console_or_bash_lines(text, "kinchain ik ur5 --pose ")
    assert main(shlex.split(pose, comments=True)[1:]) == 0
    assert "success: True" in capsys.readouterr().out
    assert "**3** when one is not" in text and "Not done yet" not in text and "issue 13" not in text


def test_calibrated_model_with_beta_is_written_as_documented(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    # the docs said a calibrated model with β was written as an exact kind = "poe" description
    import kinchain
    from kinchain.kinematics import HayatiRobot

    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "ur5", "-o", "m.csv", "-n", "40", "--sigma-pos", "1e-5", "--sigma-rot", "1e-5"]) == 0
    assert main(["calibrate", "ur5", "m.csv", "-o", "cal.toml"]) == 0
    capsys.readouterr()
    text = (tmp_path / "cal.toml").read_text()
    assert 'kind = "dh"' in text and "\nbeta = " in text and 'kind = "poe"' not in text
    assert "a modified DH table with Hayati's beta column" in text.splitlines()[0]
    model = kinchain.load_description("cal.toml", as_model=True)
    assert isinstance(model, HayatiRobot) and not model.is_plain_dh
    for doc in ("calibration.md", "deploy.md"):
        body = (DOCS / doc).read_text(encoding="utf-8")
        assert "exact `kind = \"poe\"` description" not in body and "exact PoE\n  description" not in body
    assert "a `kind = \"dh\"` modified DH table" in (DOCS / "calibration.md").read_text(encoding="utf-8")


def _documented_argvs() -> list[tuple[str, list[str]]]:
    """Every ``kinchain ...`` command of a ```bash / ```console block of README.md and docs/
    (continuations joined, ``a && b`` split, a pipe or a comment ended, shell variables and
    substitutions replaced by a placeholder), with the file it comes from."""
    out = []
    for path in [README, *sorted(DOCS.glob("*.md"))]:
        text = path.read_text(encoding="utf-8")
        for block in re.findall(r"```(?:bash|console|sh|shell)\n(.*?)```", text, flags=re.S):
            for line in block.replace("\\\n", " ").splitlines():
                line = line.strip().removeprefix("$ ")
                if not line.startswith("kinchain ") and " && kinchain " not in line:
                    continue
                line = re.sub(r"\$\([^)]*\)|\$\{?\w+\}?", "PLACEHOLDER", line)
                line = line.split(" | ")[0]
                words = shlex.split(line, comments=True)
                cmd: list[str] = []
                for w in [*words, "&&"]:
                    if w == "&&":
                        if cmd and cmd[0] == "kinchain" and len(cmd) > 1:
                            out.append((path.name, cmd[1:]))
                        cmd = []
                    else:
                        cmd.append(w)
    return out


def test_every_documented_command_is_one_kinchain_accepts() -> None:
    """Each documented command line parses: its command exists and takes every option and
    argument as written (a renamed or removed option in the docs fails here). Commands that
    run on built-in robots are run by the tests above and by the docs' own tests."""
    from kinchain.cli import build_parser

    argvs = _documented_argvs()
    assert len(argvs) > 50  # README and docs/ are full of them: the extraction works
    bad = []
    for source, argv in argvs:
        if argv[0] in ("-h", "--help", "--version"):
            continue
        try:
            build_parser(argv[0]).parse_args(argv)
        except SystemExit as exc:  # argparse's own error exit
            if exc.code not in (0, None):
                bad.append(f"{source}: kinchain {' '.join(argv)}")
    assert not bad, "documented commands kinchain refuses:\n" + "\n".join(bad)


_FILE = re.compile(r"\.(csv|txt|toml|ya?ml|json|urdf|xml|xacro|db3|mcap|bag|png|svg|pdf|html)$|/$")
_OUTPUT_FLAGS = {"-o", "--out", "--json", "--plot", "--report", "--html", "--true-model", "--extrinsics", "--map-out"}


@pytest.mark.parametrize("doc", [README.name, *sorted(p.name for p in DOCS.glob("*.md"))])
def test_documented_commands_run_as_written(doc: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    """The commands of each page run in order in a fresh folder, as a reader would type them:
    each one whose input files exist there (built-in robots, files that earlier commands of the
    page wrote) must succeed. Skipped: `view` (a server), commands with a shell variable, and
    commands that name the reader's own files (a URDF of theirs, their measurements)."""
    monkeypatch.chdir(tmp_path)
    ran = 0
    for source, argv in _documented_argvs():
        if source != doc or argv[0] == "view" or "PLACEHOLDER" in argv:
            continue
        outputs = {argv[i + 1] for i, a in enumerate(argv[:-1]) if a in _OUTPUT_FLAGS}
        inputs = [a for a in argv[1:] if not a.startswith("-") and _FILE.search(a) and a not in outputs]
        if not all(Path(f).exists() for f in inputs):
            continue
        code = main(argv)
        err = capsys.readouterr().err
        assert code == 0, f"{doc}: `kinchain {' '.join(argv)}` exited {code}: {err.strip()[:300]}"
        ran += 1
    if doc == README.name:
        assert ran >= 15  # the README's own walk-through runs, not only its first lines
