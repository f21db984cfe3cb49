import numpy as np
import pytest

from radar_lidar_calib.bev import BevGrid
from radar_lidar_calib.config import config_file, load_params
from radar_lidar_calib.errors import DecodeError
from radar_lidar_calib.lidar import (lidar_bev, LidarBevStyle, LidarScan, pointcloud2_message, read_lidar_file,
                                     scan_from_pointcloud2, SpinModel)
from radar_lidar_calib.messages import message_types

KINDS = ["rclpy", "rosbags"]
# float64 absolute seconds resolve 0.24 us at today's epoch: that is the floor of every tolerance
EPOCH_ULP = 4.8e-7


def make_scan(n=5000, stamp=1_700_000_000.25, seed=0):
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(-60, 60, (n, 3))
    times = stamp + np.sort(rng.uniform(0, 0.1, n))
    return LidarScan(xyz, rng.uniform(0, 255, n).astype(np.float32), times, stamp, "os_lidar")


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("time_field,tol", [("t", EPOCH_ULP), ("time", EPOCH_ULP), ("timestamp", EPOCH_ULP)])
@pytest.mark.parametrize("point_step", [None, 48])
def test_round_trip_per_time_field(kind, time_field, tol, point_step):
    scan = make_scan()
    msg = pointcloud2_message(scan, message_types(kind), time_field, point_step=point_step)
    assert msg.point_step == (48 if point_step else {"t": 20, "time": 20, "timestamp": 24}[time_field])
    back = scan_from_pointcloud2(msg)
    np.testing.assert_allclose(back.xyz, scan.xyz, atol=1e-5)  # float32 on the wire
    np.testing.assert_allclose(back.intensity, scan.intensity, rtol=1e-6)
    np.testing.assert_allclose(back.times, scan.times, atol=tol, rtol=0)
    assert back.stamp == pytest.approx(scan.stamp, abs=1e-9) and back.frame_id == "os_lidar"


@pytest.mark.parametrize("kind", KINDS)
def test_no_time_field_derives_time_from_azimuth(kind):
    pts = np.array([[-10, 0.001, 0], [-10, -0.001, 0], [10, 0, 0], [0, 10, 0]], float)
    scan = LidarScan(pts, np.zeros(4, np.float32), np.zeros(4), 5.0)
    msg = pointcloud2_message(scan, message_types(kind), None)
    ccw = scan_from_pointcloud2(msg, SpinModel(0.1, "start", "ccw", np.pi)).times - 5.0
    np.testing.assert_allclose(ccw, [0.1, 0.0, 0.05, 0.075], atol=1e-4)
    cw_end = scan_from_pointcloud2(msg, SpinModel(0.1, "end", "cw", np.pi)).times - 5.0
    np.testing.assert_allclose(cw_end, np.array([0.0, 0.1, 0.05, 0.025]) - 0.1, atol=1e-4)


@pytest.mark.parametrize("kind", KINDS)
def test_non_dense_organised_cloud_with_padding(kind):
    scan = make_scan(64 * 32)
    scan.xyz[::7] = np.nan
    scan.xyz[3::11, 2], scan.xyz[5::13, 1], scan.xyz[6::17, 0] = np.inf, -np.inf, np.nan  # one coordinate only
    msg = pointcloud2_message(scan, message_types(kind), "t", point_step=32, organised=(64, 32))
    assert (msg.height, msg.width, msg.is_dense) == (64, 32, False)
    back = scan_from_pointcloud2(msg)
    ok = np.isfinite(scan.xyz).all(axis=1)
    assert len(back) == ok.sum()
    np.testing.assert_allclose(back.xyz, scan.xyz[ok], atol=1e-5)
    np.testing.assert_allclose(back.times, scan.times[ok], atol=EPOCH_ULP, rtol=0)
    assert len(scan_from_pointcloud2(msg, keep_invalid=True)) == len(scan)


@pytest.mark.parametrize("kind", KINDS)
def test_big_endian_and_row_padding(kind):
    types = message_types(kind)
    scan = make_scan(6 * 10)
    big = pointcloud2_message(scan, types, "time", big_endian=True)
    np.testing.assert_allclose(scan_from_pointcloud2(big).xyz, scan.xyz, atol=1e-5)
    # rows padded to 300 bytes: build the buffer by hand from a packed cloud
    packed = np.frombuffer(bytes(pointcloud2_message(scan, types, "t", organised=(6, 10)).data), np.uint8)
    rows = np.zeros((6, 300), np.uint8)
    rows[:, :200] = packed.reshape(6, 200)
    msg = types.PointCloud2(header=types.header(scan.stamp, "l"), height=6, width=10, fields=big.fields[:4] +
                            [types.PointField(name="t", offset=16, datatype=6, count=1)], is_bigendian=False,
                            point_step=20, row_step=300, data=types.byte_array(rows.tobytes()), is_dense=True)
    for f in msg.fields:  # the big-endian fields list is reused: offsets are the same
        assert f.offset in (0, 4, 8, 12, 16)
    np.testing.assert_allclose(scan_from_pointcloud2(msg).times, scan.times, atol=EPOCH_ULP, rtol=0)


def test_bad_clouds_name_the_field():
    types = message_types("rosbags")
    msg = pointcloud2_message(make_scan(10), types, "t")
    msg.fields = [f for f in msg.fields if f.name != "z"]
    with pytest.raises(DecodeError, match=r"/lidar/points: fields = .*missing z"):
        scan_from_pointcloud2(msg)
    msg = pointcloud2_message(make_scan(10), types, "t")
    msg.row_step = 10
    with pytest.raises(DecodeError, match="row_step = 10"):
        scan_from_pointcloud2(msg)
    msg = pointcloud2_message(make_scan(10), types, "t")
    msg.fields[0].datatype = 42
    with pytest.raises(DecodeError, match=r"fields\[x\].datatype = 42"):
        scan_from_pointcloud2(msg)


def test_lidar_bev_keeps_structure_and_drops_ground():
    grid = BevGrid()
    rng = np.random.default_rng(0)
    ground = np.c_[rng.uniform(-70, 70, (20000, 2)), np.full(20000, -1.8)]
    wall = np.c_[np.full(2000, 20.0), rng.uniform(-10, 10, 2000), rng.uniform(-1.5, 2.5, 2000)]
    img = lidar_bev(np.vstack([ground, wall]), grid, LidarBevStyle())
    row = int(grid.x_top - 20.0) * 2  # x = 20 m -> row 110
    assert img[row, :].max() == 1.0 and np.count_nonzero(img) == np.count_nonzero(img[row - 1:row + 1])
    occ = lidar_bev(np.vstack([ground, wall]), grid, LidarBevStyle(z_min=-2.0, mode="occupancy"))
    assert np.count_nonzero(occ) > 10 * np.count_nonzero(img)  # the ground is back


def test_pcd_binary_and_ascii(tmp_path):
    scan = make_scan(100)
    head = ("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity t\nSIZE 4 4 4 4 4\nTYPE F F F F U\n"
            "COUNT 1 1 1 1 1\nWIDTH 100\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 100\nDATA {}\n")
    arr = np.zeros(100, [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4"), ("t", "<u4")])
    for i, n in enumerate("xyz"):
        arr[n] = scan.xyz[:, i]
    arr["intensity"], arr["t"] = scan.intensity, np.round((scan.times - scan.stamp) * 1e9)
    (tmp_path / "b.pcd").write_bytes(head.format("binary").encode() + arr.tobytes())
    rows = "\n".join(" ".join(repr(float(v)) if k < 4 else str(int(v)) for k, v in enumerate(r)) for r in arr.tolist())
    (tmp_path / "a.pcd").write_text(head.format("ascii") + rows + "\n")
    for name in ("a.pcd", "b.pcd"):
        back = read_lidar_file(tmp_path / name, stamp=scan.stamp)
        np.testing.assert_allclose(back.xyz, scan.xyz, atol=1e-5)
        np.testing.assert_allclose(back.times, scan.times, atol=EPOCH_ULP, rtol=0)


def test_kitti_samples_stored_counter_clockwise_from_the_front(samples):
    """config/kitti.yaml's spin model gives times that rise along the stored order."""
    spin = SpinModel.from_params(load_params(config_file("kitti.yaml")))
    for path in samples["kitti"]:
        scan = read_lidar_file(path, spin)
        assert 100_000 < len(scan) < 140_000
        rising = np.diff(scan.times) >= 0
        assert rising.mean() > 0.97, path
        assert scan.times.max() - scan.times.min() == pytest.approx(0.1, abs=0.002)
        cw = read_lidar_file(path, SpinModel(0.1, "start", "cw", 0.0))
        assert (np.diff(cw.times) >= 0).mean() < 0.1


def test_kitti_bev_shows_structure(samples):
    grid = BevGrid()
    img = lidar_bev(read_lidar_file(samples["kitti"][0]).xyz, grid)
    lit = np.count_nonzero(img) / img.size
    assert 0.005 < lit < 0.15  # sparse, clean structure (paper Fig. 6), not a filled disc


def test_wide_fields_and_truncated_pcd_are_refused(tmp_path):
    types = message_types("rosbags")
    msg = pointcloud2_message(make_scan(10), types, "t")
    msg.fields[3].count = 2
    with pytest.raises(DecodeError, match=r"fields\[intensity\].count = 2"):
        scan_from_pointcloud2(msg)
    head = "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 10\nHEIGHT 1\nPOINTS 10\nDATA binary\n"
    (tmp_path / "t.pcd").write_bytes(head.encode() + bytes(50))
    with pytest.raises(DecodeError, match="truncated"):
        read_lidar_file(tmp_path / "t.pcd")


def test_default_spin_model_matches_the_synthetic_os1():
    from radar_lidar_calib.datasets import synthetic

    scan = synthetic.lidar_scan(synthetic.demo_scene(), stamp=3.0)
    np.testing.assert_allclose(SpinModel().times(scan.xyz, 3.0), scan.times, atol=1e-3 * 0.1 + 1e-9)
