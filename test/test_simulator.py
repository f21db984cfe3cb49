"""The drive simulator against its own ground truth: world, drive, sensors, rolling shutter."""
import dataclasses

import numpy as np
import pytest

from radar_lidar_calib.datasets.drive import DriveProfile, make_drive
from radar_lidar_calib.datasets.raycast import first_hits, GROUND, intersect
from radar_lidar_calib.datasets.sensor_models import (ideal_imu, imu_track, ImuModel, LidarModel, odometry_track,
                                                      OdometryModel, RadarModel)
from radar_lidar_calib.datasets.simulator import RIGS, SimConfig, Simulation
from radar_lidar_calib.datasets.world import custom_world, KIND, make_world, Route, SCENES
from radar_lidar_calib.transforms import apply, inverse, matrix_from_xyzrpy, planar, rotation_log


@pytest.fixture(scope="module")
def canyon():
    return Simulation(SimConfig(scene="street_canyon", duration=3.0, seed=3))


def _world_points(sim, scan):
    """LiDAR points of a scan in the world, each with the pose of its own column time."""
    ok = np.isfinite(scan.xyz[:, 0])
    t_rel = scan.times[ok] - sim.start
    T = sim.drive.pose(t_rel) @ sim.rig.T_base("lidar")
    return apply(T, scan.xyz[ok]), t_rel


@pytest.mark.parametrize("scene", SCENES)
def test_scenes_are_seeded_and_keep_the_road_clear(scene):
    a, b, c = make_world(scene, 5), make_world(scene, 5), make_world(scene, 6)
    assert np.array_equal(a.box_centre, b.box_centre) and np.array_equal(a.cyl_centre, b.cyl_centre)
    assert not (a.box_centre.shape == c.box_centre.shape and np.allclose(a.box_centre, c.box_centre))
    static = a.box_mover < 0
    assert static.sum() > 10 and (a.cyl_mover < 0).sum() > 5
    # no static object reaches into the road: corners and poles stay beyond its half width
    for j in np.nonzero(static)[0]:
        c_, s_ = np.cos(a.box_yaw[j]), np.sin(a.box_yaw[j])
        hx, hy = a.box_half[j]
        corners = a.box_centre[j] + np.array([[sx * hx * c_ - sy * hy * s_, sx * hx * s_ + sy * hy * c_]
                                              for sx in (-1, 1) for sy in (-1, 1)])
        assert a.route.distance(corners).min() > a.road_half_width or a.box_kind[j] == KIND["rail"]
    poles = a.cyl_mover < 0
    assert (a.route.distance(a.cyl_centre[poles]) - a.cyl_radius[poles] > a.road_half_width).all()
    kinds = set(a.kinds)
    assert KIND["building"] in kinds or KIND["pole"] in kinds
    if scene != "feature_poor_road":
        assert {KIND["moving_car"], KIND["pedestrian"], KIND["trunk"], KIND["canopy"]} <= kinds


def test_drive_speeds_stops_and_attitude():
    world = make_world("open_campus", 0)
    drive = make_drive(world.route, 60.0, DriveProfile(cruise_speed=14.0, stops_per_minute=1.0), seed=2)
    t = np.arange(0, 60, 0.01)
    speed = drive.speed(t)
    assert speed.min() >= 0 and speed.max() <= 15.0 + 1e-6 and speed.max() > 10.0
    stopped = speed < 0.05
    assert stopped.sum() * 0.01 >= 2.0  # a stop of seconds
    rpy = drive.xyz_rpy(t)[1]
    assert np.abs(rpy[:, :2]).max() < np.radians(3) and np.abs(rpy[:, :2]).max() > np.radians(0.1)
    acc = np.linalg.norm(drive._xyz(t, 2)[:, :2], axis=1)
    assert acc.max() < 5.0  # within tyre grip: braking, accelerating and curves
    # the drive follows the road, and drives on after every stop
    assert world.route.distance(drive.xyz_rpy(t)[0][:, :2]).max() < 0.3
    last_stop = np.nonzero(stopped)[0].max() * 0.01
    assert last_stop < 59 and speed[-100:].min() > 3.0
    # it leans out of curves: a left turn (positive lateral acceleration) rolls it right side down
    vel, acc = drive.velocity(t), drive._xyz(t, 2)
    a_lat = (vel[:, 0] * acc[:, 1] - vel[:, 1] * acc[:, 0]) / np.maximum(speed, 0.1)
    turning = np.abs(a_lat) > 1.0
    assert turning.any() and (np.sign(rpy[turning, 0]) == np.sign(a_lat[turning])).mean() > 0.9


@pytest.mark.parametrize("scene", SCENES)
def test_long_drives_keep_slowing_for_curves(scene):
    world = make_world(scene, 0)
    drive = make_drive(world.route, 300.0, DriveProfile(stops_per_minute=0.0), seed=3)
    t = np.arange(0, 300, 0.02)
    assert np.sum(drive.speed(t)) * 0.02 > 1.5 * world.route.length or world.route.length > 3000  # laps
    assert np.linalg.norm(drive._xyz(t, 2)[:, :2], axis=1).max() < 3.0


def test_lidar_points_lie_on_the_surfaces_they_hit(canyon):
    scan = canyon.lidar_scan(7)
    xyz, t = _world_points(canyon, scan)
    sigma = canyon.config.lidar.range_noise
    dist = canyon.world.surface_distance(xyz, t)
    assert len(xyz) > 40000
    # perpendicular to the surface the range noise shrinks by the cosine of the incidence (ground)
    assert dist.max() < 6 * sigma and 0.1 * sigma < np.median(dist) < sigma
    assert np.nanmax(np.linalg.norm(scan.xyz, axis=1)) <= canyon.config.lidar.max_range + 6 * sigma
    sweep = canyon.lidar_sweep(7)
    hit_kinds = set(canyon.world.kinds[sweep.hit[sweep.hit >= 0]]) | ({GROUND} if (sweep.hit == GROUND).any() else set())
    assert {GROUND, KIND["building"], KIND["pole"], KIND["parked_car"], KIND["canopy"]} <= hit_kinds
    dropped = np.isnan(scan.xyz[:, 0]).mean()
    assert 0.005 < dropped < 0.5  # sky and far points plus random dropouts


def test_noise_free_lidar_is_exact():
    sim = Simulation(SimConfig(duration=0.5, seed=4, lidar=LidarModel(range_noise=0.0, dropout=0.0)))
    scan = sim.lidar_scan(2)
    xyz, t = _world_points(sim, scan)
    # exact up to the float64 absolute clock (0.24 us at 1.6e9 s: a few um at 12 m/s)
    assert sim.world.surface_distance(xyz, t).max() < 1e-5


def test_moving_objects_are_hit_where_they_are_at_that_time():
    route = Route.through([[-100, 0], [300, 0]], closed=False)
    world = custom_world(route, boxes=[(0, 0, 0, 2.3, 0.9, 0, 1.5, "moving_car")])
    world.box_mover[:] = 0
    world.mover_s0, world.mover_speed, world.mover_offset = np.array([220.0]), np.array([10.0]), np.array([4.0])  # x = 120 m
    origin = np.array([[120.0 + 10.0 * t, -10.0, 1.0] for t in (0.0, 1.0)])
    direction = np.tile([0.0, 1.0, 0.0], (2, 1))
    r, hit = first_hits(world, origin, direction, np.array([0.0, 1.0]), 100.0)
    assert np.allclose(r, 14.0 - 0.9) and (hit == 0).all()  # the car moved 10 m, and so did the ray
    r, hit = first_hits(world, origin[:1], direction[:1], np.array([1.0]), 100.0)
    assert np.isinf(r[0])  # a second later the car is no longer in front of that ray


def _brute_first_hits(world, o, d, t, max_range):
    """Every ray against every primitive, no culling."""
    n, P = len(o), world.n_primitives
    rays, prim = np.repeat(np.arange(n), P), np.tile(np.arange(P), n)
    tt = intersect(world, prim, o[rays], d[rays], t[rays]).reshape(n, P)
    best = tt.min(1)
    best_id = np.where(np.isfinite(best), tt.argmin(1), -2)
    with np.errstate(divide="ignore", invalid="ignore"):
        ground = np.where(d[:, 2] < 0, -o[:, 2] / d[:, 2], np.inf)
    best_id = np.where(ground < best, GROUND, best_id)
    best = np.minimum(ground, best)
    return np.where(best > max_range, np.inf, best), np.where(best > max_range, -2, best_id)


def test_ray_culling_never_loses_a_hit():
    # movers off the centreline of a tight loop move faster than the road; culling must still hold
    route = Route.through([[20 * np.cos(a), 20 * np.sin(a)] for a in np.linspace(0, 2 * np.pi, 40, endpoint=False)])
    world = custom_world(route, boxes=[(0, 0, 0, 2.3, 0.9, 0, 1.5, "moving_car")] * 4,
                         cylinders=[(0, 0, 0.25, 0, 1.8, "pedestrian")] * 4)
    world.box_mover[:], world.cyl_mover[:] = np.arange(4), np.arange(4, 8)
    world.mover_s0 = np.linspace(0, route.length, 8, endpoint=False)
    world.mover_speed = np.array([12.0, -12, 12, -12, 1.5, -1.5, 1.5, -1.5])
    world.mover_offset = np.array([10.0, -5, 8, -10, 12, -8, 6, 9])
    rng = np.random.default_rng(0)
    for w, height in ((world, 1.0), (make_world("street_canyon", 1), 1.9)):
        for trial in range(3):
            n = 2500
            t = np.sort(rng.uniform(0, 0.25, n)) + 3 * trial
            xy = w.route.at(np.array([40.0 * trial]))[0] if w is not world else np.zeros((1, 2))
            o = np.column_stack([xy + rng.uniform(-0.5, 0.5, (n, 2)), np.full(n, height)])
            ang, el = rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.29, 0.29, n)
            d = np.column_stack([np.cos(ang) * np.cos(el), np.sin(ang) * np.cos(el), np.sin(el)])
            got, want = first_hits(w, o, d, t, 120.0), _brute_first_hits(w, o, d, t, 120.0)
            assert np.array_equal(got[1], want[1]) and np.allclose(got[0], want[0], equal_nan=True)
            assert (want[1] >= 0).sum() > 50  # object hits, not only the ground


def _bright_cells(scan, threshold):
    az, b = np.nonzero(scan.intensity * 255 > threshold)
    r = scan.ranges[b]
    return az, np.column_stack([r * np.cos(scan.azimuths[az]), r * np.sin(scan.azimuths[az])])


def test_bright_radar_cells_sit_at_world_objects_with_the_pose_of_their_azimuth():
    sim = Simulation(SimConfig(duration=2.0, seed=5, radar=RadarModel(artefacts=False)))
    scan = sim.radar_scan(3, absolute=False)
    az, xy = _bright_cells(scan, 60)
    assert len(az) > 300
    T = sim.drive.pose(scan.times[az]) @ sim.rig.T_base("radar")
    world_xy = apply(T, np.column_stack([xy, np.zeros(len(xy))]))[:, :2]
    r = np.hypot(*xy.T)
    tol = 0.5 + r * np.tan(np.radians(1.2 * sim.config.radar.beamwidth / 2))
    err = sim.world.footprint_distance(world_xy, scan.times[az])
    assert (err < tol).mean() > 0.99 and np.median(err) < 0.3


def test_radar_returns_of_poles_need_the_pose_of_their_own_azimuth():
    # sparse poles: a point put with the wrong pose lands away from every object
    rng = np.random.default_rng(0)
    route = Route.through([[-200, 0], [600, 0]], closed=False)
    xy = np.column_stack([rng.uniform(150, 300, 60), rng.choice([-1, 1], 60) * rng.uniform(6, 50, 60)])
    world = custom_world(route, cylinders=[(x, y, 0.3, 0, 6, "pole") for x, y in xy])
    profile = DriveProfile(cruise_speed=10, start_speed=10, stops_per_minute=0, undulation=0.0,
                           roll_per_lateral=0.0, pitch_per_accel=0.0, start_s=400.0)
    sim = Simulation(SimConfig(duration=1.0, radar=RadarModel(artefacts=False)), world=world,
                     drive=make_drive(route, 2.0, profile, seed=0))
    scan = sim.radar_scan(1, absolute=False)
    az, cells = _bright_cells(scan, 60)
    P = np.column_stack([cells, np.zeros(len(az))])
    T_radar = sim.rig.T_base("radar")
    medians = {}
    for name, T in (("own", sim.drive.pose(scan.times[az]) @ T_radar),
                    ("mid-sweep", sim.drive.pose(np.full(len(az), scan.times[200])) @ T_radar),
                    ("yaw + 1 deg", sim.drive.pose(scan.times[az]) @ T_radar @ matrix_from_xyzrpy([0, 0, 0, 0, 0, 0.01745]))):
        medians[name] = np.median(world.footprint_distance(apply(T, P)[:, :2], scan.times[az]))
    assert medians["own"] < 0.25 and medians["mid-sweep"] > 1.6 * medians["own"], medians
    assert medians["yaw + 1 deg"] > 1.4 * medians["own"], medians


def test_radar_artefacts_keep_most_bright_cells_on_objects(canyon):
    scan = canyon.radar_scan(4, absolute=False)
    counts = scan.intensity * 255
    on_objects = {}
    for q in (99.9, 99.0):
        az, xy = _bright_cells(scan, np.percentile(counts, q))
        T = canyon.drive.pose(scan.times[az]) @ canyon.rig.T_base("radar")
        world_xy = apply(T, np.column_stack([xy, np.zeros(len(xy))]))[:, :2]
        err = canyon.world.footprint_distance(world_xy, scan.times[az])
        on_objects[q] = (err < 1.0 + 0.03 * np.hypot(*xy.T)).mean()
    # the brightest cells are objects; among the top 1 % ghosts, side-lobes, streaks and clutter show
    assert on_objects[99.9] > 0.9 and 0.4 < on_objects[99.0] < 0.95, on_objects
    assert (counts == 0).mean() < 0.5 and np.median(counts) > 2  # a speckled noise floor (Oxford: 35 % zeros)


def _straight_sim(speed, walls, rig="forward"):
    route = Route.through([[-200, 0], [600, 0]], closed=False)
    world = custom_world(route, boxes=walls)
    profile = DriveProfile(cruise_speed=speed, start_speed=speed, stops_per_minute=0, undulation=0.0,
                           roll_per_lateral=0.0, pitch_per_accel=0.0, start_s=200.0)
    drive = make_drive(route, 2.0, profile, seed=0)
    config = SimConfig(duration=1.0, rig=rig, lidar=LidarModel(range_noise=0.0, dropout=0.0),
                       radar=RadarModel(artefacts=False))
    return Simulation(config, world=world, drive=drive)


def test_rolling_shutter_offsets_a_wall_by_the_distance_driven():
    # a wall 20 m behind the start, across the road; the LiDAR turn starts and ends facing it
    sim = _straight_sim(10.0, [(-20.0, 0.0, 0.0, 0.1, 40.0, 0.0, 10.0, "wall"),
                               (45.0, 0.0, 0.0, 0.1, 40.0, 0.0, 10.0, "wall")])
    sweep = sim.lidar_sweep(3)
    level = np.argmin(np.abs(sim.config.lidar.elevations()))
    x = sweep.xyz[level, :, 0]
    first, last = x[0], x[-1]
    expected = 10.0 * (sweep.times[-1] - sweep.times[0])
    assert abs((first - last) - expected) < 0.01  # ~1 m: the seam the deskew must close
    # the radar (clockwise from the front, 0.25 s a turn) sees the wall ahead 2.5 m nearer at the end
    scan = sim.radar_scan(1, absolute=False)
    peak = scan.ranges[np.argmax(scan.intensity, axis=1)]
    expected = 10.0 * (scan.times[-1] - scan.times[0])
    assert abs((peak[0] - peak[-1]) - expected) < 3 * scan.range_resolution


def test_imu_measures_the_drive():
    world = make_world("street_canyon", 1)
    drive = make_drive(world.route, 12.0, seed=1)
    T_base_imu = matrix_from_xyzrpy([0.5, -0.3, 1.0, 0.02, -0.01, 0.3])
    t = np.arange(0, 10, 0.01)
    omega, force, T = ideal_imu(drive, T_base_imu, t)
    # integrating the rates reproduces the rotation; integrating the specific force the path
    R = T[0, :3, :3]
    from scipy.spatial.transform import Rotation
    for k in range(len(t) - 1):
        R = R @ Rotation.from_rotvec(0.5 * (omega[k] + omega[k + 1]) * 0.01).as_matrix()
    assert np.linalg.norm(rotation_log(R.T @ T[-1, :3, :3])) < 2e-3
    acc_world = np.einsum("nij,nj->ni", T[:, :3, :3], force) - [0, 0, 9.80665]
    v0 = (apply(drive.pose(0.001) @ T_base_imu, np.zeros(3)) - apply(drive.pose(-0.001) @ T_base_imu, np.zeros(3))) / 0.002
    v = v0 + np.concatenate([[np.zeros(3)], np.cumsum(0.5 * (acc_world[1:] + acc_world[:-1]) * 0.01, axis=0)])
    p = T[0, :3, 3] + np.concatenate([[np.zeros(3)], np.cumsum(0.5 * (v[1:] + v[:-1]) * 0.01, axis=0)])
    assert np.linalg.norm(p[-1] - T[-1, :3, 3]) < 0.05
    # noise and bias as configured
    model = ImuModel()
    track = imu_track(drive, T_base_imu, model, 0.0, 10.0, np.random.default_rng(0))
    residual = track.gyro[:len(t)] - omega - track.gyro_bias[:len(t)]
    assert abs(residual.std() / model.gyro_noise - 1) < 0.05
    assert np.allclose(np.diff(track.times), 0.01)


def test_imu_at_rest_reads_gravity():
    route = Route.through([[0, 0], [100, 0]], closed=False)
    drive = make_drive(route, 3.0, DriveProfile(start_speed=0, cruise_speed=0, undulation=0.0, start_s=10.0))
    omega, force, _ = ideal_imu(drive, matrix_from_xyzrpy([0, 0, 1, 0, 0, 1.0]), np.array([1.0, 2.0]))
    assert np.allclose(force, [[0, 0, 9.80665]] * 2, atol=1e-6) and np.allclose(omega, 0, atol=1e-9)


def test_odometry_drifts_like_an_odometry():
    world = make_world("street_canyon", 1)
    drive = make_drive(world.route, 31.0, seed=1)
    tr = odometry_track(drive, OdometryModel(), 0.0, 30.0, np.random.default_rng(1))
    assert np.allclose(np.diff(tr.times), 0.1) and np.allclose(tr.T_odom_base[0], np.eye(4))
    truth = inverse(tr.T_world_odom) @ drive.pose(tr.times)
    err = np.linalg.norm(tr.T_odom_base[:, :3, 3] - truth[:, :3, 3], axis=1)
    travelled = np.sum(np.linalg.norm(np.diff(truth[:, :3, 3], axis=0), axis=1))
    assert 0 < err[-1] < 0.03 * travelled and err[-1] > 1e-3
    # the twist is the body-frame velocity
    assert np.allclose(tr.linear[:, 0], drive.speed(tr.times), atol=0.05)


def test_rigs_give_the_documented_extrinsics():
    x, y, yaw = planar(RIGS["mulran"].T_lidar_radar)
    assert abs(x - 0.204) < 2e-3 and abs(y - 0.020) < 2e-3 and abs(np.degrees(yaw) + 178.77) < 0.01
    yaws = {name: np.degrees(planar(rig.T_lidar_radar)[2]) for name, rig in RIGS.items()}
    assert len({round(v) for v in yaws.values()}) == len(RIGS)  # every rig has its own yaw
    assert np.hypot(*planar(RIGS["large_offset"].T_lidar_radar)[:2]) > 2.5


def test_simulated_radar_resembles_the_real_oxford_scans(samples):
    from radar_lidar_calib.radar import read_radar_png, scan_statistics

    real = [scan_statistics(read_radar_png(p)) for p in samples["oxford"][:4]]
    sim = Simulation(SimConfig(scene="street_canyon", duration=4.0, seed=0))
    simulated = [scan_statistics(sim.radar_scan(k)) for k in (4, 8, 12)]
    mean = lambda stats, key: float(np.mean([s[key] for s in stats]))  # noqa: E731
    assert abs(mean(simulated, "median") - mean(real, "median")) <= 4
    assert abs(mean(simulated, "mean") - mean(real, "mean")) <= 4
    assert abs(mean(simulated, "zero") - mean(real, "zero")) <= 0.1
    assert 0.75 < mean(simulated, "p99.9") / mean(real, "p99.9") < 1.33
    assert 1 / 3 < mean(simulated, "bright64") / mean(real, "bright64") < 3


def test_a_brighter_floor_and_more_interference_make_a_boreas_like_radar(samples):
    """sim specs radar_floor / radar_interference (simulate --radar-floor, --radar-interference) set
    the radar model: -44 dB brings the median and the empty share near the real Boreas-RT scan's,
    more interference more saturated azimuths; an interference outside [0, 1] is refused by name."""
    from radar_lidar_calib.radar import read_radar_png, scan_statistics

    boreas = scan_statistics(read_radar_png(samples["boreas_rt"][0]))
    c = SimConfig.from_spec("sim:street_canyon:0:4:mulran:radar_floor=-44:radar_interference=0.05")
    assert (c.radar.noise_floor, c.radar.interference) == (-44.0, 0.05)
    bright, plain = Simulation(c).radar_scan(6), Simulation(SimConfig(scene="street_canyon", duration=4.0)).radar_scan(6)
    stats = scan_statistics(bright)
    assert abs(stats["median"] - boreas["median"]) <= 6 and abs(stats["zero"] - boreas["zero"]) <= 0.06
    assert scan_statistics(plain)["median"] < boreas["median"] - 10
    streaky = lambda scan: int((np.median(scan.intensity, axis=1) > np.median(scan.intensity) + 20 / 255).sum())  # noqa: E731
    assert streaky(bright) > streaky(Simulation(SimConfig.from_spec(
        "sim:street_canyon:0:4:mulran:radar_floor=-44")).radar_scan(6)) + 5
    with pytest.raises(ValueError, match="radar_interference 2"):
        SimConfig.from_spec("sim:street_canyon:0:4:mulran:radar_interference=2")


def test_late_sensor_clocks_and_drive_specs():
    from radar_lidar_calib.datasets.simulator import SimConfig, Simulation

    c = SimConfig.from_spec("sim:parking_lot:3:2:forward:radar_latency=0.04:lidar_latency=-0.01:speed=6")
    assert (c.scene, c.seed, c.duration, c.rig) == ("parking_lot", 3, 2.0, "forward")
    assert c.drive.cruise_speed == c.drive.start_speed == c.drive.max_speed == 6.0
    late, on_time = Simulation(c), Simulation(SimConfig(scene="parking_lot", seed=3, duration=2.0, rig="forward"))
    a, b = late.radar_scan(2), on_time.radar_scan(2)
    assert a.stamp - b.stamp == pytest.approx(0.04, abs=1e-6) and np.allclose(a.times - b.times, 0.04, atol=1e-6)
    assert late.lidar_scan(3).stamp - on_time.lidar_scan(3).stamp == pytest.approx(-0.01, abs=1e-6)
    assert late.ground_truth(1.0)["time_offset"] == pytest.approx(0.05)  # radar minus LiDAR lateness
    arrivals = {(s, k): ns for ns, s, k in late.events()}
    assert arrivals[("radar", 2)] - late.radar_stamp_ns(2) >= 0  # a late stamp still arrives after it
    for bad in ("sim:parking_lot:3", "sim:parking_lot:x:2", "sim:parking_lot:3:2:mulran:warp=9"):
        with pytest.raises(ValueError, match="sim:parking_lot"):
            SimConfig.from_spec(bad)


def test_a_knock_and_a_driver_restart_change_the_radar_from_their_time_on():
    """``mount_change`` and ``latency_change`` in a spec: sweeps before them are the unchanged
    drive's to the bit; after them the radar's cells sit at the world's objects with the moved mount
    (not the old one), its stamps are later by the step, and the truth lists both changes."""
    spec = "sim:street_canyon:5:3:forward"
    c = SimConfig.from_spec(spec + ":mount_change=1.5,0.30,-0.20,3:latency_change=2.0,0.03")
    assert c.mount_change == (1.5, 0.30, -0.20, 3.0) and c.latency_change == (2.0, 0.03)
    plain = Simulation(SimConfig.from_spec(spec))
    quiet = RadarModel(artefacts=False)
    knocked = Simulation(dataclasses.replace(c, radar=quiet))
    unknocked = Simulation(dataclasses.replace(plain.config, radar=quiet))
    before, same = knocked.radar_scan(4), unknocked.radar_scan(4)  # starts at 1.0 s
    assert np.array_equal(before.intensity, same.intensity) and before.stamp == same.stamp
    after, old = knocked.radar_scan(9, absolute=False), unknocked.radar_scan(9, absolute=False)  # starts at 2.25 s
    assert not np.array_equal(after.intensity, old.intensity)
    az, xy = _bright_cells(after, 60)
    assert len(az) > 300

    def off_objects(T_base_radar):  # m: the bright cells' mean distance from the objects they return from
        world_xy = apply(knocked.drive.pose(after.times[az]) @ T_base_radar,
                         np.column_stack([xy, np.zeros(len(xy))]))[:, :2]
        return knocked.world.footprint_distance(world_xy, after.times[az]).mean()

    assert off_objects(knocked.T_base_radar(2.25)) < 0.3 < 0.5 < off_objects(knocked.rig.T_base("radar"))
    stamps = [knocked.radar_scan(k).stamp - unknocked.radar_scan(k).stamp for k in (7, 8)]  # start 1.75, 2.0 s
    assert stamps[0] == pytest.approx(0.0, abs=1e-6) and stamps[1] == pytest.approx(0.03, abs=1e-6)
    truth = knocked.ground_truth(1.0)
    was = truth["T_lidar_radar"]
    mount, latency = truth["changes"]
    assert (mount["kind"], latency["kind"]) == ("mount", "latency")
    assert mount["stamp"] == pytest.approx(knocked.start + 1.5)
    assert mount["T_lidar_radar"]["x"] - was["x"] == pytest.approx(0.30)  # the forward rig's LiDAR faces ahead
    assert mount["T_lidar_radar"]["y"] - was["y"] == pytest.approx(-0.20)
    assert mount["T_lidar_radar"]["yaw_deg"] - was["yaw_deg"] == pytest.approx(3.0)
    assert (mount["time_offset"], latency["time_offset"]) == (0.0, pytest.approx(0.03))
    assert latency["T_lidar_radar"] == mount["T_lidar_radar"] and plain.ground_truth(1.0)["changes"] == []
    for bad in ("mount_change=1,0.1", "latency_change=a,b", "mount_change=-1,0,0,0"):
        with pytest.raises(ValueError, match="change"):
            SimConfig.from_spec(f"{spec}:{bad}")


def test_a_mount_drift_moves_the_radar_linearly_between_its_times_then_holds():
    """``mount_drift=T0,T1,DX,DY,DYAW``: the unchanged mount before T0, the share (t - T0) / (T1 - T0)
    of the move between, all of it after T1; the truth lists it with its end."""
    spec = "sim:street_canyon:5:3:forward"
    drifting = Simulation(SimConfig.from_spec(spec + ":mount_drift=1,2,0.1,-0.2,1.0"))
    plain = Simulation(SimConfig.from_spec(spec))

    def moved(t):  # dx m, dy m, dyaw deg of the mount at drive time t
        a, b = planar(drifting.T_base_radar(t)), planar(plain.T_base_radar(t))
        return np.array([a[0] - b[0], a[1] - b[1], np.degrees(a[2] - b[2])])

    assert np.allclose(moved(0.5), 0.0) and np.allclose(moved(1.25), [0.025, -0.05, 0.25])
    assert np.allclose(moved(2.0), [0.1, -0.2, 1.0]) and np.allclose(moved(2.9), [0.1, -0.2, 1.0])
    (drift,) = drifting.ground_truth(1.0)["changes"]
    assert drift["kind"] == "drift" and drift["end"] - drift["stamp"] == pytest.approx(1.0)
    assert drift["T_lidar_radar"]["yaw_deg"] - plain.ground_truth(1.0)["T_lidar_radar"]["yaw_deg"] == pytest.approx(1.0)
    for bad in ("mount_drift=2,1,0,0,1", "mount_drift=1,2,0,0"):
        with pytest.raises(ValueError, match="mount_drift"):
            SimConfig.from_spec(f"{spec}:{bad}")
