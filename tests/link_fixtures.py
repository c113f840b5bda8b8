"""Keys and secured-link ends for tests: a fleet of fresh keys, as `rover-link keygen` makes."""

from __future__ import annotations

import itertools
import secrets
from collections.abc import Iterable

from rover_link.key_files import signing_key
from rover_link.link_security import ROVER_ID, LinkKeys, SecureLink
from rover_link.transports import radio_framing, secoc_can


class Counter:
    """FVs from ``start`` on (a PacketCounter without the clock: tests choose the values)."""

    def __init__(self, start: int = 1) -> None:
        self._values = itertools.count(start)

    def next(self) -> int:
        return next(self._values)


def fleet(uav_ids: Iterable[int] = (1, 2)) -> dict[int, LinkKeys]:
    """Every end's keys: 0 the rover (signing key, every UAV's key), then each UAV."""
    ids = list(uav_ids)
    rover = signing_key(secrets.token_bytes(32))
    shared = {uav: secrets.token_bytes(32) for uav in ids}
    ends = {
        ROVER_ID: LinkKeys(ROVER_ID, signing_key=rover, uav_keys={u: (shared[u],) for u in ids})
    }
    for uav in ids:
        ends[uav] = LinkKeys(
            uav, rover_public_keys=(rover.public_key(),), uav_keys={uav: (shared[uav],)}
        )
    return ends


def radio_link(keys: LinkKeys, start: int = 1, one_way: bool = False) -> SecureLink:
    return SecureLink(
        keys, Counter(start), radio_framing.TRANSPORT, radio_framing.MAC_BYTES, one_way=one_way
    )


def can_link(keys: LinkKeys, start: int = 1) -> SecureLink:
    return SecureLink(keys, Counter(start), secoc_can.TRANSPORT, secoc_can.MAC_BYTES)
