"""Reading delimited text tables as spreadsheets and trackers export them (one reader for
every table kinchain reads: configuration files, measurement files).

What it accepts: UTF-8 with or without a byte-order mark (Excel's "CSV UTF-8"), LF or CRLF line
ends, and the separators comma, semicolon, tab or runs of white space, detected from the header
line; with a semicolon or tab separator a decimal comma (``1,5``) is read as ``1.5``. Lines
starting with ``#`` and blank lines are skipped. Numbers are ASCII decimal floats
(``-1.25e-3``): Python's ``float`` also takes ``1_0``, full-width and other Unicode digits,
``nan`` and ``inf``, which no instrument writes; those are refused here, as is a number too
large for a float (``1e309``, which ``float`` reads as infinity). `number_error` says why a
field is refused, `cell` where it is: every reader reports a bad value with its line and column.

Limits (untrusted input): a line longer than `MAX_LINE` characters is refused with its line
number before it is held in memory in full, so ``/dev/zero`` or a single 2 GB line costs
`MAX_LINE` characters of memory, not gigabytes.
"""

from __future__ import annotations

import csv
import difflib
import io
import re
from collections.abc import Iterator, Sequence
from typing import Any, TextIO

from kinchain._validation import KinchainError

__all__ = [
    "MAX_LINE",
    "TableError",
    "cell",
    "detect_separator",
    "is_number",
    "joint_columns",
    "number_error",
    "numbered_lines",
    "open_table",
    "parse_float",
    "read_header",
    "split_fields",
    "table_lines",
]

#: Longest line accepted (characters).
MAX_LINE = 1 << 20
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_DECIMAL_COMMA = re.compile(r"[+-]?[0-9]+,[0-9]+(?:[eE][+-]?[0-9]+)?")
SEPARATOR_NAMES = {",": "comma", ";": "semicolon", "\t": "tab", None: "white space"}


class TableError(KinchainError):
    """A table file is malformed; ``errors`` lists ``(line, message)`` of every bad row."""

    def __init__(self, message: str, errors: Sequence[tuple[int, str]] = ()) -> None:
        super().__init__(message)
        self.errors = list(errors)


def open_table(path: str) -> TextIO:
    """Open `path` ('-' is stdin) as UTF-8 text, a byte-order mark dropped."""
    import sys

    if path == "-":
        return io.TextIOWrapper(sys.stdin.buffer, encoding="utf-8-sig", newline="")
    try:
        return open(path, encoding="utf-8-sig", newline="")
    except FileNotFoundError:
        raise TableError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise TableError(f"{path}: is a directory") from None
    except OSError as exc:
        raise TableError(f"{path}: cannot read: {exc.strerror or exc}") from None


def numbered_lines(
    fh: Any, source: str, *, max_line: int = MAX_LINE, decode_prefix: str = "cannot read: "
) -> Iterator[tuple[int, int, str]]:
    """``(line number, characters read so far, stripped text)`` of every line that is not blank
    or a ``#`` comment; `fh` needs ``readline(limit)``.

    A line over `max_line` characters, or text that is not UTF-8, raises `TableError` naming the
    line; at most `max_line` characters are read at a time.
    """
    lineno = 0
    consumed = 0
    while True:
        try:
            raw = fh.readline(max_line + 1)
        except UnicodeDecodeError as exc:
            after = f" after line {lineno}" if lineno else ""
            raise TableError(f"{source}: {decode_prefix}not UTF-8 text ({exc.reason}){after}") from None
        if not raw:
            return
        lineno += 1
        consumed += len(raw)
        if len(raw) > max_line and not raw.endswith("\n"):
            raise TableError(
                f"{source}: line {lineno}: longer than {max_line:,} characters (the limit of a line)"
            )
        s = raw.strip().lstrip("\ufeff")
        if s and not s.startswith("#"):
            yield lineno, consumed, s


def table_lines(fh: TextIO, source: str, *, max_line: int = MAX_LINE) -> Iterator[tuple[int, str]]:
    """``(line number, stripped text)`` of every line that is not blank or a ``#`` comment
    (see `numbered_lines`)."""
    for lineno, _, s in numbered_lines(fh, source, max_line=max_line):
        yield lineno, s


def detect_separator(header: str) -> str | None:
    """The separator of a table from its header line: tab, semicolon or comma (the most
    frequent of them), None for white space."""
    counts = {sep: header.count(sep) for sep in ("\t", ";", ",")}
    sep = max(counts, key=lambda k: counts[k])
    return sep if counts[sep] else None


def read_header(lines: Iterator[tuple[int, str]], source: str, empty: str) -> tuple[int, str | None, list[str]]:
    """The header of a table from its `lines` (of `table_lines`): (line number, separator,
    fields). A table without lines raises ``"{source}: {empty}"``; unreadable fields raise
    naming the line."""
    first = next(lines, None)
    if first is None:
        raise TableError(f"{source}: {empty}")
    lineno, text = first
    sep = detect_separator(text)
    try:
        return lineno, sep, split_fields(text, sep)
    except KinchainError as exc:
        raise TableError(f"{source}: line {lineno} (header): {exc}") from None


def split_fields(line: str, sep: str | None) -> list[str]:
    """The stripped fields of one line (quotes as in CSV for a separator; white space runs)."""
    if sep is None:
        return line.split()
    try:
        return [f.strip() for f in next(csv.reader([line], delimiter=sep))]
    except csv.Error as exc:  # a field over csv's size limit, a stray quote
        raise KinchainError(f"unreadable fields ({exc})") from None


def is_number(text: str, sep: str | None = ",") -> bool:
    """Whether `text` is written as a number `parse_float` reads (whatever its size): what
    tells a data line from a header."""
    return bool(_NUMBER.fullmatch(text) or (sep != "," and _DECIMAL_COMMA.fullmatch(text)))


def parse_float(text: str, sep: str | None = ",") -> float:
    """A strict ASCII decimal number; a decimal comma where the separator is not a comma.

    Raises ValueError for anything else (``1_0``, Unicode digits, ``nan``, ``inf``, empty) and
    for a number beyond the range of a float (``1e309``: `float` gives infinity);
    `number_error` says which.
    """
    if _NUMBER.fullmatch(text):
        x = float(text)
    elif sep != "," and _DECIMAL_COMMA.fullmatch(text):
        x = float(text.replace(",", "."))
    else:
        raise ValueError(text)
    if x - x != 0.0:  # inf (nan cannot come from the patterns): an overflow
        raise ValueError(text)
    return x


def number_error(text: str, sep: str | None = ",") -> str:
    """Why `parse_float` refuses the field `text` (quoted, cut to 40 characters), for a message
    that names its line and column (`cell`)."""
    shown = repr(text[:40]) + ("..." if len(text) > 40 else "")
    if not text:
        return "empty field, expected a number"
    if text.lower().lstrip("+-") in ("nan", "inf", "infinity"):
        return f"expected a finite number, got {shown}"
    if is_number(text, sep):
        return f"{shown} is beyond the range of a float (about ±1.8e308): it overflows to infinity"
    return f"not a number: {shown}"


def cell(lineno: int, column: int, header: Sequence[str] | None = None) -> str:
    """``"line 3, column 2"`` (`column` counted from 0, shown from 1), with the column's name
    from `header` when there is one: ``"line 3, column 2 ('elbow')"``."""
    name = f" ({header[column]!r})" if header is not None and column < len(header) else ""
    return f"line {lineno}, column {column + 1}{name}"


def joint_columns(
    header: Sequence[str],
    joint_names: Sequence[str],
    where: str,
    *,
    allow_other: bool = True,
) -> list[int]:
    """Column indices of the joints, in the robot's order.

    The joints are named either by the robot's joint names (any order) or ``q1..qn``. With
    `allow_other` False every column must be a joint column.
    """
    n = len(joint_names)
    names = list(joint_names)
    qnames = [f"q{k}" for k in range(1, n + 1)]
    for want in (names, qnames):
        if all(c in header for c in want):
            if not allow_other and len(header) != n:
                extra = [h for h in header if h not in want]
                raise TableError(f"{where}: unexpected column(s) {extra}; expected the {n} joints")
            return [list(header).index(c) for c in want]
    have_names = [c for c in names if c in header]
    if have_names:
        missing = [c for c in names if c not in header]
        raise TableError(f"{where}: missing joint column(s) {missing} (the robot's joints: {', '.join(names)})")
    have_q = sorted((h for h in header if re.fullmatch(r"q[0-9]+", h)), key=lambda h: int(h[1:]))
    if have_q:
        raise TableError(
            f"{where}: joint columns {have_q} do not match the robot's {n} joints; "
            f"expected q1..q{n} or the joint names {', '.join(names)}"
        )
    hint = ""
    for h in header:
        close = difflib.get_close_matches(h, names, n=1, cutoff=0.8)
        if close:
            hint = f" ({h!r}: did you mean {close[0]!r}?)"
            break
    raise TableError(
        f"{where}: no joint columns; expected q1..q{n} or the joint names {', '.join(names)}{hint}"
    )
