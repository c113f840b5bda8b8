"""SPEC §5.5's ``forge_as_rover_at_s`` in hil: flags forged with a stolen UAV's own key files.

An attacker who took one UAV's key files tries two things on the radio:
flags signed "as the rover" with a signing key made from that UAV's secret,
and flags sealed as the UAV itself. Each clears the stolen UAV to land.
Every companion must refuse both — the rover's public key does not verify
the first, and the second is not the rover's to send — and count them.
Only loopback addresses, like every socket of hil.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Sequence

from rover_link.codec import RoverLinkCodec
from rover_link.key_files import signing_key
from rover_link.link_security import ROVER_ID, LinkKeys
from rover_link.messages import LandingFlag
from rover_link.transports.udp_radio import UdpRadioTransport, UdpSettings

HOST = "127.0.0.1"
FORGED_FLAGS = 10
"""Flags sent by each of the two forgeries, 50 ms apart."""


async def forge_as_rover(
    uav_secret_hex: str,
    rover_seed_hex: str,
    forger: int,
    companion_ports: Sequence[int],
    codec: RoverLinkCodec,
    first_seq: int,
    now_s: Callable[[], float],
) -> int:
    """Send both forgeries to every companion's radio port; the number of flags sent."""
    secret = bytes.fromhex(uav_secret_hex)
    rover_public = signing_key(bytes.fromhex(rover_seed_hex)).public_key()
    peers = tuple((HOST, port) for port in companion_ports)
    as_rover = LinkKeys(ROVER_ID, signing_key=signing_key(secret), uav_keys={forger: (secret,)})
    as_itself = LinkKeys(forger, rover_public_keys=(rover_public,), uav_keys={forger: (secret,)})
    sent = 0
    for keys in (as_rover, as_itself):
        link = await UdpRadioTransport.open(UdpSettings(bind=(HOST, 0), peers=peers, keys=keys))
        try:
            for k in range(FORGED_FLAGS):
                forged = LandingFlag(
                    now_s(), True, forger, (forger,), seq=first_seq + k, engaged_uav_ids=(forger,)
                )
                await link.send_all(codec.encode_flag(forged))
                sent += 1
                await asyncio.sleep(0.05)
        finally:
            await link.close()
    return sent
