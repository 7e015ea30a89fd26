"""Static joint torques of gravity from a chain's lumped inertials (see ``docs/gravity.md``).

Convention: the generalised gravity force on joint j,

    τ_j(q) = Σ_i J_{c_i, j}(q)ᵀ (m_i g),

summed over every mass m_i that joint j carries (centre of mass c_i, linear Jacobian
``J_{c_i}`` of that point), g the gravity vector in the base frame {s}. It is the torque (N m,
revolute) or force (N, prismatic) that gravity exerts on the joint, so that a static arm needs
the motor torque ``-τ``: τ is minus pinocchio's ``computeGeneralizedGravity`` and minus
MuJoCo's ``qfrc_bias`` at zero velocity.

How it is computed. The masses of frames that move with the same joints are one rigid body;
their total mass m_s and centre of mass ``c_s`` (at θ = 0, in {s}) move with the product of
exponentials of the first s joints, so a chain whose frames are those centres gives every
``c_s(θ)`` from one `Chain.fk_all`. A point force F at c is the wrench ``W = [c × F; F]`` in
{s}, and the power of a spatial twist ``V = [ω; v]`` against it is ``Vᵀ W``; column i of the
space Jacobian is joint i's twist per unit rate, so ``τ_i = J_s,iᵀ Σ_{s > i} W_s`` (Lynch &
Park, *Modern Robotics*, 2017, sec. 5.2 and eq. 8.1's static form ``τ = Jᵀ F``). With mimic
joints, ``θ = A q + b`` gives ``τ_q = Aᵀ τ_θ`` (the same power).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from kinchain._validation import FloatArray, KinchainError, as_float_array, check_array
from kinchain.kinematics import autodiff

if TYPE_CHECKING:
    from kinchain.kinematics.chain import Chain

__all__ = ["STANDARD_GRAVITY", "body_masses", "combine_masses", "gravity_torques"]

#: The default gravity vector in the base frame (m/s²): -z, standard gravity rounded to 9.81.
STANDARD_GRAVITY = (0.0, 0.0, -9.81)

NO_INERTIALS = (
    "chain {name!r} has no inertials (masses and centres of mass), which gravity torques need: "
    "load it from a URDF with <inertial> elements or an MJCF model with <inertial> or geoms, "
    "give `mass` and `com` per joint in a PoE description file, or build it with "
    "Chain(..., inertials=...) (rows (m, cx, cy, cz) per frame)"
)


def combine_masses(masses: ArrayLike, points: ArrayLike) -> tuple[float, FloatArray]:
    """Total mass and centre of mass ``(Σ m_i, Σ m_i c_i / Σ m_i)`` of point masses.

    Parameters
    ----------
    masses : array_like, shape (k,)
        Masses (kg), non-negative, or NaN where unknown.
    points : array_like, shape (k, 3)
        Their centres of mass, all in one frame (m).

    Returns
    -------
    (float, ndarray of shape (3,))
        The total and the centre (the origin when the total is 0); NaN for both when any mass
        is NaN (an unknown part makes the whole unknown).
    """
    m = np.asarray(masses, dtype=float).reshape(-1)
    c = np.asarray(points, dtype=float).reshape(-1, 3)
    if np.isnan(m).any():
        return float("nan"), np.full(3, np.nan)
    total = float(m.sum())
    if total <= 0.0:
        return 0.0, np.zeros(3)
    return total, (m @ c) / total


def check_inertials(inertials: Any, k: int) -> FloatArray:
    """`Chain.inertials` checked: shape (k, 4), rows finite with mass >= 0, or all NaN."""
    arr = check_array(inertials, "inertials", (k, 4), finite=False, batch=False)
    nan_rows = np.isnan(arr).all(axis=1)
    bad = ~nan_rows & ~np.isfinite(arr).all(axis=1)
    if bad.any():
        f = int(np.flatnonzero(bad)[0])
        raise KinchainError(
            f"expected `inertials` rows of finite (m, cx, cy, cz) (or all NaN: unknown), got "
            f"{arr[f].tolist()} in row {f}"
        )
    neg = ~nan_rows & (arr[:, 0] < 0)
    if neg.any():
        f = int(np.flatnonzero(neg)[0])
        raise KinchainError(f"expected non-negative masses in `inertials`, got {arr[f, 0]} in row {f}")
    return arr


def _bodies(chain: Chain) -> tuple[Chain, FloatArray]:
    """(a chain whose frames are the centre of mass of each moving body and then the tool, the
    masses (n,) of those bodies); cached on the chain."""
    cached = chain._cache.get("gravity")
    if cached is not None:
        return cached
    assert chain.inertials is not None
    n = chain.n_joints
    fj = np.asarray(chain.frame_joints)
    H = chain.frame_homes
    rows = chain.inertials
    carried = fj > 0
    unknown = carried & np.isnan(rows).all(axis=1)
    if unknown.any():
        names = [chain.frame_names[f] for f in np.flatnonzero(unknown)]
        raise KinchainError(
            f"chain {chain.name!r}: the mass of frames {names} is not known (an MJCF body with "
            "mesh geoms and no <inertial>?); give those bodies an <inertial> for gravity torques"
        )
    points = np.einsum("fij,fj->fi", H[:, :3, :3], rows[:, 1:]) + H[:, :3, 3]  # centres at θ = 0 in {s}
    masses = np.zeros(n)
    homes = np.tile(np.eye(4), (n + 1, 1, 1))
    for s in range(1, n + 1):  # the body moved by joints 0 .. s-1
        sel = fj == s
        if sel.any():
            masses[s - 1], homes[s - 1, :3, 3] = combine_masses(rows[sel, 0], points[sel])
    homes[n] = chain.home
    bodies = chain._replace(  # the same joints, uncoupled (θ in), frames at the centres
        frame_homes=homes,
        frame_joints=(*range(1, n + 1), n),
        frame_names=(*(f"com{s}" for s in range(1, n + 1)), "tool"),
        limits=None,
        coupling=None,
        coupling_offset=None,
        inertials=None,
        name=f"{chain.name}:masses",
    )
    masses.setflags(write=False)
    chain._cache["gravity"] = (bodies, masses)
    return bodies, masses


def body_masses(chain: Chain) -> tuple[FloatArray, FloatArray]:
    """The mass (kg) of the body each joint moves and its centre of mass at θ = 0 in {s} (m):
    ``(masses (n,), centres (n, 3))``, over the chain's uncoupled joints (those of its screws).
    These are what `gravity_torques` sums; a DH table of the same robot carries them per frame
    (`kinchain.kinematics.HayatiRobot.inertials`)."""
    if chain.inertials is None:
        raise KinchainError(NO_INERTIALS.format(name=chain.name))
    bodies, masses = _bodies(chain)
    return np.array(masses), np.array(bodies.frame_homes[:-1, :3, 3])


def _check_payload(payload: Any, batch: tuple[int, ...]) -> tuple[FloatArray, FloatArray] | None:
    """(masses (...,), centres (..., 3) in {b}) broadcast to `batch`, or None."""
    if payload is None:
        return None
    if autodiff.is_tensor(payload):
        raise KinchainError("expected `payload` as numbers or a numpy array, got a tensor")
    p = as_float_array(payload, "payload")
    if p.ndim == 0:
        p = np.array([float(p), 0.0, 0.0, 0.0])
    elif p.shape[-1] != 4:  # one mass per configuration
        if p.shape != batch:
            raise KinchainError(
                f"expected `payload` as a mass, (mass, cx, cy, cz), rows of shape (..., 4) that "
                f"broadcast with q's batch shape {batch}, or one mass per configuration with shape "
                f"{batch}; got shape {p.shape}"
            )
        p = np.stack([p, *np.zeros((3, *p.shape))], axis=-1)
    try:
        p = np.broadcast_to(p, (*batch, 4))
    except ValueError:
        raise KinchainError(
            f"expected `payload` rows (..., 4) that broadcast with q's batch shape {batch}, got shape "
            f"{p.shape}"
        ) from None
    if not np.isfinite(p).all():
        raise KinchainError(f"expected `payload` to be finite, got {p[~np.isfinite(p).all(-1)][0].tolist()}")
    if (p[..., 0] < 0).any():
        raise KinchainError(f"expected a non-negative payload mass, got {p[..., 0][p[..., 0] < 0][0]} kg")
    return p[..., 0], p[..., 1:]


def gravity_torques(
    chain: Chain,
    q: ArrayLike,
    *,
    gravity: ArrayLike = STANDARD_GRAVITY,
    payload: ArrayLike | None = None,
) -> FloatArray:
    """Static generalised gravity forces ``τ(q)`` (..., dof) on the actuated joints.

    ``τ_j = Σ_i J_{c_i, j}ᵀ (m_i g)`` over the masses that joint j carries: the chain's
    `Chain.inertials` (links, their fixed children and the subtrees of the robot that hang off
    the chain, with those subtrees' own joints at zero) and the `payload`. It is the torque
    that gravity exerts (N m for a revolute joint, N for a prismatic one), minus the torque a
    motor must supply to hold the pose: ``τ = -pinocchio.computeGeneralizedGravity`` (and
    ``-qfrc_bias`` of MuJoCo at rest). With mimic joints q holds the actuated coordinates and
    ``τ_q = couplingᵀ τ_θ``: an actuated joint's torque includes that of the joints that
    follow it.

    Parameters
    ----------
    chain : Chain
        With `Chain.inertials` (otherwise a `KinchainError` says how to give them).
    q : array_like, shape (..., dof)
        Joint coordinates (rad, m), any leading batch dimensions.
    gravity : array_like, shape (3,)
        The gravity vector in the chain's base frame {s} (m/s²); default ``(0, 0, -9.81)``.
    payload : float or array_like, optional
        A mass (kg) at the tool frame's origin; ``(mass, cx, cy, cz)`` with its centre of mass
        in the tool frame {b} (m); rows of shape (..., 4) that broadcast with q's batch (one
        payload per configuration); or one mass per configuration, shape equal to q's batch
        shape (at the tool origin; for a batch whose last dimension is 4, give rows
        ``(m, 0, 0, 0)`` instead).

    Returns
    -------
    ndarray, shape (..., dof)
        In the order of `Chain.coordinate_names`; float64 (float32 for a float32 q).

    Examples
    --------
    >>> import numpy as np, kinchain
    >>> arm = kinchain.Chain.from_poe([[0, 1, 0, 0, 0, 0]], np.eye(4), inertials=[[2.0, 0.5, 0, 0]])
    >>> np.round(arm.gravity_torques([0.0]), 12) + 0.0    # 2 kg at 0.5 m along x, axis y
    array([9.81])
    """
    if chain.inertials is None:
        raise KinchainError(NO_INERTIALS.format(name=chain.name))
    if autodiff.is_tensor(q):
        raise KinchainError("gravity_torques takes numpy arrays (q as a tensor is not supported)")
    theta = chain.joint_values(q)
    dtype = theta.dtype
    theta = theta.astype(np.float64, copy=False)
    g = check_array(gravity, "gravity", (3,), batch=False).astype(np.float64)
    batch = theta.shape[:-1]
    pay = _check_payload(payload, batch)
    n = chain.n_joints
    if n == 0:
        return np.zeros((*batch, chain.dof), dtype=dtype)
    bodies, m = _bodies(chain)
    T = bodies.fk_all(theta)  # (..., n + 1, 4, 4): centres of the bodies, then the tool
    J = bodies.jacobian(theta)  # (..., 6, n): the joints' space twists
    # Σ_{s >= i} m_s c_s and Σ_{s >= i} m_s: what joint i carries (bodies s > i, 0-based i),
    # as one product with the upper triangle U[i, s] = m_s (s >= i)
    U = np.triu(np.broadcast_to(m, (n, n)))
    mc = U @ T[..., :n, :3, 3]
    mass = np.broadcast_to(U.sum(axis=1), (*batch, n))
    if pay is not None:
        mp, cp = pay
        point = np.einsum("...ij,...j->...i", T[..., n, :3, :3], cp) + T[..., n, :3, 3]
        mc = mc + (mp[..., None] * point)[..., None, :]
        mass = mass + mp[..., None]
    # τ_i = ω_i · ((Σ m c) × g) + (Σ m) v_i · g, with a × g = a @ [g]× (rows) for speed
    skew_g = np.array([[0.0, -g[2], g[1]], [g[2], 0.0, -g[0]], [-g[1], g[0], 0.0]])
    tau = np.einsum("...ki,...ik->...i", J[..., :3, :], mc @ skew_g) + mass * (g @ J[..., 3:, :])
    if chain.coupling is not None:
        tau = tau @ chain.coupling
    return np.asarray(tau, dtype=dtype)
