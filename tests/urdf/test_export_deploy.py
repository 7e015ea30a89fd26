"""`kinchain export` for deployment (issue 13 item 2): limits and joint types kept, clean
numbers, and files that pinocchio loads with nq equal to the dof."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest

import kinchain
import kinchain.urdf as ku
from kinchain.calibration import perturb
from kinchain.cli import main
from kinchain.urdf.export import _num


@pytest.mark.parametrize(
    ("x", "text"),
    [(0.6799999999999999, "0.68"), (-3.77e-49, "0"), (1.5707963267948966, "1.5707963267948966"),
     (2.0000000000001, "2"), (-0.0, "0"), (0.1 + 0.2, "0.3"), (1e-9, "1e-09"), (0.1234567, "0.1234567"),
     (0.1234567000000004, "0.1234567000000004"), (123456.7, "123456.7")],
)
def test_clean_numbers(x, text):
    assert _num(x) == text
    assert abs(float(_num(x)) - x) <= 1e-12


@pytest.mark.parametrize("name", ["ur5", "puma560", "panda"])
def test_exported_arm_loads_in_pinocchio_with_nq_dof(name, tmp_path):
    pin = pytest.importorskip("pinocchio")
    out = tmp_path / f"{name}.urdf"
    assert main(["export", name, "-o", str(out)]) == 0
    text = out.read_text()
    chain = kinchain.load(name)
    assert "continuous" not in text and text.count('type="revolute"') == chain.dof
    for m in re.finditer(r'(?:xyz|rpy|lower|upper)="([^"]+)"', text):
        for v in m.group(1).split():
            x = float(v)
            assert len(v) <= 8 or abs(x - round(x, 6)) > 1e-12, v  # no 0.6799999999999999
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = pin.buildModelFromUrdf(str(out))
    assert model.nq == chain.dof
    lim = chain.coordinate_limits
    np.testing.assert_allclose(model.lowerPositionLimit, lim[:, 0])
    np.testing.assert_allclose(model.upperPositionLimit, lim[:, 1])
    back = ku.parse_urdf(text).chain()
    q = np.random.default_rng(0).uniform(lim[:, 0], lim[:, 1], (20, chain.dof))
    np.testing.assert_allclose(back.fk(q), chain.fk(q), atol=1e-10)


def test_calibrated_model_keeps_limits_and_unlimited_joints_say_why(tmp_path):
    true, _ = perturb("puma560", seed=1)
    text = ku.chain_to_urdf(true.to_chain())
    assert "continuous" not in text
    free = kinchain.Chain.from_poe(true.to_chain().screws, true.to_chain().home)  # no limits
    text = ku.chain_to_urdf(free)
    assert text.count('type="continuous"') == 6
    assert text.count("<!-- continuous: the source gives no limits for this joint -->") == 6
