"""The SDRE error state X (eq. 2–6) for the automaton's current reference.

Errors are reference − UAV (the paper's rover − drone), rotated into the
UAV's heading frame (yaw only: the attitude loop keeps roll and pitch small,
and the heading frame is what the pitch/roll mapping of eq. 12–13 needs).

The reference depends on the mode:
  * HOVER_TRACK — a station fixed in the rover's frame (paper: 8 m behind,
    ±4 m to the side, 10 m above), moving with the rover, so the UAV keeps
    the rover in view and out of the way; or, for the UAV that is cleared
    but waiting for a safe stretch, close behind the pad at the height it
    holds (``CloseTrack``);
  * TAKEOFF, GOAL — a fixed waypoint, given as the estimate itself;
  * LAND — the pad centre, but the altitude reference is gated by a glide
    cone: the UAV may be at most ``cone_slope`` × (horizontal error −
    ``capture_radius_m``) above the pad, so it descends only as it closes in
    and the target stays ahead of the forward-tilted camera. The horizontal
    error counts ``closing_lookahead_s`` of relative motion on top, so a UAV
    still sliding over the pad is not yet 'there' (faded out over the last
    ``final_height_m``, where the pad is below the camera's view). Once inside the
    capture radius the reference sinks ``sink_m`` below the pad — by default
    without end, at the touchdown speed, until the autopilot reports the
    touchdown: the height above the pad is an estimate (a barometer drifts by
    half a metre, SPEC §5.6), and a reference that stops at an estimated
    surface leaves the UAV hovering a hand's width above the real one while
    the rover drives away — seen in the field profile before this. A UAV
    that finds itself ``miss_depth_m`` below the pad's top, still sinking
    faster than ``miss_sink_mps``, without a touchdown has missed the pad,
    and climbs back to ``final_height_m``. The
    descent speed itself is bounded by ``vertical_reference``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.control.vertical_reference import VerticalReference
from companion.messages import FlightMode, TargetEstimate, VehicleTelemetry


@dataclass(frozen=True)
class GlideCone:
    cone_slope: float = 1.0
    capture_radius_m: float = 0.25
    sink_m: float = math.inf
    closing_lookahead_s: float = 1.0
    final_height_m: float = 0.6
    bearing_blend_m: float = 0.5
    miss_depth_m: float = 0.25
    miss_sink_mps: float = 0.1
    short_leg_s: float = 10.0
    short_leg_lookahead_s: float = 0.5
    """On a straight stretch shorter than ``short_leg_s`` (the rover's landing window, issue
    15.4) the closing look-ahead is ``short_leg_lookahead_s``: after a corner the UAV is
    1-2.5 m behind the pad, and with the full second it held its height until it had all
    but stopped closing, 1.5-2 s of a 4 s leg, and went around every leg when the rest of
    the descent no longer fitted (the staircase at 5 m/s, 2 m/s gusts: 18/21 landed in
    60 s, 21/21 with 0.5 s). On a road with no end in sight the full second stays."""


@dataclass(frozen=True)
class CloseTrack:
    """How a cleared UAV waits out an unsafe stretch (paper Fig. 5a, hover-track).

    It holds the height it had when the flag dropped (within
    [``min_height_m``, its station height]) and follows the pad from behind
    at ``behind_per_height`` × height (at least ``min_behind_m``), which keeps
    the pad ahead of the forward-tilted camera and lets the next safe
    stretch finish the descent instead of starting it again from 10 m — the
    paper lands on sides as short as 2 m this way.
    """

    min_height_m: float = 1.0
    behind_per_height: float = 0.2
    min_behind_m: float = 0.2


@dataclass(frozen=True)
class Station:
    """Where a UAV waits: in the rover's frame (x forward, y left), height above the pad."""

    behind_m: float = 8.0
    left_m: float = 0.0
    height_m: float = 10.0


def rotate_to_heading(vec_x: float, vec_y: float, yaw_rad: float) -> tuple[float, float]:
    """World (x, y) → the frame turned by ``yaw_rad`` (x along the heading)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return c * vec_x + s * vec_y, -s * vec_x + c * vec_y


def wrap_angle(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def _behind_rover(
    rel_p: np.ndarray, rel_v: np.ndarray, estimate: TargetEstimate, behind_m: float, left_m: float
) -> None:
    """Shift pad-relative position/velocity (in place) to a point fixed in the rover's frame."""
    c, s = math.cos(estimate.rover_heading_rad), math.sin(estimate.rover_heading_rad)
    off_x = -behind_m * c - left_m * s
    off_y = -behind_m * s + left_m * c
    omega = estimate.rover_yaw_rate_radps
    rel_p += np.array([off_x, off_y, 0.0])
    rel_v += np.array([-omega * off_y, omega * off_x, 0.0])


def reference_offset(
    mode: FlightMode,
    estimate: TargetEstimate,
    station: Station,
    cone: GlideCone,
    hold_height_m: float | None = None,
    close: CloseTrack | None = None,
    straight_left_s: float | None = None,
) -> tuple[np.ndarray, np.ndarray, float | None]:
    """Reference − UAV position and velocity (world frame), and the target height above the pad.

    ``hold_height_m`` is the height the UAV had when it entered this mode:
    the ceiling of a descent in LAND, the height held in HOVER_TRACK while
    cleared; ``None`` in HOVER_TRACK means "not cleared: go to the station".

    The height is ``None`` for waypoint modes, whose z error is already in
    the estimate; otherwise the vertical components returned are relative to
    the pad and the caller regulates to the (rate-limited) target height.
    """
    rel_p = np.array(estimate.rel_position_m, dtype=float)
    rel_v = np.array(estimate.rel_velocity_mps, dtype=float)
    if mode in (FlightMode.TAKEOFF, FlightMode.GOAL):
        return rel_p, rel_v, None  # the estimate already points at the waypoint
    if mode is FlightMode.LAND:
        horizontal = math.hypot(rel_p[0], rel_p[1])
        # The closing look-ahead fades out over the last ``final_height_m``: there the
        # pad has left the camera's view, the relative velocity is a prediction that
        # only grows worse, and hovering a hand's width above the pad while it drifts
        # is the one thing not to do.
        fade = min(1.0, max(0.0, -rel_p[2]) / cone.final_height_m)
        short = straight_left_s is not None and straight_left_s < cone.short_leg_s
        lookahead = cone.short_leg_lookahead_s if short else cone.closing_lookahead_s
        closing = math.hypot(rel_v[0], rel_v[1]) * lookahead * fade
        gate = max(0.0, horizontal + closing - cone.capture_radius_m)
        target_height = cone.cone_slope * gate if gate > 0.0 else -cone.sink_m
        if -rel_p[2] < -cone.miss_depth_m and rel_v[2] > cone.miss_sink_mps:
            # Well below the pad's top, still sinking, no touchdown reported: the pad is
            # not under us (a blind descent drifted off it). Climb back to where the camera
            # sees it. A UAV resting on the pad (the land detector takes a moment, and the
            # height may read a little low) does not sink, so it stays.
            target_height = cone.final_height_m
        # The cone is followed both ways (a UAV that falls behind climbs back
        # up to it), but never above the height the descent started from.
        ceiling = -rel_p[2] if hold_height_m is None else hold_height_m
        return rel_p, rel_v, min(ceiling, target_height)
    if hold_height_m is not None and close is not None:
        # HOVER_TRACK while cleared: stay close, at the held height.
        height = min(station.height_m, max(close.min_height_m, hold_height_m))
        behind = max(close.min_behind_m, close.behind_per_height * height)
        _behind_rover(rel_p, rel_v, estimate, behind, 0.0)
        return rel_p, rel_v, height
    # HOVER_TRACK, not cleared: wait at the station.
    _behind_rover(rel_p, rel_v, estimate, station.behind_m, station.left_m)
    return rel_p, rel_v, station.height_m


def yaw_reference(
    mode: FlightMode, estimate: TargetEstimate, rel_p: np.ndarray, cone: GlideCone
) -> float:
    """The heading to hold: the rover's, except while a descent still has ground to cover.

    In LAND the camera must keep the pad in view, and the pad lies along the
    line of sight, not along the rover's heading: after a corner the two
    differ by tens of degrees, and a vision-only heading estimate lags the
    corner too. So the yaw reference turns to the bearing of the pad while
    it is more than ``bearing_blend_m`` beyond the capture radius away, and
    blends back to the rover's heading as the UAV closes in (straight
    behind the rover the two agree).
    """
    heading = estimate.rover_heading_rad
    if mode is not FlightMode.LAND:
        return heading
    horizontal = math.hypot(rel_p[0], rel_p[1])
    weight = min(1.0, max(0.0, (horizontal - cone.capture_radius_m) / cone.bearing_blend_m))
    if weight <= 0.0:
        return heading
    bearing = math.atan2(rel_p[1], rel_p[0])
    return wrap_angle(heading + weight * wrap_angle(bearing - heading))


def error_state(
    mode: FlightMode,
    telemetry: VehicleTelemetry,
    estimate: TargetEstimate,
    station: Station,
    cone: GlideCone,
    vertical: VerticalReference,
    hold_height_m: float | None = None,
    close: CloseTrack | None = None,
    straight_left_s: float | None = None,
) -> np.ndarray:
    """X = [e_x, ė_x, e_y, ė_y, e_z, ė_z, e_ψ] in the UAV's heading frame.

    ``straight_left_s``: the straight road the rover has left, where it knows its route
    (``GlideCone.short_leg_s``); None where it does not.
    """
    rel_p, rel_v, target_height = reference_offset(
        mode, estimate, station, cone, hold_height_m, close, straight_left_s
    )
    if target_height is None:
        vertical.reset()
        e_z, e_z_dot = rel_p[2], rel_v[2]
    else:
        height = -rel_p[2]
        ref_height, ref_rate = vertical.update(telemetry.t_s, target_height, height)
        e_z, e_z_dot = ref_height - height, ref_rate + rel_v[2]
    yaw = telemetry.yaw_rad
    e_x, e_y = rotate_to_heading(rel_p[0], rel_p[1], yaw)
    v_x, v_y = rotate_to_heading(rel_v[0], rel_v[1], yaw)
    e_yaw = wrap_angle(yaw_reference(mode, estimate, rel_p, cone) - yaw)
    return np.array([e_x, v_x, e_y, v_y, e_z, e_z_dot, e_yaw])
