"""The live server: loopback only, stops cleanly."""

from __future__ import annotations

import socket
from pathlib import Path
from urllib.parse import urlparse

import pytest

from wbqp.viewer import LoopbackServer


def _listening(port: int) -> list[str]:
    """Local addresses of the sockets listening on ``port`` (from /proc/net/tcp, tcp6)."""
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        path = Path(table)
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            fields = line.split()
            address, hex_port = fields[1].split(":")
            if int(hex_port, 16) == port and fields[3] == "0A":  # 0A: LISTEN
                found.append(address)
    return found


@pytest.fixture(scope="module")
def server():
    if not Path("/proc/net/tcp").exists():
        pytest.skip("needs /proc/net/tcp (Linux) to read the bound addresses")
    server = LoopbackServer()
    yield server
    server.close()


def test_web_and_zmq_sockets_listen_on_loopback_only(server):
    web_port = urlparse(server.web_url).port
    zmq_port = int(server.zmq_url.rsplit(":", 1)[1])
    assert server.web_url.startswith("http://127.0.0.1:")
    for port in (web_port, zmq_port):
        assert port is not None
        addresses = _listening(port)
        assert addresses, f"nothing listens on port {port}"
        assert set(addresses) == {"0100007F"}, f"port {port} bound to {addresses}"


def test_web_port_refuses_a_non_loopback_address(server):
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.connect(("192.0.2.1", 9))  # no packet is sent: this only picks the route
        own = probe.getsockname()[0]
    except OSError:
        own = "127.0.0.1"
    finally:
        probe.close()
    if own.startswith("127."):
        pytest.skip("no non-loopback address on this machine")
    port = urlparse(server.web_url).port
    assert port is not None
    with pytest.raises(OSError):
        socket.create_connection((own, port), timeout=2).close()


def test_close_stops_the_process():
    server = LoopbackServer()
    server.close()
    assert server.process.poll() is not None
