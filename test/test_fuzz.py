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

from hypothesis import event, given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from radar_lidar_calib.config import defaults, file_params, share_dir
from radar_lidar_calib.datasets.sources import bag_samples, MAX_ACCEL, MAX_GYRO, MessageDecoder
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


def decoded(params: dict, sensor: str, msg, topic: str, counts: Counter, name: str, what: str, valid: bool = True):
    """The decoder's sample of ``msg``, or None once its DecodeError is checked (it names the
    topic; an unperturbed, ``valid`` message must not be refused)."""
    try:
        return MessageDecoder(params)(sensor, msg, topic)
    except DecodeError as exc:
        assert str(exc).startswith(topic + ": ")
        assert what != "none" or not valid, f"a valid message was refused: {exc}"
        outcome(counts, name, "refused", what)
        return None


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
        scan = decoded(defaults(), "lidar", msg, "/lidar/points", counts, "PointCloud2", what, len(expected) > 0)
        if scan is None:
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


# --------------------------------------------------------------------------- PCD files

PCD_CODES = {"f4": ("F", 4), "f8": ("F", 8), "u1": ("U", 1), "u2": ("U", 2), "u4": ("U", 4), "i2": ("I", 2),
             "i4": ("I", 4), "u8": ("U", 8), "i8": ("I", 8), "i1": ("I", 1)}
PCD_PERTURBATIONS = ("truncate", "no_data_line", "compressed", "bad_type", "wide_x", "no_z")


@st.composite
def pcd_files(draw, what: str):
    """(file bytes, expected xyz, expected times relative to the stamp or None): a PCD v0.7 file
    with x, y, z and some of intensity, a time field, padding and a multi-count field."""
    fields = [(a, draw(st.sampled_from(["f4", "f8"])), 1) for a in "xyz"]
    if draw(st.booleans()):
        fields.append(("intensity", draw(st.sampled_from(["f4", "u1", "u2", "f8"])), 1))
    time_name = draw(st.sampled_from([None, "t", "time"]))
    if time_name:
        fields.append((time_name, {"t": "u4", "time": "f4"}[time_name], 1))
    if draw(st.booleans()):
        fields.append(("normal", "f4", 3))  # read past, not used
    if draw(st.booleans()):
        fields.append(("_", "u1", draw(st.integers(1, 4))))  # padding
    fields = draw(st.permutations(fields))
    n = draw(st.integers(1, 30))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    dtype = np.dtype([(name if name != "_" else "pad", "<" + code, (count,) if count > 1 else ())
                      for name, code, count in fields])
    arr = np.zeros(n, dtype)
    for name, code, count in fields:
        if name in "xyz":
            arr[name] = np.round(rng.uniform(-80, 80, n), 3)
        elif name == "t":
            arr[name] = rng.integers(0, 100_000_000, n)
        elif name == "time":
            arr[name] = np.round(rng.uniform(0, 0.1, n), 4)
        elif name == "intensity":
            arr[name] = rng.integers(0, 200, n)
    ascii_mode = draw(st.booleans())
    mode = "ascii" if ascii_mode else "binary"
    kinds = [PCD_CODES[c] for _, c, _ in fields]
    if what == "bad_type":
        kinds[draw(st.integers(0, len(kinds) - 1))] = ("F", 2)
    names = [name for name, _, _ in fields]
    counts = [count for _, _, count in fields]
    if what == "wide_x":
        counts[names.index("x")] = 2
    if what == "no_z":
        names[names.index("z")] = "w"
    head = ["# .PCD v0.7 - Point Cloud Data file format", "VERSION 0.7", "FIELDS " + " ".join(names),
            "SIZE " + " ".join(str(k[1]) for k in kinds), "TYPE " + " ".join(k[0] for k in kinds),
            "COUNT " + " ".join(map(str, counts)), f"WIDTH {n}", "HEIGHT 1", "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {n}",
            "DATA " + ("binary_compressed" if what == "compressed" else mode)]
    if what == "no_data_line":
        head = head[:-1]
    text = "\n".join(head) + "\n"
    if ascii_mode:
        lines = [" ".join(str(v) for name in dtype.names for v in np.atleast_1d(arr[k][name]).tolist()) for k in range(n)]
        body = "\n".join(lines) + "\n"
        blob = (text + body).encode()
    else:
        blob = text.encode() + arr.tobytes()
    if what == "truncate":
        if ascii_mode:
            what = "none"  # a shorter text is a valid file of fewer points
        else:
            blob = blob[: len(blob) - draw(st.integers(1, arr.itemsize * n))]
    xyz = np.stack([arr[a].astype(np.float64) for a in "xyz"], axis=1)
    rel = None if time_name is None else arr[time_name].astype(np.float64) * (1e-9 if time_name == "t" else 1.0)
    return blob, xyz, rel, what


@pytest.mark.parametrize("what", ("none",) + PCD_PERTURBATIONS)
def test_pcd_files_decode_to_what_was_written_or_one_error(what, tmp_path_factory):
    import tempfile

    from radar_lidar_calib.lidar import read_lidar_file

    counts = Counter()
    folder = tmp_path_factory.mktemp("pcd")

    @examples(what)
    @given(pcd=pcd_files(what))
    def run(pcd):
        blob, xyz, rel, kind = pcd
        with tempfile.NamedTemporaryFile(suffix=".pcd", dir=folder, delete=False) as f:
            f.write(blob)
        try:
            scan = read_lidar_file(f.name, stamp=T0)
        except DecodeError as exc:
            assert str(exc).startswith(f.name + ": ")
            assert kind != "none", f"a valid file was refused: {exc}"
            outcome(counts, "PCD file", "refused", kind)
            return
        assert kind == "none", kind
        assert np.allclose(scan.xyz, xyz, rtol=0, atol=1e-4) and len(scan.times) == len(xyz)
        if rel is not None:
            assert np.allclose(scan.times - T0, rel, rtol=0, atol=1e-6)
        outcome(counts, "PCD file", "decoded", kind)

    run()
    if what == "none":
        assert decoded_share(counts) == 1, counts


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
        scan = decoded(params, "radar", msg, "/radar/polar", counts, f"Navtech radar ({config})", what)
        if scan is None:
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


COMPRESSED_PERTURBATIONS = ("truncate", "flip", "garbage", "colour")


@pytest.mark.parametrize("what", ("none",) + COMPRESSED_PERTURBATIONS)
def test_compressed_radar_decodes_to_its_image_or_one_error(what):
    """CompressedImage radar (MulRan's layout): a PNG decodes to exactly its image; cut, flipped or
    garbage bytes and colour images are one DecodeError naming the topic."""
    import cv2

    params, counts = defaults(), Counter()

    # a colour image of one row has channels that agree (it decodes): hypothesis draws that edge often,
    # and 15 or more of the 30 colour examples once, so colour images have two rows or more
    @examples(what)
    @given(width=st.integers(1, 40), height=st.integers(2 if what == "colour" else 1, 40), deep=st.booleans(),
           seed=st.integers(0, 2**32 - 1), cut=st.floats(0.05, 0.95))
    def run(width, height, deep, seed, cut):
        rng = np.random.default_rng(seed)
        image = rng.integers(1, 65535 if deep else 255, (height, width)).astype(np.uint16 if deep else np.uint8)
        data = cv2.imencode(".png", np.dstack([image, image[::-1], image]) if what == "colour" else image)[1].tobytes()
        if what == "truncate":
            data = data[: int(len(data) * cut)]
        elif what == "flip":  # a byte inside the image data, past the header (CRC-checked)
            k = 40 + int((len(data) - 52) * cut)
            data = data[:k] + bytes([data[k] ^ 0x5A]) + data[k + 1:]
        elif what == "garbage":
            data = rng.integers(0, 256, int(200 * cut), dtype=np.uint8).tobytes()
        msg = NS(header=header(), format="mono8; png compressed", data=data)
        scan = decoded(params, "radar", msg, "/radar/polar/compressed", counts, "compressed radar (MulRan)", what)
        if scan is None:
            return
        outcome(counts, "compressed radar (MulRan)", "decoded", what)
        assert what in ("none", "flip")
        np.testing.assert_allclose(scan.intensity, image.T / np.iinfo(image.dtype).max, rtol=1e-6)

    run()
    assert decoded_share(counts) > 0.95 if what == "none" else decoded_share(counts) < 0.5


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
        sample = decoded(defaults(), "imu", imu, "/imu/data", counts, "IMU", what)
        if sample is None:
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
        sample = decoded(defaults(), "odom", odom, "/odom", counts, "Odometry", what)
        if sample is None:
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
