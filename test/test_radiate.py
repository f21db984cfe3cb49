"""RADIATE (a real Navtech CTS350-X and Velodyne HDL-32E of one drive, no IMU, no odometry, arrival
stamps): the folder reader, radiate-to-bag, and the calibration with the LiDAR's own odometry."""
import json
import math
import sys

import numpy as np
import pytest

from radar_lidar_calib.cli import main
from radar_lidar_calib.datasets.radiate import (is_radiate, radiate_records, read_frame_times, read_velodyne_csv,
                                                regular_stamps)
from radar_lidar_calib.errors import DecodeError

#: the dataset's published lever arm (config/default-calib.yaml: T = [0.6003, -0.120102, 0.250012] m), in the plane
PUBLISHED_LEVER_ARM = math.hypot(0.6003, 0.120102)
#: read as sideways: 0.60 m across the track (the LiDAR frame has x to the right)
PUBLISHED_LATERAL = 0.6003


@pytest.fixture(scope="module")
def radiate(samples):
    if not samples.get("radiate"):
        pytest.skip("no RADIATE sample in ../shared/data")
    return samples["radiate"][0]


def test_the_folder_reads_in_arrival_order_with_times_per_point(radiate):
    assert is_radiate(radiate) and not is_radiate(radiate / "velo_lidar")
    recs = radiate_records(radiate)
    assert [r[2] for r in recs].count("radar") == 18 and [r[2] for r in recs].count("lidar") == 42
    assert all(a[1] <= b[1] for a, b in zip(recs, recs[1:]))  # arrival order
    radar = [r for r in recs if r[2] == "radar"]
    gaps = np.diff([r[0] for r in radar])
    assert np.ptp(gaps) < 1e-6 and 0.24 < gaps[0] < 0.25  # one sweep each 0.246 s: the line through the arrivals
    assert np.abs(np.array([r[1] - r[0] for r in radar])).max() < 0.04  # the arrivals jitter around it
    scan = read_velodyne_csv(radiate / "velo_lidar" / "000030.csv", 100.0)
    assert len(scan) > 20_000 and scan.times.max() == pytest.approx(100.0) and scan.times.min() == pytest.approx(99.9)
    # the file is in firing order, clockwise: time grows as the azimuth falls, one turn in all
    az = np.unwrap(np.arctan2(scan.xyz[:, 1], scan.xyz[:, 0]))
    assert np.corrcoef(az, scan.times)[0, 1] < -0.99


def test_bad_timestamp_files_say_where(tmp_path):
    (tmp_path / "t.txt").write_text("Frame: 000001 Time: 1574859771.744660272\nFrame 2 at noon\n")
    with pytest.raises(DecodeError, match=r"t.txt:2: line = Frame 2 at noon; expected 'Frame: N Time: T'"):
        read_frame_times(tmp_path / "t.txt")
    assert regular_stamps(np.arange(2), np.array([1.0, 1.3])).tolist() == [1.0, 1.3]


def test_calibrating_the_folder_and_its_bag_without_odometry(radiate, tmp_path, capsys):
    assert main(["calibrate", str(radiate), "--output", str(tmp_path / "folder.json"), "--quiet"]) == 0
    assert "ego-motion from the LiDAR scans (KISS-ICP)" in capsys.readouterr().err  # said, once
    folder = json.loads((tmp_path / "folder.json").read_text())
    assert main(["radiate-to-bag", str(radiate), "--out", str(tmp_path / "rec"), "--quiet"]) == 0
    assert main(["calibrate", str(tmp_path / "rec" / "bag"), "--config", str(tmp_path / "rec" / "params.yaml"),
                 "--output", str(tmp_path / "bag.json"), "--quiet"]) == 0
    bag = json.loads((tmp_path / "bag.json").read_text())
    for r in (folder, bag):
        assert r["pairs_used"] >= 12 and r["pairs_total"] == 17
        assert abs(math.degrees(r["yaw"]) - 90.0) < 1.0  # the LiDAR frame has x to the right, y forward
        assert set(r["deskew_modes"]) <= {"lidar-odometry", "none"} and r["deskew_modes"]["lidar-odometry"] >= 15
        # nearly straight at 10 m/s: the along-track translation is the time offset's, and it says so
        assert not r["converged"] and not r["time_offset_observable"] and "vary the speed, or turn" in r["advice"]
        lever = math.hypot(r["x"], r["y"])
        se = math.hypot(r["standard_error"]["x"], r["standard_error"]["y"])
        assert abs(lever - PUBLISHED_LEVER_ARM) < 0.3 or abs(lever - PUBLISHED_LEVER_ARM) < 3 * se
        assert r["standard_error"]["y"] > 1.0 and r["standard_error"]["x"] < 0.2  # across the track it is known
        assert abs(-r["x"] - PUBLISHED_LATERAL) < 0.1  # and it is the published one: the radar left of the LiDAR
        # no change (its 17 pairs are fewer than a segment's 40 before the watch tests it)
        assert r["changes"] == [] and r["change_watch"]["alarms"] == 0 and len(r["segments"]) == 1
    assert abs(folder["x"] - bag["x"]) < 0.05 and abs(folder["yaw"] - bag["yaw"]) < math.radians(0.2)


def test_bev_draws_a_radiate_folder_and_its_files(radiate, tmp_path):
    assert main(["bev", str(radiate / "Navtech_Polar" / "000005.png"), str(radiate / "velo_lidar" / "000030.csv"),
                 "--out", str(tmp_path)]) == 0
    import cv2

    radar = cv2.imread(str(tmp_path / "000005_radar_forward.png"), cv2.IMREAD_GRAYSCALE)
    lidar = cv2.imread(str(tmp_path / "000030_lidar.png"), cv2.IMREAD_GRAYSCALE)
    assert radar.shape == lidar.shape == (300, 300) and radar.std() > 5 and (lidar > 0).sum() > 500


def test_kiss_icp_missing_says_so_once_and_falls_back(monkeypatch):
    from radar_lidar_calib.config import defaults
    from radar_lidar_calib.lidar_odometry import EgoMotion
    from radar_lidar_calib.trajectory import TrajectoryEstimator

    monkeypatch.setitem(sys.modules, "kiss_icp", None)  # import kiss_icp... raises ImportError
    monkeypatch.setitem(sys.modules, "kiss_icp.config", None)
    said = []
    ego = EgoMotion({**defaults(), "odometry.source": "lidar"}, TrajectoryEstimator(), np.eye(4), said.append)
    assert ego.source == "none" and not ego.waiting
    assert said == ["odometry.source lidar: KISS-ICP is not installed (pip install kiss-icp); no odometry: the "
                    "scans are deskewed by the IMU alone, if there is one"]


def test_the_shipped_generator_holds_on_this_real_radar(radiate, tmp_path):
    """RADIATE was held out from the generator's training (its radar domain: simulated drives and the
    Oxford and Boreas-RT scans): through it, most pairs are registered on the translation itself, and
    the estimate is the raw radar's in yaw and across the track."""
    assert main(["calibrate", str(radiate), "--output", str(tmp_path / "raw.json"), "--quiet"]) == 0
    assert main(["calibrate", str(radiate), "--translator", "cyclegan", "--output", str(tmp_path / "gan.json"),
                 "--quiet"]) == 0
    raw, gan = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("raw", "gan"))
    assert gan["pairs_used"] >= 12 and gan["pairs_total"] == 17
    assert abs(math.degrees(gan["yaw"] - raw["yaw"])) < 1.0 and abs(gan["x"] - raw["x"]) < 0.15
    assert gan["translator_guarded"] >= 17 and gan["translator_fallbacks"] <= 0.25 * gan["translator_guarded"]
    assert "does not fit" not in gan["advice"] and raw["translator_fallbacks"] == raw["translator_guarded"] == 0
    from radar_lidar_calib.translate import default_model_path, read_metadata

    sources = " ".join(read_metadata(default_model_path())["data"]["sources"])
    assert "radiate" not in sources.lower() and "oxford" in sources.lower()  # held out, and real radar was in
