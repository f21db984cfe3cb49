"""Trajectory: SE(3) exp/log, the cumulative cubic B-spline, and the gtsam odometry + IMU fusion."""
import numpy as np
import pytest

from radar_lidar_calib.datasets.drive import DriveProfile, make_drive
from radar_lidar_calib.datasets.simulator import SimConfig, Simulation
from radar_lidar_calib.datasets.world import make_world
from radar_lidar_calib.imu import ImuSample
from radar_lidar_calib.odometry import OdometrySample
from radar_lidar_calib.trajectory import BSpline, interpolate_poses, StampedPoses, TrajectoryEstimator
from radar_lidar_calib.transforms import inverse, matrix_from_xyzrpy, rotation_log, se3_exp, se3_log


def _errors(T_est, T_true):
    E = inverse(T_true) @ T_est
    return np.linalg.norm(E[..., :3, 3], axis=-1), np.linalg.norm(rotation_log(E[..., :3, :3]), axis=-1)


def test_se3_exp_and_log_are_inverse_and_match_gtsam():
    import gtsam

    rng = np.random.default_rng(0)
    xi = rng.normal(0, 1, (200, 6)) * [2, 2, 2, 0.8, 0.8, 0.8]
    xi[:5, 3:] *= 1e-7  # the small-angle series
    xi = xi[np.linalg.norm(xi[:, 3:], axis=1) < 3.0]
    T = se3_exp(xi)
    assert np.allclose(se3_log(T), xi, atol=1e-9)
    for k in range(5):
        ref = gtsam.Pose3.Expmap(np.r_[xi[k, 3:], xi[k, :3]]).matrix()  # gtsam orders [rotation, translation]
        assert np.allclose(T[k], ref, atol=1e-12)


def test_bspline_is_exact_for_a_constant_twist():
    xi = np.array([8.0, 0.5, 0.1, 0.02, -0.01, 0.4])  # m/s and rad/s in the body frame
    T0 = matrix_from_xyzrpy([3, -2, 1, 0.1, 0.05, 1.0])
    knots = np.arange(0, 2.0001, 0.1)
    spline = BSpline(StampedPoses(knots, T0 @ se3_exp(knots[:, None] * xi)))
    t = np.random.default_rng(1).uniform(-0.2, 2.2, 500)  # inside, and beyond both ends
    pos, rot = _errors(spline.pose(t), T0 @ se3_exp(t[:, None] * xi))
    assert pos.max() < 1e-9 and rot.max() < 1e-10


def test_bspline_error_on_an_accelerating_turning_drive():
    world = make_world("street_canyon", 0)  # 15 m corners: about 0.4 rad/s of yaw, 2 m/s^2
    drive = make_drive(world.route, 60.0, DriveProfile(cruise_speed=15.0, stops_per_minute=2.0), seed=3)
    t = np.random.default_rng(0).uniform(1, 59, 20000)
    assert np.abs(drive._rpy(t, 1)[:, 2]).max() > 0.3 and np.linalg.norm(drive._xyz(t, 2), axis=1).max() > 1.5
    worst = {}
    for rate in (100, 10):
        knots = np.arange(0, 60.0001, 1 / rate)
        pos, rot = _errors(BSpline(StampedPoses(knots, drive.pose(knots))).pose(t), drive.pose(t))
        worst[rate] = pos.max()
    # at IMU rate the spline is exact to far below a millimetre; through 10 Hz odometry poses, a few mm
    assert worst[100] < 1e-4 and worst[10] < 0.01, worst


def test_bspline_resamples_jittered_poses():
    xi = np.array([10.0, 0, 0, 0, 0, 0.3])
    knots = np.sort(np.arange(0, 3, 0.01) + np.random.default_rng(2).uniform(-0.002, 0.002, 300))
    T = se3_exp(knots[:, None] * xi)
    t = np.linspace(0.5, 2.5, 50)
    pos, _ = _errors(BSpline(StampedPoses(knots, T)).pose(t), se3_exp(t[:, None] * xi))
    assert pos.max() < 1e-6
    pos, _ = _errors(interpolate_poses(StampedPoses(knots, T), t), se3_exp(t[:, None] * xi))
    assert pos.max() < 1e-6


def _feed(sim, est, imu=True, odom=True, until=None):
    for log_ns, sensor, k in sim.events():
        if until is not None and log_ns * 1e-9 - sim.start > until:
            break
        if sensor == "imu" and imu:
            est.add_imu(sim.imu_sample(k))
        elif sensor == "odom" and odom:
            est.add_odometry(sim.odometry_sample(k))


def _window_error(sim, window, a, b):
    """Max position error (m) of the window's motion relative to its start, against the truth."""
    tt = np.linspace(a, b, 11)
    T = window.spline.pose(sim.start + tt)
    truth = sim.drive.pose(tt)
    return _errors(inverse(T[0]) @ T, inverse(truth[0]) @ truth)[0].max()


@pytest.fixture(scope="module")
def drive_sim():
    return Simulation(SimConfig(scene="street_canyon", duration=24.0, seed=1))


def test_fusion_gives_the_motion_over_a_sweep_to_millimetres(drive_sim):
    sim = drive_sim
    est = TrajectoryEstimator(sim.rig.T_base("imu"))
    _feed(sim, est)
    errs = []
    for a in np.arange(1.0, 23.0, 0.37):  # across two graph re-starts (every 10 s)
        w = est.window(sim.start + a, sim.start + a + 0.25)
        assert w.mode == "imu+odometry"
        errs.append(_window_error(sim, w, a, a + 0.25))
    # a radar sweep moves the vehicle ~3 m; the fused motion is right to about a centimetre
    assert np.median(errs) < 0.012 and max(errs) < 0.03, (np.median(errs), max(errs))
    # the estimated biases approach the simulator's
    imu = sim.imu()
    bias = est.keys[-1][3]
    assert np.linalg.norm(bias[3:] - imu.gyro_bias[-1]) < 1e-3


def test_fusion_runs_ahead_of_the_last_odometry_pose_on_the_imu(drive_sim):
    sim = drive_sim
    est = TrajectoryEstimator(sim.rig.T_base("imu"))
    _feed(sim, est, until=12.0)
    last_key = est.keys[-1][0] - sim.start
    a = last_key - 0.05
    w = est.window(sim.start + a, sim.start + a + 0.1)  # mostly after the last key: IMU propagation
    assert w.mode == "imu+odometry" and _window_error(sim, w, a, a + 0.1) < 0.01


def test_degraded_modes_say_so(drive_sim):
    sim = drive_sim
    a = 10.0
    modes, errs = {}, {}
    for name, imu, odom in (("imu", True, False), ("odometry", False, True), ("none", False, False)):
        est = TrajectoryEstimator(sim.rig.T_base("imu"))
        _feed(sim, est, imu=imu, odom=odom)
        w = est.window(sim.start + a, sim.start + a + 0.1)
        modes[name] = w.mode
        errs[name] = _window_error(sim, w, a, a + 0.1) if w.spline is not None else None
    assert modes == {"imu": "imu", "odometry": "odometry", "none": "none"}
    assert errs["odometry"] < 0.03
    # IMU alone and never an odometry: rotation only, the translation (about 1 m) is not known
    assert errs["imu"] > 0.3
    # ... but the rotation is: in a curve it is right, where standing still would be wrong by it
    sim_turn = Simulation(SimConfig(scene="parking_lot", duration=40.0, seed=1))
    yaw_rate = np.abs(sim_turn.drive._rpy(np.arange(1, 39, 0.1), 1)[:, 2])
    a = 1 + 0.1 * int(np.argmax(yaw_rate))
    est = TrajectoryEstimator(sim_turn.rig.T_base("imu"))
    _feed(sim_turn, est, odom=False)
    w = est.window(sim_turn.start + a, sim_turn.start + a + 0.25)
    R = w.spline.pose(sim_turn.start + np.array([a, a + 0.25]))
    truth = sim_turn.drive.pose(np.array([a, a + 0.25]))
    turned = rotation_log((inverse(truth[0]) @ truth[1])[:3, :3])
    got = rotation_log((inverse(R[0]) @ R[1])[:3, :3])
    assert np.linalg.norm(turned) > 0.05 and np.linalg.norm(got - turned) < 0.05 * np.linalg.norm(turned)
    # odometry that stops: the IMU carries on with the last known velocity
    est = TrajectoryEstimator(sim.rig.T_base("imu"))
    for log_ns, sensor, k in sim.events():
        if sensor == "imu":
            est.add_imu(sim.imu_sample(k))
        elif sensor == "odom" and log_ns * 1e-9 - sim.start < 8.0:
            est.add_odometry(sim.odometry_sample(k))
    w = est.window(sim.start + 12.0, sim.start + 12.1)
    assert w.mode == "imu"
    speed = sim.drive.speed(np.array([8.0, 12.0]))
    assert _window_error(sim, w, 12.0, 12.1) < 0.1 * abs(speed[1] - speed[0]) + 0.05


def test_a_stamp_jump_backwards_resets_the_estimator(drive_sim):
    sim = drive_sim
    est = TrajectoryEstimator(sim.rig.T_base("imu"))
    _feed(sim, est, until=5.0)
    assert len(est.keys) > 40
    n_imu = len(est.imu)
    est.add_imu(ImuSample(sim.start + 1.0, np.zeros(3), np.array([0, 0, 9.8])))  # one straggler
    assert est.resets == 0 and len(est.imu) == n_imu and est.dropped["stale"] == 1
    for k in range(3):  # the bag loops: stamps keep coming from the start again
        est.add_imu(ImuSample(sim.start + 1.0 + 0.01 * k, np.zeros(3), np.array([0, 0, 9.8])))
    assert est.resets == 1 and len(est.imu) == 2 and not est.keys
    est.add_odometry(OdometrySample(sim.start + 1.005, np.eye(4)))
    assert len(est.keys) == 1  # starts again from the new data
    for k in range(3):
        est.add_imu(ImuSample(sim.start + 0.001 * k, np.zeros(3), np.array([0, 0, 9.8])))
    assert est.resets == 2  # and counts every loop


@pytest.mark.parametrize("rig", ["large_offset", "sideways"])
def test_fusion_uses_the_imu_mounting(rig):
    # these rigs turn the IMU by 180 and 90 deg and move it off the base origin
    sim = Simulation(SimConfig(scene="open_campus", duration=8.0, seed=2, rig=rig))
    right, wrong = TrajectoryEstimator(sim.rig.T_base("imu")), TrajectoryEstimator(np.eye(4))
    for est in (right, wrong):
        _feed(sim, est)
    errs = {name: np.median([_window_error(sim, est.window(sim.start + a, sim.start + a + 0.25), a, a + 0.25)
                             for a in np.arange(2.0, 7.5, 0.5)]) for name, est in (("right", right), ("wrong", wrong))}
    assert errs["right"] < 0.015 and errs["wrong"] > 5 * errs["right"], errs


def test_an_imu_gap_is_not_bridged(drive_sim):
    sim = drive_sim
    est = TrajectoryEstimator(sim.rig.T_base("imu"))
    for _, sensor, k in sim.events():
        if sensor == "imu" and not 8.0 <= sim.imu().times[k] < 8.6:  # the IMU drops out for 0.6 s
            est.add_imu(sim.imu_sample(k))
        elif sensor == "odom":
            est.add_odometry(sim.odometry_sample(k))
    inside = est.window(sim.start + 8.2, sim.start + 8.3)
    assert inside.mode == "odometry"  # not imu+odometry on a stale sample
    after = est.window(sim.start + 9.5, sim.start + 9.6)
    assert after.mode == "imu+odometry" and _window_error(sim, after, 9.5, 9.6) < 0.01


def test_odometry_ahead_of_the_imu_waits_for_it(drive_sim):
    sim = drive_sim
    est = TrajectoryEstimator(sim.rig.T_base("imu"))
    events = [(t + (150_000_000 if s == "imu" else 0), s, k) for t, s, k in sim.events()]  # IMU 0.15 s late
    for _, sensor, k in sorted(events):
        if sensor == "imu":
            est.add_imu(sim.imu_sample(k))
        elif sensor == "odom":
            est.add_odometry(sim.odometry_sample(k))
    errs = [_window_error(sim, est.window(sim.start + a, sim.start + a + 0.25), a, a + 0.25)
            for a in np.arange(2.0, 20.0, 0.7)]
    assert np.median(errs) < 0.012 and max(errs) < 0.03 and len(est.keys) > 150


def test_parameters_reach_the_fusion_and_the_pairing():
    from radar_lidar_calib.config import defaults
    from radar_lidar_calib.pairing import ApproximateTimePairer
    from radar_lidar_calib.trajectory import TrajectoryParams

    assert TrajectoryParams.from_params(defaults()) == TrajectoryParams()
    p = TrajectoryParams.from_params({**defaults(), "imu.gyro_noise": 1e-3, "odometry.translation_sigma": 0.2})
    assert p.gyro_noise == 1e-3 and p.odometry_translation_sigma == 0.2
    pairer = ApproximateTimePairer.from_params({**defaults(), "pairing.t_max": 0.02})
    assert pairer.t_max == 0.02 and pairer.reorder_window == defaults()["pairing.reorder_window"]


def test_pose_buffer_windows_resets_and_a_scan_between_two_poses():
    from radar_lidar_calib.trajectory import PoseBuffer

    buf = PoseBuffer(horizon=5.0)
    T = np.eye(4)
    for k in range(100):  # 1 m/s along x at 100 Hz, then a 0.09 s hole
        T = np.eye(4)
        T[0, 3] = 0.01 * k
        buf.add(100.0 + 0.01 * k, T)
    T2 = np.eye(4)
    T2[0, 3] = 1.08
    buf.add(101.08, T2)
    assert buf.covers(100.5, 100.6) and not buf.covers(99.0, 100.5) and not buf.covers(100.5, 102.0)
    w = buf.window(101.0, 101.02, margin=0.0)  # no pose inside: the neighbours make it
    assert w.mode == "imu+odometry" and w.spline.pose(101.01)[0][0, 3] == pytest.approx(1.01, abs=1e-3)
    assert buf.window(200.0, 201.0).mode == "none"
    holed = PoseBuffer()
    for t in [*np.arange(0.0, 0.5, 0.01), *np.arange(0.8, 1.0, 0.01)]:  # a 0.31 s hole in 100 Hz poses
        holed.add(10.0 + t, np.eye(4))
    assert holed.covers(10.1, 10.3) and holed.covers(10.82, 10.9) and not holed.covers(10.4, 10.85)
    assert holed.window(10.45, 10.6).mode == "none"
    buf.add(50.0, np.eye(4))  # far back: a loop clears it
    assert buf.resets == 1 and buf.times == [50.0]


def test_the_imu_samples_grow_trim_and_slice_like_the_list_they_replace():
    """ImuSamples against a plain list of (t, gyro, accel): appends past the capacity (doubling and
    moving to the front), trims keeping the newest two, and between() with the sample before t0."""
    from radar_lidar_calib.trajectory import ImuSamples

    rng = np.random.default_rng(0)
    buf, ref = ImuSamples(capacity=8), []
    t = 0.0
    for k in range(3000):
        t += rng.uniform(0.005, 0.015)
        g, a = rng.normal(size=3), rng.normal(size=3)
        buf.append(t, g, a)
        ref.append((t, g, a))
        if k % 7 == 0:
            horizon = t - rng.uniform(0.0, 2.0)
            buf.trim(horizon)
            while len(ref) > 2 and ref[0][0] < horizon:
                ref.pop(0)
        assert len(buf) == len(ref) and buf.newest == ref[-1][0]
        if k % 97 == 0:
            t0, t1 = ref[0][0] + rng.uniform(-0.1, 1.0), t - rng.uniform(0.0, 0.5)
            times, gyro, accel = buf.between(t0, t1)
            lo = max(0, sum(e[0] <= t0 for e in ref) - 1)
            sel = [e for e in ref[lo:] if e[0] <= t1]
            assert np.array_equal(times, [e[0] for e in sel])
            assert np.array_equal(gyro.reshape(-1, 3), np.reshape([e[1] for e in sel], (-1, 3)))
            assert np.array_equal(accel.reshape(-1, 3), np.reshape([e[2] for e in sel], (-1, 3)))
    assert np.array_equal(buf.times, [e[0] for e in ref]) and not buf.times.flags.writeable
