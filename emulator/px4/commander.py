"""PX4's commander: arming, mode switching and its refusals, and the failsafes.

Who may switch the mode, and when PX4 says no:

* a companion or ground station (DO_SET_MODE, NAV_TAKEOFF, NAV_LAND,
  NAV_RETURN_TO_LAUNCH): Offboard only while a setpoint is younger than
  COM_OF_LOSS_T (PX4 checks the last one's age) and not refused by fault
  injection; the manual modes (Position, Altitude, Manual, Stabilized,
  Acro) only with an RC transmitter connected, as PX4 requires manual
  control for them; Mission only with a mission; the rest always.
* the pilot's RC mode switch (``rc_switch``): obeyed at once, Offboard
  again only with a setpoint stream.

Arming is refused in the air, with Offboard selected but no stream, and
when fault injection says the pre-flight checks failed; disarming is
refused in the air unless forced. Failsafes, one table (``FAILSAFES``),
checked every physics step: offboard loss (no setpoint for
``COM_OF_LOSS_T``) runs ``COM_OBL_RC_ACT``. Auto-disarm:
``COM_DISARM_LAND`` after landing, ``COM_DISARM_PRFLT`` when armed and
never flown; battery, geofence and RC loss (``check_failsafes``). Status
texts go to ``on_status`` (MAVLink STATUSTEXT).
"""

from __future__ import annotations

import enum
from collections.abc import Callable

from emulator.px4 import modes
from emulator.px4.modes import Px4Mode
from emulator.px4.params import OffboardLossAction, Px4Params


class MavResult(enum.IntEnum):
    """MAV_RESULT: what a COMMAND_ACK carries back."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class Severity(enum.IntEnum):
    """MAV_SEVERITY of a STATUSTEXT."""

    CRITICAL = 2
    WARNING = 4
    INFO = 6


MANUAL_MODES = (modes.POSCTL, modes.ALTCTL, modes.MANUAL, modes.STABILIZED, modes.ACRO)
"""Modes flown from the sticks: PX4 needs manual control (an RC or a joystick) for them."""

LOSS_ACTION_MODE: dict[OffboardLossAction, Px4Mode | None] = {
    OffboardLossAction.POSITION: modes.POSCTL,
    OffboardLossAction.ALTITUDE: modes.ALTCTL,
    OffboardLossAction.MANUAL: modes.MANUAL,
    OffboardLossAction.RETURN: modes.AUTO_RTL,
    OffboardLossAction.LAND: modes.AUTO_LAND,
    OffboardLossAction.HOLD: modes.HOLD,
    OffboardLossAction.TERMINATE: None,
    OffboardLossAction.DISARM: None,
}
FAILSAFES = (
    ("offboard setpoints older than COM_OF_LOSS_T", "COM_OBL_RC_ACT"),
    ("battery below BAT_CRIT_THR (BAT_EMERGEN_THR: Land)", "COM_LOW_BAT_ACT"),
    ("farther than GF_MAX_HOR_DIST from home or higher than GF_MAX_VER_DIST", "GF_ACTION"),
    ("RC lost for COM_RC_LOSS_T while the pilot flies (a manual mode)", "NAV_RCL_ACT"),
)
"""Condition → action, the table the docs mirror."""

GF_ACTION_MODE: dict[int, Px4Mode | None] = {
    2: modes.HOLD, 3: modes.AUTO_RTL, 4: None, 5: modes.AUTO_LAND
}  # fmt: skip
NAV_RCL_ACT_MODE: dict[int, Px4Mode | None] = {
    1: modes.HOLD, 2: modes.AUTO_RTL, 3: modes.AUTO_LAND, 5: None, 6: None
}  # fmt: skip

StatusFn = Callable[[Severity, str], None]


def _no_status(severity: Severity, text: str) -> None:
    return None


class Commander:
    """Arming state and mode of one vehicle; ``enter_mode`` is the navigator's activation."""

    def __init__(
        self,
        mode: Px4Mode,
        armed: bool,
        enter_mode: Callable[[Px4Mode], None],
        on_status: StatusFn = _no_status,
    ) -> None:
        self.mode = mode
        self.armed = armed
        self.refuse_arming = False
        self.refuse_offboard = False
        self.rc_connected = False
        self.has_mission = False
        self.armed_for_s = 0.0
        self.flew_since_arming = armed
        self.offboard_losses = 0
        self.rc_lost_since_s: float | None = None
        """When the pilot's RC signal stopped (fault injection), None while it is there."""
        self._latched: set[str] = set()
        self._enter_mode = enter_mode
        self.on_status = on_status

    # ---------------------------------------------------------------- mode

    def switch(self, mode: Px4Mode) -> None:
        """Enter ``mode`` unconditionally (the checks are the callers')."""
        self._enter_mode(mode)
        self.mode = mode

    def mode_refusal(self, mode: Px4Mode | None, offboard_ok: bool) -> str | None:
        """Why a companion's DO_SET_MODE to ``mode`` is refused, or None if PX4 takes it."""
        if mode is None:
            return "unknown mode"
        if mode == modes.OFFBOARD and (self.refuse_offboard or not offboard_ok):
            return "offboard signal not available"
        if mode in MANUAL_MODES and not self.rc_connected:
            return "no manual control input"
        if mode == modes.AUTO_MISSION and not self.has_mission:
            return "no valid mission"
        if mode == modes.AUTO_TAKEOFF and not self.armed:
            return "not armed"
        if mode in (modes.AUTO_READY, modes.AUTO_FOLLOW_TARGET, modes.ORBIT):
            return "mode not available"
        return None

    def request_mode(self, mode: Px4Mode | None, offboard_ok: bool) -> MavResult:
        """DO_SET_MODE from a companion or ground station: ACCEPTED (switched) or DENIED."""
        reason = self.mode_refusal(mode, offboard_ok)
        if reason is not None:
            self.on_status(Severity.CRITICAL, f"Switching mode denied: {reason}")
            return MavResult.DENIED
        assert mode is not None
        if mode != self.mode:
            self.switch(mode)
        return MavResult.ACCEPTED

    def rc_switch(self, mode: Px4Mode, offboard_ok: bool) -> bool:
        """The pilot's RC mode switch: obeyed at once (Offboard only with a stream)."""
        self.rc_connected = True
        if mode == modes.OFFBOARD and (self.refuse_offboard or not offboard_ok):
            return False
        if mode != self.mode:
            self.switch(mode)
        return True

    # ---------------------------------------------------------------- arming

    def arming_refusal(self, landed: bool, offboard_ok: bool) -> str | None:
        """PX4's pre-arm checks as far as they apply here, or None when arming is allowed."""
        if self.refuse_arming:
            return "preflight checks failed"
        if not landed:
            return "not landed"
        if self.mode == modes.OFFBOARD and not offboard_ok:
            return "offboard signal lost"
        if self.mode in MANUAL_MODES and not self.rc_connected:
            return "no manual control input"
        return None

    def request_arm(self, landed: bool, offboard_ok: bool, force: bool) -> MavResult:
        if self.armed:
            return MavResult.ACCEPTED
        reason = self.arming_refusal(landed, offboard_ok)
        if reason and not force:
            self.on_status(Severity.CRITICAL, f"Arming denied: {reason}")
            return MavResult.DENIED
        self.armed = True
        self.armed_for_s = 0.0
        self.flew_since_arming = False
        return MavResult.ACCEPTED

    def request_disarm(self, landed: bool, force: bool) -> MavResult:
        if not self.armed:
            return MavResult.ACCEPTED
        if not landed and not force:
            self.on_status(Severity.CRITICAL, "Disarming denied: not landed")
            return MavResult.DENIED
        self.disarm("command")
        return MavResult.ACCEPTED

    def terminate(self) -> None:
        """Flight termination: motors off, whatever the state (it falls)."""
        was_armed = self.armed
        self.armed = False
        if was_armed:
            self.on_status(Severity.CRITICAL, "Flight termination active")

    def disarm(self, reason: str) -> None:
        self.armed = False
        self.on_status(Severity.INFO, f"Disarmed by {reason}")
        if self.mode in (modes.AUTO_LAND, modes.AUTO_TAKEOFF, modes.AUTO_RTL, modes.AUTO_PRECLAND):
            self.switch(modes.HOLD)

    # ---------------------------------------------------------------- every step

    def update(
        self,
        params: Px4Params,
        dt: float,
        offboard_age_s: float,
        landed: bool,
        landed_for_s: float,
    ) -> None:
        """Failsafes and auto-disarm, once per physics step."""
        p = params
        if self.mode == modes.OFFBOARD and offboard_age_s > p.com_of_loss_t_s:
            self.offboard_losses += 1
            self.on_status(Severity.WARNING, "Failsafe: offboard lost")
            self._failsafe(LOSS_ACTION_MODE.get(p.offboard_loss_action), p.offboard_loss_action)
        if not self.armed:
            return
        self.armed_for_s += dt
        if not landed:
            self.flew_since_arming = True
        elif self.flew_since_arming and 0.0 < p.com_disarm_land_s <= landed_for_s:
            self.disarm("landing")
        elif not self.flew_since_arming and 0.0 < p.com_disarm_prflt_s <= self.armed_for_s:
            self.disarm("preflight timeout")

    def check_failsafes(
        self,
        params: Px4Params,
        t_s: float,
        battery_remaining: float,
        distance_from_home_m: float,
        height_above_home_m: float,
    ) -> None:
        """The battery, geofence and RC-loss rows of FAILSAFES; each acts once per breach."""
        p = params
        if p.bat_crit_thr > 0.0 and battery_remaining <= p.bat_crit_thr:
            emergency = battery_remaining <= p.bat_emergen_thr
            key = "battery emergency" if emergency else "battery critical"
            if key not in self._latched:
                self._latched.add(key)
                self.on_status(Severity.CRITICAL, f"Failsafe: {key}")
                if p.com_low_bat_act == 2 or (p.com_low_bat_act == 3 and emergency):
                    self._act(modes.AUTO_LAND)
                elif p.com_low_bat_act == 3:
                    self._act(modes.AUTO_RTL)
        elif battery_remaining <= p.bat_low_thr and "battery low" not in self._latched:
            self._latched.add("battery low")
            self.on_status(Severity.WARNING, "Low battery level")
        out = (0.0 < p.gf_max_hor_dist_m < distance_from_home_m) or (
            0.0 < p.gf_max_ver_dist_m < height_above_home_m
        )
        if out and "geofence" not in self._latched:
            self._latched.add("geofence")
            self.on_status(Severity.CRITICAL, "Failsafe: geofence breached")
            if p.gf_action in GF_ACTION_MODE:
                self._act(GF_ACTION_MODE[p.gf_action], terminate=p.gf_action == 4)
        elif not out:
            self._latched.discard("geofence")
        lost = self.rc_lost_since_s is not None and t_s - self.rc_lost_since_s > p.com_rc_loss_t_s
        if lost and self.mode in MANUAL_MODES and "rc" not in self._latched:
            self._latched.add("rc")
            self.on_status(Severity.CRITICAL, "Failsafe: manual control lost")
            if p.nav_rcl_act in NAV_RCL_ACT_MODE:
                self._act(NAV_RCL_ACT_MODE[p.nav_rcl_act], terminate=p.nav_rcl_act in (5, 6))
        elif not lost:
            self._latched.discard("rc")

    def _act(self, mode: Px4Mode | None, terminate: bool = False) -> None:
        if mode is None or terminate:
            self.terminate()
            return
        if mode != self.mode:
            self.switch(mode)

    def _failsafe(self, mode: Px4Mode | None, action: OffboardLossAction) -> None:
        """Run a failsafe action: a mode, or termination / disarm (both cut the motors)."""
        if mode is None:
            self.armed = False
            self.on_status(Severity.CRITICAL, f"Failsafe: {action.name.lower()}")
            self.switch(modes.HOLD)
            return
        if mode in MANUAL_MODES and not self.rc_connected:
            mode = modes.HOLD  # PX4 falls back to Hold when the manual mode cannot run
        self.switch(mode)
