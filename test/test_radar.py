import dataclasses
import itertools

import cv2
import numpy as np
import pytest

from radar_lidar_calib import radar
from radar_lidar_calib.bev import BevGrid
from radar_lidar_calib.errors import DecodeError
from radar_lidar_calib.messages import message_types
from radar_lidar_calib.radar import polar_to_bev, PRESETS, RadarLayout, scan_from_array

A, R, RES = 400, 1500, 0.0595238
GRID = BevGrid()


def raw_polar(layout: RadarLayout, targets, t0_us=1_000_000_000, half_length=0):
    """A polar image built by hand in ``layout``: 255 at each (azimuth row, bin).

    With ``half_length`` the target spans bin +- half_length and azimuth +- 1.
    """
    img = np.zeros((A, R), np.uint8)
    for k, b in targets:
        img[np.arange(k - (half_length > 0), k + (half_length > 0) + 1) % A,
            b - half_length:b + half_length + 1] = 255
    if layout.metadata_columns:
        meta = np.zeros((A, 11), np.uint8)
        meta[:, :8] = (t0_us + 625 * np.arange(A, dtype="<i8"))[:, None].view(np.uint8)
        meta[:, 8:10] = (14 * np.arange(A)).astype("<u2")[:, None].view(np.uint8)
        meta[:, 10] = 255
        img = np.hstack([meta, img])
    return img.T.copy() if layout.layout == "range_rows" else img


def expected_xy(layout, k, b):
    """Where the docs say sample (k, b) lies: angle offset + s 2 pi k / A, range at the bin centre."""
    s = 1 if layout.azimuth_direction == "ccw" else -1
    theta = layout.azimuth_offset + s * 2 * np.pi * k / A  # with metadata: encoder 14 k of 5600
    r = layout.range_offset + (b + 0.5) * layout.range_resolution
    return np.array([r * np.cos(theta), r * np.sin(theta)])


def well_inside_targets(layout, n=12, seed=1):
    """Targets whose expected position is not within 0.1 px of a cell edge."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        k, b = int(rng.integers(A)), int(rng.integers(550, 1200))
        row, col = GRID.pixel_coords(expected_xy(layout, k, b))
        if min(row % 1, col % 1) > 0.1 and max(row % 1, col % 1) < 0.9 and (k, b) not in out:
            out.append((k, b))
    return out


LAYOUTS = [RadarLayout(lay, meta, RES, roff, 0.25, stamp, direction, aoff)
           for lay, meta, stamp, direction, aoff, roff in itertools.product(
               ["azimuth_rows", "range_rows"], [0, 11], ["start", "middle", "end"], ["cw", "ccw"],
               [0.0, 0.3], [0.0, -0.31])
           if not (meta and lay == "range_rows")]


@pytest.mark.parametrize("layout", LAYOUTS, ids=lambda c: f"{c.layout}-m{c.metadata_columns}-{c.stamp}-"
                         f"{c.azimuth_direction}-a{c.azimuth_offset}-r{c.range_offset}")
def test_point_targets_land_on_their_pixels(layout):
    targets = well_inside_targets(layout)
    scan = scan_from_array(raw_polar(layout, targets), layout, stamp=50.0)
    fwd = polar_to_bev(scan, GRID, "forward")
    # Backward sampling sees a target only where a cell centre falls within a bin of it, so
    # these targets span a cell (+-8 bins = +-0.5 m, +-1 azimuth), as real returns do.
    extended = scan_from_array(raw_polar(layout, targets, half_length=8), layout, stamp=50.0)
    bwd = polar_to_bev(extended, GRID, "backward")
    assert np.count_nonzero(fwd) == len(targets)
    for k, b in targets:
        row, col = (int(v) for v in np.floor(GRID.pixel_coords(expected_xy(layout, k, b))))
        assert fwd[row, col] == pytest.approx(1.0), (k, b)
        assert bwd[row, col] > 0.5, (k, b)
        window = bwd[row - 3:row + 4, col - 3:col + 4]
        centroid = (np.indices(window.shape) * window).sum(axis=(1, 2)) / window.sum()
        assert np.all(np.abs(centroid - 3) <= 1.0), (k, b, centroid)


@pytest.mark.parametrize("layout", [c for c in LAYOUTS if c.azimuth_offset == 0 and c.range_offset == 0],
                         ids=lambda c: f"{c.layout}-m{c.metadata_columns}-{c.stamp}-{c.azimuth_direction}")
def test_azimuth_times_follow_the_stamp_option(layout):
    stamp = 50.0
    scan = scan_from_array(raw_polar(layout, []), layout, stamp=stamp)
    assert np.all(np.diff(scan.times) > 0)
    np.testing.assert_allclose(np.diff(scan.times), 0.25 / A, rtol=1e-6)
    where = {"start": scan.times[0], "end": scan.times[-1],
             "middle": 0.5 * (scan.times[0] + scan.times[-1])}[layout.stamp]
    assert where == pytest.approx(stamp, abs=1e-9)
    assert scan.stamp == stamp


def test_forward_leaves_empty_cells_far_out_where_backward_does_not():
    layout = PRESETS["mulran"]
    scan = scan_from_array(np.full((3360, 400), 200, np.uint8), layout, stamp=0.0)
    fwd, bwd = polar_to_bev(scan, GRID, "forward"), polar_to_bev(scan, GRID, "backward")
    r = np.hypot(*np.moveaxis(GRID.cell_centres(), -1, 0))
    far, near = (r > 55) & (r < 74), r < 20
    assert np.mean(fwd[far] == 0) > 0.2  # the arc between azimuths is wider than a cell
    assert np.all(bwd[far] > 0) and np.all(bwd[r < 74] > 0)
    assert np.all(fwd[near] > 0)


def test_forward_equals_points_rasterised():
    layout = PRESETS["mulran"]
    rng = np.random.default_rng(3)
    img = (rng.random((3360, 400)) ** 8 * 255).astype(np.uint8)
    scan = scan_from_array(img, layout, stamp=10.0)
    pts = radar.radar_points(scan)
    assert pts.xy.shape[0] == np.count_nonzero(scan.intensity)
    np.testing.assert_allclose(radar.points_bev(pts, GRID), polar_to_bev(scan, GRID, "forward"), atol=1e-6)
    # per-point times are their azimuth's time
    k = np.nonzero(scan.intensity)[0]
    np.testing.assert_array_equal(pts.times, scan.times[k])


def test_min_and_max_range_mask_bins():
    layout = dataclasses.replace(PRESETS["mulran"], min_range=5.0, max_range=60.0)
    scan = scan_from_array(np.full((3360, 400), 255, np.uint8), layout, stamp=0.0)
    assert scan.max_range == pytest.approx(60.0, abs=RES)
    assert np.all(scan.intensity[:, scan.ranges < 5.0] == 0) and np.all(scan.intensity[:, scan.ranges > 5.0] == 1)


# ------------------------------------------------------------------ real samples


def _real_scans(samples):
    files = samples["oxford"] + samples["boreas_rt"]
    assert len(samples["oxford"]) >= 13 and samples["boreas_rt"]
    return [(f, radar.read_radar_png(f)) for f in files]


def test_real_samples_decode_with_increasing_times_over_a_quarter_second(samples):
    for f, scan in _real_scans(samples):
        assert scan.intensity.shape[0] == 400
        assert np.all(np.diff(scan.times) > 0), f
        assert 0.24 < scan.times[-1] - scan.times[0] < 0.26, f
        step = np.diff(scan.azimuths)
        np.testing.assert_allclose(step, -2 * np.pi / 400, atol=1e-9)  # clockwise, 14 counts a row


def test_presets_are_detected_and_stamps_placed(samples):
    ox = radar.read_radar_png(samples["oxford"][0])
    assert radar.detect_preset(cv2.imread(str(samples["oxford"][0]), cv2.IMREAD_UNCHANGED)) == "oxford"
    assert ox.range_resolution == 0.0438 and ox.intensity.shape[1] == 3768
    assert ox.stamp == pytest.approx(int(samples["oxford"][0].stem) * 1e-6)  # Oxford: stamp = start
    assert ox.times[0] == pytest.approx(ox.stamp)
    br = radar.read_radar_png(samples["boreas_rt"][0])
    assert br.range_resolution == 0.04381 and br.intensity.shape[1] == 6848
    assert set(np.unique(br.flags)) == {0, 255}  # up/down chirps kept as flags
    assert br.stamp == pytest.approx(0.5 * (br.times[0] + br.times[-1]))


def test_encoder_seam_inside_a_scan_is_unwrapped(samples):
    img = cv2.imread(str(samples["oxford"][0]), cv2.IMREAD_UNCHANGED)
    img[:, 8:10] = np.roll(img[:, 8:10], -100, axis=0)  # the sweep starts a quarter turn late
    scan = scan_from_array(img, PRESETS["oxford"])
    step = np.diff(scan.azimuths)
    np.testing.assert_allclose(step, -2 * np.pi / 400, atol=1e-9)
    assert scan.azimuths[0] == pytest.approx(-(13 + 14 * 100) * 2 * np.pi / 5600)


def test_oxford_clockwise_azimuths_agree_with_the_dataset_odometry(samples):
    """The BEV rotation between scans 0 and 4 has the sign of the dataset's radar odometry.

    The odometry (SDK vehicle frame: x forward, y right, z down) turns -2.3 deg about z-down over
    these four steps, i.e. +2.3 deg left in REP 103, so the world turns -2.3 deg in the radar
    frame. Decoding the azimuths counter-clockwise mirrors the scan and flips that sign.
    """
    files = samples["oxford"]
    grid = BevGrid(400, 400, 0.25)

    def rotation_and_shift(direction):
        layout = dataclasses.replace(PRESETS["oxford"], azimuth_direction=direction)
        a, b = (polar_to_bev(radar.read_radar_png(files[i], layout), grid, "backward") for i in (0, 4))
        best = (0.0, -1.0, 0.0)
        for deg in np.arange(-6, 6.01, 0.25):
            rot = cv2.getRotationMatrix2D((grid.cols / 2 - 0.5, grid.rows / 2 - 0.5), deg, 1.0)
            (dx, dy), response = cv2.phaseCorrelate(cv2.warpAffine(a, rot, grid.shape[::-1]), b)
            if response > best[1]:
                best = (deg, response, dy * grid.resolution)
        return best

    deg, _, forward_m = rotation_and_shift("cw")
    assert deg == pytest.approx(-2.3, abs=0.6)
    assert forward_m == pytest.approx(8.7, abs=0.5)  # odometry: 2.40 + 2.29 + 2.08 + 1.93 m
    assert rotation_and_shift("ccw")[0] == pytest.approx(2.3, abs=0.6)


# ------------------------------------------------------------------ Image messages


@pytest.mark.parametrize("kind", ["rclpy", "rosbags"])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_image_messages_decode_for_both_message_kinds(kind, dtype):
    from radar_lidar_calib.messages import image_message

    types = message_types(kind)
    rng = np.random.default_rng(0)
    arr = (rng.random((3360, 400)) * (np.iinfo(dtype).max if dtype != np.float32 else 1)).astype(dtype)
    msg = image_message(arr, 12.5, "navtech", types)
    scan = radar.scan_from_image_msg(msg, PRESETS["mulran"])
    full = np.iinfo(dtype).max if dtype != np.float32 else 1.0
    np.testing.assert_allclose(scan.intensity, arr.T.astype(np.float32) / full, rtol=1e-6)
    assert scan.stamp == pytest.approx(12.5) and scan.frame_id == "navtech"
    assert scan.times[-1] == pytest.approx(12.5)  # MulRan: stamp = end of sweep


@pytest.mark.parametrize("kind", ["rclpy", "rosbags"])
def test_image_with_row_padding_and_big_endian(kind):
    types = message_types(kind)
    arr = np.arange(40 * 30, dtype=np.uint16).reshape(40, 30)
    padded = np.zeros((40, 64), ">u2")
    padded[:, :30] = arr
    msg = types.Image(header=types.header(1.0, "r"), height=40, width=30, encoding="mono16",
                      is_bigendian=1, step=128, data=types.byte_array(padded.tobytes()))
    np.testing.assert_array_equal(radar.image_array(msg), arr)


def test_bad_images_name_the_field_and_value():
    types = message_types("rosbags")
    good = np.zeros((10, 20), np.uint8)
    msg = types.Image(header=types.header(1.0, "r"), height=10, width=20, encoding="rgb8",
                      is_bigendian=0, step=20, data=types.byte_array(good.tobytes()))
    with pytest.raises(DecodeError, match=r"/radar/polar: encoding = rgb8"):
        radar.scan_from_image_msg(msg, PRESETS["mulran"])
    msg.encoding, msg.step = "mono8", 30
    with pytest.raises(DecodeError, match=r"data = 200 bytes"):
        radar.image_array(msg, "/radar/polar")
    times_back = raw_polar(PRESETS["oxford"], [])
    times_back[5, :8] = times_back[3, :8]
    with pytest.raises(DecodeError, match="metadata timestamp"):
        scan_from_array(times_back, PRESETS["oxford"])


@pytest.mark.parametrize("kind", ["rclpy", "rosbags"])
def test_compressed_scans_decode_as_the_image_they_carry(samples, kind):
    """image_transport's ``compressed`` radar: PNG gives the very scan the Image gives (a real
    Oxford scan, metadata columns and all, and 16-bit bins); JPEG decodes close to it."""
    from radar_lidar_calib.messages import compressed_image_message, image_message

    types = message_types(kind)
    image = cv2.imread(str(samples["oxford"][0]), cv2.IMREAD_UNCHANGED)
    for array, layout in ((image, PRESETS["oxford"]),
                          ((image[:, 11:].T.astype(np.uint16) * 257), PRESETS["mulran"])):
        want = radar.scan_from_image_msg(image_message(array, 3.25, "navtech", types), layout)
        got = radar.scan_from_image_msg(compressed_image_message(array, 3.25, "navtech", types), layout)
        assert type(got.intensity) is np.ndarray and got.frame_id == "navtech"
        for field in ("intensity", "azimuths", "times"):
            np.testing.assert_array_equal(getattr(got, field), getattr(want, field))
    bins = image[:, 11:].T.copy()
    jpeg = radar.scan_from_image_msg(compressed_image_message(bins, 3.25, "r", types, "jpeg"), PRESETS["mulran"])
    want = radar.scan_from_image_msg(image_message(bins, 3.25, "r", types), PRESETS["mulran"])
    assert 0 < np.abs(jpeg.intensity - want.intensity).mean() < 0.01
    grey3 = cv2.imencode(".png", np.dstack([bins] * 3))[1]  # a mono scan saved as colour: equal channels
    msg = compressed_image_message(bins, 3.25, "r", types)
    msg.data = types.byte_array(grey3.tobytes())
    np.testing.assert_array_equal(radar.polar_image_array(msg), bins)


def test_bad_compressed_scans_name_the_field_and_value():
    from radar_lidar_calib.messages import compressed_image_message

    types = message_types("rosbags")
    bins = (np.random.default_rng(1).random((60, 40)) * 255).astype(np.uint8)
    msg = compressed_image_message(bins, 1.0, "r", types)
    msg.data = types.byte_array(b"\x89PNG garbage")
    with pytest.raises(DecodeError, match=r"/radar/polar/compressed: data = 12 bytes of format 'mono8; png"):
        radar.scan_from_image_msg(msg, PRESETS["mulran"], "/radar/polar/compressed")
    colour = np.dstack([bins, bins[::-1], bins])
    msg.data = types.byte_array(cv2.imencode(".png", colour)[1].tobytes())
    with pytest.raises(DecodeError, match=r"format = .*3 different channels.*one-channel"):
        radar.scan_from_image_msg(msg, PRESETS["mulran"])
    msg.format = "16UC1; compressedDepth png"
    with pytest.raises(DecodeError, match="not compressedDepth"):
        radar.scan_from_image_msg(msg, PRESETS["mulran"])
    with_meta = raw_polar(PRESETS["oxford"], [])
    jpeg = compressed_image_message(with_meta, 1.0, "r", types, "jpeg")
    with pytest.raises(DecodeError, match="format = mono8; jpeg compressed .*garbles the Navtech metadata"):
        radar.scan_from_image_msg(jpeg, PRESETS["oxford"])
    jpeg.format = "png"  # a format that says otherwise: the data's JPEG marker tells
    with pytest.raises(DecodeError, match="garbles the Navtech metadata"):
        radar.scan_from_image_msg(jpeg, PRESETS["oxford"])


# ------------------------------------------------------------------ seam, partial sweeps, units


def _reference_backward(polar, layout, grid):
    """Brute-force bilinear sampling with azimuth wrap-around, straight from the documented geometry."""
    n_az, n_bins = polar.shape
    centres = grid.cell_centres()
    r = np.hypot(centres[..., 0], centres[..., 1])
    theta = np.arctan2(centres[..., 1], centres[..., 0])
    v = np.mod(layout.direction_sign * (theta - layout.azimuth_offset), 2 * np.pi) / (2 * np.pi / n_az)
    u = (r - layout.range_offset) / layout.range_resolution - 0.5
    v0, u0 = np.floor(v).astype(int), np.floor(u).astype(int)
    fv, fu = v - v0, u - u0
    out = np.zeros(r.shape)
    for dv, du, w in ((0, 0, (1 - fv) * (1 - fu)), (1, 0, fv * (1 - fu)), (0, 1, (1 - fv) * fu), (1, 1, fv * fu)):
        uu = u0 + du
        ok = (uu >= 0) & (uu < n_bins)
        out += np.where(ok, w * polar[(v0 + dv) % n_az, np.clip(uu, 0, n_bins - 1)], 0)
    return out, r


@pytest.mark.parametrize("direction", ["cw", "ccw"])
@pytest.mark.parametrize("offset", [0.0, 0.3, 2.5, -1.0])
def test_backward_matches_a_wrap_aware_reference(direction, offset):
    layout = RadarLayout("azimuth_rows", 0, 0.2, 0.0, 0.25, "start", direction, offset)
    polar = np.random.default_rng(7).random((A, 400)).astype(np.float32)
    scan = scan_from_array(polar, layout, stamp=0.0)
    grid = BevGrid(200, 200, 0.5)
    ref, r = _reference_backward(polar, layout, grid)
    inside = r > 1.0  # the centre cell samples below the first bin centre differently
    np.testing.assert_allclose(polar_to_bev(scan, grid, "backward")[inside], ref[inside], atol=1e-4)


def test_backward_leaves_an_unobserved_sector_empty():
    img = raw_polar(PRESETS["oxford"], [])[:100]  # a quarter turn
    img[:, 11:] = 200
    scan = scan_from_array(img, PRESETS["oxford"])
    r = np.hypot(*np.moveaxis(GRID.cell_centres(), -1, 0))
    ring = (r > 5) & (r < 60)
    for prop in ("forward", "backward"):
        lit = np.mean(polar_to_bev(scan, GRID, prop)[ring] > 0)
        assert 0.15 < lit < 0.3, (prop, lit)


def test_range_bins_are_sampled_at_their_centres():
    layout = RadarLayout("azimuth_rows", 0, 0.25, -0.31, 0.25, "start", "ccw", 0.0)
    scan = scan_from_array(raw_polar(layout, [(0, 100)]), layout, stamp=0.0)
    assert scan.ranges[0] == pytest.approx(-0.31 + 0.125)
    pts = radar.radar_points(scan)
    np.testing.assert_allclose(pts.xy, [[-0.31 + 100.5 * 0.25, 0.0]], atol=1e-12)


def test_ns_metadata_and_short_images_get_their_time_unit():
    img = np.zeros((400, 11 + 3360), np.uint8)
    img[:, :8] = (1_600_000_000_000_000_000 + 625_000 * np.arange(400, dtype="<i8"))[:, None].view(np.uint8)
    img[:, 8:10] = (14 * np.arange(400)).astype("<u2")[:, None].view(np.uint8)
    assert radar.detect_preset(img) == "mulran_oxford_form"
    scan = scan_from_array(img, PRESETS["mulran_oxford_form"])
    assert scan.times[-1] - scan.times[0] == pytest.approx(399 * 0.25 / 400)
    assert scan.stamp == pytest.approx(1.6e9 + 399 * 0.25 / 400)  # MulRan: stamp = last azimuth
    short = raw_polar(PRESETS["oxford"], [])[:10]  # ten rows of µs times, 5.6 ms in all
    times = scan_from_array(short, PRESETS["oxford"]).times
    assert times[-1] - times[0] == pytest.approx(9 * 625e-6)


@pytest.mark.parametrize("kind", ["rclpy", "rosbags"])
def test_float_images_big_endian_and_negative_values(kind):
    types = message_types(kind)
    arr = np.linspace(-1, 2, 12 * 5, dtype=np.float32).reshape(12, 5)
    msg = types.Image(header=types.header(1.0, "r"), height=12, width=5, encoding="32FC1", is_bigendian=1,
                      step=20, data=types.byte_array(arr.astype(">f4").tobytes()))
    np.testing.assert_array_equal(radar.image_array(msg), arr)
    layout = RadarLayout("azimuth_rows", 0, 1.0, 0.0, 0.25, "start", "ccw", 0.0)
    scan = radar.scan_from_image_msg(msg, layout)
    np.testing.assert_array_equal(scan.intensity, np.maximum(arr, 0))  # 0 is "no return"
    np.testing.assert_allclose(radar.points_bev(radar.radar_points(scan), BevGrid(20, 20, 1.0)),
                               polar_to_bev(scan, BevGrid(20, 20, 1.0), "forward"))
