"""MuJoCo as the oracle for kinchain's MJCF reader.

`compare` sets MuJoCo's ``qpos`` from a kinchain chain's coordinates (every chain joint's value
θ is its ``qpos``; joints off the chain stay at ``qpos0``), runs ``mujoco.mj_kinematics`` and
returns the largest difference between kinchain's pose of every body and site frame of the chain
and MuJoCo's ``xpos``/``xmat`` (``site_xpos``/``site_xmat``), both in the chain's base frame.
"""

from __future__ import annotations

import functools
import os
from typing import Any

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

#: MuJoCo's warnings (e.g. a near-singular inertia of the random test models, which does not
#: matter to kinematics). Without a handler MuJoCo appends them to MUJOCO_LOG.TXT in the
#: current folder, which would litter the work tree.
MUJOCO_WARNINGS: list[str] = []
mujoco.set_mju_user_warning(MUJOCO_WARNINGS.append)


def mj_model(src: Any) -> Any:
    if isinstance(src, str) and src.lstrip().startswith("<"):
        return mujoco.MjModel.from_xml_string(src)
    return _from_path(str(src), os.stat(src).st_mtime_ns)


@functools.lru_cache(maxsize=4)
def _from_path(path: str, mtime_ns: int) -> Any:
    # compiling a model with meshes takes a while: once per file (and version of it; the
    # included files of the tests that rewrite them are written before the main file is read)
    return mujoco.MjModel.from_xml_path(path)


def random_q(chain: Any, rng: np.random.Generator, n: int) -> np.ndarray:
    lo = np.full(chain.dof, -np.pi)
    hi = np.full(chain.dof, np.pi)
    if chain.limits is not None:
        lim = chain.limits[list(chain.coordinate_joints)] if chain.coordinate_joints else chain.limits
        if chain.coupling is None:
            lim = chain.limits
        lo = np.where(np.isfinite(lim[:, 0]), lim[:, 0], lo)
        hi = np.where(np.isfinite(lim[:, 1]), lim[:, 1], hi)
    return rng.uniform(lo, hi, size=(n, chain.dof))


def mj_poses(m: Any, d: Any, name: str, model: Any) -> np.ndarray:
    """MuJoCo's world pose of body or site `name` (kinchain's link name)."""
    T = np.eye(4)
    site = {v: k for k, v in model.sites.items()}.get(name)
    if name == "world":
        return T
    if site is not None and name not in model.bodies:
        s = m.site(site).id
        T[:3, :3] = d.site_xmat[s].reshape(3, 3)
        T[:3, 3] = d.site_xpos[s]
        return T
    b = model.bodies.index(name)
    assert m.body(b).name in (name, ""), (name, m.body(b).name)
    T[:3, :3] = d.xmat[b].reshape(3, 3)
    T[:3, 3] = d.xpos[b]
    return T


def compare(src: Any, model: Any, chain: Any, n: int = 20, seed: int = 0) -> tuple[float, int]:
    """(largest pose difference, number of frames compared) over `n` random configurations."""
    m = mj_model(src)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    names = [f for f in chain.frame_names if f in model.bodies or f in model.sites.values()]
    # joint ids: kinchain's joint_kinds are in MuJoCo's joint order (unnamed joints included)
    jid = {name: k for k, name in enumerate(model.joint_kinds)}
    assert len(jid) == m.njnt
    for name, k in jid.items():
        assert m.jnt(k).name in (name, ""), (name, m.jnt(k).name)
    worst = 0.0
    for q in random_q(chain, rng, n):
        d.qpos[:] = m.qpos0
        theta = chain.joint_values(q)
        for jn, th in zip(chain.joint_names, theta, strict=True):
            d.qpos[m.jnt_qposadr[jid[jn]]] = th
        for jn, kind in model.joint_kinds.items():  # joints locked by an equality
            if kind in ("hinge", "slide") and model.robot.joint(jn).type == "fixed":
                d.qpos[m.jnt_qposadr[jid[jn]]] = model.locked[jn]
        mujoco.mj_kinematics(m, d)
        worst = max(worst, coupling_residual(m, d, chain))
        T_all = chain.fk_all(q)
        base_inv = np.linalg.inv(mj_poses(m, d, chain.frame_names[0], model))
        for f in names:
            T_mj = base_inv @ mj_poses(m, d, f, model)
            T_kc = T_all[chain.frame_names.index(f)]
            worst = max(worst, float(np.max(np.abs(T_mj - T_kc))))
    return worst, len(names)


def coupling_residual(m: Any, d: Any, chain: Any) -> float:
    """Largest violation, as MuJoCo computes it (``efc_pos`` of the equality rows after
    ``mj_forward``), of the joint equalities that the chain holds as couplings (both joints on
    the chain, the first one not a coordinate); 0 when there are none."""
    coupled = set(chain.joint_names) - set(chain.coordinate_names)
    rows = [
        k for k in range(m.neq)
        if m.eq_type[k] == mujoco.mjtEq.mjEQ_JOINT and m.eq_active0[k]
        and m.jnt(m.eq_obj1id[k]).name in coupled and m.eq_obj2id[k] >= 0
        and m.jnt(m.eq_obj2id[k]).name in chain.joint_names
    ]
    if not rows:
        return 0.0
    d.qvel[:] = 0
    mujoco.mj_forward(m, d)
    eq = (d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY) & np.isin(d.efc_id, rows)
    assert eq.sum() == len(rows)
    return float(np.max(np.abs(d.efc_pos[eq])))
