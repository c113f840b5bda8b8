"""Loopback UDP ports to hand to a process that binds them itself (MAVSDK, a daemon).

"Bind port 0, read the port, close, pass it on" races: until the new owner
binds it, the kernel may give that very port to any other socket asking for
an ephemeral one — the emulated vehicle's own socket, say — and MAVSDK then
fails with BIND_ERROR (seen once in a CI run). Ports handed out here come
from *below* the kernel's ephemeral range, which ``bind(0)`` never assigns,
so only another explicit bind could take them; each candidate is test-bound
first. Ports are drawn from a generator seeded by the process id, so parallel
runs start in different places.
"""

from __future__ import annotations

import os
import random
import socket
from pathlib import Path

HOST = "127.0.0.1"
_RANGE_FILE = Path("/proc/sys/net/ipv4/ip_local_port_range")
_LOWEST = 20000
_rng = random.Random(os.getpid())
_handed_out: set[int] = set()


def _ephemeral_start() -> int:
    try:
        return int(_RANGE_FILE.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768  # Linux's default


def free_udp_port(attempts: int = 200) -> int:
    """A UDP port on 127.0.0.1 that is free now and outside the ephemeral range."""
    return _free_port(socket.SOCK_DGRAM, attempts)


def free_tcp_port(attempts: int = 200) -> int:
    """The same for a TCP listener (a dask scheduler, a camera server)."""
    return _free_port(socket.SOCK_STREAM, attempts)


def free_udp_port_range(count: int, attempts: int = 200) -> int:
    """The first of ``count`` consecutive free UDP ports (a base port like PX4 SITL's 14540+i)."""
    high = _ephemeral_start() - count
    low = min(_LOWEST, high - 1000)
    for _ in range(attempts):
        base = _rng.randint(low, high)
        ports = range(base, base + count)
        if any(p in _handed_out for p in ports):
            continue
        try:
            for port in ports:
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                    s.bind((HOST, port))
        except OSError:
            continue
        _handed_out.update(ports)
        return base
    raise OSError(f"no {count} consecutive free ports in {low}..{high} on {HOST}")


def _free_port(kind: int, attempts: int) -> int:
    high = _ephemeral_start() - 1
    low = min(_LOWEST, high - 1000)
    for _ in range(attempts):
        port = _rng.randint(low, high)
        if port in _handed_out:
            continue
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind((HOST, port))
            except OSError:
                continue
        _handed_out.add(port)
        return port
    raise OSError(f"no free port in {low}..{high} on {HOST} after {attempts} tries")
