"""Batched numpy kinematics in bounded pieces (the reference path of `Chain.fk`/`jacobian`).

The numpy formulas build per-configuration intermediates (a 4x4 exponential per joint, running
products) whose total is 20-30 times the output for long batches; `over_batch` runs them over
pieces of the batch so that the peak memory is the output plus about `CHUNK_BYTES`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from kinchain._validation import FloatArray

#: Working memory per piece of the batch, in bytes (the intermediates of the numpy formulas).
CHUNK_BYTES = 32 * 1024 * 1024


def over_batch(fn: Callable[[FloatArray], FloatArray], x: FloatArray, n_joints: int) -> FloatArray:
    """``fn(x)`` for x (..., k) computed over pieces of the flattened batch.

    `fn` maps a (m, k) array to (m, ...) row by row (a batched call equals the loop, as every
    kinchain function does); `n_joints` sizes the pieces (about 40 4x4 float64 matrices per
    joint and configuration are live in the numpy formulas). A batch that fits one piece, or
    no batch at all, is passed through unchanged.
    """
    per_row = 40 * 16 * 8 * (max(int(n_joints), 1) + 1)
    step = max(1, CHUNK_BYTES // per_row)
    if x.ndim < 2 or x.size // max(x.shape[-1], 1) <= step:
        return fn(x)
    flat = x.reshape(-1, x.shape[-1])
    first = fn(flat[:step])
    out = np.empty((flat.shape[0], *first.shape[1:]), dtype=first.dtype)
    out[:step] = first
    for lo in range(step, flat.shape[0], step):
        out[lo : lo + step] = fn(flat[lo : lo + step])
    return out.reshape(*x.shape[:-1], *first.shape[1:])
