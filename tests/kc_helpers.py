"""Shared test helpers: hypothesis profiles and strategies, numpy samplers, batch shapes.

Imported as `kc_helpers` (not `conftest`): several test folders have a conftest.py.

Samplers draw rotation vectors / twists / transforms in four regimes (as jaxlie's tests do
for its groups): ``uniform`` (angle uniform in [0, π)), ``near_identity`` (1e-12 .. 1e-3,
where the Taylor branches run), ``small`` (1e-3 .. 1e-1, just past the switch, where
cancellation bites) and ``near_pi`` (π - 1e-3 .. π - 1e-12, where the logarithm's θ ≈ π
branch runs). Batch shapes ``()``, ``(1,)`` and ``(3, 1, 2)`` are the standard
parametrisation for "any leading dimensions".

Hypothesis profiles: ``default`` (100 examples), ``ci`` (200), ``dev`` (20); pick one with
``HYPOTHESIS_PROFILE=ci``.
"""

from __future__ import annotations

import importlib.metadata
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

settings.register_profile(
    "default", max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("ci", max_examples=200, deadline=None)
settings.register_profile("dev", max_examples=20, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

#: Leading batch dimensions every batched function is tested with.
BATCH_SHAPES = [(), (1,), (3, 1, 2)]
REGIMES = ("uniform", "near_identity", "small", "near_pi")

#: Agreement bar between independent routes for unit-scale robots (m, rad).
ATOL = 1e-12


@pytest.fixture(params=BATCH_SHAPES, ids=lambda s: f"batch{s}")
def batch_shape(request: pytest.FixtureRequest) -> tuple[int, ...]:
    return request.param  # type: ignore[no-any-return]


@pytest.fixture(params=REGIMES)
def regime(request: pytest.FixtureRequest) -> str:
    return request.param  # type: ignore[no-any-return]


# ----------------------------------------------------------------------------- numpy samplers
def unit_vectors(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    v = rng.normal(size=(*shape, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def angles(rng: np.random.Generator, shape: tuple[int, ...], regime: str) -> np.ndarray:
    if regime == "uniform":
        return rng.uniform(0.0, np.pi, size=shape) * (1 - 1e-9)
    if regime == "small":  # just above the Taylor switch, where cancellation bites
        return 10.0 ** rng.uniform(-3, -1, size=shape)
    small = 10.0 ** rng.uniform(-12, -3, size=shape)
    if regime == "near_identity":
        return small
    if regime == "near_pi":
        return np.pi - small
    raise ValueError(regime)


def sample_rotvec(rng: np.random.Generator, shape: tuple[int, ...] = (), regime: str = "uniform"):
    """Rotation vectors ω̂θ with θ < π in the given regime."""
    return unit_vectors(rng, shape) * angles(rng, shape, regime)[..., None]


def sample_twist(rng: np.random.Generator, shape: tuple[int, ...] = (), regime: str = "uniform"):
    """Twists [ω̂θ; v] with θ < π (so that log(exp(V)) = V) and |v| ~ 1."""
    return np.concatenate([sample_rotvec(rng, shape, regime), rng.normal(size=(*shape, 3))], -1)


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


ELEMENTARY = {"x": rot_x, "y": rot_y, "z": rot_z}


def rodrigues(axis, angle) -> np.ndarray:
    """Plain textbook rotation about a unit `axis` (independent of kinchain)."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def homog(R=None, p=None) -> np.ndarray:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if p is not None:
        T[:3, 3] = p
    return T


def trans(x=0.0, y=0.0, z=0.0) -> np.ndarray:
    return homog(p=[x, y, z])


def sample_transforms(
    rng: np.random.Generator, shape: tuple[int, ...] = (), regime: str = "uniform"
) -> np.ndarray:
    """Transforms built without kinchain (Rodrigues per element), angle < π."""
    w = sample_rotvec(rng, shape, regime).reshape(-1, 3)
    p = rng.normal(size=(w.shape[0], 3))
    out = np.empty((w.shape[0], 4, 4))
    for i in range(w.shape[0]):
        th = np.linalg.norm(w[i])
        R = rodrigues(w[i], th) if th > 0 else np.eye(3)
        out[i] = homog(R, p[i])
    return out.reshape(*shape, 4, 4)


# ----------------------------------------------------------------------------- hypothesis
finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)
vec6 = st.tuples(*[finite] * 6).map(np.array)

unit3 = (
    st.tuples(*[st.floats(-1.0, 1.0)] * 3)
    .filter(lambda v: np.linalg.norm(v) > 1e-3)
    .map(lambda v: np.array(v) / np.linalg.norm(v))
)


def _angle_strategy(regime: str) -> st.SearchStrategy[float]:
    if regime == "uniform":
        return st.floats(0.0, np.pi * (1 - 1e-9))
    if regime == "small":
        return st.floats(-3.0, -1.0).map(lambda e: 10.0**e)
    exps = st.floats(-12.0, -3.0)
    if regime == "near_identity":
        return exps.map(lambda e: 10.0**e)
    return exps.map(lambda e: np.pi - 10.0**e)


def rotvecs(regime: str | None = None) -> st.SearchStrategy[np.ndarray]:
    """Rotation vectors with θ < π; regime None mixes the three regimes."""
    if regime is None:
        ang = st.one_of(*[_angle_strategy(r) for r in REGIMES])
    else:
        ang = _angle_strategy(regime)
    return st.tuples(unit3, ang).map(lambda t: t[0] * t[1])


def twists(regime: str | None = None) -> st.SearchStrategy[np.ndarray]:
    return st.tuples(rotvecs(regime), vec3).map(lambda t: np.concatenate(t))


seeds = st.integers(0, 2**32 - 1)


def assert_close(actual, desired, *, atol: float = ATOL, rtol: float = 0.0, err_msg: str = ""):
    """`numpy.testing.assert_allclose` with an absolute bar by default (its default
    ``rtol=1e-7`` would hide errors far above the 1e-12 this project promises)."""
    np.testing.assert_allclose(actual, desired, atol=atol, rtol=rtol, err_msg=err_msg)


def example_robots_dir() -> Path | None:
    """The URDF folder of the ``example-robot-data`` package (test extra), or None without it."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return None
    d = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    return d if d.is_dir() else None


def tiago_data_dir() -> Path:
    """The real TIAGo motion-capture sessions, ``../shared/data/tiago-mocap`` beside the
    project root (laid there for developers and CI)."""
    return Path(__file__).resolve().parents[1].parent / "shared" / "data" / "tiago-mocap"


def tiago_files() -> tuple[Path, Path]:
    """(TIAGo's URDF, the folder of its real sessions); the test is skipped where either the
    data or example-robot-data (test extra) is missing."""
    data, robots = tiago_data_dir(), example_robots_dir()
    if robots is None or not data.exists():
        pytest.skip("real data or example-robot-data missing")
    return robots / "tiago_description/robots/tiago.urdf", data


def run_cli(capsys: pytest.CaptureFixture[str], *argv: object) -> tuple[int, str, str]:
    """``kinchain ARGV`` in-process: (exit status, stdout, stderr)."""
    from kinchain.cli import main

    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


# ------------------------------------------------------------------------------ IK test chains
def tilted(chain):
    """`chain` on a base turned 0.4 rad about x and moved to (0.1, 0.2, 0.3) m."""
    c, s = np.cos(0.4), np.sin(0.4)
    return chain.with_base(np.array([[1, 0, 0, 0.1], [0, c, -s, 0.2], [0, s, c, 0.3], [0, 0, 0, 1.0]]))


def perturbed(chain, seed=0, angle=1e-3, offset=1e-3):
    """A calibrated-like copy: every axis turned by ~angle rad and moved by ~offset m."""
    from kinchain import Chain

    rng = np.random.default_rng(seed)
    S = np.array(chain.screws)
    w, p = S[:, :3], np.cross(S[:, :3], S[:, 3:])
    w = w + rng.normal(0, angle, w.shape)
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    p = p + rng.normal(0, offset, p.shape)
    return Chain.from_poe(np.concatenate([w, -np.cross(w, p)], axis=1), chain.home, limits=chain.limits,
                          name=chain.name + "-cal")


def wrapped(d):
    """Angle differences wrapped into [-π, π)."""
    return np.mod(d + np.pi, 2 * np.pi) - np.pi
