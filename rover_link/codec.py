"""The rover link's messages as CAN frames, through the DBC file, and back.

``coopland.dbc`` is the single definition of the wire format (ids, bit
positions, resolutions, the phase value table); this module only maps the
``messages.py`` dataclasses onto it with cantools. A LandingFlag travels as
three frames (flag, queue, engaged UAVs) and a RoverState as five, so the
receiving side assembles whole messages from parts that carry the same
sequence number and never mixes two samples. A flag may be preceded by a
LandingWindow frame (the rover's route, policy "route"): optional, so a flag
from a rover that sends none is whole without it, and its window is unknown.
Freshness is judged on the receiver's own clock (time of receipt): the
sender's timestamp rides along for the estimator, but the two clocks are not
synchronised, so it cannot tell a receiver how old a message is.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path

import cantools
from cantools.database.can import Database, Message
from cantools.database.errors import DecodeError, EncodeError

from rover_link.messages import LandingFlag, LandingWindow, RoverState, UavPhase, UavStatus
from rover_link.transports.base import Frame

DBC_PATH = Path(__file__).with_name("coopland.dbc")

LANDING_FLAG_ID = 0x100
LANDING_QUEUE_ID = 0x101
LANDING_ENGAGE_ID = 0x102
LANDING_WINDOW_ID = 0x103
FLAG_PART_IDS = (LANDING_FLAG_ID, LANDING_QUEUE_ID, LANDING_ENGAGE_ID)
UAV_STATUS_BASE_ID = 0x200
MAX_UAV_ID = 0xFF
MAX_QUEUE_IDS = 6
FLAG_SEQ_BITS = 16
STATUS_SEQ_BITS = 16
ROVER_SEQ_BITS = 8
QUEUE_FLAG_SEQ_BITS = 8
TIMESTAMP_MODULO_MS = 1 << 32

# The five DBC messages one RoverState is split over, by name -> frame id.
ROVER_PARTS: dict[str, int] = {
    "RoverStateTime": 0x110,
    "RoverStatePosition": 0x111,
    "RoverStatePose": 0x112,
    "RoverStateVelocity": 0x113,
    "RoverStateAcceleration": 0x114,
}
_ROVER_PART_BY_ID = {frame_id: name for name, frame_id in ROVER_PARTS.items()}


class FrameDecodeError(ValueError):
    """A frame with one of our ids whose content cannot be one of our messages."""


PER_UAV_PART = "BO_ 513 UavStatus1:"
"""Where the DBC's generated per-UAV copies begin (scripts/dbc_per_uav.py): they tell CAN tools
each UAV's own ids; the codec needs only the base messages above them."""


@functools.cache
def load_dbc(path: Path = DBC_PATH, whole: bool = False) -> Database:
    """The message set, parsed once per process (strict: overlapping signals are refused).

    Without ``whole``, the per-UAV copies are left out: the same messages, a tenth of the
    parse time (it is paid by every process that speaks the link).
    """
    text = path.read_text(encoding="utf-8")
    if not whole:
        text = text.split(PER_UAV_PART, 1)[0]
    db = cantools.database.load_string(text, database_format="dbc", strict=True)
    assert isinstance(db, Database)
    return db


def wrapped(value: int, bits: int) -> int:
    return value % (1 << bits)


def is_newer(seq: int, last: int, bits: int) -> bool:
    """Serial-number arithmetic (RFC 1982): is ``seq`` after ``last`` on a wrapping counter?"""
    delta = (seq - last) % (1 << bits)
    return 0 < delta < (1 << (bits - 1))


def _timestamp_ms(t_s: float) -> int:
    return round(t_s * 1000.0) % TIMESTAMP_MODULO_MS


class SequenceCounter:
    """A sender's wrapping sequence number, one per message stream."""

    def __init__(self, bits: int, start: int = 0) -> None:
        self.bits = bits
        self._value = wrapped(start, bits)

    def next(self) -> int:
        value = self._value
        self._value = wrapped(value + 1, self.bits)
        return value


@dataclass(frozen=True, slots=True)
class FlagPart:
    seq: int
    t_s: float
    safe: bool
    cleared_uav_id: int | None


@dataclass(frozen=True, slots=True)
class IdListPart:
    """LandingQueue or LandingEngage (``frame_id`` says which): UAV ids tied to a flag's seq."""

    frame_id: int
    flag_seq: int
    ids: tuple[int, ...]


@dataclass(frozen=True, slots=True)
class WindowPart:
    flag_seq: int
    window: LandingWindow


@dataclass(frozen=True, slots=True)
class RoverPart:
    name: str
    seq: int
    signals: dict[str, float]


Part = FlagPart | IdListPart | WindowPart | RoverPart | UavStatus


class RoverLinkCodec:
    """Encodes the link's dataclasses into frames and decodes frames into parts."""

    def __init__(self, dbc_path: Path = DBC_PATH) -> None:
        db = load_dbc(dbc_path)
        self._flag = db.get_message_by_frame_id(LANDING_FLAG_ID)
        self._id_lists = {i: db.get_message_by_frame_id(i) for i in FLAG_PART_IDS[1:]}
        self._window = db.get_message_by_frame_id(LANDING_WINDOW_ID)
        self._status = db.get_message_by_frame_id(UAV_STATUS_BASE_ID)
        self._rover = {name: db.get_message_by_name(name) for name in ROVER_PARTS}
        choices = self._status.get_signal_by_name("Phase").choices or {}
        self._phase_by_number = {int(n): UavPhase[str(c)] for n, c in choices.items()}
        missing = set(UavPhase) - set(self._phase_by_number.values())
        if missing:
            names = sorted(p.name for p in missing)
            raise ValueError(f"{dbc_path}: Phase value table lacks {names}")

    @staticmethod
    def _encode(message: Message, signals: dict[str, object], frame_id: int | None = None) -> Frame:
        try:
            data = message.encode(signals, strict=True)
        except EncodeError as exc:
            raise ValueError(f"{message.name}: {exc}") from None
        return Frame(message.frame_id if frame_id is None else frame_id, data)

    def encode_flag(self, flag: LandingFlag) -> list[Frame]:
        """LandingFlag, LandingQueue and LandingEngage, tied together by the flag's seq.

        With a window, LandingWindow goes first: a receiver completes the flag on its
        last required part, and finds the window already there.
        """
        for name, ids in (("queue", flag.queue), ("engaged ids", flag.engaged_uav_ids)):
            if len(ids) > MAX_QUEUE_IDS:
                raise ValueError(f"{name}: {len(ids)}; the DBC holds at most {MAX_QUEUE_IDS}")
        cleared = 0 if flag.cleared_uav_id is None else flag.cleared_uav_id
        listed = (*flag.queue, *flag.engaged_uav_ids)
        if not 0 <= cleared <= MAX_UAV_ID or any(not 1 <= i <= MAX_UAV_ID for i in listed):
            raise ValueError(f"UAV ids must be 1..{MAX_UAV_ID}: {flag}")
        flag_frame = self._encode(
            self._flag,
            {
                "Safe": int(flag.safe),
                "ClearedUavId": cleared,
                "Seq": wrapped(flag.seq, FLAG_SEQ_BITS),
                "TimestampMs": _timestamp_ms(flag.t_s),
            },
        )
        lists = ((LANDING_QUEUE_ID, flag.queue), (LANDING_ENGAGE_ID, flag.engaged_uav_ids))
        frames = [flag_frame, *(self._encode_ids(i, flag.seq, ids) for i, ids in lists)]
        if flag.window is not None:
            frames.insert(0, self._encode_window(flag.seq, flag.window))
        return frames

    def _encode_window(self, flag_seq: int, window: LandingWindow) -> Frame:
        """Seconds rounded to the DBC's 0.01 s and capped at its range (a longer stretch is
        at least that long, which is all a UAV needs to know)."""
        top = self._window.get_signal_by_name("StraightLeft").maximum or 0.0
        values = (window.straight_left_s, window.next_straight_in_s, window.next_straight_s)
        if not all(math.isfinite(v) and v >= 0.0 for v in values):
            raise ValueError(f"LandingWindow: seconds must be finite and >= 0: {window}")
        left, next_in, length = (min(round(v, 2), top) for v in values)
        return self._encode(
            self._window,
            {
                "FlagSeq": wrapped(flag_seq, QUEUE_FLAG_SEQ_BITS),
                "StraightLeft": left,
                "NextStraightIn": next_in,
                "NextStraight": length,
            },
        )

    def _encode_ids(self, frame_id: int, flag_seq: int, ids: tuple[int, ...]) -> Frame:
        padded = (*ids, *([0] * (MAX_QUEUE_IDS - len(ids))))
        signals: dict[str, object] = {f"Id{k + 1}": uav for k, uav in enumerate(padded)}
        signals["FlagSeq"] = wrapped(flag_seq, QUEUE_FLAG_SEQ_BITS)
        signals["Count"] = len(ids)
        return self._encode(self._id_lists[frame_id], signals)

    def encode_rover_state(self, state: RoverState, seq: int) -> list[Frame]:
        """Five frames sharing ``seq``; raises ValueError if a value is outside the DBC's range."""
        s = wrapped(seq, ROVER_SEQ_BITS)
        (px, py, pz), (vx, vy, vz) = state.position_m, state.velocity_mps
        ax, ay, az = state.acceleration_mps2
        values: dict[str, dict[str, object]] = {
            "RoverStateTime": {"TimestampMs": _timestamp_ms(state.t_s)},
            "RoverStatePosition": {"PosX": px, "PosY": py},
            "RoverStatePose": {
                "PosZ": pz,
                "Heading": math.remainder(state.heading_rad, math.tau),
                "YawRate": state.yaw_rate_radps,
            },
            "RoverStateVelocity": {"VelX": vx, "VelY": vy, "VelZ": vz},
            "RoverStateAcceleration": {"AccX": ax, "AccY": ay, "AccZ": az},
        }
        return [self._encode(self._rover[name], {"Seq": s, **sig}) for name, sig in values.items()]

    def encode_status(self, status: UavStatus) -> Frame:
        """At 0x200 + uav_id: each UAV owns its identifier on a shared CAN bus."""
        if not 1 <= status.uav_id <= MAX_UAV_ID:
            raise ValueError(f"UAV id {status.uav_id} outside 1..{MAX_UAV_ID}")
        signals = {
            "UavId": status.uav_id,
            "Phase": status.phase.name,
            "Seq": wrapped(status.seq, STATUS_SEQ_BITS),
            "TimestampMs": _timestamp_ms(status.t_s),
        }
        return self._encode(self._status, signals, UAV_STATUS_BASE_ID + status.uav_id)

    def decode(self, frame: Frame) -> Part | None:
        """The part a frame carries; ``None`` for ids that are not ours."""
        frame_id = frame.arbitration_id
        if frame_id == LANDING_FLAG_ID:
            s = self._signals(self._flag, frame)
            cleared = int(s["ClearedUavId"])
            return FlagPart(
                seq=int(s["Seq"]),
                t_s=s["TimestampMs"] / 1000.0,
                safe=bool(s["Safe"]),
                cleared_uav_id=cleared or None,
            )
        if frame_id == LANDING_WINDOW_ID:
            s = self._signals(self._window, frame)
            window = LandingWindow(s["StraightLeft"], s["NextStraightIn"], s["NextStraight"])
            return WindowPart(flag_seq=int(s["FlagSeq"]), window=window)
        if frame_id in self._id_lists:
            message = self._id_lists[frame_id]
            s = self._signals(message, frame)
            count = int(s["Count"])
            ids = tuple(int(s[f"Id{k + 1}"]) for k in range(MAX_QUEUE_IDS))
            if count > MAX_QUEUE_IDS or 0 in ids[:count] or any(ids[count:]):
                raise FrameDecodeError(f"{message.name}: inconsistent count {count} for ids {ids}")
            return IdListPart(frame_id, flag_seq=int(s["FlagSeq"]), ids=ids[:count])
        if frame_id in _ROVER_PART_BY_ID:
            name = _ROVER_PART_BY_ID[frame_id]
            s = self._signals(self._rover[name], frame)
            return RoverPart(name=name, seq=int(s.pop("Seq")), signals=s)
        if UAV_STATUS_BASE_ID < frame_id <= UAV_STATUS_BASE_ID + MAX_UAV_ID:
            s = self._signals(self._status, frame)
            uav_id = int(s["UavId"])
            if uav_id != frame_id - UAV_STATUS_BASE_ID:
                raise FrameDecodeError(f"UavStatus from UAV {uav_id} sent at id {frame_id:#x}")
            phase = self._phase_by_number.get(int(s["Phase"]))
            if phase is None:
                raise FrameDecodeError(f"UavStatus: unknown phase {int(s['Phase'])}")
            return UavStatus(
                t_s=s["TimestampMs"] / 1000.0, uav_id=uav_id, phase=phase, seq=int(s["Seq"])
            )
        return None

    @staticmethod
    def _signals(message: Message, frame: Frame) -> dict[str, float]:
        if len(frame.data) != message.length:
            raise FrameDecodeError(
                f"{message.name}: {len(frame.data)} bytes, expected {message.length}"
            )
        try:
            decoded = message.decode(frame.data, decode_choices=False, scaling=True)
        except DecodeError as exc:
            raise FrameDecodeError(f"{message.name}: {exc}") from None
        assert isinstance(decoded, dict)
        return {name: float(value) for name, value in decoded.items()}  # type: ignore[arg-type]


def rover_state_from_parts(parts: dict[str, dict[str, float]]) -> RoverState:
    t, p, o = parts["RoverStateTime"], parts["RoverStatePosition"], parts["RoverStatePose"]
    v, a = parts["RoverStateVelocity"], parts["RoverStateAcceleration"]
    return RoverState(
        t_s=t["TimestampMs"] / 1000.0,
        position_m=(p["PosX"], p["PosY"], o["PosZ"]),
        velocity_mps=(v["VelX"], v["VelY"], v["VelZ"]),
        acceleration_mps2=(a["AccX"], a["AccY"], a["AccZ"]),
        heading_rad=o["Heading"],
        yaw_rate_radps=o["YawRate"],
    )


class SequenceFilter:
    """Passes a stream's messages only in order, once each.

    A counter that has been silent longer than ``restart_after_s`` (receiver
    clock) starts afresh with whatever comes next: the sender may have
    restarted, and a wrapped 8-bit counter says nothing after a long gap.
    Replays by a third party are the radio layer's job (MAC + packet counter).
    """

    def __init__(self, bits: int, restart_after_s: float) -> None:
        self.bits = bits
        self.restart_after_s = restart_after_s
        self._last: tuple[int, float] | None = None

    def accept(self, seq: int, received_s: float) -> bool:
        if self._last is not None:
            last_seq, last_s = self._last
            recent = received_s - last_s <= self.restart_after_s
            if recent and not is_newer(seq, last_seq, self.bits):
                return False
        self._last = (seq, received_s)
        return True


@dataclass
class AssemblerStats:
    """What the receiving side made of the frames it was fed."""

    frames: int = 0
    unknown_id: int = 0
    undecodable: int = 0
    out_of_order: int = 0
    incomplete: int = 0
    flags: int = 0
    rover_states: int = 0
    statuses: int = 0


@dataclass
class _RoverAssembly:
    seq: int
    first_s: float
    parts: dict[str, dict[str, float]] = field(default_factory=dict)


LinkMessage = LandingFlag | RoverState | UavStatus


class FrameAssembler:
    """Receiver-side state: frames in, whole, in-order messages out.

    Pure (no clock, no I/O): the caller passes the time each frame was
    received, so the emulator, the daemon and the tests all drive it alike.
    Parts of one message must share their seq and arrive within
    ``max_age_s`` of each other; a part of a newer sample abandons an
    unfinished older one (counted as incomplete), so a lost or mismatched
    part never produces a message made of two samples.
    """

    def __init__(self, max_age_s: float, codec: RoverLinkCodec | None = None) -> None:
        self.codec = codec if codec is not None else RoverLinkCodec()
        self.max_age_s = max_age_s
        self.stats = AssemblerStats()
        self._flag_parts: dict[int, tuple[FlagPart | IdListPart, float]] = {}
        self._window_part: tuple[WindowPart, float] | None = None
        self._rover: _RoverAssembly | None = None
        self._flag_seq = SequenceFilter(FLAG_SEQ_BITS, max_age_s)
        self._rover_seq = SequenceFilter(ROVER_SEQ_BITS, max_age_s)
        self._status_seq: dict[int, SequenceFilter] = {}

    def feed(self, frame: Frame, received_s: float) -> LinkMessage | None:
        """The message this frame completes, if any."""
        self.stats.frames += 1
        try:
            part = self.codec.decode(frame)
        except FrameDecodeError:
            self.stats.undecodable += 1
            return None
        if part is None:
            self.stats.unknown_id += 1
            return None
        if isinstance(part, UavStatus):
            return self._on_status(part, received_s)
        if isinstance(part, RoverPart):
            return self._on_rover_part(part, received_s)
        if isinstance(part, WindowPart):
            self._window_part = (part, received_s)
            return None
        return self._on_flag_part(part, received_s)

    def _on_status(self, status: UavStatus, received_s: float) -> UavStatus | None:
        seq_filter = self._status_seq.setdefault(
            status.uav_id, SequenceFilter(STATUS_SEQ_BITS, self.max_age_s)
        )
        if not seq_filter.accept(status.seq, received_s):
            self.stats.out_of_order += 1
            return None
        self.stats.statuses += 1
        return status

    def _on_flag_part(self, part: FlagPart | IdListPart, received_s: float) -> LandingFlag | None:
        frame_id = LANDING_FLAG_ID if isinstance(part, FlagPart) else part.frame_id
        if frame_id in self._flag_parts:
            self.stats.incomplete += 1
        parts = self._flag_parts
        parts[frame_id] = (part, received_s)
        if len(parts) < len(FLAG_PART_IDS):
            return None
        (flag, flag_s) = parts[LANDING_FLAG_ID]
        (queue, queue_s), (engaged, engaged_s) = (parts[i] for i in FLAG_PART_IDS[1:])
        assert isinstance(flag, FlagPart)
        assert isinstance(queue, IdListPart) and isinstance(engaged, IdListPart)
        seq8 = wrapped(flag.seq, QUEUE_FLAG_SEQ_BITS)
        if queue.flag_seq != seq8 or engaged.flag_seq != seq8:
            return None
        times = (flag_s, queue_s, engaged_s)
        if max(times) - min(times) > self.max_age_s:
            return None
        parts.clear()
        if not self._flag_seq.accept(flag.seq, received_s):
            self.stats.out_of_order += 1
            return None
        self.stats.flags += 1
        window, self._window_part = self._window_part, None
        matched = (
            window is not None
            and window[0].flag_seq == seq8
            and max(times) - window[1] <= self.max_age_s
        )
        return LandingFlag(
            t_s=flag.t_s,
            safe=flag.safe,
            cleared_uav_id=flag.cleared_uav_id,
            queue=queue.ids,
            seq=flag.seq,
            engaged_uav_ids=engaged.ids,
            window=window[0].window if matched and window is not None else None,
        )

    def _on_rover_part(self, part: RoverPart, received_s: float) -> RoverState | None:
        assembly = self._rover
        if (
            assembly is None
            or assembly.seq != part.seq
            or received_s - assembly.first_s > self.max_age_s
        ):
            if assembly is not None:
                self.stats.incomplete += 1
            assembly = self._rover = _RoverAssembly(seq=part.seq, first_s=received_s)
        assembly.parts[part.name] = part.signals
        if len(assembly.parts) < len(ROVER_PARTS):
            return None
        self._rover = None
        if not self._rover_seq.accept(part.seq, received_s):
            self.stats.out_of_order += 1
            return None
        self.stats.rover_states += 1
        return rover_state_from_parts(assembly.parts)
