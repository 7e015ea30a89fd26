"""`kinchain.load`: one entry point from a name, a file or a model to a `Chain`."""

from __future__ import annotations

import importlib
import os
from pathlib import Path
from typing import Any

from kinchain._validation import KinchainError, did_you_mean
from kinchain.kinematics.chain import Chain
from kinchain.kinematics.dh import DHRobot

__all__ = ["load", "load_model"]

URDF_SUFFIXES = (".urdf", ".xacro", ".urdf.xacro")
MJCF_SUFFIXES = (".xml", ".mjcf")
DESCRIPTION_SUFFIXES = (".toml", ".yaml", ".yml")


def load_model(
    source: str | os.PathLike[str] | Chain | DHRobot, *, allow_xacro: bool = False, **params: Any
) -> Chain | DHRobot:
    """The robot as it is described: a `DHRobot` for DH sources, otherwise a `Chain`.

    `source` is a built-in robot name (see `kinchain.robots.names`), a path to a TOML or
    YAML description file (``.toml``, ``.yaml``, ``.yml``), a URDF or xacro file
    (``xacro_args={...}`` passes xacro arguments), a MuJoCo MJCF file (``.xml``, ``.mjcf``),
    or a `Chain`/`DHRobot` (returned as is).
    `params` go to a built-in robot's builder (link lengths) or to the URDF loader.
    A ``.xacro`` file is refused unless ``allow_xacro=True``: expanding it evaluates the
    Python expressions in the file (see docs/security.md).
    """
    if isinstance(source, (Chain, DHRobot)):
        if params:
            raise KinchainError(f"parameters {sorted(params)} given with a ready model")
        return source
    if not isinstance(source, (str, os.PathLike)):
        raise KinchainError(
            f"expected `source` to be a robot name, a file path, a Chain or a DHRobot, got {type(source).__name__}"
        )
    text = os.fspath(source)
    from kinchain import robots

    if text in robots.ROBOTS:
        return robots.get(text, **params)
    path = Path(text)
    lower = path.name.lower()
    if lower.endswith(URDF_SUFFIXES):
        if not path.exists():
            raise KinchainError(f"{text}: no such file")
        try:
            urdf = importlib.import_module("kinchain.urdf")
        except ImportError as exc:  # pragma: no cover - the URDF module ships with kinchain
            raise KinchainError(f"{text}: URDF support is unavailable: {exc}") from exc
        return urdf.load_urdf(path, allow_xacro=allow_xacro, **params)
    if lower.endswith(MJCF_SUFFIXES):
        if not path.exists():
            raise KinchainError(f"{text}: no such file")
        from kinchain.mjcf import load_mjcf

        return load_mjcf(path, **params)
    if lower.endswith(DESCRIPTION_SUFFIXES):
        if params:
            raise KinchainError(f"parameters {sorted(params)} are not accepted for a description file")
        from kinchain.description import load_description

        return load_description(path)
    if path.exists():
        raise KinchainError(
            f"{text}: unknown file type; expected {', '.join(DESCRIPTION_SUFFIXES + URDF_SUFFIXES + MJCF_SUFFIXES)}"
        )
    raise KinchainError(
        f"unknown robot {text!r}{did_you_mean(text, robots.ROBOTS)}: not a built-in robot "
        f"({', '.join(robots.ROBOTS)}) and no such file"
    )


def load(
    source: str | os.PathLike[str] | Chain | DHRobot,
    *,
    base: str | None = None,
    tip: str | None = None,
    allow_xacro: bool = False,
    **params: Any,
) -> Chain:
    """Load a robot as a `Chain` from a built-in name, a file path, or a model.

    Parameters
    ----------
    source : str, path, Chain or DHRobot
        A built-in robot (``"ur5"``, ``"panda"``, …), a TOML or YAML description, a
        URDF/xacro file, a MuJoCo MJCF file (``.xml``), or a ready model (a `DHRobot` is
        converted with ``to_chain()``).
    base, tip : str, optional
        Frames (link names) between which to take the chain; the result is expressed in the
        `base` frame. For a URDF these pick the chain in the tree, for MJCF they name bodies
        or sites.
    allow_xacro : bool
        Expand a ``.xacro`` file (refused otherwise): xacro evaluates the Python expressions in
        the file, so only for files you trust; kinchain runs them restricted, in a separate
        process with time and memory limits.
    **params
        Link lengths of a parameterised built-in robot (``load("planar3r", L1=0.5)``) or
        options of the URDF loader.

    Examples
    --------
    >>> import kinchain
    >>> kinchain.load("planar3r", L1=2.0).home[0, 3]
    np.float64(4.0)
    """
    if isinstance(source, (str, os.PathLike)):
        lower = os.fspath(source).lower()
        if lower.endswith(URDF_SUFFIXES + MJCF_SUFFIXES):
            model = load_model(source, base=base, tip=tip, allow_xacro=allow_xacro, **params)
            base = tip = None
        else:
            model = load_model(source, **params)
    else:
        model = load_model(source, **params)
    chain = model.to_chain() if isinstance(model, DHRobot) else model
    if base is not None or tip is not None:
        chain = chain.subchain(base, tip)
    return chain
