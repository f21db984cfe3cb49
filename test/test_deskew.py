"""Deskewing (eq. 1) against the simulator's ground truth, for every trajectory mode and mounting."""
import numpy as np
import pytest

from radar_lidar_calib.bev import BevGrid
from radar_lidar_calib.datasets.deskew_check import estimator_for, lidar_errors, radar_errors
from radar_lidar_calib.datasets.simulator import RIGS, SimConfig, Simulation
from radar_lidar_calib.deskew import deskew_lidar, deskew_points, deskew_radar_bev, radar_mount
from radar_lidar_calib.radar import polar_to_bev
from radar_lidar_calib.trajectory import BSpline, StampedPoses, Window
from radar_lidar_calib.transforms import planar


def _true_window(sim):
    t = np.arange(0, sim.config.duration + 0.5, 0.01)
    return Window(BSpline(StampedPoses(sim.start + t, sim.drive.pose(t))), "imu+odometry")


@pytest.fixture(scope="module")
def sim():
    return Simulation(SimConfig(scene="street_canyon", duration=6.0, seed=4))


@pytest.mark.parametrize("rig", ["mulran", "sideways", "large_offset"])
def test_deskew_with_the_true_trajectory_is_exact(rig):
    # MulRan's LiDAR faces backwards, the others sideways: the mounting must be taken into account
    s = Simulation(SimConfig(scene="open_campus", duration=3.0, seed=1, rig=rig))
    w = _true_window(s)
    lidar_all, lidar_seam = lidar_errors(s, 12, w)
    radar_all, radar_seam = radar_errors(s, 5, w)
    raw = lidar_errors(s, 12, Window(None, "none"))
    # to the B-spline's smoothing of 100 Hz poses: 1e-5 rad is 1 mm at the radar's 100 m
    assert lidar_seam < 1e-3 and radar_seam < 3e-3 and raw[1] > 0.5, (lidar_seam, radar_seam, raw)
    # the same trajectory with the mounting ignored (sensor = body) is wrong by far more
    wrong = deskew_lidar(s.lidar_scan(12), w, np.eye(4))
    right = deskew_lidar(s.lidar_scan(12), w, s.rig.T_base("lidar"))
    assert np.median(np.linalg.norm(wrong.xyz - right.xyz, axis=1)) > 0.05


def test_fused_trajectory_brings_the_seam_to_the_noise_level(sim):
    est = estimator_for(sim, True, True)
    k = 40
    t0 = sim.start + sim.lidar_start(k)
    w = est.window(t0, t0 + 0.1)
    assert w.mode == "imu+odometry"
    before, after = lidar_errors(sim, k, Window(None, "none")), lidar_errors(sim, k, w)
    assert before[1] > 0.5 and after[1] < sim.config.lidar.range_noise, (before, after)
    rs = sim.radar_scan(16)
    w = est.window(float(rs.times.min()), float(rs.times.max()))
    before, after = radar_errors(sim, 16, Window(None, "none")), radar_errors(sim, 16, w)
    # the radar's own range bins are 6 cm: its seam closes to below one bin from over a metre
    assert before[1] > 1.0 and after[1] < sim.config.radar.range_resolution, (before, after)


def test_each_mode_deskews_as_well_as_it_can(sim):
    k = 40
    t0 = sim.start + sim.lidar_start(k)
    raw = lidar_errors(sim, k, Window(None, "none"))
    got = {}
    for name, imu, odom in (("odometry", False, True), ("imu", True, False), ("none", False, False)):
        w = estimator_for(sim, imu, odom).window(t0, t0 + 0.1)
        assert w.mode == name
        got[name] = lidar_errors(sim, k, w)
    assert got["odometry"][1] < 0.03
    assert got["none"] == raw  # nothing moved, flagged none
    assert abs(got["imu"][1] - raw[1]) < 0.1 * raw[1]  # rotation only: the drive is nearly straight


def test_imu_only_deskews_the_turn_of_a_curve():
    """Without odometry the IMU knows the rotation, not the velocity: in a curve (4 deg per LiDAR
    turn) its window turns as the vehicle did and takes the rotation's share of the seam out;
    the translation's (v T, about 1 m) stays."""
    s = Simulation(SimConfig.from_spec("sim:street_canyon:4:3:mulran:start=0"))
    T_body_lidar = s.rig.T_base("lidar")
    est = estimator_for(s, True, False)
    for k in (4, 8):
        t0 = s.start + s.lidar_start(k)
        w = est.window(t0, t0 + 0.1)
        assert w.mode == "imu"
        turned = planar(w.motion(T_body_lidar, t0, np.array([t0 + 0.1]))[0])
        true = planar(np.linalg.inv(s.drive.pose(t0 - s.start) @ T_body_lidar)
                      @ s.drive.pose(t0 + 0.1 - s.start) @ T_body_lidar)
        assert abs(true[2]) > np.radians(3) and abs(turned[2] - true[2]) < 0.02 * abs(true[2]), (turned, true)
        # no velocity: the LiDAR moves only by its lever arm's swing (12 cm here), not the vehicle's 1 m
        assert np.hypot(*turned[:2]) < 0.2 < 0.9 < np.hypot(*true[:2])
        raw, got = lidar_errors(s, k, Window(None, "none")), lidar_errors(s, k, w)
        assert got[1] < 0.6 * raw[1] and got[1] > 0.7 * np.hypot(*true[:2]), (raw, got)


def test_time_bins_cost_at_most_millimetres(sim):
    scan = sim.lidar_scan(30)
    w = _true_window(sim)
    ok = np.isfinite(scan.xyz[:, 0])
    coarse = deskew_points(scan.xyz[ok], scan.times[ok], w, sim.rig.T_base("lidar"), scan.stamp)
    fine = deskew_points(scan.xyz[ok], scan.times[ok], w, sim.rig.T_base("lidar"), scan.stamp, resolution=1e-6)
    assert np.abs(coarse - fine).max() < 2e-3


def test_deskewed_radar_bev_matches_the_forward_bev_when_standing_still(sim):
    scan = sim.radar_scan(3)
    grid = BevGrid(300, 300, 0.5)
    bev = deskew_radar_bev(scan, Window(None, "none"), sim.rig.T_base("radar"), grid)
    ref = polar_to_bev(scan, grid, "forward")
    assert (np.abs(bev - ref) < 1e-6).mean() > 0.99  # the range pooling keeps each cell's maximum
    moved = deskew_radar_bev(scan, _true_window(sim), sim.rig.T_base("radar"), grid)
    assert (np.abs(moved - ref) > 0.05).mean() > 0.01  # at ~10 m/s the sweep's cells move


@pytest.mark.parametrize("rig", ["mulran", "sideways", "large_offset"])
def test_the_deskewed_radar_bev_puts_every_deskewed_sample_in_its_cell(rig):
    """deskew_radar_bev folds each azimuth's motion into pixel coordinates; the BEV is the same
    as splatting deskewed_radar_points (max per cell), also for samples beyond the grid's edge."""
    from radar_lidar_calib.bev import max_per_cell
    from radar_lidar_calib.deskew import deskewed_radar_points

    s = Simulation(SimConfig(scene="street_canyon", duration=4.0, seed=3, rig=rig))
    w, grid = _true_window(s), BevGrid(200, 260, 0.4)  # not square, smaller than the radar's reach
    T = s.rig.T_base("radar")
    for k in (4, 9):
        scan = s.radar_scan(k)
        t_ref = float(scan.times.mean())
        pts = deskewed_radar_points(scan, w, T, t_ref=t_ref)
        idx = grid.flat_index(pts.xy)
        ref = max_per_cell(idx[idx >= 0], pts.intensity[idx >= 0], grid.rows * grid.cols).reshape(grid.shape)
        bev = deskew_radar_bev(scan, w, T, grid, t_ref=t_ref)
        assert bev.shape == grid.shape and ref.max() > 0
        assert (np.abs(bev - ref) > 1e-6).mean() < 1e-3  # float32 rounding on a cell's edge
        assert bev[0].max() > 0 and bev[:, -1].max() > 0  # the edges are drawn, the border is not


def test_radar_mount_composes_the_lidar_mount_with_the_estimate():
    rig = RIGS["mulran"]
    x, y, yaw = planar(rig.T_lidar_radar)
    T = radar_mount(rig.T_base("lidar"), x, y, yaw)
    assert np.allclose(planar(T), planar(rig.T_base("radar")), atol=1e-9)


@pytest.mark.parametrize("rig", ["mulran", "sideways"])
def test_the_lidar_bev_deskews_only_the_points_that_can_land_in_it(rig):
    """deskewed_lidar_bev leaves the ground near the sensor and what lies beyond the grid out of
    the deskewing, and draws the same BEV as deskewing every point, on a drive through curves
    and with a time offset of 0.1 s between the scan and its reference time."""
    from radar_lidar_calib.deskew import deskewed_lidar_bev
    from radar_lidar_calib.lidar import LidarBevStyle, scan_bev

    s = Simulation(SimConfig(scene="open_campus", duration=4.0, seed=2, rig=rig))
    w, grid, style = _true_window(s), BevGrid(300, 300, 0.5), LidarBevStyle()
    T = s.rig.T_base("lidar")
    for k in (5, 17, 33):
        scan = s.lidar_scan(k)
        ok = np.isfinite(scan.xyz[:, 0])
        for t_ref in (scan.stamp, scan.stamp + 0.1):
            every = scan_bev(deskew_lidar(scan, w, T, t_ref=t_ref), grid, style)
            assert np.array_equal(deskewed_lidar_bev(scan, w, T, grid, style, t_ref), every), (k, t_ref)
    r = np.hypot(scan.xyz[ok, 0], scan.xyz[ok, 1])
    near_ground = (scan.xyz[ok, 2] < style.z_min - 0.3 - 0.02 * r).mean()
    assert near_ground > 0.25  # a quarter of the cloud or more is not moved
