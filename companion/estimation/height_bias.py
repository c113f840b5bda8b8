"""The autopilot height's bias, measured against the pad's apparent size.

The homography and the descent both need the height above the pad, and the
autopilot's comes from a barometer: it drifts by half a metre and more over
minutes (weather, temperature, prop wash; SPEC §5.6). The pad itself is a
ruler: its red disc has a known diameter, and the ground area a blob covers
under the homography scales with the height squared, so a blob that looks
ρ times the disc's area says the height is h·√(1/ρ)... the difference from
the autopilot's is the bias. A scalar Kalman filter (random walk sized from
the baro's drift) averages those measurements, each weighted by how well a
blob of its pixel size measures area (edges are a pixel wide either way),
and gates out the ones a glare, a clutter blob or a smear spoils.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class HeightBiasTuning:
    """A baro drifts ``drift_std_m`` with time constant ``drift_tau_s`` (EKF2: 0.5 m, 2 min).

    ``area_edge_px`` is the 1-σ error of a blob's area in pixels of its outline
    (anti-aliased edges, threshold, blur): the height's relative error is half
    the area's, ½·edge·2πR/(πR²) = edge/R for a blob of radius R pixels. Blobs
    under ``min_radius_px`` (the pad from beyond ~5 m) measure too coarsely,
    and over ``max_radius_px`` the homography's Jacobian at the centroid no
    longer stands for the whole disc (measured: 3 % small at R = 50–80 px, 12 % beyond 100).
    """

    drift_std_m: float = 0.5
    drift_tau_s: float = 120.0
    area_edge_px: float = 1.5
    relative_floor: float = 0.03
    min_radius_px: float = 8.0
    max_radius_px: float = 60.0
    gate_chi2: float = 9.0

    def radius_px(self, area_px: float) -> float:
        """The radius of a blob of ``area_px`` pixels."""
        return math.sqrt(max(area_px, 0.0) / math.pi)

    def first_order_holds(self, area_px: float) -> bool:
        """Is a blob this small enough for the Jacobian's first-order area (``max_radius_px``)?"""
        return self.radius_px(area_px) <= self.max_radius_px


class HeightBiasFilter:
    """b = autopilot height − true height above the pad, from pad-size measurements."""

    def __init__(self, tuning: HeightBiasTuning | None = None) -> None:
        self.tuning = tuning or HeightBiasTuning()
        self.bias_m = 0.0
        self.variance_m2 = self.tuning.drift_std_m**2
        self._t_s: float | None = None
        self.accepted = 0
        self.rejected = 0

    def _predict(self, t_s: float) -> None:
        if self._t_s is not None and t_s > self._t_s:
            tuning = self.tuning
            # Random walk with the drift's rate: 2σ²/τ per second, never beyond the prior σ².
            q = 2.0 * tuning.drift_std_m**2 / tuning.drift_tau_s * (t_s - self._t_s)
            self.variance_m2 = min(self.variance_m2 + q, tuning.drift_std_m**2)
        if self._t_s is None or t_s > self._t_s:
            self._t_s = t_s

    def update(
        self,
        t_s: float,
        reported_height_m: float,
        area_ratio: float,
        area_px: float,
        exact_area: bool = False,
    ) -> bool:
        """Fuse one blob: ``area_ratio`` = its ground area (at the corrected height) / the disc's.

        ``reported_height_m`` is the autopilot's height above the pad at the
        blob's capture. ``exact_area``: the area is the outline's, mapped to the ground
        vertex by vertex (``ground_homography.outline_area_on_ground``), which holds at
        any size, so ``max_radius_px`` does not apply. True when the measurement was used.
        """
        tuning = self.tuning
        radius_px = tuning.radius_px(area_px)
        sized = radius_px >= tuning.min_radius_px and (
            exact_area or tuning.first_order_holds(area_px)
        )
        if area_ratio <= 0.0 or not sized:
            self._predict(t_s)
            return False
        relative_sigma = tuning.area_edge_px / radius_px + tuning.relative_floor
        return self.update_from_scale(t_s, reported_height_m, math.sqrt(area_ratio), relative_sigma)

    def update_from_scale(
        self, t_s: float, reported_height_m: float, scale: float, relative_sigma: float
    ) -> bool:
        """Fuse one size measurement: the disc looks ``scale`` × its size at the corrected height.

        Lengths on the pad's plane scale with the height, so the height is the
        corrected one over ``scale``, to ``relative_sigma`` of itself (1 σ). The
        whole disc's area (``update``) is one way to measure ``scale``; the radius of
        a cut disc's arc (``clipped_disc``), low over the pad, is another.
        """
        tuning = self.tuning
        self._predict(t_s)
        if scale <= 0.0:
            return False
        corrected = reported_height_m - self.bias_m
        from_size = corrected / scale
        measured = reported_height_m - from_size
        sigma = from_size * relative_sigma
        r = sigma * sigma
        innovation = measured - self.bias_m
        s = self.variance_m2 + r
        if innovation * innovation > tuning.gate_chi2 * s:
            self.rejected += 1
            return False
        gain = self.variance_m2 / s
        self.bias_m += gain * innovation
        self.variance_m2 *= 1.0 - gain
        self.accepted += 1
        return True


class SmoothedHeight:
    """The autopilot's height with its sample-to-sample noise filtered out, its speed kept.

    A complementary filter: the height is carried forward by the reported
    vertical velocity and pulled toward the reported height with time
    constant ``tau_s``. A barometric height jitters by ~0.1 m from sample to
    sample (SPEC §5.6); through the homography that is a fix jumping by 10 %
    of its distance, and through the z chain thrust noise. The velocity (GNSS
    Doppler) is far quieter; its small bias costs bias × τ of lag.
    """

    def __init__(self, tau_s: float = 0.5) -> None:
        self.tau_s = tau_s
        self.height_m: float | None = None
        self._t_s = 0.0

    def reset(self) -> None:
        self.height_m = None

    def update(self, t_s: float, height_m: float, climb_mps: float) -> float:
        if self.height_m is None or t_s <= self._t_s - 1.0:
            self.height_m, self._t_s = height_m, t_s
            return height_m
        dt = max(0.0, t_s - self._t_s)
        self._t_s = max(self._t_s, t_s)
        predicted = self.height_m + climb_mps * dt
        self.height_m = predicted + min(1.0, dt / self.tau_s) * (height_m - predicted)
        return self.height_m
