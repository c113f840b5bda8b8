"""SPEC §5.5's attacks on fast mode's link: every replayed and forged frame refused, counted.

Driven through ``FastRoverLink`` as the fast runner drives it (broadcast,
hear, report at 10 Hz); the fault table's scenarios fly the same attacks
end to end.
"""

from __future__ import annotations

from emulator.fast_link import FastRoverLink
from emulator.link_attacks import LinkAttacker
from rover_link.landing_policy import SafetyThresholds
from rover_link.messages import RoverState, UavPhase


def _rover(t: float) -> RoverState:
    return RoverState(t, (t, 0.0, 0.4), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)


def _fly(link, attacker, seconds, t0=0.0, on_step=None):
    """``seconds`` of link traffic; every flag each UAV accepted, by UAV."""
    heard = {1: [], 2: []}
    for k in range(round(seconds * 10)):
        t = round(t0 + k * 0.1, 6)
        link.broadcast(_rover(t))
        if on_step is not None:
            on_step(t)
        for uav in (1, 2):
            flag, _ = link.hear(uav, t)
            if flag is not None and (not heard[uav] or heard[uav][-1].seq != flag.seq):
                heard[uav].append(flag)
            link.report(uav, UavPhase.WAITING, t)
        attacker.overhear()
    return heard


def test_replaying_everything_recorded_changes_nothing_a_uav_acts_on():
    link = FastRoverLink(SafetyThresholds(), [1, 2])
    attacker = LinkAttacker(link)
    try:
        before = _fly(link, attacker, 5.0)
        replayed = attacker.replay_all()
        after = _fly(link, attacker, 2.0, t0=5.0)
        assert replayed > 500
        for uav in (1, 2):
            seqs = [f.seq for f in before[uav] + after[uav]]
            assert seqs == sorted(set(seqs)), "an old flag was taken again"
            assert link.security_stats(uav).replayed >= 45  # the rover's 50 cycles, refused
        assert link.security_stats(None).replayed >= 90  # 100 statuses, refused by the rover
    finally:
        attacker.close()
        link.close()


def test_flags_forged_with_a_uavs_own_key_clear_nobody():
    link = FastRoverLink(SafetyThresholds(), [1, 2])
    attacker = LinkAttacker(link)
    try:
        _fly(link, attacker, 2.0)
        heard = _fly(
            link, attacker, 3.0, t0=2.0, on_step=lambda t: attacker.forge_as_rover(2, t, 60_000)
        )
        for uav in (1, 2):
            assert all(f.cleared_uav_id == 1 for f in heard[uav]), "the rover clears UAV 1 only"
            assert all(f.seq < 60_000 for f in heard[uav])
        assert link.security_stats(2).forged >= 300  # UAV 2 itself refused its own forgeries
        assert link.security_stats(1).forged >= 300
        # Flags inside UAV 2's own authenticator: on CAN the identifier says who sent a frame, so
        # the rover's ids are not UAV 2's to vouch for; its authenticators cover nothing.
        assert link.security_stats(None).incomplete >= 300
    finally:
        attacker.close()
        link.close()
