"""Bad input and faults: one clear message naming the topic, field and value, a counter in
/diagnostics, no crash, and the estimate unchanged (issue 8)."""
import errno
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy", reason="the ROS 2 wheels are the [ros] extra (make venv installs them)")

from radar_lidar_calib.config import defaults, file_params  # noqa: E402
from radar_lidar_calib.datasets.sources import MessageDecoder  # noqa: E402
from radar_lidar_calib.errors import BadInput, DecodeError  # noqa: E402
from radar_lidar_calib.imu import imu_message, ImuSample  # noqa: E402
from radar_lidar_calib.lidar import LidarScan, pointcloud2_message  # noqa: E402
from radar_lidar_calib.messages import image_message, message_types  # noqa: E402
from radar_lidar_calib.odometry import odometry_message, OdometrySample  # noqa: E402
from radar_lidar_calib.pipeline import Calibrator  # noqa: E402
from radar_lidar_calib.state_file import read_state, write_state  # noqa: E402
from radar_lidar_calib.statistics import Measurement  # noqa: E402

T = message_types("rclpy")
STAMP = 1_600_000_000.0


def _state_file(path):
    cal = Calibrator(defaults())
    rng = np.random.default_rng(1)
    for k in range(25):
        cal.stats.add(Measurement(float(k), 0.2 + 0.02 * rng.normal(), 0.02 + 0.02 * rng.normal(), -3.12, 0.3))
    return write_state(path, cal.result(), cal.state())


@pytest.fixture
def node(tmp_path):
    from radar_lidar_calib.nodes.calibration_node import CalibrationNode

    state = _state_file(tmp_path / "state.yaml")
    rclpy.init(args=["test", "--ros-args", "-p", f"node.state_file:={state}", "-p", "node.state_period:=3600.0",
                     "-p", "node.input:=scans"])
    n = CalibrationNode()
    lines = []
    n.bad.say = lines.append
    n.lines = lines
    yield n
    n.close()
    n.destroy_node()
    rclpy.try_shutdown()


def _cloud(n=100, **kw):
    rng = np.random.default_rng(0)
    xyz = rng.uniform(-20, 20, (n, 3))
    xyz[:, 2] = rng.uniform(-1, 2, n)
    return pointcloud2_message(LidarScan(xyz, np.ones(n, np.float32), STAMP + np.linspace(0, 0.1, n), STAMP, "lidar"),
                               T, **kw)


def _radar(shape=(3360, 400), value=30):
    img = np.zeros(shape, np.uint8)
    img[100:200, :] = value
    return image_message(img, STAMP + 0.25, "radar", T)


def _with(msg, **changes):
    for k, v in changes.items():
        setattr(msg, k, v)
    return msg


def _nan_cloud():
    m = _cloud(10)
    data = np.frombuffer(bytes(m.data), np.uint8).copy()
    f = data.view(np.float32).reshape(10, -1)
    f[:, :3] = np.nan
    m.data = f.view(np.uint8).tobytes()
    return m


def _missing_z():
    m = _cloud(10)
    m.fields = [f for f in m.fields if f.name != "z"]
    return m


def _bad_datatype():
    m = _cloud(10)
    m.fields[0].datatype = 42
    return m


def _imu(gyro=(0.0, 0.0, 0.1), accel=(0.0, 0.0, 9.8), stamp=STAMP):
    return imu_message(ImuSample(stamp, np.array(gyro, float), np.array(accel, float)), T)


def _odom(x=0.0, stamp=STAMP):
    pose = np.eye(4)
    pose[0, 3] = x
    return odometry_message(OdometrySample(stamp, pose), T)


CASES = [  # sensor, messages (the last one is the bad one), topic, field, value in the message
    ("lidar", [lambda: _with(_cloud(0), width=0, row_step=0, data=b"")], "/lidar/points", "points", "0 points"),
    ("lidar", [_nan_cloud], "/lidar/points", "points", "none finite"),
    ("lidar", [_missing_z], "/lidar/points", "fields", "missing z"),
    ("lidar", [lambda: _with(_cloud(10), row_step=10)], "/lidar/points", "row_step", "row_step = 10"),
    ("lidar", [lambda: _with(_cloud(10), data=bytes(50))], "/lidar/points", "data", "50 bytes"),
    ("lidar", [_bad_datatype], "/lidar/points", "fields[x].datatype", "= 42"),
    ("radar", [lambda: _with(_radar(), encoding="rgb8")], "/radar/polar", "encoding", "rgb8"),
    ("radar", [_radar, lambda: _radar((3360, 200))], "/radar/polar", "azimuths x bins", "200 x 3360"),
    ("radar", [lambda: _with(_radar(), step=100)], "/radar/polar", "step", "step = 100"),
    ("radar", [lambda: _radar(value=0)], "/radar/polar", "data", "all zeros"),
    ("imu", [lambda: _imu(gyro=(np.nan, 0, 0))], "/imu/data", "angular_velocity", "nan"),
    ("imu", [lambda: _imu(gyro=(0, 0, 57.3))], "/imu/data", "angular_velocity", "degrees where radians"),
    ("imu", [lambda: _imu(accel=(0, 0, np.inf))], "/imu/data", "linear_acceleration", "inf"),
    ("odom", [_odom, lambda: _odom(x=100.0, stamp=STAMP + 0.1)], "/odom", "pose.position", "a jump of 100.00 m"),
]


GOOD = {"lidar": lambda: _cloud(100), "radar": _radar, "imu": lambda: _imu(stamp=STAMP + 1.0),
        "odom": lambda: _odom(stamp=STAMP + 0.2)}


@pytest.mark.parametrize("sensor, messages, topic, field, value", CASES,
                         ids=[f"{c[0]}-{c[3]}-{c[4][:12]}" for c in CASES])
def test_bad_input_is_one_message_a_counter_and_no_change(node, sensor, messages, topic, field, value):
    before = node.cal.result()
    taken = node.counts["messages"]
    for make in messages:
        node.callbacks[sensor](make())
    assert node.counts["messages"] == taken + len(messages) - 1  # the bad one never reached the front end
    assert len(node.lines) == 1, node.lines
    line = node.lines[0]
    assert f"{topic}: {field} = " in line and value in line, line
    key = f"{topic} {field}"
    assert node.bad.counts[key] == 1
    assert node.diagnostics_values()[f"bad_input {key}"] == 1
    # the same again: counted, not said again
    node.callbacks[sensor](messages[-1]())
    assert node.bad.counts[key] == 2 and len(node.lines) == 1
    node.callbacks[sensor](GOOD[sensor]())  # and the topic goes on: the next good message is taken
    assert node.counts["messages"] == taken + len(messages) and len(node.lines) == 1, node.lines
    time.sleep(0.2)  # the front-end thread has the good messages: nothing changes either
    after = node.cal.result()
    assert (after["x"], after["y"], after["yaw"], after["pairs_used"]) == \
        (before["x"], before["y"], before["yaw"], before["pairs_used"]) and after["pairs_used"] == 25


def test_big_endian_clouds_decode_like_little_endian_ones():
    decode = MessageDecoder(defaults())
    little = decode("lidar", _cloud(50), "/lidar/points")
    big = decode("lidar", _cloud(50, big_endian=True), "/lidar/points")
    assert np.allclose(big.xyz, little.xyz) and np.allclose(big.times, little.times)


def test_a_trajectory_batch_with_a_bad_pose_is_refused_naming_the_pose():
    """trajectory_node's nav_msgs/Path batches: checked pose by pose as odometry is."""
    from radar_lidar_calib.odometry import path_message

    decode, topic = MessageDecoder(defaults()), "/trajectory/batch"
    stamps = STAMP + 0.01 * np.arange(5)
    T_all = np.repeat(np.eye(4)[None], 5, axis=0)
    T_all[:, 0, 3] = 0.1 * np.arange(5)  # 10 m/s
    good = decode("path", path_message(stamps, T_all, "odom", T), topic)
    assert [o.stamp for o in good] == pytest.approx(list(stamps)) and good[3].T_frame_child[0, 3] == pytest.approx(0.3)
    assert good[0].frame_id == "odom"
    bad = path_message(stamps + 0.05, T_all, "odom", T)
    bad.poses[2].pose.orientation.w = float("nan")
    with pytest.raises(DecodeError, match=r"/trajectory/batch: poses\[2\]\.pose\.orientation"):
        decode("path", bad, topic)
    bad = path_message(stamps + 0.05, T_all, "odom", T)
    bad.poses[1].pose.position.y = float("inf")
    with pytest.raises(DecodeError, match=r"poses\[1\]\.pose\.position = \[0\.\d+, inf"):
        decode("path", bad, topic)
    with pytest.raises(DecodeError, match="poses = 0 poses"):
        decode("path", path_message([], np.zeros((0, 4, 4)), "odom", T), topic)
    jump = T_all.copy()
    jump[:, 0, 3] += 100.0
    with pytest.raises(DecodeError, match=r"poses\[0\]\.pose\.position = a jump of 99\.60 m in 0\.010 s"):
        decode("path", path_message(stamps + 0.05, jump, "odom", T), topic)


def test_radar_metadata_with_impossible_timestamps_is_refused():
    from radar_lidar_calib.config import share_dir
    from radar_lidar_calib.datasets.bag import BagWriter  # noqa: F401  (the decoder is the bag's too)

    params = {**defaults(), **file_params(share_dir() / "config" / "oxford.yaml")}
    decode = MessageDecoder(params)
    img = np.zeros((400, 11 + 3768), np.uint8)
    img[:, 11 + 500] = 80
    t_us = (1_547_131_046_000_000 + np.arange(400) * 625).astype("<i8")
    img[:, :8] = t_us.view(np.uint8).reshape(400, 8)
    enc = (np.arange(400) * 14).astype("<u2")
    img[:, 8:10] = enc.view(np.uint8).reshape(400, 2)
    img[:, 10] = 255
    ok = decode("radar", image_message(img, 0.0, "radar", T), "/radar/polar")
    assert ok.intensity.shape == (400, 3768)
    bad = img.copy()
    bad[200, :8] = np.array([-5], "<i8").view(np.uint8)  # a time going back mid-sweep
    with pytest.raises(DecodeError, match="/radar/polar: metadata timestamp"):
        decode("radar", image_message(bad, 0.0, "radar", T), "/radar/polar")
    bad = img.copy()
    bad[:, 8:10] = np.full(400, 7000, "<u2").view(np.uint8).reshape(400, 2)  # past the 5600 counts
    with pytest.raises(DecodeError, match="/radar/polar: metadata encoder"):
        decode("radar", image_message(bad, 0.0, "radar", T), "/radar/polar")


def test_imu_and_odometry_out_of_order_are_dropped_and_counted_a_loop_resets():
    from radar_lidar_calib.trajectory import TrajectoryEstimator

    est = TrajectoryEstimator()
    for k in range(50):
        est.add_imu(ImuSample(STAMP + 0.01 * k, np.zeros(3), np.array([0, 0, 9.8])))
    est.add_imu(ImuSample(STAMP + 0.2, np.zeros(3), np.array([0, 0, 9.8])))  # back in time: a straggler
    assert est.dropped["duplicate"] + est.dropped["stale"] == 1 and est.resets == 0
    for k in range(3):  # a bag loop: a run of stamps far back restarts cleanly
        est.add_imu(ImuSample(STAMP - 100 + 0.01 * k, np.zeros(3), np.array([0, 0, 9.8])))
    assert est.resets == 1 and est.imu.newest == pytest.approx(STAMP - 100 + 0.02)
    decode = MessageDecoder(defaults())
    decode("odom", _odom(0.0, STAMP), "/odom")
    decode("odom", _odom(1.0, STAMP + 0.1), "/odom")
    with pytest.raises(DecodeError, match=r"/odom: header.stamp = .*\(a straggler\)"):  # one wild message: refused
        decode("odom", _odom(9000.0, STAMP - 50), "/odom")
    assert decode("odom", _odom(1.5, STAMP + 0.2), "/odom").stamp == STAMP + 0.2  # and it locked nothing out
    for k in range(2):  # a loop: far back, three in a row, is a new start, not a jump
        with pytest.raises(DecodeError):
            decode("odom", _odom(500.0 + k, STAMP - 50 + 0.1 * k), "/odom")
    assert decode("odom", _odom(502.0, STAMP - 49.8), "/odom").T_frame_child[0, 3] == 502.0
    assert decode("odom", _odom(502.5, STAMP - 49.7), "/odom").T_frame_child[0, 3] == 502.5


def test_a_full_disk_keeps_the_old_state_file_and_the_estimate(node, monkeypatch):
    path = node.state_path
    old = open(path).read()
    before = node.cal.result()

    def full(*_):
        raise OSError(errno.ENOSPC, "No space left on device")

    import os as _os

    monkeypatch.setattr(_os, "fsync", full)  # the real writer: its data never reaches the disk
    node.save_state()
    monkeypatch.undo()
    assert open(path).read() == old and len(read_state(path)["measurements"])
    from pathlib import Path as _P

    assert not list(_P(path).parent.glob(f".{_P(path).name}.*"))  # no temporary file left behind
    assert any("No space left on device" in line and path in line for line in node.lines), node.lines
    assert node.cal.result()["x"] == before["x"]


def test_a_missing_corrupt_or_other_grid_model_stops_the_node_at_start(tmp_path):
    from pathlib import Path
    import subprocess
    import sys

    exe = Path(sys.executable).parent / "calibration_node"
    (tmp_path / "corrupt.pt").write_bytes(b"not a model")
    for model, say in ((tmp_path / "missing.pt", "missing.pt"), (tmp_path / "corrupt.pt", "corrupt.pt")):
        out = subprocess.run([str(exe), "--ros-args", "-p", "calibration.translator:=cyclegan",
                              "-p", f"calibration.model:={model}"], capture_output=True, text=True, timeout=120)
        assert out.returncode == 2 and say in out.stderr and "Traceback" not in out.stderr, out.stderr
    out = subprocess.run([str(exe), "--ros-args", "-p", "calibration.translator:=cyclegan", "-p", "bev.size:=256"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "grid" in out.stderr and "Traceback" not in out.stderr, out.stderr


def test_calibrate_skips_bad_messages_and_names_a_truncated_bag(tmp_path, capsys):
    from radar_lidar_calib.cli import main
    from radar_lidar_calib.datasets.bag import BagWriter
    from radar_lidar_calib.datasets.sources import bag_samples

    rb = message_types("rosbags")
    with BagWriter(tmp_path / "bag") as w:
        for k in range(5):
            w.write("/imu/data", "sensor_msgs/msg/Imu", int((STAMP + 0.01 * k) * 1e9),
                    imu_message(ImuSample(STAMP + 0.01 * k, np.array([0, 0, 90.0 if k == 2 else 0.1]),
                                          np.array([0, 0, 9.8])), rb))
        img = np.zeros((3360, 400), np.uint8)
        w.write("/radar/polar", "sensor_msgs/msg/Image", int(STAMP * 1e9), image_message(img, STAMP, "radar", rb))
        w.write("/lidar/points", "sensor_msgs/msg/PointCloud2", int(STAMP * 1e9),
                pointcloud2_message(LidarScan(np.zeros((0, 3)), np.zeros(0, np.float32), np.zeros(0), STAMP), rb))
    bad = BadInput(lambda text: None)
    samples = list(bag_samples(tmp_path / "bag", defaults(), bad=bad))
    assert [s for s, _ in samples] == ["imu"] * 4  # the 90 rad/s one, the empty radar and cloud are skipped
    assert bad.counts == {"/imu/data angular_velocity": 1, "/radar/polar data": 1, "/lidar/points points": 1}
    assert main(["calibrate", str(tmp_path / "bag"), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "/imu/data: angular_velocity = [0.0, 0.0, 90.0] rad/s" in err and "/radar/polar: data = all zeros" in err
    # a truncated bag: one line naming the file
    mcap = next((tmp_path / "bag").glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    assert main(["calibrate", str(tmp_path / "bag"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert str(tmp_path / "bag") in err and "Traceback" not in err


class _Log:
    def __init__(self):
        self.lines = []

    def __getattr__(self, level):
        return lambda text, **kw: self.lines.append((level, text))


@pytest.mark.serial  # wall-clock staleness
def test_imu_stopping_mid_run_falls_back_says_so_and_a_silent_sensor_shows(tmp_path):
    from radar_lidar_calib.datasets.simulator import SimConfig, Simulation
    from radar_lidar_calib.datasets.sources import simulation_samples
    from radar_lidar_calib.nodes.calibration_node import CalibrationNode
    from radar_lidar_calib.radar import polar_image, RadarLayout

    sim = Simulation(SimConfig(scene="street_canyon", duration=4.0, seed=7))
    params = {**defaults(), **sim.parameters()}
    layout = RadarLayout.from_params(params)
    args = ["test", "--ros-args", "-p", "node.input:=scans", "-p", "node.max_pending_pairs:=100",
            "-p", "calibration.initial_guess:=[0.2, 0.0, -3.12]"]
    for k in ("radar.layout", "radar.azimuth_direction", "lidar.mount", "imu.mount"):
        args += ["-p", f"{k}:={params[k]}"]
    rclpy.init(args=args)
    node = CalibrationNode()
    node.log = _Log()
    sent = []
    try:
        stop = sim.config.start_ns * 1e-9 + 2.0
        for sensor, s in simulation_samples(sim, pairable_only=0.05):
            if sensor == "imu" and s.stamp > stop:
                continue  # the IMU stops after 2 s
            msg = {"radar": lambda: image_message(polar_image(s, layout), s.stamp, "radar", T),
                   "lidar": lambda: pointcloud2_message(s, T),
                   "imu": lambda: imu_message(s, T),
                   "odom": lambda: odometry_message(s, T)}[sensor]()
            node.callbacks[sensor](msg)
            sent.append(sensor)
        end = time.monotonic() + 120
        last = -1
        while time.monotonic() < end:  # until the worker is done with every pair
            time.sleep(1.0)
            if node.reg.counts["pairs_processed"] == last and not node.reg.pending and node.front.inbox.empty():
                break
            last = node.reg.counts["pairs_processed"]
        modes = node.cal.modes
        assert modes.get("imu+odometry", 0) >= 3 and modes.get("odometry", 0) >= 2, modes
        warnings = [t for level, t in node.log.lines if level == "warning"]
        assert any("deskew: imu+odometry -> odometry" in t for t in warnings), node.log.lines
        assert node.cal.result()["pairs_used"] >= 5
        # the IMU has been silent for over 2 s: /diagnostics says so
        time.sleep(2.1 - min(2.1, time.monotonic() - node.inputs.arrived["/imu/data"]))
        published = []
        node.pub_diag.publish = published.append
        node.publish_diagnostics()
        status = published[-1].status[0]
        stale = status.message.split("no message for over 2 s on ")[-1].split("; ")[0].split(", ")
        assert "/imu/data" in stale and status.level == bytes([1]), status.message
    finally:
        node.close()
        node.destroy_node()
        rclpy.try_shutdown()


def test_clock_jumps_under_sim_time_change_nothing_but_the_diagnostics_stamp(tmp_path):
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    from radar_lidar_calib.nodes.calibration_node import CalibrationNode

    state = _state_file(tmp_path / "state.yaml")
    rclpy.init(args=["test", "--ros-args", "-p", "use_sim_time:=true", "-p", "node.input:=scans",
                     "-p", f"node.state_file:={state}"])
    node = CalibrationNode()
    try:
        before = node.cal.result()
        pub = node.create_publisher(Clock, "/clock", 10)
        published = []
        node.pub_diag.publish = published.append
        seen = []
        for sec in (1000, 500, 2000, 10):  # forwards, back, forwards, far back
            pub.publish(Clock(clock=Time(sec=sec)))
            end = time.monotonic() + 5
            while time.monotonic() < end and node.get_clock().now().seconds_nanoseconds()[0] != sec:
                rclpy.spin_once(node, timeout_sec=0.1)
            node.publish_diagnostics()
            seen.append(published[-1].header.stamp.sec)
        assert seen == [1000, 500, 2000, 10]
        after = node.cal.result()
        assert (after["x"], after["pairs_used"]) == (before["x"], before["pairs_used"])
        node.callbacks["imu"](_imu(stamp=STAMP))  # and the node still takes data
        assert node.counts["messages"] == 1
    finally:
        node.close()
        node.destroy_node()
        rclpy.try_shutdown()


def test_a_parameter_file_with_an_unknown_name_or_a_wrong_type_stops_the_node(tmp_path):
    from pathlib import Path
    import subprocess
    import sys

    exe = Path(sys.executable).parent / "calibration_node"
    for text, say in (("/**:\n  ros__parameters:\n    bev:\n      sise: 200\n", "'bev.sise' (did you mean 'bev.size'?)"),
                      ("radar_lidar_calibration:\n  ros__parameters:\n    pairing:\n      t_max: fast\n",
                       "'pairing.t_max' = 'fast'"),
                      ("other_node:\n  ros__parameters:\n    speed: 3\n/**:\n  ros__parameters:\n    node:\n"
                       "      state_period: 0.1\n", "node.state_period")):
        f = tmp_path / "p.yaml"
        f.write_text(text)
        out = subprocess.run([str(exe), "--ros-args", "--params-file", str(f)], capture_output=True, text=True,
                             timeout=120)
        assert out.returncode == 2 and say in out.stderr and "Traceback" not in out.stderr, out.stderr


@pytest.mark.parametrize("error", ["BrokenProcessPool", "RuntimeError"])
def test_a_registration_worker_that_cannot_start_is_not_made_again_for_every_pair(node, error):
    """A worker that dies at once (e.g. a broken install), or a pool whose submit itself fails
    (RuntimeError: a process started before the parent finished bootstrapping; such a submit keeps
    its work item, the pair's images, in the pool), costs pairs, counted: the pool is dropped and
    the node backs off before making another, not one per pair, and the estimate stays."""
    from concurrent.futures.process import BrokenProcessPool
    from types import SimpleNamespace

    class Broken:
        def submit(self, *args, **kwargs):
            if error == "RuntimeError":
                raise RuntimeError("An attempt has been made to start a new process before the current process "
                                   "has finished its bootstrapping phase.")
            raise BrokenProcessPool("A child process terminated abruptly")

    made = []

    reg = node.reg

    def pool():
        if reg.pool is None:
            reg.pool, reg.pool_started = Broken(), time.monotonic()
            made.append(time.monotonic())
        return reg.pool

    reg._stop_pool()  # the real worker goes; from now on every one made dies at once
    reg._pool, reg._stop_pool = pool, lambda failed=None: setattr(reg, "pool", None)
    before = node.cal.result()
    image = np.zeros(node.grid.shape, np.float32)
    t0 = time.monotonic()
    for k in range(30):  # 3 s of pairs at 10 Hz
        reg.put(SimpleNamespace(radar_bev=image, lidar_bev=image, stamp=STAMP + k, mode="imu+odometry",
                                lidar_twist=np.array([-10.0, 0.0, 0.0]), time_offset=0.0, radar_lag=0.0))
        time.sleep(0.1)
    assert 2 <= len(made) <= 4, [round(t - t0, 2) for t in made]  # 1 s, then 2 s between tries
    assert node.bad.counts[f"registration {error}"] >= 2 and all(w.is_alive() for w in reg.threads)
    assert node.cal.result()["pairs_used"] == before["pairs_used"] == 25


def _published_status(node, publish):
    got = []
    node.pub_diag.publish = got.append
    publish()
    (status,) = got[-1].status
    return status.level[0], status.message


def test_a_node_that_dropped_bad_input_in_the_last_10_s_warns_on_diagnostics_then_returns_to_ok(node):
    """radar_bev_node (and every node through the same status) is WARN while bad input came within
    10 s, naming the topic, field and value, and OK again 10 s after the last; the calibration node
    puts the same line in its own status."""
    from radar_lidar_calib.nodes.radar_bev_node import RadarBevNode

    bev = RadarBevNode()
    try:
        now = [1000.0]
        for n in (bev, node):
            n.bad.clock, n.bad.say = (lambda: now[0]), (lambda text: None)
        assert _published_status(bev, bev.publish_diagnostics) == (0, "ok")
        bev.on_scan(_with(_radar(), encoding="rgb8"))
        node.callbacks["radar"](_with(_radar(), encoding="rgb8"))
        now[0] += 3.0
        level, text = _published_status(bev, bev.publish_diagnostics)
        assert level == 1 and "bad input dropped in the last 10 s" in text and "/radar/polar: encoding = rgb8" in text
        assert "(1 so far)" in text, text
        assert "/radar/polar: encoding = rgb8" in _published_status(node, node.publish_diagnostics)[1]
        now[0] += 6.9  # 9.9 s after it: still
        assert _published_status(bev, bev.publish_diagnostics)[0] == 1
        now[0] += 0.2  # 10.1 s after it: OK again, the counter kept
        assert _published_status(bev, bev.publish_diagnostics) == (0, "ok")
        assert "bad input" not in _published_status(node, node.publish_diagnostics)[1]
        assert bev.bad.counts["/radar/polar encoding"] == 1
    finally:
        bev.destroy_node()


def test_every_nodes_level_follows_one_rule_for_a_stopped_topic_and_no_ego_motion(node):
    """docs/nodes.md's rule on the nodes themselves: a topic a node takes that stopped for 3 s is WARN,
    named; one that never came (a rig without it) is not; no ego-motion at all is ERROR (trajectory_node
    without IMU or odometry source; the calibration node whose pairs have no trajectory). Bad input:
    test_a_node_that_dropped_bad_input_in_the_last_10_s_warns_on_diagnostics_then_returns_to_ok."""
    from rclpy.parameter import Parameter

    from radar_lidar_calib.nodes.radar_bev_node import RadarBevNode
    from radar_lidar_calib.nodes.trajectory_node import TrajectoryNode

    bev = RadarBevNode()
    none = TrajectoryNode(parameter_overrides=[Parameter("odometry.source", value="none")])
    try:
        assert _published_status(bev, bev.publish_diagnostics) == (0, "ok")  # nothing came yet: not stale
        bev.on_scan(_radar())
        assert _published_status(bev, bev.publish_diagnostics) == (0, "ok")
        bev.inputs.arrived["/radar/polar"] -= 3.0  # its radar stopped 3 s ago
        assert _published_status(bev, bev.publish_diagnostics) == (1, "no message for over 2 s on /radar/polar")
        none.started -= 3.0  # 3 s without an IMU message, and no odometry source
        level, text = _published_status(none, none.publish_diagnostics)
        assert level == 2 and text.startswith("no ego-motion"), text
        none.on_imu(_imu(stamp=STAMP))  # an IMU: the gyro deskews, and the trajectory node has motion
        assert _published_status(none, none.publish_diagnostics)[0] == 0
        assert _published_status(node, node.publish_diagnostics)[0] == 1  # calibrating
        node.cal.modes.update(none=6)  # six pairs without a trajectory
        level, text = _published_status(node, node.publish_diagnostics)
        assert level == 2 and "no ego-motion: none of 6 pairs had a trajectory" in text, text
    finally:
        bev.destroy_node()
        none.destroy_node()


def test_a_backlog_of_scans_is_drawn_in_slices_that_hand_the_executor_back():
    """A BEV node's backlog (scans that waited for the trajectory) is drawn FLUSH_BUDGET s at a
    time, at least one scan a call, oldest first, so the executor takes the scans that arrive
    meanwhile; the next calls draw the rest."""
    from collections import deque
    from types import SimpleNamespace

    from radar_lidar_calib.nodes.bev_base import BevNode, FLUSH_BUDGET
    from radar_lidar_calib.trajectory import Window

    drawn = []

    def bev(scan, window):
        time.sleep(0.6 * FLUSH_BUDGET)  # a slow scan: two fit in one budget
        drawn.append(scan.stamp)
        return None, True

    covered = SimpleNamespace(newest=100.0, covers=lambda t0, t1: True, window=lambda t0, t1: Window(None, "none"))
    now = time.monotonic()
    node = SimpleNamespace(pending=deque((now, SimpleNamespace(stamp=float(k)), (k, k + 0.1)) for k in range(7)),
                           poses=covered, deskew=True, bev=bev, counts={"deskewed": 0, "not_deskewed": 0},
                           bad=None, in_topic="/lidar/points", publish_bev=lambda scan, image: None)
    calls = 0
    while node.pending:
        before = len(drawn)
        BevNode.flush(node)
        calls += 1
        assert 1 <= len(drawn) - before <= 2  # at least one scan, and never past the budget by more than one
    assert drawn == [float(k) for k in range(7)] and calls >= 4 and node.counts["deskewed"] == 7
