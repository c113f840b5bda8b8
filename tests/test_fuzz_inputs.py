"""Property-based fuzzing (hypothesis) of every input the project reads: 0 tracebacks, 0 hangs.

Radio packets, serial byte streams, CAN frames, scenario files, both service
configs and MCAP flight logs, mutated from genuine ones and made up whole.
Each property: the reader either accepts or refuses with its own one-line
error, never anything else, and nothing forged is ever passed on. Bounded in
count (``max_examples``) and derandomized, so CI runs the same cases in about
20 s; ``FUZZ_EXAMPLES=N`` multiplies them for a longer run (see the closing
note for the counts of one).
"""

from __future__ import annotations

import os
import random
import tomllib
from pathlib import Path

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from link_fixtures import can_link, fleet, radio_link

from companion.flight_log.log_reader import LogReadError
from companion.flight_log.replay import ReplayError, replay
from companion.service.config import parse_service_config
from emulator.scenario_loader import ScenarioError, load_scenario
from rover_link.codec import FrameAssembler, RoverLinkCodec
from rover_link.config_table import ConfigError
from rover_link.daemon_config import parse_config
from rover_link.link_security import ROVER_ID
from rover_link.messages import LandingFlag, UavPhase, UavStatus
from rover_link.transports.base import Frame
from rover_link.transports.radio_framing import PacketOpener, PacketSealer
from rover_link.transports.secoc_can import ROVER_AUTH_ID, SecOcReceiver, SecOcSender
from rover_link.transports.serial_radio import PacketSplitter, stuff

REPO = Path(__file__).resolve().parents[1]
SCALE = max(1, int(os.environ.get("FUZZ_EXAMPLES", "1")))
FUZZ = settings(
    max_examples=150 * SCALE,
    deadline=None,
    derandomize=SCALE == 1,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    database=None,
)
CODEC = RoverLinkCodec()
KEYS = fleet([1, 2])


def _mutate(data: bytes, rng: random.Random) -> bytes:
    """Flip, cut, splice or duplicate a few bytes: what noise and an attacker both do."""
    out = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        kind = rng.randrange(4)
        if not out:
            out += rng.randbytes(rng.randint(1, 8))
        at = rng.randrange(len(out))
        if kind == 0:
            out[at] ^= 1 << rng.randrange(8)
        elif kind == 1:
            del out[at : at + rng.randint(1, 16)]
        elif kind == 2:
            out[at:at] = rng.randbytes(rng.randint(1, 16))
        else:
            out[at : at + 1] = bytes([rng.randrange(256)])
    return bytes(out)


# -- the rover link ----------------------------------------------------------------------------


def _genuine_flag_packet(sealer: PacketSealer, seq: int) -> bytes:
    return sealer.seal(CODEC.encode_flag(LandingFlag(seq / 10, True, 2, (2, 1), seq=seq)))


@FUZZ
@given(seed=st.integers(0, 2**32 - 1), junk=st.binary(max_size=300))
def test_no_mutated_or_made_up_radio_packet_is_accepted(seed, junk):
    rng = random.Random(seed)
    rover_link, uav_link = radio_link(KEYS[ROVER_ID]), radio_link(KEYS[1])
    sealer, opener = PacketSealer(rover_link), PacketOpener(uav_link)
    opener.open(PacketSealer(uav_link).seal([]))  # (the UAV has sent nothing: it must, once)
    PacketOpener(rover_link).open(PacketSealer(uav_link).seal([]))
    genuine = _genuine_flag_packet(sealer, 1)
    for packet in (_mutate(genuine, rng), junk, _mutate(junk, rng)):
        if packet != genuine:
            assert opener.open(packet) is None
    assert opener.stats.accepted == 0


@FUZZ
@given(chunks=st.lists(st.binary(max_size=200), max_size=8), seed=st.integers(0, 2**32 - 1))
def test_a_serial_stream_of_noise_never_breaks_the_splitter(chunks, seed):
    rng = random.Random(seed)
    splitter = PacketSplitter(PacketOpener(radio_link(KEYS[1])))
    genuine = stuff(_genuine_flag_packet(PacketSealer(radio_link(KEYS[ROVER_ID])), 1))
    for chunk in [*chunks, _mutate(genuine, rng)]:
        assert splitter.feed(chunk) == []


FRAME_IDS = [0x100, 0x101, 0x102, 0x110, 0x111, 0x112, 0x113, 0x114, ROVER_AUTH_ID, 0x201, 0x401]
frames = st.builds(
    Frame,
    arbitration_id=st.one_of(st.sampled_from(FRAME_IDS), st.integers(0, 0x7FF)),
    data=st.binary(max_size=8),
)


@FUZZ
@given(injected=st.lists(frames, max_size=40), seed=st.integers(0, 2**32 - 1))
def test_no_injected_or_mutated_can_frame_reaches_the_codec(injected, seed):
    rng = random.Random(seed)
    rover, uav = can_link(KEYS[ROVER_ID]), can_link(KEYS[1])
    receiver = SecOcReceiver(uav)
    cycle = SecOcSender(rover).secure(CODEC.encode_flag(LandingFlag(0.1, True, 1, (1,), seq=1)))
    damaged = [Frame(f.arbitration_id, _mutate(f.data, rng)[:8]) for f in cycle]
    released = [f for frame in [*injected, *damaged] for f in receiver.feed(frame)]
    assert released == []
    assembler = FrameAssembler(0.5, CODEC)  # and the codec itself takes any frame
    for frame in injected:
        assembler.feed(frame, 0.0)


# -- files: scenarios, configs, logs -----------------------------------------------------------

TOML_VALUES = st.one_of(
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.text(max_size=20),
    st.lists(st.integers(-5, 5), max_size=5),
    st.just({"a": 1}),
)


def _edited(data: dict, rng: random.Random, value: object) -> dict:
    """The TOML tree with one value replaced (or one key dropped, or one added)."""
    tree = tomllib.loads(tomllib_dump(data))
    tables = [tree] + [v for v in tree.values() if isinstance(v, dict)]
    tables += [u for v in tree.values() if isinstance(v, list) for u in v if isinstance(u, dict)]
    table = rng.choice(tables)
    keys = list(table)
    action = rng.randrange(3)
    if action == 0 and keys:
        table[rng.choice(keys)] = value
    elif action == 1 and keys:
        del table[rng.choice(keys)]
    else:
        table[rng.choice(["nope", "seed", "max_age_s", "uav_ids", "kind"])] = value
    return tree


def tomllib_dump(data: dict) -> str:
    return tomli_w.dumps(data)


SCENARIOS = sorted((REPO / "scenarios").glob("*.toml"))


@FUZZ
@given(seed=st.integers(0, 2**32 - 1), value=TOML_VALUES, mangle=st.booleans())
def test_a_mutated_scenario_is_loaded_or_refused_in_one_line(tmp_path_factory, seed, value, mangle):
    rng = random.Random(seed)
    base = rng.choice(SCENARIOS)
    path = tmp_path_factory.mktemp("s") / "s.toml"
    if mangle:  # bytes: broken TOML, bad UTF-8, cut files
        path.write_bytes(_mutate(base.read_bytes(), rng))
    else:  # well-formed TOML with one value that may be out of bounds or of a wrong type
        data = tomllib.loads(base.read_text())
        try:
            path.write_text(tomllib_dump(_edited(data, rng, value)))
        except (ValueError, TypeError):
            return  # a value TOML cannot write (nan in a list...): nothing to test
    try:
        load_scenario(path)
    except ScenarioError as error:
        assert "\n" not in str(error)


ROVER_CONFIG = tomllib.loads((REPO / "rover_link/examples/rover-emulator.toml").read_text())
COMPANION_CONFIG = tomllib.loads((REPO / "companion/examples/companion-emulator.toml").read_text())


@FUZZ
@given(seed=st.integers(0, 2**32 - 1), value=TOML_VALUES, companion=st.booleans())
def test_a_mutated_service_config_is_loaded_or_refused_key_by_key(seed, value, companion):
    rng = random.Random(seed)
    base = COMPANION_CONFIG if companion else ROVER_CONFIG
    try:
        data = tomllib.loads(tomllib_dump(_edited(base, rng, value)))
    except (ValueError, TypeError):
        return
    parse = parse_service_config if companion else parse_config
    try:
        parse(data, "fuzz.toml", REPO)
    except ConfigError as error:
        assert error.errors and all("\n" not in line for line in error.errors)


@pytest.fixture(scope="module")
def small_log(tmp_path_factory) -> bytes:
    """A real flight log: 4 s of Fig. 6a in fast mode, frames at 2 Hz."""
    from emulator.__main__ import main

    folder = tmp_path_factory.mktemp("log")
    scenario = folder / "short.toml"
    scenario.write_text(
        (REPO / "scenarios/paper-6a-straight-1mps.toml")
        .read_text()
        .replace("max_time_s = 120", "max_time_s = 4")
    )
    out = folder / "log.mcap"
    with pytest.raises(SystemExit):
        main(["run", str(scenario), "--log", str(out), "--log-frame-rate", "2"])
    return out.read_bytes()


@settings(FUZZ, max_examples=25 * SCALE)
@given(seed=st.integers(0, 2**32 - 1))
def test_a_damaged_log_replays_up_to_the_damage_or_is_refused(small_log, tmp_path_factory, seed):
    rng = random.Random(seed)
    path = tmp_path_factory.mktemp("m") / "m.mcap"
    path.write_bytes(_mutate(small_log, rng) if rng.random() < 0.8 else rng.randbytes(40))
    try:
        report = replay(str(path))
    except (LogReadError, ReplayError) as error:
        assert "\n" not in str(error)
    else:
        assert report.setpoints_compared >= 0
        assert all("\n" not in c for c in report.cut_at)


def test_uav_status_fuzz_helpers_make_real_frames():
    """The fuzzers start from genuine frames (if these broke, every property would be vacuous)."""
    status = CODEC.encode_status(UavStatus(1.0, 1, UavPhase.LANDED, seq=3))
    assert CODEC.decode(status) == UavStatus(1.0, 1, UavPhase.LANDED, seq=3)
    assert tomllib.loads(tomllib_dump(ROVER_CONFIG)) == ROVER_CONFIG
