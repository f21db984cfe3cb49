"""Fuzzing the decoders with hypothesis: whatever arrives, a decoder returns a sample or raises
one DecodeError (the message users see) -- never another exception (issue 8)."""
from types import SimpleNamespace as NS

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from radar_lidar_calib.config import defaults, file_params, share_dir
from radar_lidar_calib.datasets.sources import MessageDecoder, bag_samples
from radar_lidar_calib.errors import BadInput, DecodeError

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
STAMP = NS(sec=1_600_000_000, nanosec=5)


def header():
    return NS(stamp=STAMP, frame_id="f")


fields = st.lists(st.builds(lambda name, offset, datatype, count: NS(name=name, offset=offset, datatype=datatype,
                                                                     count=count),
                            st.sampled_from(["x", "y", "z", "intensity", "t", "time", "timestamp", "ring"]),
                            st.integers(0, 40), st.integers(0, 10), st.integers(0, 3)), max_size=7)


@SETTINGS
@given(fields=fields, point_step=st.integers(-4, 64), width=st.integers(0, 20), height=st.integers(0, 3),
       extra=st.integers(-8, 64), big=st.booleans(), data=st.binary(max_size=2048))
def test_pointcloud2_decoding_never_raises_anything_but_a_decode_error(fields, point_step, width, height, extra, big,
                                                                       data):
    msg = NS(header=header(), fields=fields, point_step=point_step, row_step=max(width * point_step + extra, 0),
             width=width, height=height, is_bigendian=big, is_dense=False, data=data)
    try:
        scan = MessageDecoder(defaults())("lidar", msg, "/lidar/points")
    except DecodeError as exc:
        assert str(exc).startswith("/lidar/points: ")
    else:
        assert len(scan.xyz) and np.all(np.isfinite(scan.xyz)) and len(scan.times) == len(scan.xyz)


encodings = st.sampled_from(["mono8", "8UC1", "mono16", "16UC1", "32FC1", "rgb8", "bgr8", "", "mono32"])


@pytest.mark.parametrize("config", ["default.yaml", "oxford.yaml", "boreas_rt.yaml"])
@SETTINGS
@given(encoding=encodings, width=st.integers(0, 40), height=st.integers(0, 40), pad=st.integers(-4, 8),
       big=st.booleans(), data=st.binary(max_size=4096))
def test_radar_image_decoding_never_raises_anything_but_a_decode_error(config, encoding, width, height, pad, big,
                                                                       data):
    params = {**defaults(), **file_params(share_dir() / "config" / config)}
    msg = NS(header=header(), encoding=encoding, width=width, height=height, step=max(width + pad, 0),
             is_bigendian=big, data=data)
    try:
        scan = MessageDecoder(params)("radar", msg, "/radar/polar")
    except DecodeError as exc:
        assert str(exc).startswith("/radar/polar: ")
    else:
        assert scan.intensity.ndim == 2 and np.all(np.isfinite(scan.times))


numbers = st.floats(allow_nan=True, allow_infinity=True, width=64)


@SETTINGS
@given(gyro=st.tuples(numbers, numbers, numbers), accel=st.tuples(numbers, numbers, numbers),
       position=st.tuples(numbers, numbers, numbers), quat=st.tuples(numbers, numbers, numbers, numbers))
def test_imu_and_odometry_decoding_never_raises_anything_but_a_decode_error(gyro, accel, position, quat):
    v3 = lambda v: NS(x=v[0], y=v[1], z=v[2])  # noqa: E731
    decode = MessageDecoder(defaults())
    imu = NS(header=header(), angular_velocity=v3(gyro), linear_acceleration=v3(accel),
             orientation=NS(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=[-1.0] + [0.0] * 8)
    try:
        decode("imu", imu, "/imu/data")
    except DecodeError as exc:
        assert str(exc).startswith("/imu/data: ")
    q = NS(x=quat[0], y=quat[1], z=quat[2], w=quat[3])
    odom = NS(header=header(), child_frame_id="base_link",
              pose=NS(pose=NS(position=v3(position), orientation=q)),
              twist=NS(twist=NS(linear=v3((0.0, 0.0, 0.0)), angular=v3((0.0, 0.0, 0.0)))))
    try:
        sample = decode("odom", odom, "/odom")
    except DecodeError as exc:
        assert str(exc).startswith("/odom: ")
    else:
        assert np.all(np.isfinite(sample.T_frame_child))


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
