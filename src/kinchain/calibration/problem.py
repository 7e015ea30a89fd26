"""One calibration problem: the model's parameters and the residual blocks of every
measurement type (`kinchain.calibration.blocks`), stacked as the solver sees them."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError
from kinchain.calibration.blocks import Block, BlockEval
from kinchain.calibration.joints import JointTerms
from kinchain.calibration.model import KinematicModel
from kinchain.calibration.result import ErrorStats, rms

__all__ = ["Problem", "states_for"]


def _errors(stack: _Stack) -> tuple[FloatArray, FloatArray | None]:
    """The position error norms of every unit, and the rotation errors where all are poses."""
    rots = [ev.rot for ev in stack.evals]
    rot: FloatArray | None = None if any(r is None for r in rots) else np.concatenate(rots)  # type: ignore[arg-type]
    return np.concatenate([ev.pos for ev in stack.evals]), rot


class Problem:
    """The model's parameters and the residual blocks of every measurement type: the stacked
    residual, weights, calibration matrix and units that the one solver sees.

    Columns: ``model.param_names()`` (N), each block's extra unknowns, then the joint terms'
    parameters (`kinchain.calibration.joints`: compliance, backlash), whose state is the last
    entry of the states list.
    """

    def __init__(self, model: KinematicModel, blocks: list[Block], terms: JointTerms | None = None):
        self.blocks = blocks
        #: the model the problem was built on (the nominal: the masses' frames, gravity)
        self.nominal = model
        self.model_names = model.param_names()
        self.N = len(self.model_names)
        extra: list[str] = []
        self.cols: list[Any] = []
        for b in blocks:
            ex = b.extra_names()
            clash = sorted(set(ex) & set(extra))
            if clash:
                raise KinchainError(f"two measurement blocks bring the same unknowns {clash[:3]}")
            self.cols.append(np.arange(self.N + len(extra), self.N + len(extra) + len(ex)))
            extra += ex
        self.terms = terms if terms is not None and len(terms) else None
        self.term_cols = np.arange(self.N + len(extra), self.N + len(extra) + (len(self.terms) if self.terms else 0))
        self.names = self.model_names + extra + (list(self.terms.names) if self.terms else [])
        self.kinds = [b.kind for b in blocks]
        #: the columns a solve estimates (None: all): only their columns of the torques' own
        #: change are computed (`feature_jacobians`); the others are not used
        self.active: Any = None
        #: the torques' own change held fixed through a solve (`freeze`), or None: computed
        self.frozen: Any = None
        #: every σ times this (`calibrate(sigma_from_fit=True)`: the noise the residual shows)
        self.noise_scale = 1.0
        if self.terms is not None:
            # the robot's masses per frame {i} of the table, and gravity as the base frame {s}
            # of `model` (the robot's own) sees it: the torques then follow the model's geometry
            # and the measurement frame it is registered in (see `features`)
            from kinchain.calibration.joints import dh_inertials

            self.dh_rows = dh_inertials(self.terms.chain, model)
            self.g_robot = model.base[:3, :3].T @ np.asarray(self.terms.gravity, dtype=float)
            # the column of the joint's encoder offset: −∂e/∂q_j (θ_j revolute, d_j prismatic)
            self.offset_col = np.array([
                self.model_names.index(f"theta{j + 1}" if model.joint_types[j] == "revolute" else f"d{j + 1}")
                for j in self.terms.joints
            ])

    @property
    def n_units(self) -> int:
        return sum(b.n_units for b in self.blocks)

    @property
    def r(self) -> int:
        """Components per unit: 6 or 3 for one pose block, 3 otherwise (for reports)."""
        return self.blocks[0].r if len(self.blocks) == 1 and self.blocks[0].r in (3, 6) else 3

    def configurations(self) -> FloatArray:
        return np.concatenate([b.configurations() for b in self.blocks])

    def lines(self) -> FloatArray:
        return np.concatenate([b.lines for b in self.blocks])

    def initial_states(self, model: KinematicModel) -> list[Any]:
        states = [b.initial_state(model) for b in self.blocks]
        return [*states, self.terms.values.copy()] if self.terms is not None else states

    def updated(self, model: KinematicModel, states: list[Any], delta: FloatArray) -> tuple[KinematicModel, list[Any]]:
        new = model.updated(delta[: self.N])
        out = [
            b.updated(st, delta[c]) if len(c) else st for b, st, c in zip(self.blocks, states, self.cols, strict=False)
        ]
        if self.terms is not None:
            out.append(states[-1] + delta[self.term_cols])
        return new, out

    def features(self, model: KinematicModel) -> list[Any]:
        """Per block, each joint term's feature (m, K) at its configurations: the gravity torque
        τ_j (compliance) or ``tanh(τ_j/τ₀)`` (backlash), τ of the robot's masses on `model`'s own
        geometry (the fitted one, so that the calibrated table reproduces it), gravity turned
        with the model's base."""
        assert self.terms is not None
        table = model.replace(inertials=self.dh_rows, gravity=model.base[:3, :3] @ self.g_robot)
        out = []
        for b in self.blocks:
            measured = b.torque()  # measured torques (constant: no change with the geometry)
            if measured is not None:
                out.append(self.terms.features_of(measured))
                continue
            rows = b.payload()  # a payload column (kg at the tool origin), else the option's
            out.append(self.terms.features_of(
                table.gravity_torques(b.configurations(), self.terms.payload if rows is None else rows)
            ))
        return out

    def freeze(self, model: KinematicModel | None, states: list[Any] | None = None) -> None:
        """Hold ∂(feature)/∂ζ at its value at `model` for the evaluations that follow (None:
        compute it at every evaluation again). It changes by a fraction of a per cent over a
        stage of the fit, so the solver keeps it through a stage and refreshes it at the second
        look at the solution; computing it costs two torque evaluations per estimated column,
        and nothing while every term is 0 (its contribution is the term's value times it)."""
        self.frozen = None
        if model is not None and self.terms is not None:
            feats = self.features(model)
            if states is not None and not np.any(states[-1]):
                self.frozen = [np.zeros((*f.shape, self.N)) for f in feats]
            else:
                self.frozen = self.feature_jacobians(model, feats)

    def feature_jacobians(self, model: KinematicModel, feats: list[Any], h: float = 1e-6) -> list[Any]:
        """∂(feature)/∂ζ (m, K, N) per block by central differences over the model's joint
        parameters: the torques move with the geometry (an offset turns the arm against
        gravity), which the deflection's columns must see, or the fit stops short of an exact
        solution. Base and tool do not change them (gravity turns with the base)."""
        out = [np.zeros((*f.shape, self.N)) for f in feats]
        cols = range(12, self.N) if self.active is None else [j for j in self.active if 12 <= j < self.N]
        for j in cols:
            d = np.zeros(self.N)
            d[j] = h
            fp, fm = self.features(model.updated(d)), self.features(model.updated(-d))
            for b in range(len(self.blocks)):
                out[b][:, :, j] = (fp[b] - fm[b]) / (2 * h)
        return out

    def deflections(self, model: KinematicModel, states: list[Any], feats: list[Any] | None = None) -> list[Any]:
        """Per block, what the joint terms (or a calibrated model's own compliance and backlash)
        add to each configuration (None where nothing)."""
        if self.terms is None:
            if getattr(model, "has_deflection", False):
                return [model.effective_q(b.configurations(), b.payload(), b.torque()) - b.configurations()
                        for b in self.blocks]
            return [None] * len(self.blocks)
        p = np.asarray(states[-1], dtype=float)
        out = []
        for b, f in zip(self.blocks, feats if feats is not None else self.features(model), strict=True):
            dq = np.zeros_like(b.configurations())
            np.add.at(dq.T, self.terms.joints, (f * p).T)
            out.append(dq)
        return out

    def evaluate(self, model: KinematicModel, states: list[Any], jacobian: bool = True) -> _Stack:
        es, ws, As, gs, evs = [], [], [], [], []
        g0 = 0
        n_all = len(self.names)
        feats = self.features(model) if self.terms is not None else None
        dqs = self.deflections(model, states, feats)
        dfeats = None
        if jacobian and feats is not None:
            dfeats = self.frozen if self.frozen is not None else self.feature_jacobians(model, feats)
        for k_b, (b, st, c) in enumerate(zip(self.blocks, states, self.cols, strict=False)):
            ev = b.evaluate(model, st, jacobian, dqs[k_b])
            es.append(ev.e)
            ws.append(ev.w / self.noise_scale if self.noise_scale != 1.0 else ev.w)
            gs.append(ev.group + g0)
            g0 += b.n_units
            evs.append(ev)
            if jacobian:
                assert ev.A is not None
                if len(self.blocks) == 1 and n_all == ev.A.shape[1]:
                    As.append(ev.A)
                    continue
                A = np.zeros((ev.A.shape[0], n_all))
                A[:, : self.N] = ev.A[:, : self.N]
                A[:, c] = ev.A[:, self.N :]
                if self.terms is not None:
                    # a term moves joint j by feature × p: its column is the feature of the row's
                    # configuration times the joint's offset column, summed over the row's
                    # configurations (two for a distance)
                    assert feats is not None and dfeats is not None
                    f, df = feats[k_b], dfeats[k_b]
                    p = np.asarray(states[-1], dtype=float)
                    for conf, A_slot in ev.slots or [(ev.group, ev.A[:, : self.N])]:
                        A_off = A_slot[:, self.offset_col]  # −∂e/∂q_j of each term's joint
                        A[:, self.term_cols] += f[conf] * A_off
                        # and the torques' own change with the geometry: Σ_k p_k ∂f_k/∂ζ
                        A[:, : self.N] += np.einsum("mk,mkn->mn", A_off * p, df[conf])
                As.append(A)
        group = np.concatenate(gs)
        return _Stack(
            e=np.concatenate(es), w=np.concatenate(ws), A=np.concatenate(As) if jacobian else None, group=group,
            dims=np.bincount(group, minlength=g0), evals=evs,
        )

    def stats(self, stack: _Stack) -> ErrorStats:
        """`ErrorStats` over every unit (position error norms; rotations where all are poses)."""
        return ErrorStats.of(*_errors(stack))

    def rms(self, stack: _Stack) -> tuple[float, float | None]:
        """The position and rotation RMS of `stats` alone (what each solver iteration records)."""
        pos, rot = _errors(stack)
        return rms(pos), None if rot is None else rms(rot)

    def errors_by_kind(self, stack: _Stack) -> dict[str, float]:
        return {b.kind: rms(ev.pos) for b, ev in zip(self.blocks, stack.evals, strict=True)}


@dataclass(frozen=True, eq=False)
class _Stack:
    e: FloatArray
    w: FloatArray
    A: FloatArray | None
    group: Any
    dims: Any
    evals: list[BlockEval]

    def unit_norms(self) -> FloatArray:
        """‖whitened residual‖ of each unit."""
        ew = self.e * self.w
        return np.sqrt(np.bincount(self.group, weights=ew * ew, minlength=len(self.dims)))


def states_for(res: Any, blocks: list[Block]) -> list[Any]:
    """The fitted unknowns of the result `res` for `blocks` of the same types (held-out rows)."""
    by_kind = dict(zip(res.kinds, res.states, strict=False))
    out = [by_kind.get(b.kind) for b in blocks]
    if getattr(res, "joint_terms", None) is not None:
        out.append(res.joint_terms.values)
    return out
