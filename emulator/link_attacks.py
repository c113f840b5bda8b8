"""The two attacks of SPEC §5.5 on fast mode's rover link, played on its virtual CAN bus.

``LinkAttacker`` is a node on the bus (``FastRoverLink.tap()``) that overhears
every frame, as a receiver in range records a radio, and at the fault's time:

* ``replay_all()`` (``replay_attack_at_s``): re-sends every frame recorded so
  far, in order — the rover's signed cycles and the UAVs' MACed statuses;
* ``forge_as_rover(uav_id)`` (``forge_as_rover_at_s``): with UAV ``uav_id``'s
  own files (its key, the rover's public key) sends flags that clear that
  UAV, every way those files allow: signed with a signing key made from its
  secret, and inside its own MACed authenticator.

The defences are the link's (``rover_link.link_security``, ``secoc_can``):
each frame is refused and counted (``FastRoverLink.security_stats``), and
the landing goes on. Deterministic: no clock, no randomness of its own.
"""

from __future__ import annotations

import can

from emulator.fast_link import FastRoverLink, _drain, _send
from rover_link.codec import RoverLinkCodec
from rover_link.key_files import signing_key
from rover_link.link_security import ROVER_ID, LinkKeys, SecureLink
from rover_link.messages import LandingFlag
from rover_link.transports.base import Frame
from rover_link.transports.secoc_can import MAC_BYTES, TRANSPORT, SecOcSender

FORGED_FLAGS_PER_ATTACK = 10


class _Above:
    """FVs far above anything the genuine ends use (an attacker picks what passes a window)."""

    def __init__(self) -> None:
        self.value = 1 << 62

    def next(self) -> int:
        self.value += 1
        return self.value


class LinkAttacker:
    def __init__(self, link: FastRoverLink) -> None:
        self.link = link
        self.bus: can.BusABC = link.tap()
        self.recorded: list[Frame] = []
        self.codec = RoverLinkCodec()
        self.sent = 0

    def overhear(self) -> None:
        """Record what crossed the bus since the last call (call it every step)."""
        self.recorded.extend(_drain(self.bus))

    def replay_all(self) -> int:
        """Re-send every frame recorded so far; how many."""
        self.overhear()
        frames = list(self.recorded)
        for frame in frames:
            _send(self.bus, frame)
        self.sent += len(frames)
        return len(frames)

    def forge_as_rover(self, uav_id: int, t_s: float, seq: int) -> int:
        """Flags clearing ``uav_id``, made with only that UAV's files; how many frames sent."""
        stolen = self.link.stolen_keys(uav_id)
        secret = stolen.uav_keys[uav_id][0]
        as_rover = LinkKeys(ROVER_ID, signing_key=signing_key(secret), uav_keys=stolen.uav_keys)
        senders = [
            SecOcSender(SecureLink(as_rover, _Above(), TRANSPORT, MAC_BYTES)),
            SecOcSender(SecureLink(stolen, _Above(), TRANSPORT, MAC_BYTES)),
        ]
        count = 0
        for k in range(FORGED_FLAGS_PER_ATTACK):
            flag = LandingFlag(t_s, True, uav_id, (uav_id,), seq=seq + k, engaged_uav_ids=(uav_id,))
            for sender in senders:
                for frame in sender.secure(self.codec.encode_flag(flag)):
                    _send(self.bus, frame)
                    count += 1
        self.sent += count
        return count

    def close(self) -> None:
        self.bus.shutdown()
