"""Fuzzing the decoders with hypothesis.

Each decoder is fed valid messages (plausible field layouts, Navtech metadata, IMU and odometry
values), some of them perturbed in one way (an offset, a step, a size, a value). Whatever arrives,
a decoder returns a sample or raises one DecodeError naming the topic -- never another exception.
Every accepted sample is checked (finite, within limits, the right number of points), an
unperturbed message must decode to exactly what was put in, and each test asserts that a good share
of its examples decoded (the share is a hypothesis event: ``pytest test/test_fuzz.py
--hypothesis-show-statistics``)."""
from collections import Counter
from types import SimpleNamespace as NS

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from radar_lidar_calib.config import defaults, file_params, share_dir
from radar_lidar_calib.datasets.sources import MAX_ACCEL, MAX_GYRO, MessageDecoder, bag_samples
from radar_lidar_calib.errors import BadInput, DecodeError
from radar_lidar_calib.lidar import DTYPE_POINTFIELD, MAX_POINT_TIME_OFFSET
from radar_lidar_calib.messages import stamp_seconds
from radar_lidar_calib.radar import RadarLayout

SETTINGS = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def examples(what: str) -> settings:
    """Hypothesis settings for one kind of example: many valid ones, fewer of each perturbation."""
    return settings(SETTINGS, max_examples=150 if what == "none" else 30)
STAMP = NS(sec=1_600_000_000, nanosec=5)
T0 = stamp_seconds(STAMP)


def header():
    return NS(stamp=STAMP, frame_id="f")


def decoded_share(counts: Counter) -> float:
    return counts["decoded"] / max(sum(counts.values()), 1)


def outcome(counts: Counter, name: str, result: str, perturbation: str = "none"):
    """Count an example's ``result`` (decoded | refused), for the test's own share and the run's
    summary (conftest: all examples, and the unperturbed ones)."""
    from conftest import FUZZ_OUTCOMES

    counts[result] += 1
    total = FUZZ_OUTCOMES.setdefault(name, Counter())
    total[result] += 1
    if perturbation == "none":
        total["valid " + result] += 1
    event(f"{name}: {result}")


# --------------------------------------------------------------------------- PointCloud2

TIME_CODES = {"t": "u4", "time": "f4", "timestamp": "f8"}
CLOUD_PERTURBATIONS = ("truncate", "offset", "point_step", "row_step", "datatype", "count", "drop", "height",
                       "all_nan", "time_far")


#: perturbations a decoder must refuse; the others (a field moved within its point, an unread
#: field's type or count) it cannot tell from the layout, and what it decodes must still be sane
CLOUD_REFUSED = ("truncate", "point_step", "row_step", "drop", "height", "all_nan", "time_far")


@st.composite
def clouds(draw, what: str):
    """(message, expected xyz of the finite points): a plausible cloud, broken once as ``what`` says."""
    formats = [(axis, draw(st.sampled_from(["f4", "f8"]))) for axis in "xyz"]
    if draw(st.booleans()):
        formats.append(("intensity", draw(st.sampled_from(["f4", "u1", "u2", "f8"]))))
    time_name = draw(st.sampled_from(["t", "time", "timestamp"] + ([] if what == "time_far" else [None])))
    if time_name:
        formats.append((time_name, TIME_CODES[time_name]))
    if draw(st.booleans()):
        formats.append(("ring", "u2"))
    formats = draw(st.permutations(formats))
    offsets, end = [], 0
    for _, code in formats:
        end += draw(st.integers(0, 4))  # padding before the field
        offsets.append(end)
        end += np.dtype(code).itemsize
    point_step = end + draw(st.integers(0, 8))
    height, width = draw(st.integers(1, 3)), draw(st.integers(1, 24))
    row_step = width * point_step + draw(st.sampled_from([0, 0, 4, 13]))
    big = draw(st.booleans())
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    order = ">" if big else "<"
    dtype = np.dtype({"names": [n for n, _ in formats], "formats": [order + c for _, c in formats],
                      "offsets": offsets, "itemsize": point_step})
    n = height * width
    arr = np.zeros(n, dtype)
    xyz = rng.uniform(-120, 120, (n, 3))
    xyz[rng.random(n) < draw(st.sampled_from([0.0, 0.0, 0.3]))] = np.nan  # a non-dense cloud
    for axis, name in enumerate("xyz"):
        arr[name] = xyz[:, axis]
    if "intensity" in dtype.names:
        arr["intensity"] = rng.uniform(0, 250, n)
    if time_name == "t":
        arr["t"] = rng.integers(0, 100_000_000, n)
    elif time_name == "time":
        arr["time"] = rng.uniform(-0.1, 0.1, n)
    elif time_name == "timestamp":
        arr["timestamp"] = rng.uniform(0, 0.1, n) + (T0 if draw(st.booleans()) else 0.0)
    rows = np.zeros((height, row_step), np.uint8)
    rows[:, : width * point_step] = np.frombuffer(arr.tobytes(), np.uint8).reshape(height, width * point_step)
    fields = [NS(name=name, offset=o, datatype=DTYPE_POINTFIELD[np.dtype(c).str[1:]], count=1)
              for (name, c), o in zip(formats, offsets)]
    msg = NS(header=header(), fields=fields, point_step=point_step, row_step=row_step, width=width, height=height,
             is_bigendian=big, is_dense=bool(np.isfinite(xyz).all()), data=rows.tobytes())
    # the values as the decoder must read them (float32 fields round)
    expected = np.stack([arr[a].astype(np.float64) for a in "xyz"], axis=1)
    expected = expected[np.isfinite(expected).all(axis=1)]
    field = draw(st.sampled_from(fields))
    if what == "truncate":
        msg.data = msg.data[: draw(st.integers(0, len(msg.data) - 1))]
    elif what == "offset":
        field.offset = draw(st.sampled_from([point_step - 1, point_step, point_step + 7, field.offset + 1]))
    elif what == "point_step":
        msg.point_step = draw(st.integers(-4, end - 1))
    elif what == "row_step":
        msg.row_step = draw(st.integers(0, width * point_step - 1))
    elif what == "datatype":
        field.datatype = draw(st.sampled_from([0, 9, 200]))
    elif what == "count":
        field.count = draw(st.sampled_from([0, 2, 3]))
    elif what == "drop":
        axis = draw(st.sampled_from("xyz"))
        msg.fields = [f for f in fields if f.name != axis]
    elif what == "height":
        msg.height = height + draw(st.integers(1, 3))
    elif what == "all_nan":
        bad = arr.copy()
        bad["x"] = np.nan
        rows[:, : width * point_step] = np.frombuffer(bad.tobytes(), np.uint8).reshape(height, -1)
        msg.data = rows.tobytes()
    elif what == "time_far":
        far = arr.copy()
        far[time_name] = {"t": 4_000_000_000, "time": -30.0, "timestamp": T0 + 3600.0}[time_name]
        rows[:, : width * point_step] = np.frombuffer(far.tobytes(), np.uint8).reshape(height, -1)
        msg.data = rows.tobytes()
    return msg, expected


@pytest.mark.parametrize("what", ("none",) + CLOUD_PERTURBATIONS)
def test_pointcloud2_decoding_of_plausible_and_perturbed_clouds(what):
    counts = Counter()

    @examples(what)
    @given(cloud=clouds(what))
    def run(cloud):
        msg, expected = cloud
        try:
            scan = MessageDecoder(defaults())("lidar", msg, "/lidar/points")
        except DecodeError as exc:
            assert str(exc).startswith("/lidar/points: ")
            assert what != "none" or not len(expected), f"a valid cloud was refused: {exc}"
            outcome(counts, "PointCloud2", "refused", what)
            return
        assert what not in CLOUD_REFUSED, what
        n = len(scan.xyz)
        assert n and np.all(np.isfinite(scan.xyz)) and len(scan.times) == len(scan.intensity) == n
        assert n <= int(msg.width) * int(msg.height)
        assert np.all(np.isfinite(scan.times)) and np.abs(scan.times - T0).max() <= MAX_POINT_TIME_OFFSET
        if what == "none":  # every finite point, exactly as put in
            assert n == len(expected) and np.array_equal(scan.xyz, expected)
        outcome(counts, "PointCloud2", "decoded", what)

    run()
    if what == "none":  # all but the clouds drawn without a finite point
        assert decoded_share(counts) > 0.8, counts


# --------------------------------------------------------------------------- radar, Navtech metadata

RADAR_PERTURBATIONS = ("time_back", "encoder_range", "encoder_still", "unit", "narrow", "dtype", "step", "truncate",
                       "zeros", "one_row", "encoding")


@st.composite
def navtech_images(draw, what: str):
    """(message, times s, encoder counts, bins): a plausible Navtech scan, broken once as ``what`` says."""
    rows, n_bins = draw(st.integers(2, 48)), draw(st.integers(1, 40))
    unit = draw(st.sampled_from([1e-6, 1e-9]))  # Oxford/Boreas µs, MulRan's oxford form ns
    period = draw(st.floats(0.2, 0.5))
    azimuths = draw(st.sampled_from([400, 200]))
    step = 5600 // azimuths
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    start = 1_547_000_000 / unit
    raw = (start + np.cumsum(rng.integers(0, 3, rows)) + np.arange(rows) * (period / azimuths / unit)).astype(np.int64)
    encoder = (draw(st.integers(0, 5599)) + step * np.arange(rows)) % 5600
    bins = rng.integers(0, 256, (rows, n_bins), dtype=np.uint8)
    bins[0, 0] = 1 + bins[0, 0] % 255  # some return
    encoding, pad, item = draw(st.sampled_from(["mono8", "8UC1"])), draw(st.integers(0, 6)), 1
    if what == "time_back":
        i = draw(st.integers(1, rows - 1))
        raw[i] = raw[i - 1] - draw(st.integers(0, 10))
    elif what == "encoder_range":
        encoder[draw(st.integers(0, rows - 1))] = draw(st.integers(5600, 65535))
    elif what == "encoder_still":
        encoder[:] = encoder[0]
    elif what == "unit":
        raw = start + (raw - raw[0]) * 10_000_000  # a turn of weeks in µs, of hours in ns
    elif what == "zeros":
        bins[:] = 0
    elif what == "one_row":
        raw, encoder, bins = raw[:1], encoder[:1], bins[:1]
    image = np.zeros((len(raw), 11 + n_bins), np.uint8)
    image[:, 0:8] = raw.astype("<i8").view(np.uint8).reshape(-1, 8)
    image[:, 8:10] = encoder.astype("<u2").view(np.uint8).reshape(-1, 2)
    image[:, 10] = 1
    image[:, 11:] = bins
    width = image.shape[1]
    if what == "narrow":
        width = draw(st.integers(1, 11))
        image = image[:, :width]
    elif what == "dtype":
        encoding, item = "mono16", 2
        width = image.shape[1] // 2
        image = image[:, : 2 * width]
    padded = np.zeros((len(image), image.shape[1] + pad), np.uint8)
    padded[:, : image.shape[1]] = image
    msg = NS(header=header(), encoding=encoding, width=width, height=len(image), step=padded.shape[1],
             is_bigendian=False, data=padded.tobytes())
    if what == "step":
        msg.step = draw(st.integers(0, width * item - 1))
    elif what == "truncate":
        msg.data = msg.data[: draw(st.integers(0, len(msg.data) - 1))]
    elif what == "encoding":
        msg.encoding = draw(st.sampled_from(["rgb8", "bgr8", "", "mono32"]))
    return msg, raw * unit, encoder, bins


@pytest.mark.parametrize("what", ("none",) + RADAR_PERTURBATIONS)
@pytest.mark.parametrize("config", ["oxford.yaml", "boreas_rt.yaml"])
def test_navtech_radar_decoding_of_plausible_and_perturbed_scans(config, what):
    params = {**defaults(), **file_params(share_dir() / "config" / config)}
    layout = RadarLayout.from_params(params)
    counts = Counter()

    @examples(what)
    @given(image=navtech_images(what))
    def run(image):
        msg, times, encoder, bins = image
        try:
            scan = MessageDecoder(params)("radar", msg, "/radar/polar")
        except DecodeError as exc:
            assert str(exc).startswith("/radar/polar: ")
            assert what != "none", f"a valid scan was refused: {exc}"
            outcome(counts, f"Navtech radar ({config})", "refused", what)
            return
        assert what == "none", what  # each perturbation breaks the scan
        rows = int(msg.height)
        assert scan.intensity.ndim == 2 and scan.intensity.shape[0] == rows
        assert np.all(np.isfinite(scan.intensity)) and 0 <= scan.intensity.min() <= scan.intensity.max() <= 1
        assert scan.azimuths.shape == scan.times.shape == (rows,) and np.all(np.isfinite(scan.azimuths))
        assert np.all(np.diff(scan.times) > 0) and scan.times[-1] - scan.times[0] < 10.0
        if what == "none":  # exactly the scan put in: bins, metadata spacing on the stamp, encoder angles
            assert np.allclose(scan.intensity, bins / 255.0, rtol=0, atol=1e-6)
            assert np.allclose(np.diff(scan.times), np.diff(times), rtol=0, atol=1e-6)
            assert np.allclose(scan.azimuths, layout.azimuth_offset + np.unwrap(-2 * np.pi * encoder / 5600), atol=1e-9)
            where = {"start": 0, "end": -1}.get(layout.stamp)
            at = scan.times[where] if where is not None else 0.5 * (scan.times[0] + scan.times[-1])
            assert at == pytest.approx(T0, abs=1e-6)
        outcome(counts, f"Navtech radar ({config})", "decoded", what)

    run()
    assert decoded_share(counts) == (what == "none"), counts


ITEMSIZE = {"mono8": 1, "8UC1": 1, "mono16": 2, "16UC1": 2, "32FC1": 4}


@SETTINGS
@given(encoding=st.sampled_from([*ITEMSIZE, "rgb8", ""]), width=st.integers(0, 40), height=st.integers(0, 40),
       pad=st.sampled_from([0, 0, 3, -1]), short=st.sampled_from([0, 0, 0, 1]), big=st.booleans(),
       seed=st.integers(0, 2**32 - 1))
def test_radar_images_without_metadata_decode_to_bounded_scans_or_one_error(encoding, width, height, pad, short, big,
                                                                            seed):
    """MulRan's layout (range rows, one column per azimuth): images of any size and encoding, data
    a byte short or not; floats may be NaN or negative (no return)."""
    params = defaults()
    step = max(width * ITEMSIZE.get(encoding, 1) + pad, 0)
    data = np.random.default_rng(seed).integers(0, 256, max(step * height - short, 0), dtype=np.uint8).tobytes()
    msg = NS(header=header(), encoding=encoding, width=width, height=height, step=step, is_bigendian=big, data=data)
    what = "none" if encoding in ITEMSIZE and pad >= 0 and not short and width and height else "layout"
    try:
        scan = MessageDecoder(params)("radar", msg, "/radar/polar")
    except DecodeError as exc:
        assert str(exc).startswith("/radar/polar: ")
        outcome(Counter(), "radar without metadata (MulRan)", "refused", what)
        return
    outcome(Counter(), "radar without metadata (MulRan)", "decoded", what)
    assert encoding in ITEMSIZE and pad >= 0 and not short
    assert scan.intensity.shape == (width, height) and scan.times.shape == scan.azimuths.shape == (width,)
    assert np.all(np.isfinite(scan.intensity)) and scan.intensity.min() >= 0 and np.any(scan.intensity)
    assert encoding == "32FC1" or scan.intensity.max() <= 1
    assert np.all(np.diff(scan.times) > 0) and scan.times[-1] == pytest.approx(T0)


# --------------------------------------------------------------------------- IMU and odometry

wild = st.one_of(st.sampled_from([np.nan, np.inf, -np.inf, 1e3, -MAX_ACCEL - 1]), st.floats(allow_nan=True))


@pytest.mark.parametrize("what", ["none", "gyro", "accel", "quat"])
def test_imu_decoding_accepts_only_finite_samples_within_the_limits(what):
    counts = Counter()

    @examples(what)
    @given(gyro=st.lists(st.floats(-MAX_GYRO, MAX_GYRO), min_size=3, max_size=3),
           accel=st.lists(st.floats(-MAX_ACCEL, MAX_ACCEL), min_size=3, max_size=3),
           quat=st.one_of(st.none(), st.lists(st.floats(-1, 1), min_size=4, max_size=4)), axis=st.integers(0, 2),
           value=wild)
    def run(gyro, accel, quat, axis, value):
        if what in ("gyro", "accel"):
            {"gyro": gyro, "accel": accel}[what][axis] = value
        elif what == "quat" and quat is not None:
            quat[axis] = value
        v3 = lambda v: NS(x=v[0], y=v[1], z=v[2])  # noqa: E731
        q = quat or (0.0, 0.0, 0.0, 1.0)
        imu = NS(header=header(), angular_velocity=v3(gyro), linear_acceleration=v3(accel),
                 orientation=NS(x=q[0], y=q[1], z=q[2], w=q[3]),
                 orientation_covariance=[-1.0 if quat is None else 0.01] + [0.0] * 8)
        try:
            sample = MessageDecoder(defaults())("imu", imu, "/imu/data")
        except DecodeError as exc:
            assert str(exc).startswith("/imu/data: ")
            assert what != "none", f"a valid sample was refused: {exc}"
            outcome(counts, "IMU", "refused", what)
            return
        assert np.array_equal(sample.gyro, gyro) and np.array_equal(sample.accel, accel)
        assert np.abs(sample.gyro).max() <= MAX_GYRO and np.abs(sample.accel).max() <= MAX_ACCEL
        assert sample.orientation is None if quat is None else np.all(np.isfinite(sample.orientation))
        assert sample.stamp == T0
        outcome(counts, "IMU", "decoded", what)

    run()
    if what == "none":
        assert decoded_share(counts) == 1, counts


@pytest.mark.parametrize("what", ["none", "position", "quat", "twist"])
def test_odometry_decoding_accepts_only_finite_rigid_poses(what):
    counts = Counter()

    @examples(what)
    @given(position=st.lists(st.floats(-1e4, 1e4), min_size=3, max_size=3),
           quat=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.6),
           twist=st.lists(st.floats(-40, 40), min_size=3, max_size=3), axis=st.integers(0, 2), value=wild)
    def run(position, quat, twist, axis, value):
        if what != "none":
            {"position": position, "quat": quat, "twist": twist}[what][axis] = value
        v3 = lambda v: NS(x=v[0], y=v[1], z=v[2])  # noqa: E731
        q = NS(x=quat[0], y=quat[1], z=quat[2], w=quat[3])
        odom = NS(header=header(), child_frame_id="base_link", pose=NS(pose=NS(position=v3(position), orientation=q)),
                  twist=NS(twist=NS(linear=v3(twist), angular=v3((0.0, 0.0, 0.1)))))
        try:
            sample = MessageDecoder(defaults())("odom", odom, "/odom")
        except DecodeError as exc:
            assert str(exc).startswith("/odom: ")
            assert what != "none", f"a valid pose was refused: {exc}"
            outcome(counts, "Odometry", "refused", what)
            return
        assert 0.5 < np.linalg.norm(quat) < 2.0, quat  # a quaternion far from unit length is garbage, not a rotation
        T = sample.T_frame_child
        assert np.all(np.isfinite(T)) and np.array_equal(T[:3, 3], position)
        assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9) and np.linalg.det(T[:3, :3]) > 0
        assert np.all(np.isfinite(sample.linear)) and np.array_equal(sample.linear, twist)
        outcome(counts, "Odometry", "decoded", what)

    run()
    if what == "none":
        assert decoded_share(counts) == 1, counts


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(min_size=0, max_size=4096), name=st.sampled_from(["x.bag", "x.mcap", "x.db3"]))
def test_bag_reading_of_garbage_is_one_decode_error(tmp_path_factory, data, name):
    folder = tmp_path_factory.mktemp("bag")
    path = folder / name
    path.write_bytes(data)
    for target in (path, folder):
        with pytest.raises(DecodeError) as info:
            list(bag_samples(target, defaults(), bad=BadInput(lambda text: None)))
        assert str(target) in str(info.value)
