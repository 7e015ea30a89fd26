"""The XML safety shared by the URDF and MJCF readers: bounded reads, the defused parser, the
element node with its file and line, and the shortening of what hostile files put in messages.

The XML is parsed by `defusedxml.sax` (the standard library's expat behind defusedxml's guards)
with document type declarations refused outright, so there are no entities to expand (no
"billion laughs") and no external entities or DTDs to fetch (no local file is ever read through
the XML). Callers refuse inputs over their size limit before parsing (`read_bounded` never reads
more than one byte past it). A SAX content handler builds a small element tree that keeps the
line of every start tag, so that every problem names the file, the element and the line.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.sax import SAXParseException
from xml.sax.handler import ContentHandler

from kinchain._validation import KinchainError

__all__ = ["Node", "ReadError", "clip", "cycles", "name_list", "parse_xml", "read_bounded"]


@dataclass(slots=True)  # hundreds of thousands of them for a large robot
class Node:
    """An XML element: tag, attributes, the line of its start tag and the file it came from
    (MJCF includes mix files in one tree)."""

    tag: str
    attrib: dict[str, str]
    line: int
    source: str = "<xml>"
    children: list[Node] = field(default_factory=list)

    def find(self, tag: str) -> Node | None:
        for c in self.children:
            if c.tag == tag:
                return c
        return None

    def findall(self, tag: str) -> list[Node]:
        return [c for c in self.children if c.tag == tag]


class _TreeBuilder(ContentHandler):
    def __init__(self, source: str) -> None:
        super().__init__()
        self.source = source
        self.root: Node | None = None
        self.stack: list[Node] = []
        self.locator: Any = None

    def setDocumentLocator(self, locator: Any) -> None:
        self.locator = locator

    def line(self) -> int:
        return int(self.locator.getLineNumber()) if self.locator is not None else 0

    def startElement(self, name: str, attrs: Any) -> None:
        node = Node(name, dict(attrs.items()), self.line(), self.source)
        if self.stack:
            self.stack[-1].children.append(node)
        else:
            self.root = node
        self.stack.append(node)

    def endElement(self, name: str) -> None:
        self.stack.pop()


def parse_xml(data: bytes, source: str, fmt: str) -> Node:
    """The element tree of XML bytes, with DTDs, entities and external references refused;
    `source` names the file in messages (``FILE:LINE: ...``), `fmt` the format (``"URDF"``,
    ``"MJCF"``)."""
    try:
        import defusedxml
        import defusedxml.sax
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise KinchainError(
            f"{source}: reading {fmt} needs the `defusedxml` package: pip install defusedxml"
        ) from exc
    handler = _TreeBuilder(source)
    try:
        defusedxml.sax.parseString(
            data, handler, forbid_dtd=True, forbid_entities=True, forbid_external=True
        )
    except SAXParseException as exc:
        raise KinchainError(
            f"{source}:{exc.getLineNumber()}: malformed XML: {exc.getMessage()}"
        ) from None
    except defusedxml.DTDForbidden:
        raise KinchainError(
            f"{source}:{handler.line()}: <!DOCTYPE>: document type declarations are refused in "
            f"{fmt} (they allow entity expansion and external entities)"
        ) from None
    except defusedxml.EntitiesForbidden:  # pragma: no cover - a DTD is refused first
        raise KinchainError(f"{source}:{handler.line()}: entity declarations are refused") from None
    except defusedxml.ExternalReferenceForbidden:  # pragma: no cover - a DTD is refused first
        raise KinchainError(f"{source}:{handler.line()}: external references are refused") from None
    except defusedxml.DefusedXmlException as exc:  # pragma: no cover
        raise KinchainError(f"{source}:{handler.line()}: refused XML: {exc}") from None
    except (UnicodeError, ValueError) as exc:
        raise KinchainError(f"{source}: cannot decode the XML: {exc}") from None
    if handler.root is None:  # pragma: no cover - expat reports "no element found"
        raise KinchainError(f"{source}: empty XML document")
    return handler.root


class ReadError(Exception):
    """Why `read_bounded` could not read a file (``no such file``, ``not a regular file``,
    ``cannot read: ...``); each reader puts it in its own message."""


def read_bounded(path: Path, limit: int) -> bytes:
    """The bytes of regular file `path`, at most ``limit + 1`` of them: one past the limit
    shows the caller that the file is too large, and a huge or endless file (a FIFO is refused,
    ``/dev/zero`` is not regular) is never read whole. Raises `ReadError`."""
    if not path.exists():
        raise ReadError("no such file")
    if not path.is_file():
        raise ReadError("not a regular file")
    try:
        with open(path, "rb") as fh:
            return fh.read(limit + 1)
    except OSError as exc:
        raise ReadError(f"cannot read: {exc.strerror or exc}") from None


def clip(text: str, k: int) -> str:
    """`text`, cut to `k` characters (hostile files can hold megabyte-long names)."""
    if len(text) <= k:
        return text
    half = (k - 30) // 2
    return f"{text[:half]} ...({len(text)} characters)... {text[-half:]}"


def name_list(items: list[str], k: int = 10) -> str:
    """A list of names for a message, shortened past `k` entries."""
    if len(items) <= k:
        return str(list(items))
    return str(list(items[:k]))[:-1] + f", ... ({len(items)} in all)]"


def cycles(nxt: dict[str, str]) -> list[list[str]]:
    """Every cycle of a graph where each node has at most one successor, in O(n)."""
    state: dict[str, int] = {}  # 1: on the current walk, 2: done
    out = []
    for start in nxt:
        if start in state:
            continue
        path: list[str] = []
        index: dict[str, int] = {}
        node: str | None = start
        while node is not None and node not in state:
            state[node] = 1
            index[node] = len(path)
            path.append(node)
            node = nxt.get(node)
        if node is not None and state[node] == 1:
            out.append(path[index[node] :])
        for n in path:
            state[n] = 2
    return out
