"""The rover link's DBC message set: round trips, resolutions, reassembly and sequence rules."""

import math
import random

import pytest

from rover_link.codec import (
    LANDING_ENGAGE_ID,
    LANDING_FLAG_ID,
    LANDING_QUEUE_ID,
    LANDING_WINDOW_ID,
    ROVER_PARTS,
    UAV_STATUS_BASE_ID,
    FrameAssembler,
    RoverLinkCodec,
    SequenceFilter,
    is_newer,
    load_dbc,
)
from rover_link.messages import LandingFlag, LandingWindow, RoverState, UavPhase, UavStatus
from rover_link.transports.base import Frame

CODEC = RoverLinkCodec()

# (signal, DBC scale): a decoded value may differ from the sent one by half a step at most.
POSITION_STEP_M = 0.01
HEADING_STEP_RAD = 0.0001
YAW_RATE_STEP_RADPS = 0.0005
VELOCITY_STEP_MPS = 0.002
ACCEL_STEP_MPS2 = 0.002


def _state(**overrides):
    base = dict(
        t_s=12.5,
        position_m=(10.0, -20.0, 0.4),
        velocity_mps=(2.0, 0.0, 0.0),
        acceleration_mps2=(0.1, 0.0, 0.0),
        heading_rad=0.3,
        yaw_rate_radps=0.01,
    )
    base.update(overrides)
    return RoverState(**base)


def _assemble(frames, t_s=0.0, max_age_s=0.5):
    assembler = FrameAssembler(max_age_s, CODEC)
    out = [assembler.feed(f, t_s) for f in frames]
    return [m for m in out if m is not None], assembler


# -- the DBC itself ------------------------------------------------------------------------------


def test_every_message_is_one_classic_frame_with_a_standard_id():
    for message in load_dbc().messages:
        assert message.length == 8
        assert not message.is_extended_frame
        assert message.frame_id <= 0x7FF


def test_rover_messages_win_arbitration_over_every_uav_status():
    rover_ids = [LANDING_FLAG_ID, LANDING_QUEUE_ID, *ROVER_PARTS.values()]
    lowest_status_id = UAV_STATUS_BASE_ID + 1
    assert max(rover_ids) < lowest_status_id
    assert min(rover_ids) == LANDING_FLAG_ID  # the flag first of all


def test_phase_value_table_names_every_uav_phase():
    choices = load_dbc().get_message_by_name("UavStatus").get_signal_by_name("Phase").choices
    assert {str(c) for c in choices.values()} == {p.name for p in UavPhase}


# -- round trips ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "flag",
    [
        LandingFlag(t_s=1.0, safe=True, cleared_uav_id=1, queue=(1, 2), seq=7),
        LandingFlag(t_s=0.0, safe=False, cleared_uav_id=None, queue=(), seq=0),
        LandingFlag(t_s=3.25, safe=True, cleared_uav_id=255, queue=(255, 9, 8, 7, 6, 5), seq=65535),
        LandingFlag(1.0, True, 2, (2, 1), seq=9, engaged_uav_ids=(1, 2)),
        LandingFlag(1.0, False, None, (), seq=9, engaged_uav_ids=(1, 2, 3, 4, 5, 255)),
    ],
)
def test_landing_flag_round_trips(flag):
    frames = CODEC.encode_flag(flag)
    assert [f.arbitration_id for f in frames] == [
        LANDING_FLAG_ID,
        LANDING_QUEUE_ID,
        LANDING_ENGAGE_ID,
    ]
    (decoded,), _ = _assemble(frames)
    assert decoded == flag


def test_landing_flag_seq_and_timestamp_wrap_on_the_wire():
    flag = LandingFlag(t_s=2**32 / 1000 + 1.5, safe=True, cleared_uav_id=3, queue=(3,), seq=70000)
    (decoded,), _ = _assemble(CODEC.encode_flag(flag))
    assert decoded.seq == 70000 % 65536
    assert decoded.t_s == pytest.approx(1.5)


def test_queue_longer_than_the_dbc_holds_is_refused():
    flag = LandingFlag(t_s=0.0, safe=True, cleared_uav_id=1, queue=(1, 2, 3, 4, 5, 6, 7))
    with pytest.raises(ValueError, match="at most 6"):
        CODEC.encode_flag(flag)


def test_more_engaged_uavs_than_the_dbc_holds_are_refused():
    flag = LandingFlag(0.0, True, 1, (1,), engaged_uav_ids=(1, 2, 3, 4, 5, 6, 7))
    with pytest.raises(ValueError, match="at most 6"):
        CODEC.encode_flag(flag)


@pytest.mark.parametrize("phase", list(UavPhase))
def test_uav_status_round_trips_for_every_phase(phase):
    status = UavStatus(t_s=42.125, uav_id=17, phase=phase, seq=65535)
    frame = CODEC.encode_status(status)
    assert frame.arbitration_id == UAV_STATUS_BASE_ID + 17
    (decoded,), _ = _assemble([frame])
    assert decoded == status


@pytest.mark.parametrize("uav_id", [0, 256])
def test_uav_status_with_an_impossible_id_is_refused(uav_id):
    with pytest.raises(ValueError):
        CODEC.encode_status(UavStatus(0.0, uav_id, UavPhase.WAITING))


def test_uav_status_whose_payload_disagrees_with_its_id_is_dropped():
    frame = CODEC.encode_status(UavStatus(0.0, 3, UavPhase.LANDED))
    decoded, assembler = _assemble([Frame(UAV_STATUS_BASE_ID + 4, frame.data)])
    assert decoded == []
    assert assembler.stats.undecodable == 1


def test_rover_state_round_trips_within_the_documented_resolution():
    rng = random.Random(3)
    for _ in range(300):
        state = RoverState(
            t_s=rng.uniform(0, 1e5),
            position_m=(
                rng.uniform(-83000, 83000),
                rng.uniform(-83000, 83000),
                rng.uniform(-300, 300),
            ),
            velocity_mps=tuple(rng.uniform(-65, 65) for _ in range(3)),
            acceleration_mps2=tuple(rng.uniform(-65, 65) for _ in range(3)),
            heading_rad=rng.uniform(-math.pi, math.pi),
            yaw_rate_radps=rng.uniform(-16, 16),
        )
        (decoded,), _ = _assemble(CODEC.encode_rover_state(state, seq=rng.randrange(256)))
        assert decoded.t_s == pytest.approx(state.t_s, abs=0.0005 + 1e-9)
        for got, sent in zip(decoded.position_m, state.position_m, strict=True):
            assert abs(got - sent) <= POSITION_STEP_M / 2 + 1e-9
        for got, sent in zip(decoded.velocity_mps, state.velocity_mps, strict=True):
            assert abs(got - sent) <= VELOCITY_STEP_MPS / 2 + 1e-9
        for got, sent in zip(decoded.acceleration_mps2, state.acceleration_mps2, strict=True):
            assert abs(got - sent) <= ACCEL_STEP_MPS2 / 2 + 1e-9
        assert abs(decoded.heading_rad - state.heading_rad) <= HEADING_STEP_RAD / 2 + 1e-9
        assert abs(decoded.yaw_rate_radps - state.yaw_rate_radps) <= YAW_RATE_STEP_RADPS / 2 + 1e-9


def test_rover_state_extremes_of_every_range_survive():
    state = _state(
        position_m=(-83886.08, 83886.07, -327.68),
        velocity_mps=(-65.536, 65.534, 0.002),
        acceleration_mps2=(65.534, -65.536, -0.002),
        heading_rad=-math.pi,
        yaw_rate_radps=16.3835,
    )
    (decoded,), _ = _assemble(CODEC.encode_rover_state(state, seq=255))
    assert decoded.position_m == pytest.approx(state.position_m, abs=1e-9)
    assert decoded.velocity_mps == pytest.approx(state.velocity_mps, abs=1e-9)
    assert decoded.acceleration_mps2 == pytest.approx(state.acceleration_mps2, abs=1e-9)
    assert decoded.heading_rad == pytest.approx(-math.pi, abs=HEADING_STEP_RAD)
    assert decoded.yaw_rate_radps == pytest.approx(16.3835, abs=1e-9)


def test_heading_is_wrapped_before_it_goes_on_the_wire():
    (decoded,), _ = _assemble(CODEC.encode_rover_state(_state(heading_rad=1.5 * math.pi), seq=1))
    assert decoded.heading_rad == pytest.approx(-0.5 * math.pi, abs=HEADING_STEP_RAD)


@pytest.mark.parametrize(
    "overrides",
    [
        {"position_m": (90_000.0, 0.0, 0.0)},
        {"velocity_mps": (0.0, 70.0, 0.0)},
        {"yaw_rate_radps": -17.0},
    ],
)
def test_values_outside_the_dbc_ranges_are_refused_not_wrapped(overrides):
    with pytest.raises(ValueError, match="RoverState"):
        CODEC.encode_rover_state(_state(**overrides), seq=0)


# -- reassembly ----------------------------------------------------------------------------------


def test_rover_state_needs_all_five_parts():
    frames = CODEC.encode_rover_state(_state(), seq=5)
    for missing in range(len(frames)):
        decoded, _ = _assemble(frames[:missing] + frames[missing + 1 :])
        assert decoded == []


def test_a_lost_part_never_mixes_two_samples():
    first = CODEC.encode_rover_state(_state(position_m=(1.0, 1.0, 0.4)), seq=5)
    second = CODEC.encode_rover_state(_state(position_m=(2.0, 2.0, 0.4)), seq=6)
    # The first sample loses its velocity part; the second arrives whole.
    decoded, assembler = _assemble(first[:3] + first[4:] + second)
    assert len(decoded) == 1
    assert decoded[0].position_m[0] == pytest.approx(2.0)
    assert assembler.stats.incomplete == 1


def test_parts_with_mismatched_seq_are_not_assembled():
    a = CODEC.encode_rover_state(_state(position_m=(1.0, 1.0, 0.4)), seq=5)
    b = CODEC.encode_rover_state(_state(position_m=(2.0, 2.0, 0.4)), seq=6)
    mixed = [a[0], a[1], b[2], a[3], a[4]]
    decoded, _ = _assemble(mixed)
    assert decoded == []


def test_parts_spread_over_more_than_max_age_are_not_assembled():
    frames = CODEC.encode_rover_state(_state(), seq=9)
    assembler = FrameAssembler(0.5, CODEC)
    out = [assembler.feed(f, t) for f, t in zip(frames, [0.0, 0.1, 0.2, 0.3, 0.9], strict=True)]
    assert out == [None] * 5


def test_flag_needs_its_own_queue_frame():
    flag_1 = CODEC.encode_flag(LandingFlag(1.0, True, 1, (1, 2), seq=1))
    flag_2 = CODEC.encode_flag(LandingFlag(1.1, False, 2, (2,), seq=2))
    assert _assemble([flag_1[0]])[0] == []
    assert _assemble([flag_1[0], flag_2[1], flag_2[2]])[0] == []
    assert _assemble([flag_1[0], flag_1[1], flag_2[2]])[0] == []
    decoded, _ = _assemble([flag_1[0], flag_2[0], flag_2[1], flag_2[2]])
    assert decoded == [LandingFlag(1.1, False, 2, (2,), seq=2)]


def test_unknown_ids_and_short_frames_are_counted_not_decoded():
    good = CODEC.encode_flag(LandingFlag(1.0, True, 1, (1,), seq=1))[0]
    decoded, assembler = _assemble(
        [Frame(0x7FF, b"\x00"), Frame(good.arbitration_id, good.data[:5])]
    )
    assert decoded == []
    assert assembler.stats.unknown_id == 1
    assert assembler.stats.undecodable == 1


# -- sequence numbers ----------------------------------------------------------------------------


def test_duplicate_and_older_flags_are_dropped():
    assembler = FrameAssembler(0.5, CODEC)

    def feed(seq, t_s):
        out = [
            assembler.feed(f, t_s) for f in CODEC.encode_flag(LandingFlag(t_s, True, 1, (1,), seq))
        ]
        return out[-1]

    assert feed(10, 0.0) is not None
    assert feed(10, 0.1) is None
    assert feed(9, 0.2) is None
    assert feed(11, 0.3) is not None
    assert assembler.stats.out_of_order == 2


def test_sequence_numbers_wrap_around():
    assert is_newer(0, 65535, 16)
    assert is_newer(3, 250, 8)
    assert not is_newer(250, 3, 8)
    assert not is_newer(7, 7, 8)


def test_a_stream_silent_longer_than_max_age_restarts_with_any_seq():
    """A rebooted sender starts again at 0; after a silence we must hear it, not drop it."""
    seq_filter = SequenceFilter(bits=16, restart_after_s=0.5)
    assert seq_filter.accept(5000, 0.0)
    assert not seq_filter.accept(3, 0.2)
    assert seq_filter.accept(3, 1.0)
    assert seq_filter.accept(4, 1.1)


def test_status_sequences_are_kept_per_uav():
    frames = [
        CODEC.encode_status(UavStatus(0.0, 1, UavPhase.WAITING, seq=100)),
        CODEC.encode_status(UavStatus(0.0, 2, UavPhase.WAITING, seq=3)),
        CODEC.encode_status(UavStatus(0.0, 1, UavPhase.WAITING, seq=100)),
    ]
    decoded, _ = _assemble(frames)
    assert [(s.uav_id, s.seq) for s in decoded] == [(1, 100), (2, 3)]


# -- the landing window (issue 15.4) -----------------------------------------------------------


def _windowed(seq=7, window=None):
    return LandingFlag(3.0, True, 1, (1, 2), seq=seq, engaged_uav_ids=(1, 2), window=window)


def test_landing_window_round_trips_through_the_dbc_at_its_resolution():
    window = LandingWindow(3.456, 12.001, 4.0)
    frames = CODEC.encode_flag(_windowed(window=window))
    assert frames[0].arbitration_id == LANDING_WINDOW_ID  # before the parts that complete a flag
    decoded = load_dbc().decode_message(LANDING_WINDOW_ID, frames[0].data)
    assert decoded["FlagSeq"] == 7
    assert decoded["StraightLeft"] == pytest.approx(3.46)
    assert decoded["NextStraightIn"] == pytest.approx(12.0)
    assert decoded["NextStraight"] == pytest.approx(4.0)
    assembler = FrameAssembler(max_age_s=0.5)
    out = [assembler.feed(f, 3.0) for f in frames]
    assert out[-1] == _windowed(window=LandingWindow(3.46, 12.0, 4.0))


def test_a_flag_without_a_window_frame_has_an_unknown_window():
    """An older rover sends no LandingWindow: the flag is whole without it."""
    frames = CODEC.encode_flag(_windowed())
    assert LANDING_WINDOW_ID not in [f.arbitration_id for f in frames]
    assembler = FrameAssembler(max_age_s=0.5)
    assert [assembler.feed(f, 3.0) for f in frames][-1] == _windowed()


def test_a_window_of_another_flag_is_not_attached():
    assembler = FrameAssembler(max_age_s=0.5)
    stale = CODEC.encode_flag(_windowed(seq=7, window=LandingWindow(4.0, 7.0, 4.0)))[0]
    assembler.feed(stale, 3.0)
    flag = [assembler.feed(f, 3.0) for f in CODEC.encode_flag(_windowed(seq=8))][-1]
    assert flag is not None and flag.window is None


def test_window_seconds_beyond_the_dbc_are_capped_and_nonsense_refused():
    frames = CODEC.encode_flag(_windowed(window=LandingWindow(1e6, 0.0, 700.0)))
    decoded = load_dbc().decode_message(LANDING_WINDOW_ID, frames[0].data)
    assert decoded["StraightLeft"] == pytest.approx(655.35)
    with pytest.raises(ValueError):
        CODEC.encode_flag(_windowed(window=LandingWindow(-1.0, 0.0, 0.0)))
    with pytest.raises(ValueError):
        CODEC.encode_flag(_windowed(window=LandingWindow(math.nan, 0.0, 0.0)))
