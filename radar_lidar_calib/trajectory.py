"""The body's trajectory: stamped poses, IMU preintegration with gtsam, and a cubic B-spline on SE(3).

All poses are ``T_odom_body`` (4 x 4): the body frame (``base_frame``) in the frame of the
odometry. Only motion relative to a reference time matters for deskewing, so a drifting odometry
frame does no harm. Times are seconds on the sensors' clock.

:class:`TrajectoryEstimator` fuses odometry (about 10 Hz) and IMU (about 100 Hz) as LIO-SAM's IMU
preintegration does: one key per odometry pose, the pose as a prior, preintegrated IMU factors
between keys with bias estimation, in an iSAM2 graph that is re-started every
``reset_every`` keys from the marginals of its last key (a bounded, fixed-lag-like graph). Between
and after keys, poses come at IMU rate from integrating the IMU from the optimised state. It
degrades, and says so in :attr:`Window.mode`: ``imu+odometry``; ``imu`` (gyro rotation plus the
last known body velocity); ``odometry`` (the odometry poses alone); ``none`` (no deskew). When the
odometry is the package's own LiDAR odometry (:mod:`.lidar_odometry`), the modes say
``imu+lidar-odometry`` and ``lidar-odometry``.
"""
from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass

import numpy as np

from .imu import GRAVITY, ImuSample
from .linalg import matmul
from .odometry import OdometrySample
from .transforms import inverse, se3_exp, se3_log

MODES = ("imu+odometry", "imu", "odometry", "none", "imu+lidar-odometry", "lidar-odometry")


@dataclass
class StampedPoses:
    """times (N,) s, increasing; T (N, 4, 4) T_odom_body."""

    times: np.ndarray
    T: np.ndarray

    def __len__(self) -> int:
        return len(self.times)


class ImuSamples:
    """IMU samples in time order, in arrays grown by doubling: :attr:`times` (N,) s, gyro (N, 3)
    rad/s and accel (N, 3) m/s^2 in the IMU frame. Appending and trimming the oldest are amortised
    O(1), a time range is two binary searches (no list of samples to copy)."""

    def __init__(self, capacity: int = 1024):
        self._t, self._g, self._a = np.empty(capacity), np.empty((capacity, 3)), np.empty((capacity, 3))
        self._lo = self._hi = 0

    def __len__(self) -> int:
        return self._hi - self._lo

    @property
    def times(self) -> np.ndarray:
        """Stamps (N,) s, a read-only view (valid until the next append)."""
        v = self._t[self._lo:self._hi]
        v.flags.writeable = False
        return v

    @property
    def newest(self) -> float:
        return float(self._t[self._hi - 1])

    def append(self, stamp: float, gyro, accel) -> None:
        if self._hi == len(self._t):
            n = len(self)
            if n > len(self._t) // 2:  # more than half full: double, else move the samples to the front
                grow = lambda old: np.concatenate([old, np.empty_like(old)])  # noqa: E731
                self._t, self._g, self._a = grow(self._t), grow(self._g), grow(self._a)
            for buf in (self._t, self._g, self._a):
                buf[:n] = buf[self._lo:self._hi].copy()
            self._lo, self._hi = 0, n
        self._t[self._hi], self._g[self._hi], self._a[self._hi] = stamp, gyro, accel
        self._hi += 1

    def trim(self, horizon: float, keep: int = 2) -> None:
        """Drop the samples stamped before ``horizon`` s, keeping at least the newest ``keep``."""
        drop = min(int(np.searchsorted(self.times, horizon, side="left")), len(self) - keep)
        self._lo += max(drop, 0)

    def between(self, t0: float, t1: float):
        """Copies of (times, gyro, accel) with t0 < t <= t1, plus the sample just before t0."""
        times = self.times
        lo = self._lo + max(0, int(np.searchsorted(times, t0, side="right")) - 1)
        hi = self._lo + int(np.searchsorted(times, t1, side="right"))
        return self._t[lo:hi].copy(), self._g[lo:hi].copy(), self._a[lo:hi].copy()


def interpolate_poses(poses: StampedPoses, t: np.ndarray) -> np.ndarray:
    """T at times ``t`` (M,) by geodesic (constant twist) interpolation between neighbours; the
    end segments are extended at their constant twist. (M, 4, 4)."""
    t = np.asarray(t, float)
    times, T = poses.times, poses.T
    if len(times) == 1:
        return np.broadcast_to(T[0], t.shape + (4, 4)).copy()
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    alpha = (t - times[k]) / (times[k + 1] - times[k])
    xi = se3_log(matmul(inverse(T[k]), T[k + 1]))
    return matmul(T[k], se3_exp(alpha[..., None] * xi))


class BSpline:
    """Uniform cumulative cubic B-spline on SE(3) (Lovegrove et al., paper [32]).

    With control poses ``T_k`` at uniform knots ``t_k = t_0 + k dt`` and
    ``Omega_k = log(T_{k-1}^-1 T_k)``, a time ``t`` in ``[t_i, t_{i+1})``, ``u = (t - t_i) / dt``::

        T(t) = T_{i-1} exp(B1(u) Omega_i) exp(B2(u) Omega_{i+1}) exp(B3(u) Omega_{i+2})
        B1 = (5 + 3u - 3u^2 + u^3) / 6,  B2 = (1 + 3u + 3u^2 - 2u^3) / 6,  B3 = u^3 / 6

    from the four nearest poses ``T_{i-1} .. T_{i+2}``. It is C2, and exact for a constant twist
    (``B1 + B2 + B3 = 1 + u``); elsewhere it approximates (smooths) the control poses.
    Non-uniform input poses are first resampled onto a uniform grid of their median spacing by
    :func:`interpolate_poses`; both ends are extended by two poses at constant twist, so any
    time is defined. Evaluation is vectorised over times.
    """

    def __init__(self, poses: StampedPoses, dt: float | None = None):
        if len(poses) < 2:
            raise ValueError("a B-spline needs at least two poses")
        dt = float(np.median(np.diff(poses.times))) if dt is None else float(dt)
        n = max(2, int(round((poses.times[-1] - poses.times[0]) / dt)) + 1)
        knots = poses.times[0] + dt * np.arange(-2, n + 2)
        self.t0, self.dt = float(knots[0]), dt
        self.controls = interpolate_poses(poses, knots)
        self.omega = se3_log(matmul(inverse(self.controls[:-1]), self.controls[1:]))  # omega[k] = Omega_{k+1}

    @property
    def span(self) -> tuple[float, float]:
        """Times (s) inside which all four control poses of a segment are real knots or their ends."""
        return self.t0 + self.dt, self.t0 + (len(self.controls) - 2) * self.dt

    def pose(self, t) -> np.ndarray:
        """T_odom_body (M, 4, 4) at times ``t`` (M,) s."""
        t = np.atleast_1d(np.asarray(t, float))
        s = (t - self.t0) / self.dt
        i = np.clip(np.floor(s).astype(int), 1, len(self.controls) - 3)
        u = (s - i)[:, None]
        b1 = (5 + 3 * u - 3 * u ** 2 + u ** 3) / 6
        b2 = (1 + 3 * u + 3 * u ** 2 - 2 * u ** 3) / 6
        b3 = u ** 3 / 6
        return matmul(matmul(matmul(self.controls[i - 1], se3_exp(b1 * self.omega[i - 1])), se3_exp(b2 * self.omega[i])),
                      se3_exp(b3 * self.omega[i + 1]))


@dataclass
class Window:
    """The trajectory around a scan: a B-spline (None for mode ``none``) and how it was made."""

    spline: BSpline | None
    mode: str

    def motion(self, T_body_sensor: np.ndarray, t_ref: float, times: np.ndarray) -> np.ndarray:
        """``T_ref^-1 T_t`` of the sensor (M, 4, 4): where the sensor at each time sits in its frame at
        ``t_ref``; identity for mode ``none``. (``T_t = T_odom_body(t) T_body_sensor``.)"""
        times = np.atleast_1d(np.asarray(times, float))
        if self.spline is None:
            return np.broadcast_to(np.eye(4), times.shape + (4, 4)).copy()
        body = matmul(inverse(self.spline.pose(t_ref))[0], self.spline.pose(times))
        return matmul(matmul(inverse(T_body_sensor), body), T_body_sensor)

    def twist(self, T_body_sensor: np.ndarray, t: float, h: float = 0.05) -> np.ndarray:
        """The sensor's planar twist at ``t`` in its own frame: (vx, vy) m/s and the yaw rate rad/s
        (central differences over +- ``h`` s); nan for mode ``none``."""
        if self.spline is None:
            return np.full(3, np.nan)
        from .transforms import planar

        M = self.motion(T_body_sensor, t, np.array([t - h, t + h]))
        a, b = planar(M[0]), planar(M[1])
        return np.array([b[0] - a[0], b[1] - a[1], (b[2] - a[2] + np.pi) % (2 * np.pi) - np.pi]) / (2 * h)


@dataclass(frozen=True)
class TrajectoryParams:
    """Noise of the fusion (continuous-time densities) and its bookkeeping (``imu.*``, ``odometry.*``)."""

    gyro_noise: float = 2e-4          # rad/s/sqrt(Hz)
    accel_noise: float = 2e-3         # m/s^2/sqrt(Hz)
    gyro_bias_walk: float = 2e-5      # rad/s^2/sqrt(Hz)
    accel_bias_walk: float = 2e-4     # m/s^3/sqrt(Hz)
    gravity: float = GRAVITY          # m/s^2, along -z of the odometry frame
    odometry_rotation_sigma: float = 0.01    # rad, prior on each odometry pose
    odometry_translation_sigma: float = 0.05  # m
    reset_every: int = 100            # keys per iSAM2 graph
    odometry_timeout: float = 1.0     # s without odometry before IMU propagation gives way to gyro + velocity
    imu_gap: float = 0.1              # s between IMU samples that breaks preintegration
    key_interval: float = 0.05        # s: odometry poses closer than this to the last key make no key
    history: float = 30.0             # s of poses and samples kept

    @classmethod
    def from_params(cls, params: dict) -> "TrajectoryParams":
        names = {"imu.gyro_noise": "gyro_noise", "imu.accel_noise": "accel_noise",
                 "imu.gyro_bias_walk": "gyro_bias_walk", "imu.accel_bias_walk": "accel_bias_walk",
                 "imu.gravity": "gravity", "odometry.rotation_sigma": "odometry_rotation_sigma",
                 "odometry.translation_sigma": "odometry_translation_sigma"}
        return cls(**{f: float(params[p]) for p, f in names.items() if p in params})


class TrajectoryEstimator:
    """Odometry + IMU -> body poses at IMU rate (see the module docstring). Feed samples in time order
    per sensor (a stamp going back resets); ask :meth:`window` for the trajectory around a scan."""

    #: consecutive stamps this far back (s) that mean a loop or a clock jump, not a straggler
    JUMP_BACK, JUMP_COUNT = 1.0, 3

    def __init__(self, T_body_imu: np.ndarray = np.eye(4), params: TrajectoryParams = TrajectoryParams(),
                 odometry_name: str = "odometry"):
        self.T_body_imu = np.asarray(T_body_imu, float)
        self.params = params
        self.odometry_name = odometry_name  # how the modes name the odometry: odometry | lidar-odometry
        self.resets = 0
        self.dropped = {"stale": 0, "duplicate": 0, "odometry_without_imu": 0}
        self.reset()

    def reset(self) -> None:
        """Forget everything (a bag loop, a clock jump)."""
        self.imu = ImuSamples()
        self.odom: deque[OdometrySample] = deque()
        self.keys: deque[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = deque()  # t, T, v_world, bias(6)
        self.segments: deque[StampedPoses] = deque()  # optimised poses at IMU rate, between keys
        self._graph = None
        self._key = 0
        self._pending_odom: deque[OdometrySample] = deque()  # waiting for the IMU to catch up
        self._backward = 0

    # ------------------------------------------------------------------ input

    def _accept(self, stamp: float, newest: float | None) -> bool:
        """Whether a sample stamped ``stamp`` goes on; resets on a run of stamps far back."""
        if newest is None or stamp > newest:
            self._backward = 0
            return True
        if stamp < newest - self.JUMP_BACK:
            self._backward += 1
            if self._backward >= self.JUMP_COUNT:  # a bag loop or a clock jump, not one straggler
                self.reset()
                self.resets += 1
                return True
            self.dropped["stale"] += 1
            return False
        self.dropped["duplicate"] += 1  # the same stamp again, or a small reordering
        return False

    def add_imu(self, sample: ImuSample) -> None:
        if not self._accept(sample.stamp, self.imu.newest if self.imu else None):
            return
        self.imu.append(sample.stamp, sample.gyro, sample.accel)
        while self._pending_odom and self._pending_odom[0].stamp <= sample.stamp:
            self._add_key(self._pending_odom.popleft())
        self._trim(sample.stamp)

    def add_odometry(self, sample: OdometrySample) -> None:
        if not self._accept(sample.stamp, self.odom[-1].stamp if self.odom else None):
            return
        self.odom.append(sample)
        last_key = self._pending_odom[-1].stamp if self._pending_odom else (self.keys[-1][0] if self.keys else -np.inf)
        if sample.stamp - last_key < self.params.key_interval:
            pass  # a fast odometry (100 Hz poses): every key_interval is enough for the graph
        elif self.imu and self.imu.newest >= sample.stamp:
            self._add_key(sample)
        elif self.imu:  # the IMU is behind: the key waits until its interval is covered (as LIO-SAM)
            self._pending_odom.append(sample)
            while self._pending_odom and self._pending_odom[0].stamp < self.imu.newest - self.params.odometry_timeout \
                    or len(self._pending_odom) > 50:
                self._pending_odom.popleft()
                self.dropped["odometry_without_imu"] += 1
        self._trim(sample.stamp)

    def _trim(self, now: float) -> None:
        horizon = now - self.params.history
        self.imu.trim(horizon)
        for q, key in ((self.odom, lambda e: e.stamp), (self.keys, lambda e: e[0]),
                       (self.segments, lambda e: e.times[-1])):
            while len(q) > 2 and key(q[0]) < horizon:
                q.popleft()

    # ------------------------------------------------------------------ gtsam

    def _covered(self, times: np.ndarray, a: float, b: float) -> bool:
        """Whether IMU samples ``times`` cover [a, b] with no gap over ``imu_gap`` (edges included)."""
        gap = self.params.imu_gap
        sel = times[(times >= a - gap) & (times <= b + gap)]
        return bool(len(sel) >= 2 and sel[0] <= a and sel[-1] >= b - gap and np.diff(sel).max() <= gap)

    def _preintegration_params(self):
        import gtsam

        p = gtsam.PreintegrationParams.MakeSharedU(self.params.gravity)
        p.setGyroscopeCovariance(np.eye(3) * self.params.gyro_noise ** 2)
        p.setAccelerometerCovariance(np.eye(3) * self.params.accel_noise ** 2)
        p.setIntegrationCovariance(np.eye(3) * 1e-8)
        p.setBodyPSensor(gtsam.Pose3(self.T_body_imu))
        return p

    def _integrate(self, t0: float, t1: float, bias, out_times=None, state=None):
        """A PreintegratedImuMeasurements over [t0, t1] (each interval at its midpoint's rates and
        force), and the poses predicted from NavState ``state`` at ``out_times``."""
        import gtsam

        times, gyro, accel = self.imu.between(t0, t1)
        pim = gtsam.PreintegratedImuMeasurements(self._pim_params, bias)
        partial = []
        if len(times) == 0:
            return pim, partial, False
        edges = np.concatenate([[t0], times[(times > t0) & (times < t1)], [t1]])
        ok = self._covered(times, t0, t1)
        mid = 0.5 * (edges[:-1] + edges[1:])  # each interval's rates and force at its midpoint
        g = np.column_stack([np.interp(mid, times, gyro[:, i]) for i in range(3)])
        a = np.column_stack([np.interp(mid, times, accel[:, i]) for i in range(3)])
        out_times = [] if out_times is None else list(out_times)
        j = 0
        for k in range(len(edges) - 1):  # one measurement per IMU interval (10 ms), not per point
            dt = edges[k + 1] - edges[k]
            if dt > 0:
                pim.integrateMeasurement(a[k], g[k], dt)
            while j < len(out_times) and out_times[j] <= edges[k + 1] + 1e-12:
                partial.append(pim.predict(state, bias).pose().matrix())
                j += 1
        return pim, partial, ok

    def _add_key(self, sample: OdometrySample) -> None:
        import gtsam
        from gtsam.symbol_shorthand import B, V, X

        if self._graph is None:
            self._pim_params = self._preintegration_params()
        p = self.params
        pose_noise = gtsam.noiseModel.Diagonal.Sigmas(np.r_[[p.odometry_rotation_sigma] * 3,
                                                            [p.odometry_translation_sigma] * 3])
        t, T = sample.stamp, sample.T_frame_child
        if self._graph is not None and self.keys:
            t_prev = self.keys[-1][0]
            bias_prev = gtsam.imuBias.ConstantBias(self.keys[-1][3][:3], self.keys[-1][3][3:])
            pim, _, ok = self._integrate(t_prev, t, bias_prev)
            if not ok or t - t_prev > 1.0:
                self._graph = None  # an IMU gap or a long pause: start again at this key
        if self._graph is None:
            self._start_graph(sample, pose_noise)
            return
        if self._key >= self.params.reset_every:
            self._restart_at_last_key()
        k = self._key + 1
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        graph.add(gtsam.PriorFactorPose3(X(k), gtsam.Pose3(T), pose_noise))
        graph.add(gtsam.ImuFactor(X(k - 1), V(k - 1), X(k), V(k), B(k - 1), pim))
        dt = t - t_prev
        walk = np.r_[[p.accel_bias_walk] * 3, [p.gyro_bias_walk] * 3] * np.sqrt(max(dt, 1e-3))
        graph.add(gtsam.BetweenFactorConstantBias(B(k - 1), B(k), gtsam.imuBias.ConstantBias(),
                                                  gtsam.noiseModel.Diagonal.Sigmas(walk)))
        prev = self._isam.calculateEstimate()
        state = gtsam.NavState(prev.atPose3(X(k - 1)), prev.atVector(V(k - 1)))
        guess = pim.predict(state, prev.atConstantBias(B(k - 1)))
        values.insert(X(k), gtsam.Pose3(T))
        values.insert(V(k), guess.velocity())
        values.insert(B(k), prev.atConstantBias(B(k - 1)))
        try:
            self._isam.update(graph, values)
            self._isam.update()
        except RuntimeError:  # gtsam: an ill-posed system (bad data); start again here, keep going
            self.dropped["graph_restarts"] = self.dropped.get("graph_restarts", 0) + 1
            self._graph = None
            self._start_graph(sample, pose_noise)
            return
        self._key = k
        self._store_key(t, k, t_prev)

    def _restart_at_last_key(self) -> None:
        """A fresh iSAM2 graph holding only the last key, with its marginal covariances as priors
        (LIO-SAM's reset: the graph stays small, nothing is forgotten abruptly)."""
        import gtsam
        from gtsam.symbol_shorthand import B, V, X

        k = self._key
        est = self._isam.calculateEstimate()
        cov = {sym: self._isam.marginalCovariance(sym(k)) for sym in (X, V, B)}
        pose, vel, bias = est.atPose3(X(k)), est.atVector(V(k)), est.atConstantBias(B(k))
        self._isam = gtsam.ISAM2(gtsam.ISAM2Params())
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        graph.add(gtsam.PriorFactorPose3(X(0), pose, gtsam.noiseModel.Gaussian.Covariance(cov[X])))
        graph.add(gtsam.PriorFactorVector(V(0), vel, gtsam.noiseModel.Gaussian.Covariance(cov[V])))
        graph.add(gtsam.PriorFactorConstantBias(B(0), bias, gtsam.noiseModel.Gaussian.Covariance(cov[B])))
        values.insert(X(0), pose)
        values.insert(V(0), vel)
        values.insert(B(0), bias)
        self._isam.update(graph, values)
        self._key = 0

    def _start_graph(self, sample: OdometrySample, pose_noise) -> None:
        import gtsam
        from gtsam.symbol_shorthand import B, V, X

        prior_v, prior_b = 1.0, np.r_[[0.1] * 3, [0.01] * 3]
        v0 = np.einsum("ij,j->i", sample.T_frame_child[:3, :3], np.asarray(sample.linear, float))  # the odometry's twist
        b0 = self.keys[-1][3] if self.keys else np.zeros(6)
        self._isam = gtsam.ISAM2(gtsam.ISAM2Params())
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        bias = gtsam.imuBias.ConstantBias(b0[:3], b0[3:])
        graph.add(gtsam.PriorFactorPose3(X(0), gtsam.Pose3(sample.T_frame_child), pose_noise))
        graph.add(gtsam.PriorFactorVector(V(0), v0, gtsam.noiseModel.Isotropic.Sigma(3, prior_v)))
        graph.add(gtsam.PriorFactorConstantBias(B(0), bias, gtsam.noiseModel.Diagonal.Sigmas(prior_b)))
        values.insert(X(0), gtsam.Pose3(sample.T_frame_child))
        values.insert(V(0), v0)
        values.insert(B(0), bias)
        self._isam.update(graph, values)
        self._graph, self._key = True, 0
        self._store_key(sample.stamp, 0, None)

    def _store_key(self, t: float, k: int, t_prev: float | None) -> None:
        """Keep key ``k``'s state and redo the IMU-rate poses since the previous key."""
        from gtsam.symbol_shorthand import B, V, X

        est = self._isam.calculateEstimate()
        T = est.atPose3(X(k)).matrix()
        v = np.asarray(est.atVector(V(k)), float)
        b = est.atConstantBias(B(k))
        bias = np.r_[b.accelerometer(), b.gyroscope()]
        if t_prev is not None and self.keys:
            prev = (est.atPose3(X(k - 1)).matrix(), np.asarray(est.atVector(V(k - 1)), float))
            seg = self._propagate(t_prev, prev[0], prev[1], self.keys[-1][3], t_end=t)
            if seg is not None and len(seg) > 1:  # spread the end mismatch over the segment
                err = se3_log(matmul(inverse(seg.T[-1]), T))
                alpha = (seg.times - seg.times[0]) / max(seg.times[-1] - seg.times[0], 1e-9)
                seg.T = matmul(seg.T, se3_exp(alpha[:, None] * err))
                self.segments.append(seg)
        self.keys.append((t, T, v, bias))

    def _propagate(self, t0: float, T0: np.ndarray, v0: np.ndarray, bias6: np.ndarray, t_end: float):
        """Poses from integrating the IMU from state (T0, v0) at t0 to t_end, at each IMU sample time."""
        import gtsam

        times, _, _ = self.imu.between(t0, t_end)
        out = np.concatenate([[t0], times[(times > t0) & (times < t_end)], [t_end]])
        bias = gtsam.imuBias.ConstantBias(bias6[:3], bias6[3:])
        state = gtsam.NavState(gtsam.Pose3(T0), v0)
        _, partial, _ = self._integrate(t0, t_end, bias, out_times=out[1:], state=state)
        if len(partial) != len(out) - 1:
            return None
        return StampedPoses(out, np.array([T0] + partial))

    # ------------------------------------------------------------------ output

    def window(self, t0: float, t1: float, margin: float = 0.05) -> Window:
        """The trajectory around [t0, t1] s (a scan), as a B-spline, with the mode that made it."""
        lo, hi = t0 - margin, t1 + margin
        imu_t = self.imu.times
        imu_covers = self._covered(imu_t, t0, t1)
        keys_t = np.array([k[0] for k in self.keys]) if self.keys else np.zeros(0)
        if imu_covers and len(keys_t) and keys_t[0] <= t0 and hi - keys_t[keys_t <= hi].max(initial=-np.inf) \
                <= self.params.odometry_timeout + (t1 - t0) + margin:
            poses = self._fused(lo, hi)
            if poses is not None and len(poses) > 1:
                return Window(BSpline(poses), f"imu+{self.odometry_name}")
        if imu_covers:
            poses = self._gyro_only(lo, hi)
            return Window(BSpline(poses), "imu")
        odom_t = np.array([o.stamp for o in self.odom]) if self.odom else np.zeros(0)
        spacing = float(np.median(np.diff(odom_t))) if len(odom_t) > 1 else np.inf
        # the spline runs on at constant twist for up to one odometry period past the last pose
        if len(odom_t) > 1 and odom_t[0] <= t0 + spacing and odom_t[-1] >= t1 - 1.5 * spacing:
            sel = [o for o in self.odom if lo - 0.2 <= o.stamp <= hi + 0.2]
            if len(sel) > 1:
                return Window(BSpline(StampedPoses(np.array([o.stamp for o in sel]),
                                                   np.array([o.T_frame_child for o in sel]))), self.odometry_name)
        return Window(None, "none")

    def _fused(self, lo: float, hi: float) -> StampedPoses | None:
        """Optimised IMU-rate poses over [lo, hi], propagated past the last key."""
        times, T = [], []
        for seg in self.segments:
            if seg.times[-1] >= lo and seg.times[0] <= hi:
                keep = slice(0, len(seg) - 1)  # each segment's last pose is the next one's first
                times.append(seg.times[keep])
                T.append(seg.T[keep])
        last_t, last_T, last_v, last_b = self.keys[-1]
        if last_t > hi + 0.5:  # a window in the past: its own segments are the trajectory
            if not times:
                return None
            times, T = np.concatenate(times), np.concatenate(T)
            keep = (times >= lo - 0.05) & (times <= hi + 0.05)
            return StampedPoses(times[keep], T[keep]) if keep.sum() > 1 else None
        if hi > last_t:
            imu_end = self.imu.newest
            seg = self._propagate(last_t, last_T, last_v, last_b, t_end=max(min(hi, imu_end), last_t + 1e-3))
            if seg is None:
                return None
            times.append(seg.times)
            T.append(seg.T)
        else:
            times.append([last_t])
            T.append(last_T[None])
        times, T = np.concatenate(times), np.concatenate(T)
        order = np.argsort(times, kind="stable")
        times, T = times[order], T[order]
        keep = np.r_[True, np.diff(times) > 1e-6]
        return StampedPoses(times[keep], T[keep])

    def _gyro_only(self, lo: float, hi: float) -> StampedPoses:
        """Rotation from integrating the gyro (minus the last bias estimate), translation from the
        last known body velocity, starting at identity at ``lo``."""
        times, gyro, _ = self.imu.between(lo, hi)
        v_body = np.zeros(3)
        bias = np.zeros(3)
        if self.keys:
            _, T, v, b = self.keys[-1]
            v_body, bias = np.einsum("ji,j->i", T[:3, :3], v), b[3:]
        elif self.odom:
            v_body = np.asarray(self.odom[-1].linear, float)
        t = np.concatenate([[lo], times[(times > lo) & (times < hi)], [hi]])
        mid = 0.5 * (t[:-1] + t[1:])
        w_imu = np.column_stack([np.interp(mid, times, gyro[:, i]) for i in range(3)]) - bias
        w_body = np.einsum("nj,ij->ni", w_imu, self.T_body_imu[:3, :3])
        dt = np.diff(t)[:, None]
        steps = se3_exp(np.hstack([v_body * dt, w_body * dt]))  # constant body twist over each interval
        T = [np.eye(4)]
        for s in steps:  # one 4 x 4 product per IMU sample (10 ms), not per point
            T.append(matmul(T[-1], s))
        return StampedPoses(t, np.array(T))


class PoseBuffer:
    """The last ``horizon`` seconds of received poses (e.g. trajectory_node's fused odometry) and
    the :class:`Window` around a scan from them: what the BEV nodes deskew with. A stamp more than
    ``reset_after`` s behind the newest (a bag loop) clears the buffer."""

    def __init__(self, horizon: float = 10.0, reset_after: float = 1.0):
        self.horizon, self.reset_after = float(horizon), float(reset_after)
        self.times: list[float] = []
        self.T: list[np.ndarray] = []
        self.resets = 0

    @property
    def newest(self) -> float:
        return self.times[-1] if self.times else -np.inf

    def add(self, stamp: float, T_odom_body: np.ndarray) -> None:
        if self.times and stamp < self.times[-1] - self.reset_after:
            self.times, self.T = [], []
            self.resets += 1
        if self.times and stamp <= self.times[-1]:
            return  # a repeat or a small step back: the newer pose stands
        self.times.append(float(stamp))
        self.T.append(np.asarray(T_odom_body, float))
        cut = bisect.bisect_left(self.times, stamp - self.horizon)  # per pose: no list -> array
        if cut:
            del self.times[:cut], self.T[:cut]

    def covers(self, t0: float, t1: float, gap: float = 0.15) -> bool:
        """Poses on both sides of [t0, t1] with no gap over ``gap`` s from the last pose at or
        before t0 to the first at or after t1."""
        t = self.times
        if len(t) < 2 or t[0] > t0 or t[-1] < t1:
            return False
        span = t[bisect.bisect_right(t, t0) - 1:bisect.bisect_left(t, t1) + 1]
        return all(b - a <= gap for a, b in zip(span, span[1:]))

    def window(self, t0: float, t1: float, margin: float = 0.05, mode: str = "imu+odometry") -> Window:
        """The B-spline over [t0 - margin, t1 + margin]; mode ``none`` when not covered."""
        if not self.covers(t0, t1):
            return Window(None, "none")
        t = self.times
        # the poses inside [t0 - margin, t1 + margin] and one on each side (none inside: the neighbours)
        lo = max(bisect.bisect_left(t, t0 - margin) - 1, 0)
        hi = min(bisect.bisect_right(t, t1 + margin) + 1, len(t))
        if hi - lo < 2:
            return Window(None, "none")
        return Window(BSpline(StampedPoses(np.array(t[lo:hi]), np.array(self.T[lo:hi]))), mode)
