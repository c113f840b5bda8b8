"""Ports handed to processes that bind them later never collide with an ephemeral bind(0)."""

import socket

from emulator.loopback_ports import _ephemeral_start, free_udp_port


def test_ports_are_free_distinct_and_below_the_ephemeral_range():
    start = _ephemeral_start()
    ports = [free_udp_port() for _ in range(50)]
    assert len(set(ports)) == len(ports)
    assert all(1024 < p < start for p in ports)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", ports[-1]))  # still free to bind


def test_an_ephemeral_socket_never_takes_a_handed_out_port():
    port = free_udp_port()
    sockets = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(200)]
    try:
        for s in sockets:
            s.bind(("127.0.0.1", 0))
        assert port not in {s.getsockname()[1] for s in sockets}
    finally:
        for s in sockets:
            s.close()
