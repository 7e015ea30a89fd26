"""Deploying a calibration: corrected joint commands (compensation).

A controller that runs the nominal model sends a joint command ``q_c`` expecting the pose
``T_nom(q_c)``; the real robot, described by the calibrated model, reaches
``T_cal(q_c)`` instead (millimetres away). `compensate` returns, per command, the joint
coordinates ``q`` with ``T_cal(q) = T_nom(q_c)``: inverse kinematics of the calibrated chain
(`kinchain.kinematics.ik.solve_ik`), seeded with the command itself, so that the correction
is the small one next to it (a few Gauss–Newton iterations) and stays within the joint
limits. Targets may also be given directly as poses. SI units, radians; ``T_ab`` is the pose
of frame b in frame a.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError, check_array, check_transform
from kinchain.kinematics.chain import Chain
from kinchain.kinematics.ik import TOL_POSITION, TOL_ROTATION, IKResult, solve_ik

__all__ = ["Compensation", "as_chain", "compensate", "deflecting_table", "robot_frame_table"]


@dataclass(frozen=True, eq=False)
class Compensation:
    """Corrected commands for a batch of shape ``batch``.

    Attributes
    ----------
    q : ndarray (*batch, dof)
        Joint coordinates for the calibrated robot (rad, m).
    target : ndarray (*batch, 4, 4) or (*batch, 3)
        The poses aimed at (the nominal model's pose of each command, or the given poses or
        positions).
    success : ndarray of bool (*batch,)
    position_error, rotation_error : ndarray (*batch,)
        Residual ``|p_target - p_cal(q)|`` (m) and the angle between the orientations (rad).
    ik : IKResult
    """

    q: FloatArray
    target: FloatArray
    success: np.ndarray
    position_error: FloatArray
    rotation_error: FloatArray
    ik: IKResult


def as_chain(robot: Any, what: str = "robot") -> Chain:
    """A `Chain` from anything `kinchain.load` accepts, a calibration `KinematicModel` or a
    `CalibrationResult` (its calibrated model in the robot's frame: `CalibrationResult.robot_model`,
    the measurement frame and marker split off)."""
    from kinchain.calibration.model import KinematicModel
    from kinchain.kinematics.hayati import HayatiRobot
    from kinchain.loader import load

    if isinstance(getattr(robot, "model", None), KinematicModel):
        robot = robot.robot_model() if hasattr(robot, "robot_model") else robot.model
    if isinstance(robot, HayatiRobot):  # a calibrated table (a KinematicModel too)
        return robot.to_chain()
    try:
        return load(robot)
    except KinchainError as exc:
        raise KinchainError(f"{what}: {exc}") from None


def robot_frame_table(calibrated: Any, *, root_measured: bool = False, tip_measured: bool = False) -> Any:
    """The calibrated table (`HayatiRobot`) in the robot's own frame, or None for a robot that
    is not a calibrated table (a `Chain`, URDF, built-in name: those are taken as they are).

    - a `CalibrationResult` (whose model is fitted in the measurement frame) is split against
      its nominal (`CalibrationResult.robot_model`);
    - a table that carries its measurement setup (``measurement_frame``/``marker_frame``, as
      ``kinchain calibrate -o`` writes it) is the robot's already; `root_measured` /
      `tip_measured` then put the setup's base / tool part back into the geometry (the
      measurement frame was the robot's base frame; the marker is the tool frame itself);
    - a table without them (a description written before they existed, or by hand) is taken as
      it is.
    """
    from kinchain.calibration.model import KinematicModel
    from kinchain.kinematics.hayati import HayatiRobot

    model = getattr(calibrated, "model", None)
    if isinstance(model, KinematicModel) and isinstance(getattr(calibrated, "nominal", None), KinematicModel):
        return calibrated.robot_model(root_measured=root_measured, tip_measured=tip_measured)
    table = calibrated if isinstance(calibrated, HayatiRobot) else None
    if table is None and (isinstance(calibrated, str) or hasattr(calibrated, "__fspath__")):
        import os

        from kinchain.description import DescriptionError, load_description
        from kinchain.loader import DESCRIPTION_SUFFIXES

        if os.fspath(calibrated).lower().endswith(DESCRIPTION_SUFFIXES):
            try:
                table = load_description(calibrated, as_model=True)
            except DescriptionError as exc:
                if "kind" not in str(exc):  # a PoE description is a Chain: taken as it is
                    raise
    if not isinstance(table, HayatiRobot) or not table.has_setup:
        return table
    E = np.eye(4) if table.measurement_frame is None else np.asarray(table.measurement_frame)
    mk = np.eye(4) if table.marker_frame is None else np.asarray(table.marker_frame)
    changes: dict[str, Any] = {}
    if root_measured:
        changes.update(base=E @ table.base, gravity=E[:3, :3] @ table.gravity, measurement_frame=np.eye(4))
    if tip_measured:
        changes.update(tool=table.tool @ mk, marker_frame=np.eye(4))
    return table.replace(**changes) if changes else table


def compensate(
    calibrated: Any,
    nominal: Any = None,
    commands: Any = None,
    *,
    targets: Any = None,
    tol_position: float = TOL_POSITION,
    tol_rotation: float = TOL_ROTATION,
    seeds: int = 4,
    payload: Any = None,
    **ik_options: Any,
) -> Compensation:
    """Joint values with which the `calibrated` robot reaches what the `nominal` one promises.

    Parameters
    ----------
    calibrated : Chain, KinematicModel, name or file
        The robot as it is (a calibrated description, URDF, built-in name, ...).
    nominal : Chain, KinematicModel, name or file, optional
        The model the commands were planned with (needed with `commands`).
    commands : array_like (..., dof), optional
        Joint commands; the target of each is ``nominal.fk(command)`` and the command seeds
        the solve.
    targets : array_like (..., 4, 4) or (..., 3), optional
        Target poses (or positions) instead of commands; seeded from `commands` when both are
        given, else as in `solve_ik`.
    tol_position, tol_rotation, seeds, **ik_options
        As in `kinchain.kinematics.ik.solve_ik` (m, rad).
    payload : None, float or (4,)
        The payload for a calibrated table with joint compliance or backlash (see
        `kinchain.Chain.gravity_torques`): the commands then include the deflection, so that
        ``q + c τ(q) + b tanh(τ(q)/τ₀)`` is where the links must be.

    Returns
    -------
    Compensation

    Examples
    --------
    >>> import numpy as np, kinchain
    >>> from kinchain.calibration import perturb
    >>> true, _ = perturb("ur5", seed=1)                 # the real robot, ~1 mm / 0.5° off
    >>> q_c = np.array([0.3, -1.2, 1.0, -0.5, 0.8, 0.1])
    >>> out = compensate(true, "ur5", q_c)
    >>> bool(out.success), bool(out.position_error < 1e-9)
    (True, True)
    """
    cal = as_chain(calibrated, "calibrated")
    if commands is None and targets is None:
        raise KinchainError("expected `commands` (with `nominal`) or `targets`")
    q_c = None
    if commands is not None:
        q_c = check_array(commands, "commands", (cal.dof,), dtype=np.float64)
    if targets is None:
        if nominal is None:
            raise KinchainError("expected `nominal` with `commands` (the model the commands were planned with)")
        nom = as_chain(nominal, "nominal")
        if nom.dof != cal.dof:
            raise KinchainError(
                f"expected the nominal and calibrated robots to have the same number of joint "
                f"coordinates, got {nom.dof} (nominal) and {cal.dof} (calibrated)"
            )
        assert q_c is not None
        tgt = nom.fk(q_c)
        _check_same_frame(cal, nom, q_c, tgt)
    else:
        arr = np.asarray(targets)
        tgt = check_array(targets, "targets", (3,)) if arr.shape[-1:] == (3,) and arr.shape[-2:] != (4, 4) \
            else check_transform(targets, "targets")
    q0 = q_c
    if q0 is not None and cal.coordinate_limits is not None:
        lim = cal.coordinate_limits
        out = (q0 < lim[:, 0]) | (q0 > lim[:, 1])
        if out.any():
            idx = tuple(int(i) for i in np.argwhere(out)[0])
            raise KinchainError(
                f"expected `commands` within the joint limits of {cal.name}, got {q0[idx]} "
                f"at index {idx} ({cal.coordinate_names[idx[-1]]}: {lim[idx[-1]].tolist()})"
            )
    res = solve_ik(cal, tgt, q0, tol_position=tol_position, tol_rotation=tol_rotation, seeds=seeds,
                   **ik_options)
    if q_c is not None and tgt.shape[-2:] == (4, 4):
        res = _keep_branch(cal, tgt, q_c, res)
    q_out = res.q
    table = deflecting_table(calibrated)
    if table is not None:
        q_out = _undeflect(table, res.q, payload)
    elif payload is not None:
        raise KinchainError("`payload` applies to a calibrated table with joint compliance or backlash")
    return Compensation(
        q=q_out,
        target=tgt,
        success=res.success,
        position_error=res.position_error,
        rotation_error=res.rotation_error,
        ik=res,
    )


def _keep_branch(cal: Chain, tgt: FloatArray, q_c: FloatArray, res: Any) -> Any:
    """Where the calibrated chain has a closed form (`kinchain.kinematics.ik_closed`), each
    corrected command on the command's own branch (the same shoulder, elbow and wrist roots,
    the 2π copy nearest it): a correction never flips the arm, even where the seeded solve
    would have reached another branch. Rows the branch cannot reach keep the seeded solve."""
    from dataclasses import replace

    from kinchain.kinematics.ik_closed import closed_form, ik_branch

    if closed_form(cal).kind is None:
        return res
    rb = ik_branch(cal, tgt, q_c)
    keep = np.asarray(rb.success)

    def pick(a: Any, b: Any) -> Any:
        return np.where(keep.reshape(keep.shape + (1,) * (np.ndim(a) - keep.ndim)), a, b)

    return replace(res, q=pick(rb.q, res.q), success=res.success | keep,
                   position_error=pick(rb.position_error, res.position_error),
                   rotation_error=pick(rb.rotation_error, res.rotation_error))


#: Calibrated and nominal tool positions farther apart than this (m) are not a calibration of
#: the same robot in the same frame (a calibration changes them by millimetres).
_FAR = 0.1


def _check_same_frame(cal: Chain, nom: Chain, q_c: FloatArray, tgt: FloatArray) -> None:
    """Warn when the calibrated robot's tool is far from the nominal one's at the commands: the
    two are then in different frames (or of different robots), and most targets are missed."""
    import warnings

    q = q_c.reshape(-1, cal.dof)[:64]
    gap = np.linalg.norm(cal.fk(q)[..., :3, 3] - tgt.reshape(-1, 4, 4)[:64, :3, 3], axis=-1)
    if gap.size and float(np.median(gap)) > _FAR:
        warnings.warn(
            f"the calibrated and nominal tools are {float(np.median(gap)) * 1e3:.1f} mm apart at the commands "
            "(median): not the same robot in the same frame. A calibrated description written before kinchain "
            "kept the measurement frame apart has its base in the measurement frame (write it again with "
            "`kinchain calibrate ... -o`); pair a description with the URDF chain it was calibrated on "
            "(--nominal-base/--nominal-tip)",
            UserWarning,
            stacklevel=3,
        )


def deflecting_table(robot: Any) -> Any:
    """The calibrated table with compliance or backlash that `robot` is or names, else None."""
    from kinchain.kinematics.hayati import HayatiRobot

    robot = robot.robot_model() if hasattr(robot, "robot_model") else getattr(robot, "model", robot)
    if isinstance(robot, HayatiRobot):
        return robot if robot.has_deflection else None
    if isinstance(robot, str) or hasattr(robot, "__fspath__"):
        import os

        from kinchain.description import YAML_SUFFIXES, load_description

        if os.fspath(robot).lower().endswith((".toml", *YAML_SUFFIXES)):
            try:
                table = load_description(robot, as_model=True)
            except KinchainError:
                return None
            return table if isinstance(table, HayatiRobot) and table.has_deflection else None
    return None


def _undeflect(table: Any, q_links: FloatArray, payload: Any) -> FloatArray:
    """The commands q with ``q + deflection(q) = q_links``: fixed-point iteration
    ``q ← q_links − deflection(q)``, a contraction (the deflection changes with q by c ∂τ/∂q,
    a few per cent), to 1e-13 rad."""
    q = np.array(q_links, copy=True)
    for _ in range(50):
        new = q_links - (table.effective_q(q, payload) - q)
        done = float(np.max(np.abs(new - q))) < 1e-13 if q.size else True
        q = new
        if done:
            break
    return q
