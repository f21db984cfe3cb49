"""Simulated recordings as users get them: ROS 2 bags, MulRan folders, parameter and ground-truth files."""
import hashlib
from pathlib import Path
import shutil

import numpy as np
import pytest

from radar_lidar_calib.cli import main
from radar_lidar_calib.config import load_params
from radar_lidar_calib.datasets.bag import bag_topics
from radar_lidar_calib.datasets.mulran import mulran_to_bag, read_global_pose, read_mulran
from radar_lidar_calib.datasets.recording import read_ground_truth, write_recording
from radar_lidar_calib.datasets.simulator import SimConfig, Simulation, TOPICS
from radar_lidar_calib.imu import imu_from_msg
from radar_lidar_calib.lidar import scan_from_pointcloud2
from radar_lidar_calib.odometry import odometry_from_msg
from radar_lidar_calib.radar import PRESETS, RadarLayout, scan_from_image_msg
from radar_lidar_calib.transforms import planar


def _digest(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def sim():
    return Simulation(SimConfig(scene="street_canyon", duration=1.0, seed=11))


@pytest.fixture(scope="module")
def mcap_dir(sim, tmp_path_factory):
    out = tmp_path_factory.mktemp("mcap")
    write_recording(sim, out, "mcap", progress=False)
    return out


@pytest.fixture(scope="module")
def mulran_dir(sim, tmp_path_factory):
    out = tmp_path_factory.mktemp("mulran")
    write_recording(sim, out, "mulran", progress=False)
    return out


@pytest.mark.parametrize("fmt", ["mcap", "sqlite3", "mulran"])
def test_same_seed_same_bytes(tmp_path, fmt):
    config = SimConfig(scene="parking_lot", duration=0.5, seed=2)
    for name in ("a", "b"):
        write_recording(Simulation(config), tmp_path / name, fmt, progress=False)
    write_recording(Simulation(SimConfig(scene="parking_lot", duration=0.5, seed=3)), tmp_path / "c", fmt,
                    progress=False)
    a, b, c = (_digest(tmp_path / n) for n in "abc")
    assert a == b and len(a) >= 3
    assert set(a) == set(c) if fmt != "mulran" else True
    assert [k for k in a if a[k] != c.get(k)], "another seed must give other bytes"


def _reader_messages(bag_dir):
    from rosbags.highlevel import AnyReader

    from radar_lidar_calib.messages import rosbags_typestore

    with AnyReader([bag_dir], default_typestore=rosbags_typestore()) as reader:
        for conn, t, raw in reader.messages():
            yield conn, t, raw, reader.deserialize(raw, conn.msgtype)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_reads_back_with_rosbags_and_rclpy(sim, mcap_dir, tmp_path, storage):
    from rclpy.serialization import deserialize_message

    from radar_lidar_calib.messages import message_types

    get_message = message_types("rclpy").msg

    if storage == "mcap":
        out = mcap_dir
    else:
        out = tmp_path / "sqlite"
        write_recording(sim, out, "sqlite3", progress=False)
    bag = out / "bag"
    topics = bag_topics(bag)
    assert topics == {TOPICS["radar"]: ("sensor_msgs/msg/Image", sim.radar_count),
                      TOPICS["lidar"]: ("sensor_msgs/msg/PointCloud2", sim.lidar_count),
                      TOPICS["imu"]: ("sensor_msgs/msg/Imu", len(sim.imu().times)),
                      TOPICS["odom"]: ("nav_msgs/msg/Odometry", len(sim.odometry().times))}
    params = load_params(out / "params.yaml")
    layout = RadarLayout.from_params(params)
    assert layout == sim.layout
    last = -1
    seen = {"radar": 0, "lidar": 0}
    for conn, t, raw, msg in _reader_messages(bag):
        assert t >= last  # written in arrival order
        last = t
        assert msg.header.stamp.nanosec % 1_000_000 == 0  # exact ns stamps (the sim's clock ticks in ms)
        native = deserialize_message(raw, get_message(conn.msgtype))
        if conn.topic == TOPICS["radar"]:
            k = seen["radar"]
            want = sim.radar_scan(k)
            for m in (msg, native):
                got = scan_from_image_msg(m, layout)
                assert np.array_equal(got.intensity, want.intensity)
                assert np.allclose(got.times, want.times, atol=1e-6) and abs(got.stamp - want.stamp) < 1e-9
            assert t > got.times[-1] * 1e9  # a sweep arrives once it is complete
            seen["radar"] += 1
        elif conn.topic == TOPICS["lidar"]:
            k = seen["lidar"]
            want = sim.lidar_scan(k)
            ok = np.isfinite(want.xyz[:, 0])
            for m in (msg, native):
                got = scan_from_pointcloud2(m)
                assert np.allclose(got.xyz, want.xyz[ok], atol=1e-5)
                assert np.allclose(got.times, want.times[ok], atol=2e-9)
                assert m.height == 64 and m.width == 1024 and not m.is_dense
            seen["lidar"] += 1
        elif conn.topic == TOPICS["imu"]:
            a, b = imu_from_msg(msg), imu_from_msg(native)
            assert np.array_equal(a.gyro, b.gyro) and a.orientation is not None and abs(a.accel[2] - 9.8) < 0.5
        else:
            a, b = odometry_from_msg(msg), odometry_from_msg(native)
            assert np.allclose(a.T_frame_child, b.T_frame_child) and a.child_frame_id == "base_link"
    assert seen == {"radar": sim.radar_count, "lidar": sim.lidar_count}


def test_parameter_and_ground_truth_files(sim, mcap_dir):
    params = load_params(mcap_dir / "params.yaml")
    assert params["lidar.mount"] == pytest.approx(list(sim.rig.lidar))
    assert params["imu.mount"] == pytest.approx(list(sim.rig.imu))
    truth = read_ground_truth(mcap_dir / "ground_truth.yaml")
    x, y, yaw = truth.planar
    assert (x, y, yaw) == pytest.approx(tuple(planar(sim.rig.T_lidar_radar)))
    assert abs(x - 0.204) < 2e-3 and abs(np.degrees(yaw) + 178.77) < 0.01  # MulRan's rig
    assert set(truth.mounts) == {"lidar", "radar", "imu"}
    t = sim.start + np.array([0.123, 0.5, 0.987])
    assert np.allclose(truth.pose(t), sim.drive.pose(t - sim.start), atol=1e-4)


def test_mulran_folder_reads_back_and_converts_to_a_bag(sim, mulran_dir, tmp_path):
    root = mulran_dir
    for rel in ("sensor_data/radar/polar", "sensor_data/ouster", "sensor_data/xsens_imu.csv",
                "sensor_data/data_stamp.csv", "global_pose.csv"):
        assert (root / rel).exists(), rel
    pngs = sorted((root / "sensor_data/radar/polar").glob("*.png"))
    bins = sorted((root / "sensor_data/ouster").glob("*.bin"))
    assert len(pngs) == sim.radar_count and len(bins) == sim.lidar_count
    assert all(len(p.stem) == 19 for p in pngs + bins)
    assert bins[0].stat().st_size == 64 * 1024 * 16
    assert len((root / "sensor_data/xsens_imu.csv").read_text().splitlines()[0].split(",")) == 17
    stamps, T = read_global_pose(root)
    assert len(stamps) > sim.lidar_count and T.shape[1:] == (4, 4)

    records = list(read_mulran(root))
    assert [r.stamp_ns for r in records] == sorted(r.stamp_ns for r in records)
    radar = [r for r in records if r.sensor == "radar"]
    lidar = [r for r in records if r.sensor == "lidar"]
    imu = [r for r in records if r.sensor == "imu"]
    assert len(radar) == sim.radar_count and len(lidar) == sim.lidar_count and len(imu) == len(sim.imu().times)
    want = sim.radar_scan(1)
    assert np.array_equal(radar[1].data.intensity, want.intensity)
    assert np.allclose(radar[1].data.times, want.times, atol=1e-6)  # MulRan: stamp = last azimuth
    want = sim.lidar_scan(2)
    ok = np.isfinite(want.xyz[:, 0])
    got = lidar[2].data
    assert np.allclose(np.sort(got.xyz[:, 0]), np.sort(want.xyz[ok, 0]), atol=1e-4)
    assert np.allclose(np.sort(got.times), np.sort(want.times[ok]), atol=1e-6)  # times from the column
    assert np.allclose(imu[5].data.gyro, sim.imu().gyro[5], atol=1e-6)

    # the real dataset spells it Ouster: both are read
    shutil.copytree(root, tmp_path / "Seq")
    (tmp_path / "Seq/sensor_data/ouster").rename(tmp_path / "Seq/sensor_data/Ouster")
    assert sum(r.sensor == "lidar" for r in read_mulran(tmp_path / "Seq")) == sim.lidar_count

    bag = mulran_to_bag(tmp_path / "Seq", tmp_path / "converted", "mcap", progress=False)
    topics = bag_topics(bag)
    assert topics["/radar/polar"] == ("sensor_msgs/msg/Image", sim.radar_count)
    assert topics["/lidar/points"] == ("sensor_msgs/msg/PointCloud2", sim.lidar_count)
    assert topics["/imu/data"][1] == len(sim.imu().times) and topics["/odom"][1] == len(stamps)
    odom = [m for c, _, _, m in _reader_messages(bag) if c.topic == "/odom"]
    speed = np.linalg.norm([[m.twist.twist.linear.x, m.twist.twist.linear.y] for m in odom], axis=1)
    assert np.allclose(speed[5:-5], sim.drive.speed((stamps[5:-5] - sim.config.start_ns) * 1e-9), atol=0.05)
    params = load_params(tmp_path / "converted/params.yaml")
    layout = RadarLayout.from_params(params)
    assert layout == PRESETS["mulran"]
    for conn, _, _, msg in _reader_messages(bag):
        if conn.topic == "/radar/polar":
            assert np.array_equal(scan_from_image_msg(msg, layout).intensity, radar[0].data.intensity)
            break
    lidar_msgs = [m for c, _, _, m in _reader_messages(bag) if c.topic == "/lidar/points"]
    got = scan_from_pointcloud2(lidar_msgs[2])
    rows = lambda a: a[np.lexsort(a.T[::-1])]  # noqa: E731  (the bag is beam-major, the .bin column-major)
    assert np.array_equal(rows(got.xyz), rows(lidar[2].data.xyz))
    assert np.allclose(np.sort(got.times), np.sort(lidar[2].data.times), atol=2e-9)


def test_simulate_command(tmp_path, capsys):
    out = tmp_path / "drive"
    assert main(["simulate", "--scene", "open_campus", "--duration", "0.5", "--seed", "4", "--out", str(out)]) == 0
    printed = capsys.readouterr()
    assert "ground truth" in printed.out and "T_lidar_radar" in printed.out
    assert "simulate open_campus" in printed.err  # the progress bar
    assert (out / "bag" / "metadata.yaml").is_file() and (out / "params.yaml").is_file()
    assert bag_topics(out / "bag")["/lidar/points"][1] == 5
    # a non-empty folder is refused with one line
    assert main(["simulate", "--duration", "0.5", "--out", str(out), "--quiet"]) == 1
    assert "not empty" in capsys.readouterr().err
    assert main(["simulate", "--duration", "0.25", "--out", str(tmp_path / "m"), "--format", "mulran",
                 "--rig", "sideways", "--quiet", "--mount-change", "0.1,0.05,0,1", "--latency-change", "0.2,0.02",
                 "--mount-drift", "0.15,0.2,0,0,0.5"]) == 0
    truth = read_ground_truth(tmp_path / "m" / "ground_truth.yaml")
    assert truth.doc["rig"] == "sideways"
    assert [(c["kind"], round(c["stamp"] - truth.doc["start_time"], 6)) for c in truth.doc["changes"]] == \
        [("mount", 0.1), ("drift", 0.15), ("latency", 0.2)] and truth.doc["changes"][2]["time_offset"] == 0.02
    assert main(["simulate", "--duration", "0.25", "--out", str(tmp_path / "n"), "--mount-change", "0.1,0.05",
                 "--quiet"]) == 1
    assert "mount_change takes 4 numbers" in capsys.readouterr().err
    assert main(["mulran-to-bag", str(tmp_path / "m"), "--out", str(tmp_path / "mb"), "--format", "sqlite3",
                 "--quiet"]) == 0
    assert bag_topics(tmp_path / "mb" / "bag")["/radar/polar"][1] == 1


def test_a_bag_in_another_radar_layout_decodes_with_its_parameter_file(tmp_path):
    # Boreas-like rows with Navtech metadata (µs azimuth times, stamp mid-sweep), a sideways rig
    sim = Simulation(SimConfig(duration=0.5, seed=8, radar_preset="boreas", rig="large_offset"))
    write_recording(sim, tmp_path, "sqlite3", progress=False)
    layout = RadarLayout.from_params(load_params(tmp_path / "params.yaml"))
    assert layout.layout == "azimuth_rows" and layout.metadata_columns == 11 and layout.stamp == "middle"
    msg = next(m for c, _, _, m in _reader_messages(tmp_path / "bag") if c.topic == TOPICS["radar"])
    got, want = scan_from_image_msg(msg, layout), sim.radar_scan(0)
    assert np.array_equal(got.intensity, want.intensity)
    assert np.allclose(got.times, want.times, atol=1e-6) and np.allclose(got.azimuths, want.azimuths, atol=1e-3)
    with pytest.raises(ValueError, match="mulran radar preset"):
        write_recording(sim, tmp_path / "m", "mulran", progress=False)


def test_a_failed_conversion_leaves_no_bag(mulran_dir, tmp_path):
    from radar_lidar_calib.errors import DecodeError

    shutil.copytree(mulran_dir, tmp_path / "Seq")
    broken = sorted((tmp_path / "Seq/sensor_data/ouster").glob("*.bin"))[3]
    broken.write_bytes(broken.read_bytes()[:1000])  # truncated mid-point
    with pytest.raises(DecodeError, match="size"):
        mulran_to_bag(tmp_path / "Seq", tmp_path / "out", "mcap", progress=False)
    assert not (tmp_path / "out" / "bag").exists()
    assert main(["simulate", "--format", "mulran", "--radar-preset", "oxford", "--out", str(tmp_path / "x"),
                 "--quiet"]) == 1 and not (tmp_path / "x").exists()
