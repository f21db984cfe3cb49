"""Time-matched pairs under t_max (ApproximateTime-like) and motion compensation of a pair."""
import numpy as np
import pytest

from radar_lidar_calib.pairing import ApproximateTimePairer


def _run(events, **kw):
    p = ApproximateTimePairer(**{"reorder_window": 0.0, **kw})
    pairs = []
    for sensor, stamp in events:
        pairs += p.add(sensor, stamp, f"{sensor}@{stamp}")
    return p, pairs


def _stamps(pairs):
    return [(round(x.radar_stamp, 3), round(x.lidar_stamp, 3)) for x in pairs]


def _stream(t_end=2.0, radar_offset=0.0, lidar_offset=0.0):
    ev = [("radar", 0.25 * (k + 1) + radar_offset) for k in range(int(t_end / 0.25))]
    ev += [("lidar", 0.1 * k + lidar_offset) for k in range(int(t_end / 0.1) + 1)]
    return sorted(ev, key=lambda e: e[1])


def test_each_radar_scan_gets_its_nearest_lidar_scan_in_order():
    p, pairs = _run(_stream(lidar_offset=0.03))
    # radar at 0.25, 0.5, ... ; LiDAR at 0.03, 0.13, ...: the nearest is 0.23 / 0.53 / 0.73 / ...
    assert _stamps(pairs)[:4] == [(0.25, 0.23), (0.5, 0.53), (0.75, 0.73), (1.0, 1.03)]
    assert all(abs(x.dt) <= 0.05 for x in pairs)
    radar = [x.radar_stamp for x in pairs]
    assert radar == sorted(radar) and len(set(radar)) == len(radar)
    lidar = [x.lidar_stamp for x in pairs]
    assert lidar == sorted(lidar) and len(set(lidar)) == len(lidar)  # each scan used once
    assert p.counts["pairs"] == len(pairs) and p.counts["unmatched_lidar"] >= 10


def test_the_t_max_boundary_is_inclusive():
    _, pairs = _run([("radar", 1.0), ("lidar", 1.05), ("radar", 1.25), ("lidar", 1.3)], t_max=0.05)
    assert _stamps(pairs) == [(1.0, 1.05)]
    p, pairs = _run([("radar", 1.0), ("lidar", 1.0501), ("radar", 1.25), ("lidar", 1.4)], t_max=0.05)
    assert pairs == [] and p.counts["unmatched_radar"] >= 1


def test_a_scan_whose_partner_prefers_another_is_dropped():
    # l1 (0.98) is nearest to r (1.0), but r's successor-free partner choice: l2 (1.01) is nearer
    # still, so l1 goes unmatched and r pairs with l2
    p, pairs = _run([("lidar", 0.98), ("radar", 1.0), ("lidar", 1.01), ("radar", 1.25), ("lidar", 1.3)])
    assert _stamps(pairs)[0] == (1.0, 1.01) and p.counts["unmatched_lidar"] >= 1
    # and the other way round: a radar scan whose LiDAR partner prefers the next radar scan
    p, pairs = _run([("radar", 1.0), ("radar", 1.03), ("lidar", 1.04), ("radar", 1.25), ("lidar", 1.3)],
                    t_max=0.05)
    assert _stamps(pairs)[0] == (1.03, 1.04) and p.counts["unmatched_radar"] >= 1


def test_waits_for_a_possibly_nearer_scan():
    p = ApproximateTimePairer(t_max=0.05, reorder_window=0.0)
    assert p.add("radar", 1.0, "r") == []
    assert p.add("lidar", 1.04, "l1") == []  # a later LiDAR scan might be nearer to... nothing nearer: but a
    # later radar scan could be nearer to l1, so the pair waits until the next radar scan
    pairs = p.add("radar", 1.25, "r2")
    assert _stamps(pairs) == [(1.0, 1.04)]
    # and at the end of a stream, flush takes what waiting could no longer change
    p.add("lidar", 1.27, "l2")
    assert _stamps(p.flush()) == [(1.25, 1.27)]


def test_out_of_order_arrival_within_the_queue_still_pairs_right():
    ev = _stream(lidar_offset=0.01)
    # swap neighbouring LiDAR scans as a loaded executor might deliver them
    lidar = [i for i, e in enumerate(ev) if e[0] == "lidar"]
    for a, b in zip(lidar[2::4], lidar[3::4]):
        ev[a], ev[b] = ev[b], ev[a]
    _, in_order = _run(_stream(lidar_offset=0.01))
    p, shuffled = _run(ev, reorder_window=0.2)
    assert _stamps(shuffled + p.flush()) == _stamps(in_order + _run(_stream(lidar_offset=0.01))[0].flush())
    assert p.counts["late"] == 0
    # arrival as the sensors deliver it: a LiDAR turn stamped at its start comes 0.1 s later
    arrivals = sorted(_stream(lidar_offset=0.01), key=lambda e: e[1] + (0.106 if e[0] == "lidar" else 0.008))
    p, delivered = _run(arrivals, reorder_window=0.2)
    assert _stamps(delivered + p.flush())[:6] == _stamps(in_order)[:6]
    # without the reorder window the same arrivals lose pairs
    p0, lost = _run(arrivals, reorder_window=0.0)
    assert len(lost + p0.flush()) < len(in_order)


def test_a_scan_later_than_a_decision_is_dropped_as_late():
    p, pairs = _run([("radar", 1.0), ("lidar", 1.01), ("radar", 1.25), ("lidar", 1.26), ("radar", 1.5)])
    assert _stamps(pairs) == [(1.0, 1.01), (1.25, 1.26)]
    assert p.add("lidar", 0.99, "late") == [] and p.counts["late"] == 1
    p, _ = _run([("radar", 1.0), ("lidar", 1.5)], reorder_window=0.2)
    assert p.add("lidar", 1.2, "late") == [] and p.counts["late"] == 1  # beyond the 0.2 s window
    assert p.add("lidar", 1.35, "in time") == [] and p.counts["late"] == 1


def test_duplicates_are_counted_and_ignored():
    p, pairs = _run([("radar", 1.0), ("radar", 1.0), ("lidar", 1.01), ("lidar", 1.01), ("radar", 1.25)])
    assert _stamps(pairs) == [(1.0, 1.01)] and p.counts["duplicates"] == 2
    assert p.add("lidar", 1.01, "again") == [] and p.counts["duplicates"] == 3  # already paired


def test_a_stamp_jump_backwards_resets_cleanly():
    p, pairs = _run(_stream(t_end=3.0))
    n = len(pairs)
    queued = {s: len(q) for s, q in p.queues.items()}
    assert sum(queued.values()) > 0
    # the bag loops: stamps start again at 0
    more = []
    loop = _stream(t_end=1.0)
    for sensor, stamp in loop:
        more += p.add(sensor, stamp, None)
    # the loop is recognised at its third stamp (two stragglers would only be late); what the
    # queues held is discarded and counted
    assert p.counts["resets"] == 1 and p.counts["late"] == 2
    assert p.counts["discarded"] == sum(queued.values())
    assert _stamps(more) == _stamps(_run(loop[2:])[1])
    assert p.counts["pairs"] == n + len(more)
    assert p.add("radar", 0.0, None) == [] and p.counts["resets"] == 1  # one late straggler: no reset


def test_queue_overflow_drops_the_oldest():
    p, pairs = _run([("lidar", 0.1 * k) for k in range(20)], queue_size=5)
    assert pairs == [] and len(p.queues["lidar"]) == 5 and p.counts["overflow"] == 15
    assert p.queues["lidar"][0].stamp == pytest.approx(1.5)


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="t_max"):
        ApproximateTimePairer(t_max=-1)
    with pytest.raises(ValueError, match="sensor"):
        ApproximateTimePairer().add("camera", 1.0, None)


def test_motion_compensation_brings_a_pair_50_ms_apart_within_2_cm():
    from radar_lidar_calib.datasets.drive import DriveProfile, make_drive
    from radar_lidar_calib.datasets.simulator import SimConfig, Simulation
    from radar_lidar_calib.datasets.world import make_world
    from radar_lidar_calib.deskew import deskew_lidar
    from radar_lidar_calib.trajectory import TrajectoryEstimator
    from radar_lidar_calib.transforms import apply

    world = make_world("street_canyon", 2)
    drive = make_drive(world.route, 4.0, DriveProfile(cruise_speed=10.0, start_speed=10.0, stops_per_minute=0), seed=2)
    sim = Simulation(SimConfig(duration=3.0, seed=2), world=world, drive=drive)
    est = TrajectoryEstimator(sim.rig.T_base("imu"))
    for _, sensor, k in sim.events():
        if sensor == "imu":
            est.add_imu(sim.imu_sample(k))
        elif sensor == "odom":
            est.add_odometry(sim.odometry_sample(k))
    # a radar sweep stamped 1.25 s (its end) and the LiDAR turn stamped 1.3 s: 50 ms apart, at 10 m/s
    t_c = sim.start + sim.radar_stamp(4)  # the common time: the radar stamp
    scan = sim.lidar_scan(13)
    assert abs(scan.stamp - t_c - 0.05) < 1e-6 and abs(sim.drive.speed(1.3) - 10.0) < 0.3
    window = est.window(t_c, float(scan.times.max()))
    comp = deskew_lidar(scan, window, sim.rig.T_base("lidar"), t_ref=t_c)
    # every measurement where it truly is: put in the world with the true pose of its own column time
    ok = np.isfinite(scan.xyz[:, 0])
    T_lidar = sim.rig.T_base("lidar")
    truth = apply(sim.drive.pose(scan.times[ok] - sim.start) @ T_lidar, scan.xyz[ok])
    T_c = sim.drive.pose(t_c - sim.start) @ T_lidar
    err = np.linalg.norm(apply(T_c, comp.xyz) - truth, axis=1)
    # compensated to the LiDAR's own start only (a deskewed scan taken for the radar's time): 0.5 m
    own = deskew_lidar(scan, window, T_lidar)
    err_own = np.linalg.norm(apply(T_c, own.xyz) - truth, axis=1)
    assert np.percentile(err, 95) < 0.02 and np.median(err_own) > 0.4, (np.percentile(err, 95), np.median(err_own))
    # the radar sweep of the pair, compensated to the same time, sits where its samples truly are
    from radar_lidar_calib.deskew import deskewed_radar_points
    from radar_lidar_calib.radar import radar_points

    radar = sim.radar_scan(4)
    T_radar = sim.rig.T_base("radar")
    w = est.window(float(radar.times.min()), float(radar.times.max()))
    pts = deskewed_radar_points(radar, w, T_radar, t_ref=t_c)
    raw = radar_points(radar)
    T_az = sim.drive.pose(radar.times - sim.start) @ T_radar
    az = np.searchsorted(radar.times, raw.times)
    truth = np.einsum("nij,nj->ni", T_az[az, :2, :2], raw.xy) + T_az[az, :2, 3]
    placed = apply(sim.drive.pose(t_c - sim.start) @ T_radar, np.column_stack([pts.xy, np.zeros(len(pts.xy))]))
    assert np.median(np.linalg.norm(placed[:, :2] - truth, axis=1)) < 0.02


def test_a_late_radar_is_paired_at_its_data_time_once_its_lateness_is_compensated():
    from radar_lidar_calib.bev import BevGrid
    from radar_lidar_calib.config import defaults
    from radar_lidar_calib.datasets.simulator import SimConfig, Simulation
    from radar_lidar_calib.datasets.sources import feed, simulation_samples
    from radar_lidar_calib.frontend import MotionFrontEnd
    from radar_lidar_calib.register import phase_register
    from radar_lidar_calib.transforms import planar

    spec = "sim:street_canyon:2:3:forward:speed=10:stops=0"
    on_time = Simulation(SimConfig.from_spec(spec))
    late = Simulation(SimConfig.from_spec(spec + ":radar_latency=0.08"))  # the same drive, radar stamps 80 ms late
    params = {**defaults(), **on_time.parameters()}
    truth = tuple(planar(on_time.rig.T_lidar_radar))

    def pairs(sim, time_offset):
        return {round(p.stamp - time_offset, 3): p for p in feed(
            MotionFrontEnd({**params, "calibration.time_offset": time_offset}, truth), simulation_samples(sim))}

    reference, compensated, naive = pairs(on_time, 0.0), pairs(late, 0.08), pairs(late, 0.0)
    grid = BevGrid.from_params(params)
    common = sorted(set(reference) & set(compensated))
    assert len(common) >= 8 and all(compensated[t].time_offset == 0.08 for t in common)

    def shift(a, b):  # m: how far apart two BEVs of one sensor are (phase correlation, yaw held)
        r = phase_register(a, b, grid, yaw_window=np.radians(1.0), yaw_step=np.radians(0.5))
        return float(np.hypot(r.x, r.y))

    for t in common:
        # compensated: both scans drawn where the sensors were when the radar's data was taken
        assert shift(compensated[t].lidar_bev, reference[t].lidar_bev) < 0.15, t
        assert shift(compensated[t].radar_bev, reference[t].radar_bev) < 0.15, t
    # not compensated: the LiDAR is drawn 80 ms (0.8 m at 10 m/s) further along the road
    late_by = [shift(naive[round(t + 0.08, 3)].lidar_bev, reference[t].lidar_bev)
               for t in common if round(t + 0.08, 3) in naive]
    assert len(late_by) >= 8 and np.median(late_by) > 0.6, late_by


def test_the_node_front_end_moves_the_lidar_image_to_a_late_radars_data_time():
    """BevFrontEnd (the nodes' path): a radar stamped 80 ms late beside a LiDAR scan taken at the
    radar data's true time, driving 10 m/s straight on. With the lateness compensated the LiDAR BEV
    stays where it is; uncompensated it is moved 0.8 m (to the radar's stamp); compensated the wrong
    way, 1.6 m."""
    from radar_lidar_calib.bev import BevGrid
    from radar_lidar_calib.config import defaults
    from radar_lidar_calib.frontend import BevFrontEnd

    params = {**defaults(), "lidar.mount": [0.0] * 6, "pairing.t_max": 0.1}
    grid = BevGrid.from_params(params)
    lidar = np.zeros((grid.rows, grid.cols), np.float32)
    r0, c0 = grid.rows // 2, grid.cols // 2
    lidar[r0 - 40:r0 - 30, c0 + 20:c0 + 26] = 1.0  # two blocks off the centre
    lidar[r0 + 25:r0 + 33, c0 - 45:c0 - 35] = 1.0

    def moved(time_offset):  # m: how far the paired LiDAR image's mass moved
        front = BevFrontEnd({**params, "calibration.time_offset": time_offset})
        poses = [(t, np.array([[1, 0, 0, 10.0 * t], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]))
                 for t in np.arange(9.0, 11.0, 0.01)]
        pairs = front.add_poses(poses) + front.add_lidar_bev(10.0, lidar)
        pairs += front.add_radar_bev(10.08, np.zeros_like(lidar), True) + front.flush()
        assert len(pairs) == 1 and pairs[0].mode != "none" and pairs[0].time_offset == time_offset
        img = pairs[0].lidar_bev
        rows, cols = np.indices(img.shape)
        before = np.array([(rows * lidar).sum(), (cols * lidar).sum()]) / lidar.sum()
        after = np.array([(rows * img).sum(), (cols * img).sum()]) / img.sum()
        return float(np.hypot(*(after - before))) * grid.resolution

    assert moved(0.08) < 0.02
    assert moved(0.0) == pytest.approx(0.8, abs=0.03)
    assert moved(-0.08) == pytest.approx(1.6, abs=0.05)
