"""The radio between the rover daemon and one companion, in hil: a UDP relay that can fail.

hil injects link faults where they happen on a vehicle, on the air: the
daemon sends to the relay instead of the companion, the companion to the
relay instead of the daemon, and the relay forwards every datagram unchanged
— sealed packets stay sealed — but loses it with ``link_loss``, delays it by
``link_latency_s`` and drops everything while the link is silent. It also
records every datagram it forwarded, so an attacker in range can replay them
(``replay_all``, SPEC §5.5's ``replay_attack_at_s``). Only
loopback addresses, like every socket of hil. The loss draws from its own
seeded stream, though a real-time run is not reproducible anyway.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

import numpy as np

from emulator.faults.schedule import FaultSpec

HOST = "127.0.0.1"
Address = tuple[str, int]


class _Leg(asyncio.DatagramProtocol):
    """One direction: what arrives on this socket goes to ``target`` through the faults."""

    def __init__(self, relay: LinkRelay, target: Address) -> None:
        self.relay = relay
        self.target = target
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str | object, int]) -> None:
        self.relay.forward(self, data)


class LinkRelay:
    """Daemon ⇄ companion: ``to_uav_port`` stands for the companion, ``to_rover_port`` for the
    daemon, in the other's config."""

    def __init__(
        self,
        faults: FaultSpec,
        scenario_time: Callable[[], float],
        uav_address: Address,
        daemon_address: Address,
        seed: int,
    ) -> None:
        self.faults = faults
        self.scenario_time = scenario_time
        self.uav_address = uav_address
        self.daemon_address = daemon_address
        self.rng = np.random.default_rng(seed)
        self.forwarded = 0
        self.dropped = 0
        self.replayed = 0
        self._recorded: list[tuple[_Leg, bytes]] = []
        self._down: _Leg | None = None
        self._up: _Leg | None = None
        self._pending: list[asyncio.TimerHandle] = []

    async def start(self, to_uav_port: int, to_rover_port: int) -> None:
        loop = asyncio.get_running_loop()
        # Each leg forwards from its own socket: the receiver sees the relay's address,
        # and it only checks the seal.
        _, self._down = await loop.create_datagram_endpoint(
            lambda: _Leg(self, self.uav_address), local_addr=(HOST, to_uav_port)
        )
        _, self._up = await loop.create_datagram_endpoint(
            lambda: _Leg(self, self.daemon_address), local_addr=(HOST, to_rover_port)
        )

    def forward(self, leg: _Leg, data: bytes) -> None:
        faults = self.faults
        if faults.link_silent(self.scenario_time()) or (
            faults.link_loss > 0.0 and self.rng.random() < faults.link_loss
        ):
            self.dropped += 1
            return
        if faults.link_latency_s > 0.0:
            loop = asyncio.get_running_loop()
            self._pending.append(loop.call_later(faults.link_latency_s, self._send, leg, data))
            if len(self._pending) > 1000:  # keep the recent ones: the old ones have run
                self._pending = self._pending[-500:]
        else:
            self._send(leg, data)

    def _send(self, leg: _Leg, data: bytes) -> None:
        if leg.transport is not None and not leg.transport.is_closing():
            leg.transport.sendto(data, leg.target)
            self.forwarded += 1
            self._recorded.append((leg, data))

    def replay_all(self) -> int:
        """Send every datagram forwarded so far again, in order, each to where it went."""
        recorded, self._recorded = self._recorded, []
        for leg, data in recorded:
            if leg.transport is not None and not leg.transport.is_closing():
                leg.transport.sendto(data, leg.target)
                self.replayed += 1
        return self.replayed

    async def close(self) -> None:
        for handle in self._pending:
            handle.cancel()
        self._pending.clear()
        for leg in (self._down, self._up):
            if leg is not None and leg.transport is not None:
                leg.transport.close()
        await asyncio.sleep(0)  # let the transports finish closing
