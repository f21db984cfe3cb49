"""A smooth ground-truth vehicle drive along a route: the base frame's pose at any time.

The speed profile cruises (0-15 m/s), slows for curves (lateral acceleration at most
``max_lateral`` m/s^2, looking ahead), stops now and then, and accelerates and brakes within
``max_accel`` m/s^2; the acceleration is smoothed so that the IMU sees no steps. The body rolls
with lateral acceleration and pitches with longitudinal acceleration (about 0.3-1 deg), plus a
slow road undulation. x, y, z, roll, pitch and yaw are C2 cubic splines of time, so positions,
velocities and accelerations are defined at any time. Times are seconds from the drive's start.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.ndimage import gaussian_filter1d, minimum_filter1d
from scipy.spatial.transform import Rotation

from .world import Route
from ..transforms import matrix

RATE = 100.0  # Hz of the spline knots


@dataclass
class DriveProfile:
    """How the vehicle drives: speeds m/s, accelerations m/s^2, stops per minute, s each."""

    cruise_speed: float = 12.0
    start_speed: float = 10.0
    max_speed: float = 15.0
    max_accel: float = 2.0
    max_lateral: float = 2.5
    stops_per_minute: float = 1.0
    stop_duration: float = 3.0
    roll_per_lateral: float = 0.006   # rad per m/s^2 (body roll outwards in a curve)
    pitch_per_accel: float = 0.008    # rad per m/s^2 (nose down when braking)
    undulation: float = 0.003         # rad, slow road roll/pitch
    start_s: float | None = None      # m along the route; None: the start of its straightest stretch


class Drive:
    """The pose ``T_world_base(t)`` of the vehicle, t in s from the start of the drive."""

    def __init__(self, times: np.ndarray, xyz: np.ndarray, rpy: np.ndarray, speed: np.ndarray):
        self.times = times
        self._xyz = CubicSpline(times, xyz)
        self._rpy = CubicSpline(times, rpy)
        self.speed_knots = speed

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def xyz_rpy(self, t) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(t, float)
        return self._xyz(t), self._rpy(t)

    def rotation(self, t) -> np.ndarray:
        """R_world_base (N, 3, 3) at times ``t`` (N,)."""
        rpy = self._rpy(np.atleast_1d(np.asarray(t, float)))
        return Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix()

    def pose(self, t) -> np.ndarray:
        """T_world_base (N, 4, 4) at times ``t`` (N,) s (or (4, 4) for a scalar)."""
        scalar = np.ndim(t) == 0
        t = np.atleast_1d(np.asarray(t, float))
        T = matrix(self.rotation(t), self._xyz(t))
        return T[0] if scalar else T

    def velocity(self, t) -> np.ndarray:
        """World-frame velocity (N, 3) m/s of the base origin."""
        return self._xyz(np.asarray(t, float), 1)

    def speed(self, t) -> np.ndarray:
        return np.linalg.norm(self.velocity(t)[..., :2], axis=-1)


def speed_profile(route: Route, duration: float, profile: DriveProfile, rng: np.random.Generator,
                  dt: float = 1.0 / RATE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times (K,) s, arc length (K,) m and speed (K,) m/s along ``route``."""
    n = int(np.ceil(duration / dt)) + 1
    t = np.arange(n) * dt
    ds = 0.5
    # one lap of a closed route (wrapping around), or the open route and its end
    s_grid = np.arange(0, route.length, ds) if route.closed else np.arange(0, route.length + 200, ds)
    curve_limit = np.sqrt(profile.max_lateral / np.maximum(np.abs(route.curvature_at(s_grid + profile.start_s)), 1e-6))
    # look ahead far enough to brake: v^2 / (2 a) at max speed
    look = int(profile.max_speed ** 2 / (2 * profile.max_accel) / ds) + 1
    ahead = minimum_filter1d(curve_limit, size=2 * look + 1, origin=-look, mode="wrap" if route.closed else "nearest")
    lookup = (lambda s: ahead[int(s / ds) % len(ahead)]) if route.closed else \
        (lambda s: ahead[min(int(s / ds), len(ahead) - 1)])
    stops = []
    n_stops = int(np.floor(profile.stops_per_minute * duration / 60.0 + 0.5))
    if n_stops and duration > 12:  # spread over the drive, each somewhere in its own stretch
        edges = np.linspace(4.0, duration - 8.0, n_stops + 1)
        stops = edges[:-1] + rng.uniform(0.2, 0.8, n_stops) * np.diff(edges)
    v = np.empty(n)
    s = np.empty(n)
    v[0], s[0] = min(profile.start_speed, profile.max_speed), 0.0
    a_prev = 0.0
    pending = list(stops)
    halt_until = None  # while stopping: the time to drive on again (set once the vehicle stands)
    for k in range(1, n):  # a rate-limited speed controller, once per 10 ms knot
        target = min(profile.cruise_speed, profile.max_speed, lookup(s[k - 1]))
        if pending and t[k] >= pending[0] - v[k - 1] / profile.max_accel - 1.5:
            target = 0.0
            if v[k - 1] < 0.05:  # standing (the controller only approaches 0)
                halt_until = t[k] + profile.stop_duration if halt_until is None else halt_until
                if t[k] >= halt_until:
                    pending.pop(0)
                    halt_until = None
        a = np.clip((target - v[k - 1]) / 1.0, -profile.max_accel, profile.max_accel)
        a = a_prev + np.clip(a - a_prev, -3.0 * dt, 3.0 * dt)  # jerk at most 3 m/s^3
        v[k] = max(0.0, v[k - 1] + a * dt)
        if target == 0.0 and v[k] < 0.05:
            v[k], a = 0.0, 0.0
        a_prev = a if v[k] > 0 else 0.0
        s[k] = s[k - 1] + 0.5 * (v[k - 1] + v[k]) * dt
    return t, s + profile.start_s, v


def straightest_start(route: Route, ahead: float = 60.0) -> float:
    """Arc length (m) where the next ``ahead`` m of ``route`` curve least (a calm start)."""
    s = np.arange(0, route.length, 1.0)
    kappa = np.abs(route.curvature_at(s))
    window = minimum_filter1d(-kappa, size=int(ahead), origin=-int(ahead) // 2, mode="wrap")
    return float(s[np.argmax(window)])


def make_drive(route: Route, duration: float, profile: DriveProfile | None = None, seed: int = 0) -> Drive:
    """A drive of ``duration`` s along ``route``, the same for the same seed."""
    profile = profile or DriveProfile()
    if profile.start_s is None:
        import dataclasses

        profile = dataclasses.replace(profile, start_s=straightest_start(route))
    rng = np.random.default_rng([seed, 7])
    t, s, v = speed_profile(route, duration + 0.5, profile, rng)
    xy, heading = route.at(s)
    dt = t[1] - t[0]
    a_long = np.gradient(v, dt)
    a_lat = v ** 2 * route.curvature_at(s)
    smooth = lambda x: gaussian_filter1d(rng.normal(0, 1, len(t)), 1.5 * RATE) * x * 12  # noqa: E731
    # the body leans out of a curve: a left turn (a_lat > 0) lowers the right side, roll > 0
    roll = profile.roll_per_lateral * gaussian_filter1d(a_lat, 10) + smooth(profile.undulation)
    pitch = -profile.pitch_per_accel * gaussian_filter1d(a_long, 10) + smooth(profile.undulation)
    xyz = np.column_stack([xy, np.zeros(len(t))])
    return Drive(t, xyz, np.column_stack([roll, pitch, np.unwrap(heading)]), v)
