"""Start-up: what ``import kinchain`` and each quick command import (issue 24: a command pays
only for what it uses), the lazy public submodules of ``kinchain`` (PEP 562), and the command
table of the CLI. Each check runs in a fresh interpreter, so that the modules this test session
has already imported cannot hide an import. No timings: the guards are the module lists."""

from __future__ import annotations

import argparse
import importlib
import json
import re
import subprocess
import sys

import pytest

import kinchain
from kinchain import cli

#: Modules none of the quick commands on a built-in robot needs: the calibration, description
#: readers and plotting subpackages, and the heavy or optional libraries (scipy.spatial and
#: scipy.stats alone take 0.2-1 s to import; numpy.random ~45 ms, which the sampled checks of
#: ``info`` and ``dh`` do without).
HEAVY = (
    "kinchain.calibration", "kinchain.plot", "kinchain.urdf", "kinchain.mjcf", "kinchain.deploy",
    "scipy", "matplotlib", "torch", "jax", "array_api_compat", "pinocchio", "mujoco",
    "kinchain.scale", "pyarrow", "dask", "distributed", "numpy.random",
)  # fmt: skip


def _imported(code: str) -> dict:
    """Run `code` in a fresh interpreter; returns what it stored in ``out`` plus the names of
    the modules it imported (``modules``)."""
    script = (
        "import json, sys\nout = {}\n" + code + "\nout['modules'] = sorted(sys.modules)\nprint(json.dumps(out))"
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    return json.loads(proc.stdout.splitlines()[-1])


def _heavy(modules: list[str]) -> list[str]:
    return [m for m in modules if m.split(".")[0] in HEAVY or m.startswith(HEAVY)]


def _run_command(argv: list[str]) -> dict:
    code = (
        "import contextlib, io\nfrom kinchain.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()) as text:\n"
        f"    out['rc'] = main({argv!r})\n"
        "out['stdout'] = text.getvalue()"
    )
    return _imported(code)


@pytest.mark.parametrize(
    "argv",
    [
        ["fk", "ur5", "--q", "0", "0.1", "-0.2", "0.3", "0", "0"],
        ["fk", "panda", "--q", "0", "0", "0", "-1", "0", "1", "0", "--json"],
        ["ik", "ur5", "--pose", "0.4", "0.1", "0.4"],
        ["ik", "ur5", "--pose", "0.4", "0.1", "0.4", "0", "1", "0", "0"],
        ["info", "ur5"],
        ["dh", "ur5"],
        ["robots"],
    ],
)
def test_quick_commands_import_no_calibration_scipy_plotting_or_backends(argv):
    out = _run_command(argv)
    assert out["rc"] == 0 and out["stdout"]
    assert _heavy(out["modules"]) == []
    # only the module of the command that ran
    commands = [m for m in out["modules"] if m.startswith("kinchain.cli.") and m.endswith("_cmd")]
    owner = {name: module for name, module, _ in cli.COMMANDS}
    uses = {f"kinchain.cli.{owner[argv[0]]}"} | ({"kinchain.cli.fk_cmd"} if argv[0] == "ik" else set())
    assert set(commands) == uses  # ik reads its pose tables with fk's readers


def test_help_lists_every_command_without_importing_them():
    out = _imported(
        "import contextlib, io\nfrom kinchain.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()) as text:\n"
        "    try:\n        main(['--help'])\n    except SystemExit as e:\n        out['rc'] = e.code\n"
        "out['stdout'] = text.getvalue()"
    )
    assert out["rc"] == 0
    # a command's line is indented 4 spaces; a wrapped help text more (its first word may be a
    # command's name: "... from repeated\n<spaces>measurements")
    listed = [line.split()[0] for line in out["stdout"].splitlines() if re.match(r"    \S", line)]
    assert [name for name in listed if name in {n for n, _, _ in cli.COMMANDS}] == [n for n, _, _ in cli.COMMANDS]
    assert "patch-urdf" in out["stdout"] and "list the built-in robots" in out["stdout"]
    assert not [m for m in out["modules"] if m.startswith("kinchain.cli.") and m.endswith("_cmd")]
    assert _heavy(out["modules"]) == []


def test_command_table_is_what_the_modules_register():
    # COMMANDS carries the listing so that --help imports no command module: it must name each
    # command's module and repeat the help line that module gives it, in the order of the table
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    registered = []
    for module in cli.COMMAND_MODULES:
        before = len(sub._choices_actions)
        importlib.import_module(f"kinchain.cli.{module}").register(sub)
        registered += [(a.dest, module, a.help) for a in sub._choices_actions[before:]]
    assert sorted(registered) == sorted(cli.COMMANDS)
    assert len({name for name, _, _ in cli.COMMANDS}) == len(cli.COMMANDS)


def test_unknown_command_is_refused_with_the_list(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["fkk", "ur5"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'fkk'" in err and "'patch-urdf'" in err


def test_import_kinchain_loads_no_optional_subpackage_or_scipy():
    out = _imported("import kinchain")
    assert _heavy(out["modules"]) == []
    assert "kinchain.cli" not in out["modules"]


@pytest.mark.parametrize("name", ["calibration", "cli", "deploy", "mjcf", "plot", "scale", "urdf"])
def test_public_submodules_are_attributes_imported_on_first_use(name):
    out = _imported(
        "import kinchain\n"
        f"out['before'] = 'kinchain.{name}' in sys.modules\n"
        f"out['listed'] = {name!r} in dir(kinchain)\n"
        f"module = kinchain.{name}\n"
        f"out['same'] = module is sys.modules['kinchain.{name}'] and module.__name__ == 'kinchain.{name}'\n"
        f"out['bound'] = kinchain.__dict__.get({name!r}) is module"
    )
    assert out == {**out, "before": False, "listed": True, "same": True, "bound": True}


def test_every_public_submodule_is_reachable_from_import_kinchain():
    # the subpackages and modules without a leading underscore, eager or lazy
    import pkgutil

    public = {m.name for m in pkgutil.iter_modules(kinchain.__path__) if not m.name.startswith("_")}
    assert public <= set(dir(kinchain))
    for name in sorted(public):
        assert getattr(kinchain, name).__name__ == f"kinchain.{name}"


def test_analysis_and_dh_derivation_are_imported_on_first_use():
    out = _imported(
        "import kinchain\n"
        "out['before'] = sorted(m for m in sys.modules if m.endswith(('.analysis', '.derive')))\n"
        "out['names'] = [f.__module__ for f in (kinchain.classify, kinchain.redundancy, kinchain.derive_dh,"
        " kinchain.kinematics.modified_to_standard, kinchain.kinematics.standard_to_modified)]"
    )
    assert out["before"] == []
    assert out["names"] == ["kinchain.kinematics.analysis"] * 2 + ["kinchain.kinematics.derive"] * 3


@pytest.mark.parametrize("argv", [None, ["fk", "ur5", "--q", "0", "0", "0", "0", "0", "0"], ["dh", "ur5"]])
def test_the_description_reader_is_imported_on_first_use(argv):
    # ``import kinchain``, FK and DH on a built-in robot read no description file: no tomllib, no
    # description module, no temporary-file machinery; kinchain.load_description still works
    code = "import kinchain\n" if argv is None else (
        "import contextlib, io\nfrom kinchain.cli import main\n"
        f"with contextlib.redirect_stdout(io.StringIO()):\n    out['rc'] = main({argv!r})\n")
    out = _imported(
        code + "out['before'] = sorted(set(sys.modules) & {'kinchain.description', 'tomllib', 'tempfile'})\n"
        "import kinchain\nout['names'] = [f.__module__ for f in (kinchain.load_description, kinchain.save_description)]"
    )
    assert out["before"] == [] and out.get("rc", 0) == 0
    assert out["names"] == ["kinchain.description"] * 2


def test_unknown_attribute_still_raises():
    with pytest.raises(AttributeError, match="no attribute 'mjfc'"):
        kinchain.mjfc  # noqa: B018
    with pytest.raises(AttributeError, match="no attribute 'clasify'"):
        kinchain.kinematics.clasify  # noqa: B018
