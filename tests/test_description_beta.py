"""DH descriptions with Hayati's β (issue 13 item 3): a calibrated table is data that kinchain
reads back exactly, and `kinchain dh` prints it in the modified convention with β."""

from __future__ import annotations

import numpy as np
import pytest

import kinchain
from kinchain.calibration import perturb
from kinchain.cli import main
from kinchain.description import DescriptionError, dumps_description, loads_description


@pytest.mark.parametrize("fmt", ["toml", "yaml"])
def test_beta_table_round_trip_is_exact(fmt):
    true, _ = perturb("ur5", seed=3)  # the UR5's parallel axes 2-3-4 carry β on rows 3, 4
    assert true.hayati_rows == [3, 4] and np.any(true.beta != 0)
    text = dumps_description(true, fmt)
    assert text.count("beta") == 2
    model = loads_description(text, fmt=fmt, as_model=True)
    for key in ("a", "alpha", "beta", "d", "theta", "base", "tool", "limits"):
        np.testing.assert_array_equal(getattr(model, key), getattr(true, key))
    assert model.hayati == true.hayati and model.joint_names == true.joint_names
    chain = loads_description(text, fmt=fmt)  # what kinchain.load gives: the exact chain
    assert isinstance(chain, kinchain.Chain)
    q = np.random.default_rng(0).uniform(-3, 3, (50, 6))
    np.testing.assert_allclose(chain.fk(q), true.fk(q), atol=1e-14)


def test_zero_beta_is_a_plain_dh_robot():
    nominal = perturb("puma560", seed=1, length_dev=0, angle_dev=0, offset_dev=0)[0]
    text = dumps_description(nominal)
    robot = loads_description(text)
    assert isinstance(robot, kinchain.DHRobot)
    q = np.random.default_rng(1).uniform(-1, 1, (10, 6))
    np.testing.assert_allclose(robot.fk(q), nominal.fk(q), atol=1e-14)


def test_beta_needs_the_modified_convention():
    text = """kind = "dh"\nconvention = "standard"\n[[joints]]\na = 0.1\nalpha = 0\nbeta = 0.01\nd = 0\ntheta = 0\n"""
    with pytest.raises(DescriptionError, match="beta"):
        loads_description(text)


def test_kinchain_dh_prints_the_beta_table(tmp_path, capsys):
    true, _ = perturb("ur5", seed=3)
    path = tmp_path / "cal.toml"
    path.write_text(dumps_description(true))
    assert main(["dh", str(path), "--format", "json"]) == 0
    import json

    data = json.loads(capsys.readouterr().out)
    assert data["convention"] == "modified+beta" and data["self_check"]["max_error"] < 1e-12
    np.testing.assert_allclose([r["beta"] for r in data["rows"]], true.beta)
    np.testing.assert_allclose(data["tool"], true.tool)
    out = tmp_path / "again.toml"
    assert main(["dh", str(path), "-o", str(out)]) == 0
    assert "Rot(y, β_i)" in capsys.readouterr().out
    assert out.read_text() == path.read_text()
    assert main(["dh", str(path), "--convention", "standard"]) == 2
    assert "standard convention cannot hold" in capsys.readouterr().err
