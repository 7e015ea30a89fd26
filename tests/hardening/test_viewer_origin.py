"""The viewer's websocket refuses a foreign Origin or Host (a web page open in the same browser,
or DNS rebinding), and accepts its own page: raw handshakes against a live server."""

from __future__ import annotations

import socket

import pytest

import kinchain


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _handshake(port: int, host: str, origin: str | None) -> str:
    """The status line of the server's answer to a websocket upgrade request."""
    lines = [
        "GET / HTTP/1.1",
        f"Host: {host}",
        "Upgrade: websocket",
        "Connection: Upgrade",
        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==",
        "Sec-WebSocket-Version: 13",
    ]
    if origin is not None:
        lines.append(f"Origin: {origin}")
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        data = b""
        while b"\r\n" not in data:
            chunk = s.recv(4096)
            if not chunk:
                break
            data += chunk
    return data.split(b"\r\n", 1)[0].decode()


@pytest.fixture
def viewer():
    pytest.importorskip("viser", reason="the view extra (viser) is not installed")
    from kinchain.plot.view import ChainViewer

    with ChainViewer(kinchain.load("planar3r"), port=_free_port()) as v:
        yield v


def test_own_origin_is_accepted(viewer):
    port = viewer.server.get_port()
    assert " 101 " in _handshake(port, f"127.0.0.1:{port}", f"http://127.0.0.1:{port}") + " "
    assert " 101 " in _handshake(port, f"localhost:{port}", f"http://localhost:{port}") + " "
    assert " 101 " in _handshake(port, f"127.0.0.1:{port}", None) + " "  # not a browser


@pytest.mark.parametrize(
    "origin",
    ["http://evil.example", "http://127.0.0.1:1", "null", "https://127.0.0.1:{port}", "http://127.0.0.1.evil.example:{port}"],
)
def test_foreign_origin_is_refused(viewer, origin):
    port = viewer.server.get_port()
    status = _handshake(port, f"127.0.0.1:{port}", origin.format(port=port))
    assert status.startswith("HTTP/1.1 403"), status


@pytest.mark.parametrize("host", ["evil.example:{port}", "127.0.0.1:1", "", "localhost"])
def test_foreign_host_is_refused(viewer, host):
    """DNS rebinding: a foreign name that resolves to 127.0.0.1 arrives with its own Host."""
    port = viewer.server.get_port()
    status = _handshake(port, host.format(port=port), f"http://127.0.0.1:{port}")
    assert status.startswith("HTTP/1.1 403"), status


def test_page_with_foreign_host_is_refused(viewer):
    port = viewer.server.get_port()
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(f"GET / HTTP/1.1\r\nHost: evil.example:{port}\r\n\r\n".encode())
        assert s.recv(4096).startswith(b"HTTP/1.1 403")
