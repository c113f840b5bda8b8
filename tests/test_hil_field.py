"""The field realism profile in hil: the same models as fast mode, at the real boundaries.

One real-time flight (the companion and rover daemon as processes, the real
MAVSDK against the emulated PX4) of a paper scenario under
``[realism] profile = "field"``: what PX4 streams over MAVLink is its
EKF2-like estimate, off the truth by the model's magnitudes; the camera
stream comes through the pipeline's latency; the radio loses datagrams;
and the UAV still lands with nothing unsafe. The companion's service config
is checked (without flying) to hold what fast mode configures for the same
UAV — its slightly wrong calibration, the camera's nominal latency, the
rotor radius — and nothing of the emulator's truth.
"""

from __future__ import annotations

import asyncio
import math
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from companion.service.config import ConfigError, parse_service_config
from emulator.fast_uav import pipeline_config, start_state
from emulator.hil_configs import HilKeys, companion_tables, toml_text
from emulator.hil_rover_feed import RoverFeed
from emulator.hil_runner import HilRun
from emulator.loopback_ports import free_udp_port
from emulator.mavlink_frames import euler_world_from_ned, world_from_ned
from emulator.px4.autopilot import Px4Autopilot
from emulator.px4.mavlink_link import EmulatedPx4
from emulator.realism import FIELD
from emulator.realism.rover_broadcast import RoverBroadcast
from emulator.realism.uav_realism import UavRealism
from emulator.rover_motion import RoverMotion
from emulator.scenario_loader import parse_scenario

REPO = Path(__file__).resolve().parents[1]


def field_scenario(name: str, profile: str = "field", **top):
    data = tomllib.loads((REPO / f"scenarios/{name}.toml").read_text())
    data.update({"realism": {"profile": profile}, **top})
    return parse_scenario(data, f"{name} ({profile})")


@pytest.mark.parametrize("profile", ["field", "ideal"])
def test_the_hil_companion_is_configured_as_fast_mode_configures_it(profile, tmp_path):
    scenario = field_scenario("paper-6b-straight-2mps", profile)
    (spec,) = scenario.uavs
    realism = UavRealism(scenario, 0, RoverMotion(scenario.rover))
    ports = [free_udp_port() for _ in range(4)]  # written down only: nothing binds them
    mavlink_port, radio_port, daemon_port, camera_port = ports
    tables = companion_tables(
        spec, scenario, "cooperative", mavlink_port, radio_port, daemon_port,
        HilKeys.generate([spec.id]), camera_port, realism=realism,
    )  # fmt: skip
    text = toml_text(tables)
    service = parse_service_config(tomllib.loads(text), "hil.toml", tmp_path)
    fast = realism.companion_config(pipeline_config(spec, scenario))
    assert service.pipeline_config().vision == fast.vision
    assert service.pipeline_config().controller == fast.controller
    if profile == "ideal":  # nothing to tell: the pinhole of the field of view
        assert "focal_px" not in text and "rotor_radius_m" not in text
    else:
        intrinsics = service.pipeline_config().vision.camera.intrinsics
        pinhole = (
            0.5 * scenario.camera.width_px / math.tan(math.radians(0.5 * scenario.camera.hfov_deg))
        )
        off = abs(intrinsics.focal_px / pinhole - 1.0)  # measured, a little wrong: never the truth
        assert off == pytest.approx(FIELD.calibration_focal_error)
        assert service.pipeline_config().vision.capture_latency_s == FIELD.camera_latency_s


def test_the_calibration_keys_are_checked_like_every_other_key(tmp_path):
    scenario = field_scenario("paper-6b-straight-2mps")
    (spec,) = scenario.uavs
    realism = UavRealism(scenario, 0, RoverMotion(scenario.rover))
    ports = [free_udp_port() for _ in range(4)]
    tables = companion_tables(spec, scenario, "cooperative", *ports[:3],
                              HilKeys.generate([spec.id]), ports[3], realism=realism)  # fmt: skip
    tables["vision"].update(focal_px=-1.0, principal_px=[320.0], capture_latency_s=5.0)
    tables["vehicle"]["rotor_radius_m"] = -0.1
    with pytest.raises(ConfigError) as refused:
        parse_service_config(tomllib.loads(toml_text(tables)), "hil.toml", tmp_path)
    named = " ".join(refused.value.errors)
    for key in ("focal_px", "principal_px", "capture_latency_s", "rotor_radius_m"):
        assert key in named
    assert len(refused.value.errors) == 4


class _Tap(asyncio.DatagramProtocol):
    """A ground station's ear on the emulated PX4: each LOCAL_POSITION_NED beside the truth."""

    def __init__(self, vehicle: EmulatedPx4) -> None:
        self.vehicle = vehicle
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.position: list[tuple[np.ndarray, np.ndarray]] = []  # (wire − truth) position, velocity
        self.heading_deg: list[float] = []

    def datagram_received(self, data: bytes, addr: tuple[str | object, int]) -> None:
        truth = self.vehicle.state  # the step the message was sent on, or the one after it
        for msg in self.parser.parse_buffer(data) or []:
            kind = msg.get_type()
            if kind == "LOCAL_POSITION_NED":
                wire_p = np.array(world_from_ned((msg.x, msg.y, msg.z)))
                wire_v = np.array(world_from_ned((msg.vx, msg.vy, msg.vz)))
                self.position.append((wire_p - truth.position_m, wire_v - truth.velocity_mps))
            elif kind == "ATTITUDE":
                _, _, yaw = euler_world_from_ned(msg.roll, msg.pitch, msg.yaw)
                error = (yaw - truth.yaw_rad + math.pi) % (2 * math.pi) - math.pi
                self.heading_deg.append(math.degrees(error))


async def _listen(run: HilRun, taps: list[_Tap]) -> None:
    """Once the vehicle is up, open a second MAVLink link on its PX4 (as SITL's GCS link)."""
    while not run.uavs:
        await asyncio.sleep(0.05)
    vehicle = run.uavs[0].vehicle
    port = free_udp_port()
    tap = _Tap(vehicle)
    loop = asyncio.get_running_loop()
    transport, _ = await loop.create_datagram_endpoint(lambda: tap, local_addr=("127.0.0.1", port))
    gcs = EmulatedPx4(vehicle.system_id, port, autopilot=vehicle.autopilot, clock=time.monotonic)
    taps.append(tap)
    await gcs.start()
    try:
        await asyncio.Event().wait()
    finally:
        await gcs.stop()
        transport.close()


def _white(series: np.ndarray) -> np.ndarray:
    """The white part's σ per axis: successive samples differ by √2 σ (the bias is slow)."""
    return np.std(np.diff(series, axis=0), axis=0) / math.sqrt(2.0)


@pytest.mark.slow  # real time, ~30 s: CI runs it on one Python (tests/conftest.py)
@pytest.mark.asyncio
@pytest.mark.timeout(150)
async def test_hil_field_px4_streams_its_estimate_and_the_uav_still_lands_safely():
    scenario = field_scenario("paper-6a-straight-1mps", max_time_s=45.0, estimator="cooperative")
    run = HilRun(scenario)
    taps: list[_Tap] = []
    listener = asyncio.create_task(_listen(run, taps))
    try:
        out = await asyncio.wait_for(run.run(asyncio.Event()), 120.0)
    finally:
        listener.cancel()
        await asyncio.gather(listener, return_exceptions=True)
        run.cleanup(keep=False)
    (uav,) = out["uavs"]
    # (b) It lands, and nothing unsafe happened on the way.
    assert out["unsafe"] == 0 and uav["outcome"] == "landed", uav
    assert uav["touchdown_error_m"] < 0.5
    # (a) What PX4 streams is the estimate: off the truth by the model's magnitudes.
    (tap,) = taps
    assert len(tap.position) > 300
    position = np.array([p for p, _ in tap.position])
    velocity = np.array([v for _, v in tap.position])
    white_p = _white(position)  # measured: 0.103, 0.100, 0.098 m; velocity 0.051, 0.048, 0.052
    assert white_p[:2] == pytest.approx([FIELD.position_white_m] * 2, rel=0.3)
    assert white_p[2] == pytest.approx(FIELD.height_white_m, rel=0.3)
    assert _white(velocity) == pytest.approx([FIELD.velocity_white_mps] * 3, rel=0.3)
    bias = position.mean(axis=0)  # the Gauss–Markov bias and baro drift, over one short flight
    assert np.all(np.abs(bias[:2]) < 4 * FIELD.position_bias_m)
    assert abs(bias[2]) < 4 * FIELD.height_drift_m
    heading = np.array(tap.heading_deg)  # a slow wander within its bound, no white part
    assert abs(heading.mean()) < 4 * FIELD.heading_error_deg
    assert _white(heading[:, None])[0] < 0.2
    # The field camera came through its pipeline's latency; the radio lost datagrams.
    camera = run.uavs[0].camera
    assert camera is not None and camera.delivery is not None and camera.published > 100
    latencies = np.array(camera.delivery.latencies_s)  # measured: 59.2 ms ± 10.1 ms
    assert latencies.mean() == pytest.approx(FIELD.camera_latency_s, abs=0.005)
    assert latencies.std() == pytest.approx(FIELD.camera_latency_jitter_s, rel=0.3)
    (relay,) = run._relays
    lost = relay.dropped / (relay.dropped + relay.forwarded)  # measured: 80 of 1600, 5.0 %
    assert lost == pytest.approx(FIELD.link_loss, abs=0.025)


def _autopilot(scenario, motion):
    """A field PX4 holding its station, as hil's world steps it (200 Hz)."""
    realism = UavRealism(scenario, 0, motion)
    start = start_state(scenario.uavs[0], motion.state_at(0.0))
    return Px4Autopilot(1, realism.airframe(start), estimate=realism.estimate_fn(),
                        start_airborne=True)  # fmt: skip


def test_the_truth_feed_is_an_oracle_of_the_relative_state_the_others_hear_the_rover():
    scenario = field_scenario("paper-6a-straight-1mps")
    motion = RoverMotion(scenario.rover)
    autopilot = _autopilot(scenario, motion)
    broadcast = RoverBroadcast(scenario.realism, scenario.seed)
    oracle = RoverFeed(broadcast, "truth", [autopilot])
    errors, shifts = [], []
    for k in range(1, 1601):  # 8 s
        t = k / 200.0
        autopilot.step(t, 1 / 200.0)
        if k % 4:
            continue  # the feed runs at 50 Hz
        rover = motion.state_at(t)
        seen, real = autopilot.reported(), autopilot.airframe.telemetry(t)
        errors.append(np.subtract(seen.position_m, real.position_m))
        shifts.append(np.subtract(oracle(rover).position_m, rover.position_m))
    slow = np.mean(errors[-100:], axis=0)  # the bias and drift over the last 2 s
    assert np.linalg.norm(slow) > 0.1  # the field estimate is off, so the shift matters
    assert np.abs(shifts[-1] - slow).max() < 0.1  # shifted by it (measured: 0.04 m off)
    assert np.std(np.diff(shifts[-100:], axis=0), axis=0).max() < 0.01  # not by white noise
    # Camera estimators hear the rover's own navigation; several UAVs: no single oracle.
    rover = motion.state_at(8.0)
    assert RoverFeed(broadcast, "cooperative", [autopilot])(rover) == broadcast(rover)
    two = RoverFeed(broadcast, "truth", [autopilot, _autopilot(scenario, motion)])
    assert two(rover) == rover
