"""Residual blocks: one per measurement type, all solved by the one solver of `solver.py`.

A block turns one kind of measurement into rows of the stacked least-squares problem. Given the
model and the block's own unknowns (its *state*), `Block.evaluate` returns

- ``e`` (M,): the residuals (measured − model, m or rad),
- ``w`` (M,): the weight 1/σ of each residual,
- ``A`` (M, N + E): the rows of the calibration matrix, ``A = −∂e/∂ζ`` over the model's N
  parameters (``KinematicModel.param_names``) followed by the block's E extra unknowns,
- ``group`` (M,): the observation unit each row belongs to (a pose, a marker row, a pair, a
  contact): robust losses reweight units, outliers are units, held-out splits and
  cross-validation folds take units,
- per unit, the position error norm (m) and, for full poses, the rotation error (rad): the
  numbers that `ErrorStats` and the reports give.

The types (see `kinchain.calibration.observations` for the geometry of each):

==============  ===========================================  ======================================
block           residual                                      extra unknowns
==============  ===========================================  ======================================
`PoseBlock`     ``[log(R_m R(q)ᵀ); p_m − p(q)]`` or ``p_m − p``  none
`PointBlock`    ``P_ik − T_sb(q_i) [u_k; 1]`` per seen marker   ``marker<k>.x/y/z`` (k ≥ 2)
`DistanceBlock` ``s d − ‖p(q_a) − p(q_b)‖``                     ``distance.scale`` if unknown
`PlaneBlock`    ``c_j − n_jᵀ p(q)``                             ``plane<ID>.a/b/c`` (unknown planes)
`FixedBlock`    ``P_g − p(q)``                                  ``point<G>.x/y/z``
==============  ===========================================  ======================================

The model columns are the screw motion of each parameter evaluated at the tool point concerned
(`kinchain.calibration.regressor`), the extra columns are direct; every block is checked
against finite differences in the tests. A new measurement type is a new block.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError
from kinchain.calibration.identifiability import whitening
from kinchain.calibration.measurements import Measurements
from kinchain.calibration.model import KinematicModel
from kinchain.calibration.observations import (
    DistanceRows,
    FixedPointRows,
    Observations,
    PlaneRows,
    PointRows,
)
from kinchain.calibration.regressor import _columns, _columns_of, _matrix_of, pose_error
from kinchain.lie.so3 import _exp as _so3_exp

__all__ = [
    "Block",
    "BlockEval",
    "DistanceBlock",
    "FixedBlock",
    "PlaneBlock",
    "PointBlock",
    "PoseBlock",
    "blocks_of",
    "data_of",
    "data_rows",
    "data_subset",
    "joint_parameters",
    "tool_points",
]

DEFAULT_SIGMA_POS = 1e-4
DEFAULT_SIGMA_ROT = 1e-4


def tool_points(model: KinematicModel, q: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Points ``T_sb(q) [u; 1]`` (m, 3), their calibration matrix ``∂p/∂ζ`` (m, 3, N) and the
    tool rotations (m, 3, 3); u is (m, 3) or (3,) in the tool frame."""
    return _points_of(_columns(model, q), u)


def _points_of(cols: tuple[FloatArray, FloatArray, FloatArray, FloatArray], u: FloatArray,
               rows: Any = slice(None)) -> tuple[FloatArray, FloatArray, FloatArray]:
    """`tool_points` of the configurations `rows` from the parameter screws `cols` of
    `kinchain.calibration.regressor._columns` (computed once for every marker of a row)."""
    U, C, rot, Tb = (x[rows] if k != 2 else x for k, x in enumerate(cols))
    R, pb = Tb[:, :3, :3], Tb[:, :3, 3]
    u = np.broadcast_to(np.asarray(u, dtype=float), (pb.shape[0], 3))
    p = np.einsum("mij,mj->mi", R, u) + pb
    vel = np.where(rot[None, :, None], np.cross(U, p[:, None, :] - C), U)
    return p, np.swapaxes(vel, 1, 2), R


@dataclass(frozen=True, eq=False)
class BlockEval:
    """What a block gives at one model and state (see the module docstring)."""

    e: FloatArray
    w: FloatArray
    A: FloatArray | None
    group: Any
    pos: FloatArray
    rot: FloatArray | None = None
    #: (configuration of each row (M,), −∂e/∂ζ of the model through that configuration (M, N)):
    #: one slot per configuration a row uses (two for distances), for the joint terms' columns
    #: (`kinchain.calibration.joints`); None: the configuration of a row is its unit, through A
    slots: list[tuple[Any, FloatArray]] | None = None


class Block:
    """One measurement type's residual (see the module docstring). Subclasses set `kind`."""

    kind = ""
    #: residual components per unit where that is fixed (6 poses, 3 points); 0 where it varies
    r = 3
    source = "<memory>"
    #: Whether the block measures a length against a known scale (a tool position in a
    #: frame, a known distance, known planes without a common point). Where no block does,
    #: the arm's size is unobservable: scaling every length (and the blocks' unknown points
    #: and offsets) scales the residuals with it, and a noisy fit shrinks the arm without end.
    length_reference = True

    def extra_names(self) -> list[str]:
        return []

    def initial_state(self, model: KinematicModel) -> Any:
        """The block's unknowns at the start, from the (registered) model in closed form."""
        return None

    def updated(self, state: Any, delta: FloatArray) -> Any:
        """The state moved by `delta` (E,) along its extra parameters."""
        return state

    def describe(self, state: Any) -> dict[str, Any]:
        """The estimated unknowns for reports (JSON-ready)."""
        return {}

    def extra_values(self, state: Any) -> FloatArray:
        """A value per extra parameter for the parameter table (NaN where it is a tangent step)."""
        return np.zeros(0)

    def evaluate(self, model: KinematicModel, state: Any, jacobian: bool = True, dq: Any = None) -> BlockEval:
        """Residuals at `model` and `state`, the configurations moved by `dq` (the joint terms'
        deflections, one row per configuration of `configurations()`; None: none)."""
        raise NotImplementedError

    @property
    def n_units(self) -> int:
        raise NotImplementedError

    @property
    def lines(self) -> FloatArray:
        """The source line (or row number) of each unit."""
        raise NotImplementedError

    def configurations(self) -> FloatArray:
        """Every joint configuration the block uses (for the frozen-joint check, predictions)."""
        raise NotImplementedError

    def subset(self, idx: Any) -> Block:
        """The block of units `idx` (indices)."""
        raise NotImplementedError

    def tool_measurements(self, min_rows: int = 1) -> Measurements | None:
        """What of this block measures the tool's own position (the registration and the unit
        checks use it): the poses, or marker 1 of marker rows; None for the other types."""
        return None

    def payload(self) -> FloatArray | None:
        """The payload mass (kg) of each configuration, where the rows give one (a ``payload``
        column), for the gravity torques of the joint terms; None: the calibration's own."""
        return None

    def torque(self) -> FloatArray | None:
        """Measured joint torques (m, n) of the configurations, where the rows give them
        (``tau_<joint>`` columns): the joint terms use them in place of the gravity model."""
        return None

    def simulated(
        self, model: KinematicModel, state: Any, rng: np.random.Generator, sigma_pos: float = 0.0,
        sigma_rot: float = 0.0, dq: Any = None,
    ) -> tuple[Block, Any]:
        """This block's data as `model` (with the block's unknowns `state`, e.g. the true marker
        offsets) measures it, with Gaussian noise of σ `sigma_pos` (m) on every measured length
        and `sigma_rot` (rad) on every rotation vector; the configurations moved by `dq` as in
        `evaluate`. The σ's the rows state are kept. Returns the new block and, per unit,
        whether its data could be made (a contact reached). `kinchain.calibration.simulate`
        runs this over the blocks of any data."""
        raise NotImplementedError


class _RowsBlock(Block):
    """A block over one observation type's rows (`kinchain.calibration.observations`), one
    configuration per row and one unit per row."""

    rows: Any

    @property
    def n_units(self) -> int:
        return len(self.rows.q)

    @property
    def lines(self) -> FloatArray:
        return np.asarray(self.rows.lines)

    def configurations(self) -> FloatArray:
        return self.rows.q


class PoseBlock(Block):
    """Full tool poses (r = 6) or tool positions (r = 3) of `Measurements`, one unit per pose,
    weighted by the file's σ columns or `sigma_pos`/`sigma_rot` (default 1e-4 m / rad)."""

    def __init__(self, meas: Measurements, sigma_pos: float | None = None, sigma_rot: float | None = None):
        self.meas = meas
        self.kind = "pose" if meas.r == 6 else "position"
        self.r = meas.r
        self.source = meas.source
        self.sigma_pos, self.sigma_rot = sigma_pos, sigma_rot
        l = meas.n_poses
        self.sp = meas.sigma_pos if meas.sigma_pos is not None else np.full(l, sigma_pos or DEFAULT_SIGMA_POS)
        self.sr = meas.sigma_rot if meas.sigma_rot is not None else np.full(l, sigma_rot or DEFAULT_SIGMA_ROT)
        self._T = meas.poses
        self._rows: tuple[FloatArray, Any] | None = None
        self._frames: tuple[KinematicModel, FloatArray] | None = None

    def evaluate(self, model: KinematicModel, state: Any = None, jacobian: bool = True, dq: Any = None) -> BlockEval:
        m = self.meas
        q = m.q if dq is None else m.q + dq
        # The frames of every joint (the tool poses are the last): the solver evaluates a trial
        # step without Φ and, where it takes the step, the same model with Φ, from the same
        # frames (kept for the model of the last evaluation at the rows' own configurations)
        if dq is None and self._frames is not None and self._frames[0] is model:
            frames = self._frames[1]
        else:
            frames = model.fk_all(q)
            self._frames = (model, frames) if dq is None else None
        cols = _columns_of(model, frames) if jacobian else None
        T = frames[:, -1]
        e = pose_error(self._T, m.position, T, self.r)  # (l, r)
        A = None
        if cols is not None:
            Phi = _matrix_of(cols, self.r, rot_err=e[:, :3] if self.r == 6 else None)
            A = Phi.reshape(-1, Phi.shape[-1])
        w, group = self._rows_of()
        return BlockEval(
            e=e.reshape(-1),
            w=w,
            A=A,
            group=group,
            pos=np.linalg.norm(e[:, -3:], axis=1),
            rot=np.linalg.norm(e[:, :3], axis=1) if self.r == 6 else None,
        )

    def _rows_of(self) -> tuple[FloatArray, Any]:
        """The weights and units of the rows (fixed by the data: computed once, read-only)."""
        if self._rows is None:
            w = whitening(self.r, self.sp, self.sr).reshape(-1)
            group = np.repeat(np.arange(self.meas.n_poses), self.r)
            w.setflags(write=False)
            group.setflags(write=False)
            self._rows = (w, group)
        return self._rows

    @property
    def n_units(self) -> int:
        return self.meas.n_poses

    @property
    def lines(self) -> FloatArray:
        return np.asarray(self.meas.lines)

    def configurations(self) -> FloatArray:
        return self.meas.q

    def subset(self, idx: Any) -> PoseBlock:
        return PoseBlock(self.meas.subset(np.asarray(idx, dtype=int)), self.sigma_pos, self.sigma_rot)

    def simulated(
        self, model: KinematicModel, state: Any, rng: np.random.Generator, sigma_pos: float = 0.0,
        sigma_rot: float = 0.0, dq: Any = None,
    ) -> tuple[PoseBlock, FloatArray]:
        m = self.meas
        T = model.fk(m.q if dq is None else m.q + dq)
        l = m.n_poses
        # the position noise first, then the rotation's (R_meas = exp([n]) R), as drawn always
        p = T[:, :3, 3] + rng.normal(0.0, 1.0, (l, 3)) * sigma_pos
        R = _so3_exp(rng.normal(0.0, 1.0, (l, 3)) * sigma_rot) @ T[:, :3, :3]
        meas = replace(m, position=p, rotation=None if m.rotation is None else R)
        return PoseBlock(meas, self.sigma_pos, self.sigma_rot), np.ones(l, dtype=bool)

    def tool_measurements(self, min_rows: int = 1) -> Measurements | None:
        return self.meas if self.meas.n_poses >= min_rows else None

    def payload(self) -> FloatArray | None:
        return None if self.meas.payload is None else np.asarray(self.meas.payload)

    def torque(self) -> FloatArray | None:
        return None if self.meas.torque is None else np.asarray(self.meas.torque)


class PointBlock(_RowsBlock):
    """Rows that each see K tool points (markers); marker 1 is the tool origin, markers 2..K
    carry their own offsets in the tool frame (``marker<k>.x/y/z``). One unit per row."""

    kind = "points"

    def __init__(self, rows: PointRows, source: str = "<memory>"):
        self.rows = rows
        self.source = source

    def extra_names(self) -> list[str]:
        return [f"marker{k}.{c}" for k in range(2, self.rows.k + 1) for c in "xyz"]

    def initial_state(self, model: KinematicModel) -> dict[int, FloatArray]:
        pr = self.rows
        st: dict[int, FloatArray] = {}
        for k in range(1, pr.k):
            rows = np.flatnonzero(pr.seen[:, k])
            if rows.size == 0:
                raise KinchainError(f"{self.source}: marker {k + 1} is not seen in any row")
            T = model.fk(pr.q[rows])
            # u_k = Rᵀ (P − p): the least-squares marker point in the tool frame at this model.
            st[k + 1] = np.mean(np.einsum("mji,mj->mi", T[:, :3, :3], pr.points[rows, k] - T[:, :3, 3]), axis=0)
        return st

    def updated(self, state: dict[int, FloatArray], delta: FloatArray) -> dict[int, FloatArray]:
        return {k: u + delta[3 * (k - 2) : 3 * (k - 1)] for k, u in state.items()}

    def describe(self, state: dict[int, FloatArray]) -> dict[str, Any]:
        return {f"marker{k}": [float(x) for x in u] for k, u in state.items()}

    def extra_values(self, state: dict[int, FloatArray]) -> FloatArray:
        return np.concatenate([state[k] for k in sorted(state)]) if state else np.zeros(0)

    def evaluate(
        self, model: KinematicModel, state: dict[int, FloatArray], jacobian: bool = True, dq: Any = None
    ) -> BlockEval:
        pr = self.rows
        qa = pr.q if dq is None else pr.q + dq
        N = len(model.param_names())
        E = 3 * (pr.k - 1)
        es, As, ws, gs = [], [], [], []
        sq = np.zeros(len(pr.q))
        cols = _columns(model, qa) if jacobian else None
        T = None if jacobian else model.fk(qa)
        for k in range(pr.k):
            rows = np.flatnonzero(pr.seen[:, k])
            if rows.size == 0:
                continue
            u = np.zeros(3) if k == 0 else state[k + 1]
            if cols is not None:
                p, Phi, R = _points_of(cols, u, rows)
            else:
                assert T is not None
                p = T[rows, :3, :3] @ u + T[rows, :3, 3]
            e = pr.points[rows, k] - p
            es.append(e.reshape(-1))
            ws.append(np.repeat(1.0 / pr.sigma[rows, k], 3))
            gs.append(np.repeat(rows, 3))
            sq[rows] += np.sum(e * e, axis=1)
            if jacobian:
                A = np.zeros((rows.size, 3, N + E))
                A[:, :, :N] = Phi
                if k > 0:
                    A[:, :, N + 3 * (k - 1) : N + 3 * k] = R
                As.append(A.reshape(-1, N + E))
        n_seen = pr.seen.sum(axis=1)
        return BlockEval(
            e=np.concatenate(es),
            w=np.concatenate(ws),
            A=np.concatenate(As) if jacobian else None,
            group=np.concatenate(gs),
            # the RMS over the row's markers: one number per row, as for a pose
            pos=np.sqrt(sq / np.maximum(n_seen, 1)),
        )

    def marker_errors(self, model: KinematicModel, state: dict[int, FloatArray], dq: Any = None) -> FloatArray:
        """The error norm (m) of every seen marker of every row (the cross-validation score)."""
        T = model.fk(self.rows.q if dq is None else self.rows.q + dq)
        out = []
        for k in range(self.rows.k):
            seen = self.rows.seen[:, k]
            u = np.zeros(3) if k == 0 else state[k + 1]
            p = T[seen, :3, :3] @ u + T[seen, :3, 3]
            out.append(np.linalg.norm(self.rows.points[seen, k] - p, axis=1))
        return np.concatenate(out)


    def subset(self, idx: Any) -> PointBlock:
        return PointBlock(_rows_subset(self.rows, idx), self.source)

    def simulated(
        self, model: KinematicModel, state: dict[int, FloatArray], rng: np.random.Generator,
        sigma_pos: float = 0.0, sigma_rot: float = 0.0, dq: Any = None,
    ) -> tuple[PointBlock, FloatArray]:
        pr = self.rows
        T = model.fk(pr.q if dq is None else pr.q + dq)
        U = np.array([np.zeros(3) if k == 0 else state[k + 1] for k in range(pr.k)])
        P = np.einsum("lij,kj->lki", T[:, :3, :3], U) + T[:, None, :3, 3]
        P = P + rng.normal(0.0, 1.0, P.shape) * sigma_pos
        P[~pr.seen] = np.nan  # a marker the template does not see stays unseen
        return PointBlock(replace(pr, points=P), self.source), np.ones(len(pr.q), dtype=bool)

    def payload(self) -> FloatArray | None:
        return None if self.rows.payload is None else np.asarray(self.rows.payload)

    def tool_measurements(self, min_rows: int = 1) -> Measurements | None:
        rows = np.flatnonzero(self.rows.seen[:, 0])
        if rows.size < min_rows:
            return None
        return Measurements(q=self.rows.q[rows], position=self.rows.points[rows, 0], source=self.source)


class DistanceBlock(Block):
    """Measured distances between the tool points of two configurations (a ballbar), with an
    unknown scale ``distance.scale`` where the bar's length is not known. One unit per pair."""

    kind = "distances"
    r = 1

    def __init__(self, rows: DistanceRows, source: str = "<memory>"):
        self.rows = rows
        self.source = source
        self.length_reference = not rows.unknown_scale

    def extra_names(self) -> list[str]:
        return ["distance.scale"] if self.rows.unknown_scale else []

    def initial_state(self, model: KinematicModel) -> float:
        return 1.0

    def updated(self, state: float, delta: FloatArray) -> float:
        return state + float(delta[0]) if self.rows.unknown_scale else state

    def describe(self, state: float) -> dict[str, Any]:
        return {"distance.scale": float(state)} if self.rows.unknown_scale else {}

    def extra_values(self, state: float) -> FloatArray:
        return np.array([state]) if self.rows.unknown_scale else np.zeros(0)

    def evaluate(self, model: KinematicModel, state: float, jacobian: bool = True, dq: Any = None) -> BlockEval:
        dr = self.rows
        m = len(dr.distance)
        qa, qb = (dr.q_a, dr.q_b) if dq is None else (dr.q_a + dq[:m], dr.q_b + dq[m:])
        pa, Pa, _ = tool_points(model, qa, np.zeros(3))
        pb, Pb, _ = tool_points(model, qb, np.zeros(3))
        delta = pa - pb
        L = np.linalg.norm(delta, axis=1)
        e = state * dr.distance - L
        A = None
        slots = None
        if jacobian:
            n = delta / np.where(L > 0, L, 1.0)[:, None]
            A = np.zeros((len(L), len(model.param_names()) + len(self.extra_names())))
            Aa, Ab = np.einsum("mi,min->mn", n, Pa), np.einsum("mi,min->mn", n, Pb)
            A[:, : Pa.shape[2]] = Aa - Ab
            if dr.unknown_scale:
                A[:, -1] = -dr.distance
            slots = [(np.arange(m), Aa), (m + np.arange(m), -Ab)]
        return BlockEval(e=e, w=1.0 / dr.sigma, A=A, group=np.arange(len(L)), pos=np.abs(e), slots=slots)

    @property
    def n_units(self) -> int:
        return len(self.rows.distance)

    @property
    def lines(self) -> FloatArray:
        return np.asarray(self.rows.lines)

    def configurations(self) -> FloatArray:
        return np.concatenate([self.rows.q_a, self.rows.q_b])

    def subset(self, idx: Any) -> DistanceBlock:
        return DistanceBlock(_rows_subset(self.rows, idx), self.source)

    def simulated(
        self, model: KinematicModel, state: float, rng: np.random.Generator, sigma_pos: float = 0.0,
        sigma_rot: float = 0.0, dq: Any = None,
    ) -> tuple[DistanceBlock, FloatArray]:
        dr = self.rows
        m = len(dr.distance)
        qa, qb = (dr.q_a, dr.q_b) if dq is None else (dr.q_a + dq[:m], dr.q_b + dq[m:])
        L = np.linalg.norm(model.fk(qa)[:, :3, 3] - model.fk(qb)[:, :3, 3], axis=1)
        # e = s d − L: the bar of scale s reads d = (L + ε) / s
        d = (L + rng.normal(0.0, 1.0, L.shape) * sigma_pos) / float(state)
        return DistanceBlock(replace(dr, distance=d), self.source), np.ones(m, dtype=bool)


def joint_parameters(model: KinematicModel) -> list[int]:
    """Indices (in `param_names`) of the parameters that move like the joints: θ of a revolute
    joint, d of a prismatic one (their columns of A are the joint's tool velocity)."""
    names = model.param_names()
    return [
        names.index(f"theta{i + 1}" if t == "revolute" else f"d{i + 1}") for i, t in enumerate(model.joint_types)
    ]


class _ContactBlock(_RowsBlock):
    """Rows whose configuration is what is measured: the robot is moved until its tool point
    touches (a plane, a socket), so the data of a row is its joint values."""

    def __init__(self, rows: Any, source: str = "<memory>") -> None:
        self.rows = rows
        self.source = source

    def with_configurations(self, q: FloatArray) -> _ContactBlock:
        return type(self)(replace(self.rows, q=q), self.source)

    def simulated(
        self, model: KinematicModel, state: Any, rng: np.random.Generator, sigma_pos: float = 0.0,
        sigma_rot: float = 0.0, dq: Any = None, iters: int = 100,
    ) -> tuple[Block, Any]:
        """Each row's configuration moved (damped least squares on the joints, from the rows'
        own as the start) until its residual is the drawn noise: a contact measured with error
        ε ~ N(0, sigma_pos²) per residual. `dq`: None (the model's own joint terms, at every
        step) or fixed deflections."""
        cols = joint_parameters(model)
        r = self.r
        blk: _ContactBlock = self
        ev = blk.evaluate(model, state, jacobian=False)
        eps = (rng.normal(0.0, 1.0, ev.e.shape) * sigma_pos).reshape(-1, r)
        res = np.full(len(eps), np.inf)
        for _ in range(iters):
            q = blk.rows.q
            d = model.effective_q(q, self.payload(), self.torque()) - q if dq is None else dq
            ev = blk.evaluate(model, state, jacobian=True, dq=d)
            assert ev.A is not None
            # e(q + δ) ≈ e − J δ with J = A's joint columns (A = −∂e/∂ζ, θ_i moves as q_i)
            rr = ev.e.reshape(-1, r) - eps
            res = np.linalg.norm(rr, axis=1)
            if np.all(res < 1e-13):
                break
            J = ev.A[:, cols].reshape(-1, r, len(cols))
            JJt = J @ np.swapaxes(J, 1, 2) + 1e-9 * np.eye(r)
            step = np.einsum("mni,mi->mn", np.swapaxes(J, 1, 2), np.linalg.solve(JJt, rr[..., None])[..., 0])
            blk = blk.with_configurations(q + step)
        # revolute joints back into [-π, π) (the same pose; the solve may have wound them up)
        rev = np.array([t == "revolute" for t in model.joint_types])
        q = blk.rows.q
        blk = blk.with_configurations(np.where(rev, (q + np.pi) % (2 * np.pi) - np.pi, q))
        return blk, res < 1e-10


_Planes = dict[str, tuple[FloatArray, float]]


def _tangent(n: FloatArray) -> tuple[FloatArray, FloatArray]:
    a = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    t1 = np.cross(n, a)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n, t1)


class PlaneBlock(_ContactBlock):
    """Tool points on planes ``nᵀ p = c``: known planes as given, unknown ones with three
    unknowns each (``plane<ID>.a``/``.b`` tilt the unit normal in its tangent plane, ``.c`` is
    the offset). One unit per contact."""

    kind = "planes"
    r = 1

    def __init__(self, rows: PlaneRows, source: str = "<memory>"):
        self.rows = rows
        self.source = source
        self.unknown = [pid for pid in rows.ids if pid not in rows.known]
        # a scaling about a point common to every known plane leaves them all in place
        known = [rows.known[pid] for pid in rows.ids if pid in rows.known]
        self.length_reference = False
        if known:
            Nk = np.array([n for n, _ in known])
            ck = np.array([c for _, c in known])
            p0 = np.linalg.lstsq(Nk, ck, rcond=None)[0]
            self.length_reference = bool(np.abs(Nk @ p0 - ck).max() > 1e-9)

    def extra_names(self) -> list[str]:
        return [f"plane{pid}.{c}" for pid in self.unknown for c in "abc"]

    def initial_state(self, model: KinematicModel) -> _Planes:
        pl = self.rows
        st = {}
        for pid in self.unknown:
            on = [i for i, x in enumerate(pl.plane) if x == pid]
            if len(on) < 3:
                raise KinchainError(
                    f"{self.source}: plane {pid!r}: an unknown plane needs at least 3 contacts, got {len(on)}"
                )
            p = model.fk(pl.q[on])[:, :3, 3]
            cen = p.mean(axis=0)
            nrm = np.linalg.svd(p - cen)[2][-1]
            nrm = nrm if nrm[np.argmax(np.abs(nrm))] > 0 else -nrm
            st[pid] = (nrm, float(nrm @ cen))
        return st

    def updated(self, state: _Planes, delta: FloatArray) -> _Planes:
        out = {}
        for k, pid in enumerate(self.unknown):
            nrm, c = state[pid]
            t1, t2 = _tangent(nrm)
            n2 = nrm + delta[3 * k] * t1 + delta[3 * k + 1] * t2
            out[pid] = (n2 / np.linalg.norm(n2), c + float(delta[3 * k + 2]))
        return out

    def describe(self, state: _Planes) -> dict[str, Any]:
        return {f"plane{pid}": {"normal": [float(x) for x in n], "offset": float(c)} for pid, (n, c) in state.items()}

    def extra_values(self, state: _Planes) -> FloatArray:
        if not self.unknown:
            return np.zeros(0)
        return np.concatenate([[np.nan, np.nan, state[pid][1]] for pid in self.unknown])

    def plane(self, state: _Planes, pid: str) -> tuple[FloatArray, float]:
        known = self.rows.known
        if pid in known:
            n, c = known[pid]
            return np.asarray(n, dtype=float), float(c)
        if pid not in state:
            raise KinchainError(f"{self.source}: plane {pid!r} was not estimated by the fit")
        return state[pid]

    def evaluate(self, model: KinematicModel, state: _Planes, jacobian: bool = True, dq: Any = None) -> BlockEval:
        pl = self.rows
        p, Phi, _ = tool_points(model, pl.q if dq is None else pl.q + dq, np.zeros(3))
        N = Phi.shape[2]
        nc = [self.plane(state, pid) for pid in pl.plane]
        nrm = np.array([n for n, _ in nc])
        e = np.array([c for _, c in nc]) - np.einsum("mi,mi->m", nrm, p)
        A = None
        if jacobian:
            A = np.zeros((len(p), N + 3 * len(self.unknown)))
            A[:, :N] = np.einsum("mi,min->mn", nrm, Phi)
            col = {pid: N + 3 * k for k, pid in enumerate(self.unknown)}
            for i, pid in enumerate(pl.plane):
                if pid in col:
                    t1, t2 = _tangent(nrm[i])
                    A[i, col[pid] : col[pid] + 3] = [t1 @ p[i], t2 @ p[i], -1.0]
        return BlockEval(e=e, w=1.0 / pl.sigma, A=A, group=np.arange(len(p)), pos=np.abs(e))


    def subset(self, idx: Any) -> PlaneBlock:
        return PlaneBlock(_rows_subset(self.rows, idx), self.source)


class FixedBlock(_ContactBlock):
    """Tool points that coincide, within each group g, with one point ``P_g``: unknown ones
    with three unknowns each (``point<G>.x/y/z``: a ball in a socket), known ones (measured in
    the measurement frame) as given. One unit per row."""

    kind = "fixed"

    def __init__(self, rows: FixedPointRows, source: str = "<memory>"):
        self.rows = rows
        self.source = source
        self.ids = [g for g in rows.ids if g not in rows.known]
        # two known points apart fix the scale; otherwise the points scale with the arm
        P = np.array([rows.known[g] for g in rows.ids if g in rows.known]).reshape(-1, 3)
        self.length_reference = bool(len(P) >= 2 and np.ptp(P, axis=0).max() > 1e-6)

    def extra_names(self) -> list[str]:
        return [f"point{g}.{c}" for g in self.ids for c in "xyz"]

    def initial_state(self, model: KinematicModel) -> dict[str, FloatArray]:
        fx = self.rows
        return {
            g: model.fk(fx.q[[i for i, x in enumerate(fx.group) if x == g]])[:, :3, 3].mean(axis=0) for g in self.ids
        }

    def updated(self, state: dict[str, FloatArray], delta: FloatArray) -> dict[str, FloatArray]:
        return {g: state[g] + delta[3 * k : 3 * k + 3] for k, g in enumerate(self.ids)}

    def describe(self, state: dict[str, FloatArray]) -> dict[str, Any]:
        return {f"point{g}": [float(x) for x in P] for g, P in state.items()}

    def extra_values(self, state: dict[str, FloatArray]) -> FloatArray:
        return np.concatenate([state[g] for g in self.ids]) if self.ids else np.zeros(0)

    def point(self, state: dict[str, FloatArray], g: str) -> FloatArray:
        if g in self.rows.known:
            return np.asarray(self.rows.known[g])
        if g not in state:
            raise KinchainError(f"{self.source}: fixed point {g!r} was not estimated by the fit")
        return state[g]

    def evaluate(
        self, model: KinematicModel, state: dict[str, FloatArray], jacobian: bool = True, dq: Any = None
    ) -> BlockEval:
        fx = self.rows
        p, Phi, _ = tool_points(model, fx.q if dq is None else fx.q + dq, np.zeros(3))
        e = np.stack([self.point(state, g) for g in fx.group]) - p
        A = None
        if jacobian:
            N = Phi.shape[2]
            A = np.zeros((len(p), 3, N + 3 * len(self.ids)))
            A[:, :, :N] = Phi
            col = {g: N + 3 * k for k, g in enumerate(self.ids)}
            for i, g in enumerate(fx.group):
                if g in col:
                    A[i, :, col[g] : col[g] + 3] = -np.eye(3)
            A = A.reshape(-1, A.shape[-1])
        return BlockEval(
            e=e.reshape(-1), w=np.repeat(1.0 / fx.sigma, 3), A=A, group=np.repeat(np.arange(len(p)), 3),
            pos=np.linalg.norm(e, axis=1),
        )

    def tool_measurements(self, min_rows: int = 1) -> Measurements | None:
        """The contacts of known points: the tool point measured there (for the registration,
        which needs three known points not on a line)."""
        known = self.rows.known
        on = [i for i, g in enumerate(self.rows.group) if g in known]
        P = np.array([known[g] for g in known])
        if len(on) < min_rows or len(P) < 3 or np.linalg.matrix_rank(P - P.mean(axis=0), tol=1e-6) < 2:
            return None
        return Measurements(q=self.rows.q[on], position=np.array([known[self.rows.group[i]] for i in on]),
                            lines=self.rows.lines[on], source=self.source)

    def subset(self, idx: Any) -> FixedBlock:
        sub = FixedBlock(_rows_subset(self.rows, idx), self.source)
        sub.ids = self.ids  # the held-out rows use the points the fit estimated
        return sub


def _rows_subset(part: Any, idx: Any) -> Any:
    """The rows `idx` of one observation type."""
    idx = np.asarray(idx, dtype=int)
    if isinstance(part, PointRows):
        return replace(part, q=part.q[idx], points=part.points[idx], sigma=part.sigma[idx], lines=part.lines[idx],
                       payload=None if part.payload is None else part.payload[idx])
    if isinstance(part, DistanceRows):
        return replace(part, q_a=part.q_a[idx], q_b=part.q_b[idx], distance=part.distance[idx],
                       sigma=part.sigma[idx], lines=part.lines[idx])
    if isinstance(part, PlaneRows):
        return replace(part, q=part.q[idx], plane=tuple(part.plane[i] for i in idx), sigma=part.sigma[idx],
                       lines=part.lines[idx])
    return replace(part, q=part.q[idx], group=tuple(part.group[i] for i in idx), sigma=part.sigma[idx],
                   lines=part.lines[idx])


_BLOCK_OF = {"points": PointBlock, "distances": DistanceBlock, "planes": PlaneBlock, "fixed": FixedBlock}


def blocks_of(data: Any, sigma_pos: float | None = None, sigma_rot: float | None = None) -> list[Block]:
    """The residual blocks of `data`: `Measurements` (one pose block), `Observations` (a block
    per type) or a list of blocks."""
    if isinstance(data, Measurements):
        return [PoseBlock(data, sigma_pos, sigma_rot)]
    if isinstance(data, Observations):
        return [_BLOCK_OF[k](getattr(data, k), data.source) for k in data.kinds]
    if isinstance(data, (list, tuple)) and data and all(isinstance(b, Block) for b in data):
        return list(data)
    raise KinchainError(
        f"expected measurements as Measurements, Observations or a list of blocks, got {type(data).__name__}"
    )


def data_of(blocks: list[Block], like: Any = None) -> Any:
    """The data of `blocks` again: `Measurements` of one pose block, else `Observations` (with
    the source and reading details of `like`, where given)."""
    if len(blocks) == 1 and isinstance(blocks[0], PoseBlock):
        return blocks[0].meas
    kinds = {k: b for b in blocks for k, cls in _BLOCK_OF.items() if type(b) is cls}
    if len(kinds) != len(blocks):
        raise KinchainError("expected one pose block, or observation blocks of different types")
    rows: dict[str, Any] = {k: b.rows for k, b in kinds.items()}  # type: ignore[attr-defined]
    if isinstance(like, Observations):
        return Observations(**rows, source=like.source, unused_columns=like.unused_columns, units=like.units,
                            separator=like.separator)
    return Observations(**rows)


def data_rows(data: Any) -> int:
    """The number of rows (units) of `Measurements` or `Observations` for held-out splits."""
    if isinstance(data, Measurements):
        return data.n_poses
    return int(data.n_rows)


def data_subset(data: Any, idx: Any) -> Any:
    """Rows `idx` of `data`, counted over its types in the order of `Observations.kinds`."""
    idx = np.asarray(idx, dtype=int)
    if isinstance(data, Measurements):
        return data.subset(idx)
    parts: dict[str, Any] = {}
    start = 0
    for k in data.kinds:
        part = getattr(data, k)
        n = len(part.distance) if isinstance(part, DistanceRows) else len(part.q)
        mine = idx[(idx >= start) & (idx < start + n)] - start
        if mine.size:
            parts[k] = _rows_subset(part, mine)
        start += n
    if not parts:
        raise KinchainError(f"{data.source}: no rows selected")
    return Observations(**parts, source=data.source, unused_columns=data.unused_columns, units=data.units,
                        separator=data.separator)
