"""What fusion stacks receive, without rclpy: the whole transform with the rig's fixed parts, the
decision of what is published as accepted, and the forms users paste (parsed back)."""
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import yaml

from radar_lidar_calib.exports import sensor_kit_yaml, static_transform_lines, urdf, write_exports
from radar_lidar_calib.publication import Calibration, FixedParts, from_record, from_result, Publication, UNKNOWN_VARIANCE
from radar_lidar_calib.transforms import matrix_from_xyzrpy

PITCH = math.radians(2.0)
#: a radar 0.6 m below the LiDAR, pitched by 2 deg (CAD), at x 1.2 m, y -0.3 m, yaw 30 deg (estimated)
FIXED = FixedParts(z=-0.6, roll=0.0, pitch=PITCH, std=(0.01, 0.002, 0.003), known=True)
EST = (1.2, -0.3, math.radians(30.0))
COV = np.diag([0.02, 0.03, math.radians(0.05)]) ** 2


def _summary(x, y, yaw, se=(0.01, 0.01, 0.001), converged=True, tau=0.02, tau_std=0.003, n=50):
    return {"estimate": [x, y, yaw], "covariance": np.diag(np.square(se)).tolist(), "time_offset": tau,
            "time_offset_std": tau_std, "converged": converged, "pairs_total": n}


def test_the_whole_transform_is_the_estimate_composed_with_the_rigs_fixed_parts():
    cal = Calibration(*EST, COV, fixed=FIXED)
    c, s, cp, sp = math.cos(EST[2]), math.sin(EST[2]), math.cos(PITCH), math.sin(PITCH)
    # by hand: Trans(x, y, z) Rz(yaw) Ry(pitch)
    want = np.array([[c * cp, -s, c * sp, 1.2], [s * cp, c, s * sp, -0.3], [-sp, 0.0, cp, -0.6], [0, 0, 0, 1.0]])
    np.testing.assert_allclose(cal.matrix(), want, atol=1e-12)
    p = cal.matrix() @ [10.0, 0.0, 0.0, 1.0]  # a radar point 10 m ahead of it: 0.35 m lower for the pitch
    np.testing.assert_allclose(p[:3], [1.2 + 10 * c * cp, -0.3 + 10 * s * cp, -0.6 - 10 * sp], atol=1e-12)
    cov = cal.covariance6()
    np.testing.assert_allclose(np.diag(cov), [0.02 ** 2, 0.03 ** 2, 0.01 ** 2, 0.002 ** 2, 0.003 ** 2,
                                              math.radians(0.05) ** 2])
    assert np.diag(Calibration(*EST, COV).covariance6())[2:5].tolist() == [UNKNOWN_VARIANCE] * 3  # not given
    assert np.diag(Calibration(*EST).covariance6()).tolist() == [UNKNOWN_VARIANCE] * 6  # nothing known
    params = {"calibration.fixed": [-0.6, 0.0, PITCH], "calibration.fixed_std": [0.01, 0.002, 0.003]}
    assert FixedParts.from_params(params) == FIXED and not FixedParts.from_params({}).known


def test_only_an_accepted_calibration_is_published_and_only_when_it_moved():
    pub = Publication("accepted", FIXED)
    assert pub.state == "none" and pub.accepted is None
    assert pub.update(_summary(*EST, converged=False), 1.0) is None and pub.state == "calibrating"
    first = pub.update(_summary(*EST), 2.0)
    assert first is not None and first.source == "converged" and pub.state == "accepted"
    assert first.xyzrpy.tolist() == [1.2, -0.3, -0.6, 0.0, PITCH, EST[2]] and first.stamp == 2.0
    # the converged estimate moves by under half its standard error on every axis: nothing new goes out
    assert pub.update(_summary(1.2 + 0.004, -0.3 - 0.004, EST[2] + 0.0004, tau=0.0214), 3.0) is None
    assert pub.update(_summary(1.2 + 0.006, -0.3, EST[2]), 4.0).x == pytest.approx(1.206)  # x by 0.6 se
    assert pub.update(_summary(1.206, -0.3, EST[2], tau=0.022), 5.0).time_offset == 0.022  # the offset by 0.67 se
    assert pub.update(_summary(1.5, 0.0, EST[2], converged=False), 6.0) is None  # unconverged: kept
    assert pub.accepted.x == pytest.approx(1.206)
    pub.change()  # a detected change: the last accepted one stays, flagged
    assert pub.state == "change_pending" and pub.accepted.x == pytest.approx(1.206)
    assert pub.update(_summary(1.3, -0.25, EST[2], converged=False), 7.0) is None and pub.state == "change_pending"
    new = pub.update(_summary(1.3, -0.25, EST[2]), 8.0)  # the new segment converged
    assert new.x == 1.3 and pub.state == "accepted" and pub.record()["x"] == 1.3


def test_a_guess_or_a_restored_calibration_goes_out_at_start_and_the_first_convergence_replaces_it():
    guess = Calibration(*EST, source="initial_guess", fixed=FIXED)
    pub = Publication("accepted", FIXED, guess)
    assert pub.state == "accepted" and pub.accepted is guess and pub.record()["source"] == "initial_guess"
    assert pub.update(_summary(*EST, converged=False), 1.0) is None
    assert pub.update(_summary(*EST), 2.0).source == "converged"  # the same values, now converged
    record = pub.record()
    restored = from_record(record, FIXED)
    assert restored.source == "state_file" and restored.xyzrpy.tolist() == pub.accepted.xyzrpy.tolist()
    np.testing.assert_allclose(restored.standard_errors, pub.accepted.standard_errors)
    assert from_record({}, FIXED) is None


def test_the_running_policy_publishes_every_estimate():
    pub = Publication("running", FIXED)
    assert pub.update(_summary(*EST, converged=False), 1.0).source == "running"
    assert pub.update(_summary(1.2001, -0.3, EST[2]), 2.0).x == 1.2001
    with pytest.raises(ValueError, match="publish policy"):
        Publication("sometimes")


def _xyzrpy_of_origin(origin) -> np.ndarray:
    return np.array([float(v) for v in origin.get("xyz").split()] + [float(v) for v in origin.get("rpy").split()])


def test_the_pasted_forms_parse_back_to_the_whole_transform_with_the_time_offset(tmp_path):
    params = {"lidar_frame": "os_sensor", "radar_frame": "navtech", "base_frame": "base_link",
              "lidar.mount": [1.7, -0.02, 1.8, 0.01, -0.02, math.radians(179.7)]}
    cal = Calibration(*EST, COV, time_offset=0.0312, time_offset_std=0.0021, source="converged", fixed=FIXED)
    T_base_lidar = matrix_from_xyzrpy(params["lidar.mount"])
    want = {("os_sensor", "navtech"): cal.matrix(), ("base_link", "navtech"): T_base_lidar @ cal.matrix()}
    # URDF: two fixed joints, origin xyz / rpy (fixed axes: R = Rz(yaw) Ry(pitch) Rx(roll), as ours)
    text = urdf(cal, params)
    joints = ET.fromstring(text).findall("joint")
    assert len(joints) == 2 and "+31.2 +- 2.1 ms" in text
    for j in joints:
        key = (j.find("parent").get("link"), j.find("child").get("link"))
        np.testing.assert_allclose(matrix_from_xyzrpy(_xyzrpy_of_origin(j.find("origin"))), want[key], atol=1e-9)
    # the sensor-kit YAML: parent -> child -> x, y, z, roll, pitch, yaw, and the time offset
    doc = yaml.safe_load(sensor_kit_yaml(cal, params))
    for (parent, child), T in want.items():
        v = doc[parent][child]
        np.testing.assert_allclose(matrix_from_xyzrpy([v[k] for k in ("x", "y", "z", "roll", "pitch", "yaw")]), T,
                                   atol=1e-9)
        assert v["time_offset"] == 0.0312 and v["time_offset_std"] == 0.0021
    # static_transform_publisher: Jazzy's flags
    lines = static_transform_lines(cal, params).splitlines()
    assert lines[0].startswith("#") and "+31.2 +- 2.1 ms" in lines[0]
    for line in lines[1:]:
        words = line.split()
        flag = {words[i][2:]: words[i + 1] for i in range(len(words) - 1) if words[i].startswith("--")}
        v = [float(flag[k]) for k in ("x", "y", "z", "roll", "pitch", "yaw")]
        np.testing.assert_allclose(matrix_from_xyzrpy(v), want[(flag["frame-id"], flag["child-frame-id"])], atol=1e-9)
    paths = write_exports(tmp_path / "calib", cal, params)
    assert [p.name for p in paths] == ["calib.urdf.xacro", "calib_sensor_kit_calibration.yaml",
                                       "calib_static_transform_publisher.sh"]
    assert paths[0].read_text() == text


def test_a_result_json_gives_the_whole_calibration_and_says_whether_it_converged():
    result = {"x": 1.2, "y": -0.3, "yaw": EST[2], "covariance": COV.tolist(), "time_offset": 0.01,
              "time_offset_std": 0.002, "converged": False}
    cal = from_result(result, FIXED)
    assert cal.source == "not converged" and cal.xyzrpy[2] == -0.6
    assert from_result({**result, "converged": True}, FIXED).source == "converged"
    assert from_result({**result, "x": float("nan")}, FIXED) is None
