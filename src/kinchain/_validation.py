"""Boundary checks shared by every public function.

Each check turns its argument into a float array and raises a `ValueError` whose message names
the argument, what was expected and what came, in the style of scipy's `Rotation`:
``expected `q` with shape (..., 6), got (5,)``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: Length units a user may state (a description's ``length_unit``, a table's ``--length-unit``
#: or ``col:mm``, ``fk --length-unit``) and their size in metres.
LENGTH_UNITS = {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "in": 0.0254}
#: Angle units a user may state and their size in radians.
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}

FloatArray = NDArray[np.floating[Any]]


#: Longest error message kinchain gives, in characters (the middle of a longer one is cut).
MAX_MESSAGE_CHARS = 2000

# C0 and C1 controls, DEL, and the Unicode format characters that reorder or hide text
# (bidirectional overrides and isolates, zero-width characters, line/paragraph separators)
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\u200b-\u200f\u2028-\u202e\u2060-\u2069\ufeff]")
_CONTROL_BUT_LINES = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u200b-\u200f\u2028-\u202e\u2060-\u2069\ufeff]")


def _escape(m: re.Match[str]) -> str:
    c = m.group()
    return {"\n": "\\n", "\r": "\\r", "\t": "\\t"}.get(c) or (
        f"\\x{ord(c):02x}" if ord(c) < 0x100 else f"\\u{ord(c):04x}"
    )


def safe_text(text: str, limit: int | None = MAX_MESSAGE_CHARS, *, keep_lines: bool = False) -> str:
    """`text` fit for a terminal: control characters (escape sequences, carriage returns,
    newlines unless `keep_lines`, bidirectional overrides) written as ``\\xNN``/``\\uNNNN``,
    and the middle of a text longer than `limit` characters cut out.

    Hostile files carry names that clear the screen or fake further lines of output; every
    message kinchain gives and every name it prints goes through here.
    """
    if keep_lines and text.replace("\n", "").replace("\t", "").isprintable():
        pass  # the common case (numbers, tables) without the regex: a C-speed check
    else:
        text = (_CONTROL_BUT_LINES if keep_lines else _CONTROL).sub(_escape, text)
    if limit is not None and len(text) > limit:
        text = _cut(text, limit)
    return text


_CUT = re.compile(r" \.\.\.\((\d+) characters cut\)\.\.\. ")


def _cut(text: str, limit: int) -> str:
    """`text` with its middle cut out to `limit` characters, the number of characters cut
    said. A text already cut (a message with a prefix, e.g. ``"FILE: "`` or ``"kinchain:
    error: "``, around one cut before) keeps its ends and adds up both cuts, so the count
    stays the number of characters of the original that are missing."""
    half = (limit - 40) // 2  # 40: room for the marker (25 characters and the count)
    m = _CUT.search(text)
    if m is None:
        return f"{text[:half]} ...({len(text) - 2 * half} characters cut)... {text[-half:]}"
    head, tail = text[: m.start()], text[m.end() :]
    keep_head, keep_tail = min(len(head), half), min(len(tail), half)
    cut = int(m.group(1)) + (len(head) - keep_head) + (len(tail) - keep_tail)
    return f"{head[:keep_head]} ...({cut} characters cut)... {tail[len(tail) - keep_tail :]}"


class KinchainError(ValueError):
    """An input that kinchain refuses: bad shapes, bad numbers, bad files.

    A subclass of `ValueError`, so ``except ValueError`` keeps working. The message is one
    line of at most `MAX_MESSAGE_CHARS` characters, control characters escaped
    (`safe_text`), whatever names from a file it quotes.
    """

    def __init__(self, *args: object) -> None:
        super().__init__(*(safe_text(a) if isinstance(a, str) else a for a in args))


def did_you_mean(name: object, choices: Iterable[str]) -> str:
    """``" (did you mean 'ur5'?)"`` for the choices closest to `name` (case-insensitive first,
    then `difflib` similarity), or ``""`` when none is close; for error messages."""
    import difflib

    options = list(dict.fromkeys(str(c) for c in choices))
    text = str(name)
    same_case = [c for c in options if c.lower() == text.lower() and c != text]
    if same_case:
        hits = same_case
    else:
        lower = {c.lower(): c for c in options}
        hits = [lower[m] for m in difflib.get_close_matches(text.lower(), list(lower), n=3, cutoff=0.6)]
    if not hits:
        return ""
    return " (did you mean " + " or ".join(repr(h) for h in hits) + "?)"


def readonly_array(a: Any, dtype: Any = np.float64) -> FloatArray:
    """A float copy of `a` that cannot be written to (the fields of frozen robot models)."""
    arr = np.array(a, dtype=dtype, copy=True)
    arr.setflags(write=False)
    return arr


def _shape_text(tail: tuple[int | None, ...], batch: bool = True) -> str:
    inner = ", ".join("n" if t is None else str(t) for t in tail)
    if not batch:
        return f"({inner},)" if len(tail) == 1 else f"({inner})"
    return f"(..., {inner})" if tail else "(...)"


def as_float_array(x: Any, name: str, dtype: Any = None) -> FloatArray:
    """Return `x` as a floating array (float64 unless it already is float32/float64)."""
    try:
        arr = np.asarray(x)
    except (TypeError, ValueError) as exc:  # ragged lists and the like
        raise KinchainError(f"expected `{name}` to be a numeric array, got {type(x).__name__}") from exc
    if dtype is not None:
        target = np.dtype(dtype)
    elif arr.dtype in (np.float32, np.float64):
        target = arr.dtype
    else:
        target = np.dtype(np.float64)
    if arr.dtype.kind not in "biuf":
        raise KinchainError(f"expected `{name}` to be a real numeric array, got dtype {arr.dtype}")
    return np.asarray(arr, dtype=target)


def check_array(
    x: Any,
    name: str,
    tail: tuple[int | None, ...],
    *,
    finite: bool = True,
    dtype: Any = None,
    batch: bool = True,
) -> FloatArray:
    """Check that `x` has shape ``(..., *tail)`` (exactly `tail` if not `batch`) and finite
    entries; return it as floats.

    ``None`` in `tail` matches any length.
    """
    arr = as_float_array(x, name, dtype)
    k = len(tail)
    ok = (arr.ndim >= k if batch else arr.ndim == k) and all(
        t is None or s == t for s, t in zip(arr.shape[arr.ndim - k :], tail, strict=True)
    )
    if not ok:
        raise KinchainError(f"expected `{name}` with shape {_shape_text(tail, batch)}, got {arr.shape}")
    if finite and arr.size and not np.all(np.isfinite(arr)):
        raise not_finite(name, arr, tuple(np.argwhere(~np.isfinite(arr))[0]))
    return arr


def not_finite(name: str, arr: np.ndarray, index: int | tuple[int, ...]) -> KinchainError:
    """The error for the non-finite entry of `arr` at `index` (a tuple, or a flat index)."""
    idx = tuple(int(i) for i in (np.unravel_index(index, arr.shape) if isinstance(index, int) else index))
    return KinchainError(f"expected `{name}` to be finite, got {arr[idx]} at index {idx}")


def _at(batch_index: tuple[int, ...]) -> str:
    return f" at index {batch_index}" if batch_index else ""


def _worst(values: np.ndarray) -> tuple[int, ...]:
    """Batch index of the largest entry of `values` (shape = the batch shape)."""
    return tuple(int(i) for i in np.unravel_index(int(np.argmax(values)), values.shape))


def check_rotation(R: Any, name: str = "R", *, tol: float = 1e-6) -> FloatArray:
    """Check a batch of rotation matrices ``(..., 3, 3)`` (orthonormal to `tol`, det +1).

    The message gives the batch index of the worst offender.
    """
    R = check_array(R, name, (3, 3))
    if R.size:
        err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-1, -2))
        if np.max(err) > tol:
            idx = _worst(err)
            raise KinchainError(
                f"expected `{name}` to be a rotation matrix (R^T R = I within {tol:g}), "
                f"got an error of {err[idx]:.3g}{_at(idx)} (kinchain.so3.normalize gives the "
                "nearest rotation)"
            )
        det = np.linalg.det(R)
        if np.min(det) < 0:
            idx = _worst(-det)
            raise KinchainError(
                f"expected `{name}` to be a rotation matrix (det +1), got det {det[idx]:.3g}"
                f"{_at(idx)}"
            )
    return R


def check_transform(T: Any, name: str = "T", *, tol: float = 1e-6, batch: bool = True) -> FloatArray:
    """Check a batch of homogeneous transforms ``(..., 4, 4)`` (one ``(4, 4)`` if not `batch`)
    with rotation part in SO(3)."""
    T = check_array(T, name, (4, 4), batch=batch)
    if T.size:
        last = T[..., 3, :]
        dev = np.abs(last - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=-1)
        if np.max(dev) > tol:
            idx = _worst(dev)
            raise KinchainError(
                f"expected the last row of `{name}` to be [0, 0, 0, 1], got {last[idx].tolist()}"
                f"{_at(idx)}"
            )
        check_rotation(T[..., :3, :3], f"{name}[..., :3, :3]", tol=tol)
    return T


def check_limits(limits: Any, n: int, name: str = "limits") -> FloatArray:
    """Check joint limits ``(n, 2)``: lower <= upper, ±inf allowed, no NaN."""
    lim = check_array(limits, name, (2,), finite=False)
    if lim.shape != (n, 2) or np.isnan(lim).any() or np.any(lim[:, 0] > lim[:, 1]):
        raise KinchainError(
            f"expected `{name}` with shape ({n}, 2), lower <= upper, no NaN, got {lim.tolist()}"
        )
    return lim


def check_joints(q: Any, n: int, name: str = "q", *, dtype: Any = None) -> FloatArray:
    """Check joint values ``(..., n)``."""
    return check_array(q, name, (n,), dtype=dtype)
