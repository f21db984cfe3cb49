"""Filter baselines, the translator factory, image-quality metrics, and the motion front end."""
import numpy as np
import pytest

from radar_lidar_calib.bev import BevGrid
from radar_lidar_calib.config import defaults
from radar_lidar_calib.errors import ConfigError
from radar_lidar_calib.gan.evaluate import DenoiserCNN, evaluate, quality, write_table
from radar_lidar_calib.translate import cfar_filter, gaussian_filter, make_translator, median_filter, TRANSLATORS


def test_cfar_keeps_targets_and_drops_the_floor():
    rng = np.random.default_rng(0)
    img = (rng.exponential(0.05, (100, 100))).astype(np.float32)
    img[50, 50] = 0.9
    img[20, 10:40] = 0.8  # a wall
    out = cfar_filter(img)
    assert out[50, 50] == pytest.approx(0.9) and (out[20, 15:35] > 0).all()
    assert (out > 0).mean() < 0.02  # about e^-4.5 of an exponential floor is left


def test_median_and_gaussian_filters_smooth_speckle():
    rng = np.random.default_rng(1)
    img = rng.exponential(0.1, (64, 64)).clip(0, 1).astype(np.float32)
    for f in (median_filter, gaussian_filter):
        out = f(img)
        assert out.shape == img.shape and out.dtype == np.float32 and out.std() < img.std()


def test_translator_factory(tmp_path):
    grid = BevGrid(300, 300, 0.5)
    img = np.random.default_rng(0).uniform(0, 1, (300, 300)).astype(np.float32)
    for name in ("none", "median", "gaussian", "cfar"):
        assert make_translator(name, grid)(img).shape == img.shape
    with pytest.raises(ConfigError, match="not one of"):
        make_translator("sharpen", grid)
    with pytest.raises(ConfigError, match="needs --model"):
        make_translator("cnn", grid)
    assert set(TRANSLATORS) == {"cyclegan", "none", "median", "gaussian", "cnn", "cfar"}


def test_the_shipped_generator_turns_radar_into_the_lidar_image():
    """On a drive held out from its training (Table 3's parking lot, seed 7), each translated pair,
    put into the LiDAR frame with the true extrinsic, correlates with the LiDAR BEV 1.5 times as well
    as the raw radar does, and turned by 90 deg it does not: the structure is the scene's, not a
    texture. It draws about 0.6 % of the cells (the radar: 29 %), so its PSNR is about an empty
    image's, not far below (docs/validation.md, Table 3)."""
    from skimage.metrics import peak_signal_noise_ratio as psnr

    from radar_lidar_calib.datasets.simulator import SimConfig, Simulation
    from radar_lidar_calib.datasets.sources import feed, simulation_samples
    from radar_lidar_calib.frontend import MotionFrontEnd
    from radar_lidar_calib.register import warp
    from radar_lidar_calib.transforms import planar

    grid = BevGrid.from_params(defaults())
    tr = make_translator("cyclegan", grid)
    assert tr.metadata["grid"] == {"rows": 300, "cols": 300, "resolution": 0.5}
    sources = " ".join(tr.metadata["data"]["sources"])
    assert "sim:" in sources and "radar:" in sources  # simulated drives and real radar scans, and it says so
    sim = Simulation(SimConfig(scene="parking_lot", duration=1.5, seed=7))
    truth = tuple(planar(sim.rig.T_lidar_radar))
    pairs = list(feed(MotionFrontEnd({**defaults(), **sim.parameters()}, truth), simulation_samples(sim)))
    assert len(pairs) >= 4

    def ncc(a, b):
        a, b = a - a.mean(), b - b.mean()
        return float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum()))

    for p in pairs[:4]:
        out = tr(p.radar_bev)
        assert out.shape == (300, 300) and out.dtype == np.float32 and 0 <= out.min() <= out.max() <= 1
        assert 0.002 < np.mean(out > 0.1) < 0.05  # lit like a LiDAR BEV (about 1 %), not like radar (29 %)
        aligned, raw, lidar = warp(out, grid, *truth), warp(p.radar_bev, grid, *truth), p.lidar_bev
        assert psnr(lidar, aligned, data_range=1) > psnr(lidar, np.zeros_like(lidar), data_range=1) - 0.5
        assert ncc(aligned, lidar) > max(0.35, 1.5 * ncc(raw, lidar)) and abs(ncc(np.rot90(aligned), lidar)) < 0.1


def test_quality_metrics_and_table(tmp_path):
    a = np.zeros((32, 32), np.float32)
    a[10, :] = 1
    psnr, ssim = quality(a, a)
    assert np.isinf(psnr) and ssim == pytest.approx(1.0)
    b = a.copy()
    b[20, :] = 0.5
    psnr2, ssim2 = quality(b, a)
    assert psnr2 == pytest.approx(10 * np.log10(1 / (32 * 0.25 / 1024)), rel=1e-6) and ssim2 < 1
    md, csv_path = write_table([{"method": "x", "psnr": 1.0, "ssim": 0.5, "ncc": 0.7, "lit": 0.01, "n": 1},
                                {"method": "y", "psnr": 2.0, "ssim": 0.4, "ncc": 0.2, "lit": 0.02, "n": 1}], tmp_path)
    text = md.read_text()
    assert "| y | **2.00** | 0.4000 | 0.200 | 2.00 |" in text and "| x | 1.00 | **0.5000** | **0.700** | 1.00 |" in text
    assert csv_path.read_text().splitlines()[0] == "method,psnr,ssim,ncc,lit,n"


def test_evaluation_rows_on_aligned_pairs():
    from radar_lidar_calib.gan.data import BevDataset

    rng = np.random.default_rng(0)
    lidar = np.zeros((3, 40, 40), np.uint8)
    lidar[:, 20, :] = 255
    radar = np.clip(lidar * 0.6 + rng.exponential(30, lidar.shape), 0, 255).astype(np.uint8)
    ds = BevDataset(radar, lidar, radar, np.zeros(3), np.zeros(3, np.int64), ["t"], (40, 40, 0.5))
    rows = evaluate(ds, {"perfect": lambda imgs: lidar.astype(np.float32) / 255}, DenoiserCNN())
    names = [r["method"] for r in rows]
    assert names == ["original radar", "median-filtered radar", "Gaussian-filtered radar", "CFAR-filtered radar",
                     "CNN-filtered radar", "empty image (all zeros)", "perfect", "LiDAR BEV (the target)"]
    best = max(rows[:-1], key=lambda r: r["ssim"])
    assert best["method"] == "perfect" and best["ssim"] == pytest.approx(1.0) and best["ncc"] == pytest.approx(1.0)
    empty = rows[-3]
    assert empty["ncc"] == 0 and rows[0]["ncc"] > 0.3  # drawing nothing scores no correlation
    assert rows[-1]["lit"] == pytest.approx((lidar > 25).mean()) and rows[-3]["lit"] == 0


def _with_compressed_radar(bag, out):
    """A copy of ``bag`` whose radar Images are CompressedImage PNGs on ``/radar/polar/compressed``."""
    from rosbags.highlevel import AnyReader

    from radar_lidar_calib.datasets.bag import BagWriter
    from radar_lidar_calib.messages import compressed_image_message, message_types, rosbags_typestore, stamp_seconds
    from radar_lidar_calib.radar import image_array

    types = message_types("rosbags")
    with AnyReader([bag], default_typestore=rosbags_typestore()) as reader, BagWriter(out) as writer:
        for conn, t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            topic, msgtype = conn.topic, conn.msgtype
            if topic == "/radar/polar":
                msg = compressed_image_message(image_array(msg), stamp_seconds(msg.header.stamp),
                                               msg.header.frame_id, types)
                topic, msgtype = "/radar/polar/compressed", "sensor_msgs/msg/CompressedImage"
            writer.write(topic, msgtype, t, msg)


def test_the_front_end_pairs_deskews_and_draws(tmp_path):
    from radar_lidar_calib.datasets.recording import write_recording
    from radar_lidar_calib.datasets.simulator import SimConfig, Simulation
    from radar_lidar_calib.datasets.sources import bag_samples, feed, mulran_samples, simulation_samples
    from radar_lidar_calib.frontend import MotionFrontEnd
    from radar_lidar_calib.transforms import planar

    sim = Simulation(SimConfig(duration=2.0, seed=6))
    params = {**defaults(), **sim.parameters()}
    truth = tuple(planar(sim.rig.T_lidar_radar))
    direct = list(feed(MotionFrontEnd(params, truth), simulation_samples(sim)))
    assert len(direct) == sim.radar_count - 1 or len(direct) == sim.radar_count
    assert {p.mode for p in direct} == {"imu+odometry"}
    assert all(abs(p.lidar_stamp - p.radar_stamp) <= 0.05 + 1e-9 for p in direct)
    assert all(p.radar_bev.shape == (300, 300) and p.lidar_bev.max() > 0 for p in direct)
    # the same recording through a bag gives the same pairs
    write_recording(sim, tmp_path / "b", "mcap", progress=False)
    from_bag = list(feed(MotionFrontEnd(params, truth), bag_samples(tmp_path / "b" / "bag", params)))
    assert [p.stamp for p in from_bag] == pytest.approx([p.stamp for p in direct])
    assert np.allclose(from_bag[0].lidar_bev, direct[0].lidar_bev, atol=1e-6)
    # its radar through image_transport's compressed (PNG), on /radar/polar/compressed: the same pairs
    _with_compressed_radar(tmp_path / "b" / "bag", tmp_path / "c")
    from_png = list(feed(MotionFrontEnd(params, truth),
                         bag_samples(tmp_path / "c", params, {"radar": "/radar/polar/compressed"})))
    assert [p.stamp for p in from_png] == [p.stamp for p in from_bag]
    assert all(np.array_equal(a.radar_bev, b.radar_bev) for a, b in zip(from_png, from_bag))
    # no IMU, no odometry, odometry.source none: drawn at once, flagged none
    no_motion = [(s, x) for s, x in simulation_samples(sim) if s in ("radar", "lidar")]
    flat = list(feed(MotionFrontEnd({**params, "odometry.source": "none"}, truth), no_motion))
    assert flat and {p.mode for p in flat} == {"none"} and np.isnan(flat[0].lidar_twist).all()
    # the default (odometry.source topic) turns to the LiDAR's own odometry after a second without one,
    # and the pairs of that first second wait for it: every pair deskewed, with the LiDAR's motion
    said = []
    lidar_only = list(feed(MotionFrontEnd(params, truth, say=said.append), no_motion))
    assert len(lidar_only) == len(direct) and {p.mode for p in lidar_only} == {"lidar-odometry"}
    assert said == ["no odometry within 1 s of the first LiDAR scan: ego-motion from the LiDAR scans (KISS-ICP)"]
    speed = np.linalg.norm(np.array([p.lidar_twist[:2] for p in lidar_only]), axis=1)
    true_speed = sim.drive.speed(np.array([p.stamp for p in lidar_only]) - sim.start)
    assert np.median(np.abs(speed - true_speed)) < 0.35  # m/s, in the first 2 s of KISS-ICP
    # a MulRan folder: global_pose as the odometry
    write_recording(sim, tmp_path / "m", "mulran", progress=False)
    mparams = {**params, "lidar_frame": "ouster"}
    mul = list(feed(MotionFrontEnd(mparams, truth), mulran_samples(tmp_path / "m")))
    assert mul and {p.mode for p in mul} == {"imu+odometry"}
    # wrong topic names: the error lists what the bag has
    from radar_lidar_calib.errors import DecodeError

    with pytest.raises(DecodeError, match="/lidar/points .*sensor_msgs/msg/PointCloud2"):
        list(bag_samples(tmp_path / "b" / "bag", params, {"radar": "/nope"}))
    with pytest.raises(DecodeError, match="radar topic /imu/data type = sensor_msgs/msg/Imu; expected "
                                          "sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage"):
        list(bag_samples(tmp_path / "b" / "bag", params, {"radar": "/imu/data"}))


def test_an_unknown_extrinsic_leaves_the_radar_as_it_is():
    from radar_lidar_calib.datasets.simulator import SimConfig, Simulation
    from radar_lidar_calib.datasets.sources import feed, simulation_samples
    from radar_lidar_calib.frontend import MotionFrontEnd
    from radar_lidar_calib.radar import polar_to_bev

    sim = Simulation(SimConfig(duration=1.5, seed=7))
    params = {**defaults(), **sim.parameters()}
    fe = MotionFrontEnd(params, None, keep_scans=True)
    pairs = list(feed(fe, simulation_samples(sim)))
    assert pairs and all(p.mode == "imu+odometry" for p in pairs)
    for p in pairs:  # the LiDAR is deskewed, the radar (mount unknown) is not
        assert np.array_equal(p.radar_bev, polar_to_bev(p.radar_scan, fe.grid, "forward"))
