"""The ROS 2 nodes: parameters, remapping, state restore, and the whole graph with real processes."""
import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip("rclpy", reason="the ROS 2 wheels are the [ros] extra (make venv installs them)")

from radar_lidar_calib.config import defaults, write_param_file  # noqa: E402
from radar_lidar_calib.datasets.recording import write_recording  # noqa: E402
from radar_lidar_calib.datasets.simulator import SimConfig, Simulation  # noqa: E402
from radar_lidar_calib.errors import ConfigError  # noqa: E402
from radar_lidar_calib.pipeline import Calibrator, RANGE_BIAS  # noqa: E402
from radar_lidar_calib.state_file import read_state, VERSION, write_state  # noqa: E402
from radar_lidar_calib.statistics import Measurement, TABLE_COLUMNS  # noqa: E402

#: node processes at rate 1: run alone (conftest)
pytestmark = pytest.mark.serial

HERE = Path(__file__).resolve().parent
BIN = Path(sys.executable).parent


@pytest.fixture
def ros():
    def init(*ros_args):
        rclpy.init(args=["test", "--ros-args", *ros_args] if ros_args else ["test"])

    yield init
    rclpy.try_shutdown()


def test_parameters_from_a_file_with_descriptors_and_validation(ros, tmp_path):
    from radar_lidar_calib.nodes.calibration_node import CalibrationNode

    params = tmp_path / "p.yaml"
    write_param_file(params, {"bev.size": 200, "calibration.method": "phase", "lidar_frame": "os_sensor",
                              "calibration.initial_guess": [0.2, 0.0, -3.1], "node.input": "scans"})
    ros("--params-file", str(params), "-r", "/radar/polar:=/navtech/polar")
    node = CalibrationNode()
    try:
        assert node.params["bev.size"] == 200 and node.params["calibration.method"] == "phase"
        assert node.params["lidar_frame"] == "os_sensor" and node.cal.initial.tolist() == [0.2, 0.0, -3.1]
        assert node.params["radar.layout"] == defaults()["radar.layout"]  # not in the file: the default
        d = node.describe_parameter("bev.size")
        assert d.read_only and "pixels" in d.description
        d = node.describe_parameter("node.max_pending_pairs")
        assert d.integer_range[0].from_value == 1 and d.integer_range[0].to_value == 100
        assert not node.describe_parameter("node.debug_images").read_only
        # remapped: the radar subscription is on the new name, the others on their defaults
        topics = dict(node.get_topic_names_and_types())
        assert topics.get("/navtech/polar") == ["sensor_msgs/msg/Image"] and "/radar/polar" not in topics
        assert topics.get("/lidar/points") == ["sensor_msgs/msg/PointCloud2"]
        assert node.get_publishers_info_by_topic("/radar_lidar_calibration/extrinsic")
    finally:
        node.close()
        node.destroy_node()
    rclpy.try_shutdown()
    ros("-r", "/lidar/bev:=/os/bev")  # the default input: the BEV nodes' images and the trajectory
    node = CalibrationNode()
    try:
        topics = dict(node.get_topic_names_and_types())
        assert {"/radar/bev", "/radar/bev_raw", "/os/bev", "/trajectory/batch"} <= set(topics)
        assert "/lidar/points" not in topics and "/lidar/bev" not in topics
    finally:
        node.close()
        node.destroy_node()


def test_a_radar_remapped_onto_a_compressed_topic_is_read_as_compressed_images(ros):
    """image_transport's ``compressed`` radar (TOPIC/compressed): radar_bev_node and the
    calibration node (node.input scans) subscribe CompressedImage there and decode the scan the
    Image would give."""
    from radar_lidar_calib.messages import compressed_image_message, image_message, message_types
    from radar_lidar_calib.nodes.calibration_node import CalibrationNode
    from radar_lidar_calib.nodes.radar_bev_node import RadarBevNode

    ros("-r", "/radar/polar:=/navtech/polar/compressed", "-p", "node.input:=scans")
    radar_node, calib = RadarBevNode(), CalibrationNode()
    try:
        for node in (radar_node, calib):
            topics = dict(node.get_topic_names_and_types())
            assert topics.get("/navtech/polar/compressed") == ["sensor_msgs/msg/CompressedImage"]
        types = message_types("rclpy")
        polar = (np.random.default_rng(3).random((3360, 400)) ** 4 * 255).astype(np.uint8)  # MulRan: range rows
        radar_node.on_scan(compressed_image_message(polar, 5.0, "navtech", types))
        assert radar_node.counts["received"] == 1 and not radar_node.bad.counts
        scan = radar_node.pending[-1][1]
        want = radar_node.decode("radar", image_message(polar, 5.0, "navtech", types), "/navtech/polar")
        np.testing.assert_array_equal(scan.intensity, want.intensity)
        assert scan.stamp == want.stamp
    finally:
        calib.close()
        for n in (calib, radar_node):
            n.destroy_node()


@pytest.mark.parametrize("arg, message", [
    ("calibration.method:=icp", "expected one of ['mi', 'phase']"),
    ("node.max_pending_pairs:=0", "node.max_pending_pairs"),
    ("bev.resolution:=fast", "bev.resolution"),
])
def test_a_bad_parameter_is_one_clear_error_at_start(ros, arg, message):
    from radar_lidar_calib.nodes.calibration_node import CalibrationNode

    ros("-p", arg)
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        CalibrationNode()


def test_a_bad_parameter_exits_the_executable_with_one_line(tmp_path):
    out = subprocess.run([str(BIN / "calibration_node"), "--ros-args", "-p", "calibration.translator:=magic"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert "calibration.translator" in out.stderr and "magic" in out.stderr and "Traceback" not in out.stderr


def test_state_file_round_trip_restores_the_statistics(tmp_path):
    params = defaults()
    cal = Calibrator(params)
    rng = np.random.default_rng(0)
    for k in range(60):
        wild = k in (12, 30, 31)  # outside the gate: rejected online, and must stay rejected
        cal.stats.add(Measurement(float(k), 0.2 + 0.01 * rng.normal() + 3.0 * wild, 0.02 + 0.01 * rng.normal(),
                                  -3.12 + 0.001 * rng.normal(), 0.3, vx=-10.0 + rng.normal(), vy=0.1 * rng.normal(),
                                  wz=0.01 * rng.normal(), offset=0.001 * (k > 40), bias_x=0.01 * rng.normal(),
                                  bias_y=0.05 + 0.01 * rng.normal(), bias_yaw=1e-4 * rng.normal()))
    cal.stats.add(Measurement(60.0, float("nan"), 0.0, 0.0, 0.3))  # not finite: rejected, and kept as such
    path = write_state(tmp_path / "state.yaml", cal.result(), cal.state())
    r = cal.result()

    def flags(path):
        line = next(t for t in path.read_text().splitlines() if t.startswith("static_transform_publisher:"))
        words = line.split()
        return {words[i][2:]: words[i + 1] for i in range(len(words) - 1) if words[i].startswith("--")}

    f = flags(path)  # no accepted calibration: the running estimate, z, roll and pitch 0
    assert [float(f[k]) for k in ("x", "y", "yaw", "z", "roll", "pitch")] == [r["x"], r["y"], r["yaw"], 0, 0, 0]
    assert (f["frame-id"], f["child-frame-id"]) == ("lidar", "radar")
    accepted = {"x": 0.2, "y": 0.02, "z": -0.6, "roll": 0.0, "pitch": 0.035, "yaw": -3.12}
    f = flags(write_state(tmp_path / "accepted.yaml", r, {**cal.state(), "accepted": accepted}))
    assert {k: float(f[k]) for k in accepted} == accepted  # the accepted one, whole
    saved = read_state(path)
    table = cal.stats.table()  # every float comes back exactly, the NaN as NaN
    assert saved["measurements"].shape == (61, 13) and np.array_equal(saved["measurements"], table, equal_nan=True)
    again = Calibrator(params)
    again.restore(saved)
    a = cal.result()
    for b in (again.result(),):
        assert a["pairs_used"] == b["pairs_used"] == 57 and b["pairs_total"] == 61
        assert b["x"] == a["x"] and b["yaw"] == a["yaw"] and b["std"] == a["std"]
        assert b["time_offset"] == a["time_offset"] and b["covariance_with_time_offset"] == a["covariance_with_time_offset"]
        assert b["covariance"] == a["covariance"] and b["converged"] == a["converged"] is True
    # version 3 (no range-bias sensitivity): the same estimate, without the range-bias term
    columns = "measurement_columns: [" + ", ".join(TABLE_COLUMNS) + "]"
    v3 = tmp_path / "v3.yaml"
    v3.write_text(path.read_text().replace(f"version: {VERSION}", "version: 3").replace(
        columns, "measurement_columns: [" + ", ".join(TABLE_COLUMNS[:10]) + "]").split("measurements: |")[0]
        + "measurements: |\n" + "".join("  " + ",".join(repr(v) for v in row[:5]) + f",{int(row[5])},"
                                        + ",".join(repr(v) for v in row[6:10]) + "\n" for row in table.tolist()))
    before = Calibrator(params)
    before.restore(read_state(v3))
    b3 = before.result()
    assert b3["pairs_used"] == 57 and (b3["x"], b3["y"], b3["yaw"]) == (a["x"], a["y"], a["yaw"])
    assert a["range_bias_sensitivity"][1] > 0.04 and b3["range_bias_sensitivity"] == [0.0, 0.0, 0.0]
    assert b3["covariance"][1][1] == pytest.approx(a["covariance"][1][1] - (RANGE_BIAS * a["range_bias_sensitivity"][1])
                                                   ** 2, rel=1e-3)
    # older versions (1: YAML lists, with and without the decisions; 2: no twist) restore as measurements
    # without a time-offset term: as a calibration of those rows alone gives
    plain = Calibrator(params)
    for m in cal.stats.measurements:
        plain.stats.add(Measurement(m.stamp, m.x, m.y, m.yaw, m.score, vx=0.0, vy=0.0, wz=0.0))
    doc = yaml.safe_load(path.read_text())
    v1 = [[None if not np.isfinite(v) else float(v) for v in row[:6]] for row in table.tolist()]
    older = []
    for rows in (v1, [r[:5] for r in v1]):
        old = tmp_path / f"v1_{len(rows[0])}.yaml"
        old.write_text(yaml.safe_dump({"version": 1, "T_lidar_radar": doc["T_lidar_radar"],
                                       "state": {**doc["state"], "measurements": rows}}))
        older.append(Calibrator(params))
        older[-1].restore(read_state(old))
    v2 = tmp_path / "v2.yaml"
    v2.write_text(path.read_text().replace(f"version: {VERSION}", "version: 2").replace(
        columns,
        "measurement_columns: [stamp, x, y, yaw, score, accepted]").split("measurements: |")[0]
        + "measurements: |\n" + "".join("  " + ",".join(repr(v) for v in row[:5]) + f",{int(row[5])}\n"
                                        for row in table.tolist()))
    older.append(Calibrator(params))
    older[-1].restore(read_state(v2))
    p = plain.result()
    assert p["converged"] is True and p["pairs_used"] == 57
    for b in (c.result() for c in older):
        assert b["pairs_used"] == 57 and b["pairs_total"] == 61
        assert b["x"] == p["x"] and b["yaw"] == p["yaw"] and b["covariance"] == p["covariance"]

    assert [m.accepted for m in again.stats.measurements] == [m.accepted for m in cal.stats.measurements]
    assert np.array_equal(np.array(again.stats._history), np.array(cal.stats._history))  # the convergence rule's input
    assert again.frontend.estimate == tuple(a[k] for k in ("x", "y", "yaw"))  # the radar deskews at once
    assert again.bootstrap is None
    (tmp_path / "junk.yaml").write_text("hello: [1, 2\n")
    with pytest.raises(ConfigError, match="junk.yaml: not a radar_lidar_calib state file"):
        read_state(tmp_path / "junk.yaml")
    head, rows = path.read_text().split("\nmeasurements: |\n")
    (tmp_path / "short.yaml").write_text(head + "\nmeasurements: |\n" + rows.split("\n", 1)[0].rsplit(",", 1)[0]
                                         + "\n" + rows.split("\n", 1)[1])  # a row without a column
    with pytest.raises(ConfigError, match="short.yaml: not a radar_lidar_calib state file"):
        read_state(tmp_path / "short.yaml")
    assert read_state(tmp_path / "missing.yaml") is None


def _start(name, *args, log):
    return subprocess.Popen([str(BIN / name), *args], stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def _listen(timeout=150.0):
    out = subprocess.run([sys.executable, str(HERE / "helpers" / "extrinsic_listener.py"), str(timeout)],
                         capture_output=True, text=True, timeout=timeout + 60)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _teardown(procs, listener, logs):
    _stop(procs)
    if listener.poll() is None:
        listener.kill()
    for f in logs.values():
        f.close()


def _stop(procs):
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)


def test_nodes_as_processes_calibrate_a_played_bag_and_restore_after_sigkill(tmp_path):
    """The four nodes as processes with the default parameters (the sensor-data QoS, two pending
    pairs, no initial guess: the bootstrap), a bag played at rate 1: the first estimate soon after
    the first pair's data, pairs registered (the oldest waiting dropped when the machine is
    slower than the radar), no radar scan and at most one LiDAR scan lost;
    then a SIGKILL, and the restarted node goes on from the state file."""
    sim = Simulation(SimConfig(scene="street_canyon", duration=10.0, seed=7))
    write_recording(sim, tmp_path / "rec", "mcap", progress=False)
    truth = sim.ground_truth(rate=1.0)["T_lidar_radar"]
    state = tmp_path / "state.yaml"
    ros_args = ["--ros-args", "--params-file", str(tmp_path / "rec" / "params.yaml")]
    calib_args = ros_args + ["-p", f"node.state_file:={state}", "-p", "node.state_period:=1.0"]
    names = ("trajectory_node", "radar_bev_node", "lidar_bev_node", "calibration_node", "calibration_node_2")
    logs = {n: open(tmp_path / f"{n}.log", "w") for n in names}
    procs = [_start(n, *ros_args, log=logs[n]) for n in ("trajectory_node", "radar_bev_node", "lidar_bev_node")]
    calib = _start("calibration_node", *calib_args, log=logs["calibration_node"])
    procs.append(calib)
    done = tmp_path / "played"  # the listener reports once the bag is played (every node's counts complete)
    listener = subprocess.Popen([sys.executable, str(HERE / "helpers" / "extrinsic_listener.py"), "150", "14",
                                 str(done)], stdout=subprocess.PIPE, text=True)
    try:
        time.sleep(3)
        started = time.monotonic()
        played = subprocess.run([str(BIN / "bag_player"), str(tmp_path / "rec" / "bag"), "--wait-for-subscribers",
                                 "20", "--quiet"], capture_output=True, text=True, timeout=180)
        done.touch()
        assert played.returncode == 0, played.stderr
        got = json.loads(listener.communicate(timeout=200)[0].strip().splitlines()[-1])
        e, d = got["estimate"], got["diagnostics"]
        assert e["frame_id"] == "lidar"
        # 10 s do not converge: a fusion stack receives no extrinsic, only the running estimate moves
        assert d["converged"] == "False" and got["extrinsics"] == [] and got["states"][-1]["state"] == "calibrating"
        assert abs(e["x"] - truth["x"]) < 0.15 and abs(e["y"] - truth["y"]) < 0.15, (e, truth, d)
        assert abs(math.degrees(e["yaw"]) - truth["yaw_deg"]) < 0.5, (e, truth)
        # the first pair's data is out 0.35 s into the bag (the first radar sweep and the LiDAR turn
        # after it); counted from the player's start, which includes its wait for the subscribers.
        # 30 s bounds a node that waits or hangs; the 10 s target is the machine's speed, which
        # bench/realtime.py measures
        assert got["first_estimate_monotonic"] - (started + 0.35) < 30.0, (got["first_estimate_monotonic"] - started, d)
        radar_scans, formed = sim.radar_count, int(d["pairing_pairs"])
        registered = formed - int(d["pairs_dropped"])  # every pair formed but those the full queue dropped
        print(f"first estimate {got['first_estimate_monotonic'] - started:.1f} s after the start; "
              f"{registered} of {formed} pairs registered ({radar_scans} radar scans)")
        # how many of them keep up with the radar is the machine's speed: bench/realtime.py measures it
        assert formed >= 0.65 * radar_scans and registered >= 10 and int(d["pairs_used"]) >= 8, json.dumps(d)
        # the sensor-data QoS lost no scan on the way (the bootstrap's raw radar BEVs, then the deskewed ones)
        assert int(d["received /radar/bev_raw"]) + int(d["received /radar/bev"]) >= radar_scans
        assert int(d["received /lidar/bev"]) >= 0.9 * sim.lidar_count, json.dumps({**d, "nodes": got["nodes"]})
        assert int(d["messages"]) > 150 and "imu+odometry" in d["deskew_modes"]
        assert not [k for k in d if k.startswith("bad_input")], d  # nothing failed on the way (publishing included)
        # the other nodes worked too: deskewed BEVs and the fused trajectory, each node by its /diagnostics
        nodes = got["nodes"]
        assert int(nodes["radar_bev_node"]["published"]) >= 10 and int(nodes["lidar_bev_node"]["deskewed"]) >= 25
        assert int(nodes["trajectory_node"]["poses_published"]) > 300, nodes
        # the poses in batches of 50 ms (one message each), and every batch reached the calibration node
        batches = int(nodes["trajectory_node"]["batches_published"])
        assert 0.15 * int(nodes["trajectory_node"]["poses_published"]) < batches <= \
            int(d["received /trajectory/batch"]) + 2, (nodes, d)
        assert int(nodes["radar_bev_node"]["received"]) == radar_scans, nodes  # none lost on the way
        # a LiDAR scan travels in many fragments, and best effort may lose one whole on a loaded
        # 2-core machine (the suite beside it); two lost is a transport fault
        assert int(nodes["lidar_bev_node"]["received"]) >= sim.lidar_count - 1, nodes
        # raw radar BEVs only while the bootstrap takes them (the subscription goes once the mounting is
        # known; beside other work on this 2-core machine it went after 23 of the 40 scans)
        assert 8 <= int(nodes["radar_bev_node"]["published_raw"]) < radar_scans - 8, nodes
        # SIGKILL: nothing is saved at the end, the periodic state file is whole and comes back
        time.sleep(1.5)
        os.killpg(calib.pid, signal.SIGKILL)
        calib.wait(timeout=10)
        saved = read_state(state)
        assert len(saved["measurements"]) >= 10
        procs.append(_start("calibration_node", *calib_args, log=logs["calibration_node_2"]))
        again = _listen(60)  # published at start from the state, without any data
        back = again["estimate"]
        # and the statistics go on from the saved ones: every pair used before the kill, gated alike
        from radar_lidar_calib.config import file_params

        offline = Calibrator({**defaults(), **file_params(tmp_path / "rec" / "params.yaml")})
        offline.restore(saved)
        # what it publishes is the saved estimate (pairs still queued when `e` was heard may have moved it since)
        r = offline.result()
        assert abs(back["x"] - r["x"]) < 1e-4 and abs(back["y"] - r["y"]) < 1e-4
        assert abs(math.remainder(back["yaw"] - r["yaw"], 2 * math.pi)) < 1e-5
        assert abs(back["x"] - e["x"]) < 0.15 and abs(back["y"] - e["y"]) < 0.15
        assert offline.stats.used >= int(d["pairs_used"]), (offline.stats.used, d)
        assert int(again["diagnostics"]["pairs_used"]) == offline.stats.used, (again["diagnostics"], offline.stats.used)
    finally:
        _teardown(procs, listener, logs)


def _listener(*args):
    return subprocess.Popen([sys.executable, str(HERE / "helpers" / "extrinsic_listener.py"), *map(str, args)],
                            stdout=subprocess.PIPE, text=True)


def _heard(listener, timeout=200):
    return json.loads(listener.communicate(timeout=timeout)[0].strip().splitlines()[-1])


#: a drive the chain converges on well before its end, and stays converged (offline: after 19 s of its 50)
CONVERGING = "sim:open_campus:23:50:sideways:radar_latency=0.08"


def test_a_fusion_stack_receives_only_accepted_calibrations_whole_and_every_node_is_ok_once_converged(tmp_path):
    """The four nodes at rate 1 on a drive that converges, as a fusion stack sees them: ~/extrinsic
    (transient local) carries nothing before the first convergence (no initial guess), then only
    converged calibrations, whole (z, roll and pitch the rig's from calibration.fixed), republished only
    when they move; ~/estimate moves with every pair; ~/calibration_state goes from calibrating to
    accepted; once converged every status of every node is OK for the rest of the drive (20 s at
    least); the state file has the pasted forms beside it. Then five starts on the state file: each
    publishes the accepted calibration before any pair, within 2 s of the subscriber's match (the
    median), and a start with calibration.initial_guess publishes the guess."""
    from radar_lidar_calib.exports import SUFFIXES
    from radar_lidar_calib.transforms import matrix_from_xyzrpy, xyzrpy_from_matrix

    sim = Simulation(SimConfig.from_spec(CONVERGING))
    write_recording(sim, tmp_path / "rec", "mcap", progress=False)
    truth = sim.ground_truth(rate=1.0)["T_lidar_radar"]
    rig = xyzrpy_from_matrix(sim.rig.T_lidar_radar)  # the sideways rig: the radar 0.45 m below the LiDAR
    fixed = [float(v) for v in rig[2:5]]
    state = tmp_path / "calib_state.yaml"
    ros_args = ["--ros-args", "--params-file", str(tmp_path / "rec" / "params.yaml")]
    calib_args = ros_args + ["-p", f"node.state_file:={state}", "-p", f"calibration.fixed:={fixed}"]
    names = ("trajectory_node", "radar_bev_node", "lidar_bev_node", "calibration_node", "restarts")
    logs = {n: open(tmp_path / f"{n}.log", "w") for n in names}
    procs = [_start(n, *ros_args, log=logs[n]) for n in ("trajectory_node", "radar_bev_node", "lidar_bev_node")]
    procs.append(_start("calibration_node", *calib_args, log=logs["calibration_node"]))
    done = tmp_path / "played"
    listener = _listener(240, 30, done)
    try:
        time.sleep(3)
        played = subprocess.run([str(BIN / "bag_player"), str(tmp_path / "rec" / "bag"), "--wait-for-subscribers",
                                 "20", "--quiet"], capture_output=True, text=True, timeout=240)
        ended = time.monotonic()
        done.touch()
        assert played.returncode == 0, played.stderr
        got = _heard(listener, 300)
        d, accepted_states = got["diagnostics"], [s for s in got["states"] if s["state"] == "accepted"]
        assert d["converged"] == "True" and accepted_states, (d, got["states"])
        seq = [s["state"] for s in got["states"]]  # latched: the listener may come in at "none"
        assert seq[0] in ("none", "calibrating") and seq[seq.index("calibrating"):][:2] == ["calibrating", "accepted"], seq
        assert all(s["source"] == "converged" for s in accepted_states)
        first = accepted_states[0]["monotonic"]
        extrinsics = got["extrinsics"]
        # nothing before the first convergence (the two topics may arrive a moment apart), then only
        # converged calibrations: each one the state announced, and few (not one per pair)
        assert extrinsics and extrinsics[0]["monotonic"] > first - 0.5, (extrinsics[0], first)
        announced = {round(float(s["x"]), 9) for s in accepted_states}
        assert all(round(e["x"], 9) in announced for e in extrinsics), (extrinsics, announced)
        assert len(extrinsics) <= len(accepted_states) <= 12 < got["estimate"]["count"], (len(extrinsics), got["estimate"])
        last = extrinsics[-1]
        assert (last["frame_id"], last["child_frame_id"]) == ("lidar", "radar")
        assert abs(last["x"] - truth["x"]) < 0.05 and abs(last["y"] - truth["y"]) < 0.05, (last, truth)
        assert abs(math.degrees(last["yaw"]) - truth["yaw_deg"]) < 0.2, (last, truth)
        # the radar is 80 ms late: the node path estimates that, and compensates the pairs by it (a sign
        # flipped in the BEV pairs' compensation doubles the lateness the pairs see)
        tau, tau_std = float(d["time_offset_ms"]), float(d["time_offset_std_ms"])
        want = 1e3 * sim.ground_truth(rate=1.0)["time_offset"]
        assert abs(tau - want) < max(15.0, 3 * tau_std) and tau_std < 15.0, (d, want)
        assert abs(float(d["time_offset_compensated_ms"]) - want) < 25.0, (d, want)
        T = matrix_from_xyzrpy(np.r_[last["x"], last["y"], fixed, last["yaw"]])  # the whole transform, as sent
        from radar_lidar_calib.transforms import quaternion

        q = quaternion(T)
        assert last["z"] == pytest.approx(fixed[0], abs=1e-9)
        assert np.allclose([last["qx"], last["qy"], last["qz"], last["qw"]], q, atol=1e-9) or \
            np.allclose([last["qx"], last["qy"], last["qz"], last["qw"]], -q, atol=1e-9)
        # healthy and converged: every status of every node OK from convergence to the bag's end
        healthy = {n: [lv for lv, t, _ in levels if t < ended] for n, levels in got["levels_after_converged"].items()}
        assert set(healthy) >= {"trajectory_node", "radar_bev_node", "lidar_bev_node", "radar_lidar_calibration"}
        assert ended - got["converged_monotonic"] > 20.0, ended - got["converged_monotonic"]
        bad = {n: [(lv, m) for lv, t, m in got["levels_after_converged"][n] if t < ended and lv] for n in healthy}
        assert all(len(v) >= 15 for v in healthy.values()) and not any(bad.values()), bad
        # converged, the nodes watch: two pairs a second registered, the BEV nodes draw only their scans
        nodes = got["nodes"]
        assert d["pair_mode"] == "watching" and float(d["pair_period_s"]) == 0.5, d
        assert int(d["pairs_skipped_calibrating"]) == 0, d  # (the core's own; in the chain the BEV nodes skip)
        radar, lidar = nodes["radar_bev_node"], nodes["lidar_bev_node"]
        assert int(radar["skipped"]) > 20 and int(lidar["skipped"]) > 20, nodes  # 20 s at 1 of 2 and 1 of 5
        assert int(radar["skipped"]) + int(radar["published"]) <= int(radar["received"]), radar
        _stop(procs)
        for key, suffix in SUFFIXES.items():  # the pasted forms, beside the state file
            assert (tmp_path / f"calib_state{suffix}").is_file(), key
        saved = read_state(state)["accepted"]
        assert saved["source"] == "converged" and saved["z"] == fixed[0]
        # restarts on the state file: the accepted calibration before any pair, soon after the match
        delays = []
        for k in range(5):
            heard = _listener(60, 0, "-", 1)
            time.sleep(1.0)
            node = _start("calibration_node", *calib_args, log=logs["restarts"])
            try:
                back = _heard(heard, 90)
            finally:
                _stop([node])
            assert back["extrinsics"] and back["extrinsics"][0]["x"] == pytest.approx(saved["x"], abs=1e-12), back
            delays.append(back["extrinsics"][0]["monotonic"] - back["matched_monotonic"])
        assert sorted(delays)[2] < 2.0, delays
        guess = [0.8, 0.3, -0.05]
        heard = _listener(60, 0, "-", 1)
        node = _start("calibration_node", *ros_args, "-p", f"calibration.initial_guess:={guess}", log=logs["restarts"])
        try:
            back = _heard(heard, 90)
        finally:
            _stop([node])
        e = back["extrinsics"][0]
        assert [e["x"], e["y"]] == pytest.approx(guess[:2]) and e["yaw"] == pytest.approx(guess[2])
        assert back["states"] and back["states"][0]["source"] == "initial_guess"
    finally:
        _teardown(procs, listener, logs)


def _imu_bag(path, seconds=2.0, rate=100, ros1=False):
    """A bag of ``seconds`` of IMU messages at ``rate`` Hz (ROS 2 mcap, or ROS 1 with rosbags)."""
    from radar_lidar_calib.imu import imu_message, ImuSample
    from radar_lidar_calib.messages import message_types

    t0 = 1_600_000_000_000_000_000
    n = int(seconds * rate)
    if not ros1:
        from radar_lidar_calib.datasets.bag import BagWriter

        types = message_types("rosbags")
        with BagWriter(path) as w:
            for k in range(n):
                ns = t0 + k * 1_000_000_000 // rate
                w.write("/imu/data", "sensor_msgs/msg/Imu", ns, imu_message(
                    ImuSample(ns * 1e-9, np.array([0.0, 0.0, 0.1 * k]), np.array([0.0, 0.0, 9.8])), types))
        return n
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import get_typestore, Stores

    ts = get_typestore(Stores.ROS1_NOETIC)
    Imu, Header, Time = ts.types["sensor_msgs/msg/Imu"], ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    V3, Q = ts.types["geometry_msgs/msg/Vector3"], ts.types["geometry_msgs/msg/Quaternion"]
    with Writer(path) as w:
        conn = w.add_connection("/imu/data", "sensor_msgs/msg/Imu", typestore=ts)
        for k in range(n):
            ns = t0 + k * 1_000_000_000 // rate
            msg = Imu(header=Header(seq=k, stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="imu"),
                      orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=np.full(9, -1.0),
                      angular_velocity=V3(x=0.0, y=0.0, z=0.1 * k), angular_velocity_covariance=np.zeros(9),
                      linear_acceleration=V3(x=0.0, y=0.0, z=9.8), linear_acceleration_covariance=np.zeros(9))
            w.write(conn, ns, ts.serialize_ros1(msg, "sensor_msgs/msg/Imu"))
    return n


def _play_into(node, bag, *args):
    """``bag_player BAG ARGS`` (after its subscribers), ``node`` spun meanwhile and a second after;
    then the node is destroyed and the player must have succeeded."""
    player = subprocess.Popen([str(BIN / "bag_player"), str(bag), *args, "--wait-for-subscribers", "20", "--quiet"],
                              stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 60
    while player.poll() is None and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.02)
    for _ in range(20):
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    assert player.returncode == 0, player.stderr.read()


@pytest.mark.parametrize("ros1", [False, True], ids=["ros2-mcap", "ros1"])
def test_bag_player_keeps_the_timing_with_rate_start_and_clock(ros, tmp_path, ros1):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu

    bag = tmp_path / ("imu.bag" if ros1 else "imu")
    _imu_bag(bag, ros1=ros1)
    ros()
    node = rclpy.create_node("player_check")
    got, clock = [], []
    node.create_subscription(Imu, "/imu/data", lambda m: got.append((time.monotonic(), m)),
                             QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE))
    node.create_subscription(Clock, "/clock", lambda m: clock.append(m.clock.sec + 1e-9 * m.clock.nanosec), 500)
    _play_into(node, bag, "--rate", "2", "--start", "1.0", "--clock")
    assert len(got) == 100  # the second of the two seconds, every message
    stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for _, m in got])
    assert stamps[0] == pytest.approx(1_600_000_001.0) and np.all(np.diff(stamps) > 0)
    assert got[-1][1].angular_velocity.z == pytest.approx(0.1 * 199) and got[0][1].header.frame_id in ("imu", "")
    wall = got[-1][0] - got[0][0]
    assert 0.35 < wall < 0.8  # 0.99 s of bag at rate 2
    assert len(clock) >= 100 and clock[-1] == pytest.approx(stamps[-1])


def test_a_best_effort_subscriber_gets_every_large_scan_bag_player_plays(ros, tmp_path):
    """Radar-sized images (1.3 MB) at 8 Hz played into a sensor-data (best effort) subscription, as
    radar_bev_node's: every one arrives. The package's transport (bag_player and the nodes) gives
    Fast DDS's shared memory a 32 MB segment; with its 512 kB one three in four were lost here."""
    from sensor_msgs.msg import Image

    from radar_lidar_calib.datasets.bag import BagWriter
    from radar_lidar_calib.messages import image_message, message_types
    from radar_lidar_calib.nodes.common import sensor_qos

    n, types = 24, message_types("rosbags")
    scan = np.random.default_rng(0).integers(0, 255, (400, 3360), dtype=np.uint8)
    with BagWriter(tmp_path / "radar") as w:
        for k in range(n):
            ns = 1_600_000_000_000_000_000 + k * 125_000_000
            w.write("/radar/polar", "sensor_msgs/msg/Image", ns, image_message(scan, ns * 1e-9, "radar", types))
    ros()
    node = rclpy.create_node("best_effort_check")
    got = []
    node.create_subscription(Image, "/radar/polar", lambda m: got.append(len(m.data)), sensor_qos(defaults(), 5))
    _play_into(node, tmp_path / "radar")
    assert defaults()["node.sensor_qos"] == "sensor_data" and got == [scan.size] * n, (len(got), n)


def test_bag_player_names_the_topics_of_the_bag_for_a_wrong_one(tmp_path):
    _imu_bag(tmp_path / "imu", seconds=0.1)
    out = subprocess.run([str(BIN / "bag_player"), str(tmp_path / "imu"), "--topics", "/imu"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "/imu/data (sensor_msgs/msg/Imu)" in out.stderr
    out = subprocess.run([str(BIN / "bag_player"), str(tmp_path / "nothing")], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "nothing" in out.stderr and "readable" in out.stderr


def test_calibration_stack_runs_the_four_nodes_in_one_process(ros, tmp_path):
    stack = _start("calibration_stack", "--ros-args", "-p", "node.diagnostics_period:=0.2",
                   log=open(tmp_path / "stack.log", "w"))
    try:
        ros()
        node = rclpy.create_node("stack_check")
        want = {"trajectory_node", "radar_bev_node", "lidar_bev_node", "radar_lidar_calibration"}
        end = time.monotonic() + 60
        names = set()
        while time.monotonic() < end and not want <= names:
            rclpy.spin_once(node, timeout_sec=0.2)
            names = set(node.get_node_names())
        assert want <= names, names
        node.destroy_node()
    finally:
        os.killpg(stack.pid, signal.SIGINT)
        try:
            code = stack.wait(timeout=30)
        except subprocess.TimeoutExpired:  # a stack that missed it must not go on talking to the later tests
            os.killpg(stack.pid, signal.SIGKILL)
            stack.wait()
            raise
        assert code == 0  # a clean stop on SIGINT
    assert "Traceback" not in (tmp_path / "stack.log").read_text()


def test_a_stop_while_the_nodes_are_made_is_a_clean_stop():
    """A SIGINT that comes while a process still makes its nodes (calibration_stack, stopped as soon
    as its four node names showed, exited 1: its calibration node's next publisher failed on the
    context rclpy's handler had shut down): exit 0, no traceback."""
    out = subprocess.run([sys.executable, str(HERE / "helpers" / "stop_while_starting.py")], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0 and "Traceback" not in out.stderr, out.stderr


def test_a_calibration_node_whose_making_fails_leaves_no_workers(ros, monkeypatch):
    """A SIGINT while the node is made shuts the context down, so its next step raises, and main_for
    closes only the nodes it made: the registration workers (threads and processes) start last, and
    a failed start leaves none (a pool left to the interpreter's exit spawned while it ended)."""
    import multiprocessing
    import threading

    from radar_lidar_calib.nodes.calibration_node import CalibrationNode

    ros("-p", "node.input:=scans")

    made = CalibrationNode.create_service

    def shut_down(node, srv_type, name, *args, **kwargs):  # the node's own service: its last step
        if name == "~/new_segment":
            raise RuntimeError("the context is shut down")
        return made(node, srv_type, name, *args, **kwargs)

    monkeypatch.setattr(CalibrationNode, "create_service", shut_down)
    with pytest.raises(RuntimeError):
        CalibrationNode()
    time.sleep(0.5)
    names = [t.name for t in threading.enumerate() if t.is_alive()]
    assert not [n for n in names if n.startswith(("registration", "front_end"))], names
    assert not multiprocessing.active_children()


def test_the_launch_file_starts_the_four_node_executables():
    import ast
    import re

    text = (HERE.parent / "launch" / "calibration.launch.py").read_text()
    tree = ast.parse(text)  # valid Python for ros2 launch
    names = next(ast.literal_eval(n.value) for n in ast.walk(tree) if isinstance(n, ast.Assign)
                 and getattr(n.targets[0], "id", "") == "EXECUTABLES")
    scripts = set(re.findall(r'"(\w+) = radar_lidar_calib\.nodes\.', (HERE.parent / "setup.py").read_text()))
    assert set(names) == {"trajectory_node", "radar_bev_node", "lidar_bev_node", "calibration_node"} <= scripts


def test_the_nodes_diagnostics_carry_the_queue_the_translator_guard_and_the_range_bias(ros):
    """(The queue's drop policy and the workers themselves: test_workers.py.)"""
    from radar_lidar_calib.frontend import BevPair
    from radar_lidar_calib.nodes.calibration_node import CalibrationNode

    ros("-p", "node.input:=scans")  # default node.max_pending_pairs: 2
    node = CalibrationNode()
    try:
        blank = np.zeros((300, 300), np.float32)
        node.cal.bootstrap = None  # as once the bootstrap found the mounting
        with node.reg.wake:  # the workers cannot take one meanwhile
            for k in range(5):
                node.reg.put(BevPair(float(k), blank, blank, float(k), float(k), "none"))
            values = node.diagnostics_values()
            node.reg.queue.clear()
        assert values["pairs_dropped"] == 3 and values["pairs_pending"] == 2
        # the translator guard's counts and its misfit line go out on /diagnostics too
        assert values["translator_fallbacks"] == values["translator_guarded"] == 0 and "does not fit" not in values["advice"]
        node.cal.fallbacks.update(guarded=20, fallbacks=18)
        values = node.diagnostics_values()
        assert values["translator_fallbacks"] == 18 and "does not fit this radar: 18 of 20" in values["advice"]
        # and how far a radar reading its ranges long would move the estimate (structure on one side)
        for k in range(6):
            node.cal.stats.add(Measurement(float(k), 0.2, 0.0, 3.1, 1.0, bias_y=0.5))
        values = node.diagnostics_values()
        assert values["range_bias_sensitivity_y"] == pytest.approx(0.5) and values["range_bias_sensitivity_x"] == 0
        # no pair went through the node's registration: nothing to publish, and the state says so
        assert values["calibration_state"] == "none" and values["publish"] == "accepted"
    finally:
        node.close()
        node.destroy_node()


def test_release_free_memory_hands_a_fragmented_heap_back():
    """What the trim timer of the processes that hold the estimate does: blocks freed between kept
    ones stay resident until malloc_trim (glibc, as on every ROS 2 Jazzy tier-1 platform)."""
    code = """
import sys
from pathlib import Path
from radar_lidar_calib.nodes.common import release_free_memory
def rss():
    return next(int(l.split()[1]) for l in Path("/proc/self/status").read_text().splitlines() if l.startswith("VmRSS"))
blocks = [bytearray(60_000) for _ in range(3000)]  # 180 MB from the heap (under the mmap threshold)
kept = blocks[::20]  # every 20th kept: the heap cannot shrink from its top
del blocks
before = rss()
print(release_free_memory(), before, rss())
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    released, before, after = out.stdout.split()
    assert released == "True" and int(before) - int(after) > 100_000, out.stdout  # kB: over 100 MB back


def test_held_working_set_keeps_freed_arrays_resident_for_the_next_scan():
    """What the BEV and trajectory nodes start with: 40 arrays of 3 MB made, freed and made again
    (a scan's work) stay resident in the heap and are reused, so the process neither gives them
    back nor grows; under glibc's own first threshold (128 kB) each was its own mmap, given back
    when freed."""
    code = """
import sys
import numpy as np
from pathlib import Path
from radar_lidar_calib.nodes.common import held_working_set
def rss():
    return next(int(l.split()[1]) for l in Path("/proc/self/status").read_text().splitlines() if l.startswith("VmRSS"))
held = held_working_set() if sys.argv[1] == "held" else False
base = rss()
for _ in range(3):
    scan = [np.ones(375_000) for _ in range(40)]  # 40 x 3 MB, touched
    top = rss()
    del scan
    print(held, base, top, rss())
"""
    rows = {}
    for case in ("held", "glibc"):
        out = subprocess.run([sys.executable, "-c", code, case], capture_output=True, text=True, timeout=60,
                             check=True)
        rows[case] = [[int(v) if v.isdigit() else v for v in line.split()] for line in out.stdout.split("\n") if line]
    held, glibc = rows["held"], rows["glibc"]
    assert held[0][0] == "True" and glibc[0][0] == "False", rows
    assert all(after > top - 10_000 for _, _, top, after in held), rows  # kB: freed, still resident
    assert held[2][2] - held[0][2] < 10_000, rows  # made again: the same pages, no growth
    assert all(after < top - 100_000 for _, _, top, after in glibc[:1]), rows  # glibc's own gave them back


def test_fastdds_profile_is_used_only_where_the_user_configured_nothing():
    from radar_lidar_calib.nodes.common import fastdds_profile, FASTDDS_USER_SETTINGS

    env = {}
    path = fastdds_profile(env)
    assert path and Path(path).is_file() and env == {"FASTRTPS_DEFAULT_PROFILES_FILE": path,
                                                     "RMW_FASTRTPS_USE_QOS_FROM_XML": "1"}
    assert "<historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>" in Path(path).read_text()
    for key in FASTDDS_USER_SETTINGS:  # the user's own Fast DDS set-up is left as it is
        env = {key: "0" if key == "RMW_FASTRTPS_USE_QOS_FROM_XML" else "/their/profiles.xml"}
        assert fastdds_profile(env) is None and len(env) == 1
    env = {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}
    assert fastdds_profile(env) is None and env == {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}
    env = {"RMW_IMPLEMENTATION": ""}  # empty: the default RMW, Fast DDS
    assert fastdds_profile(env) == path


def test_a_burst_of_images_does_not_stay_resident_under_the_package_profile():
    """30 images of 1 MB wait in a subscription's history, then are taken: under rmw_fastrtps's own
    defaults (the user's opt-out, RMW_FASTRTPS_USE_QOS_FROM_XML=0) the reader keeps their payloads
    for the rest of its life; under the package's profile, which every node process uses, not."""
    from radar_lidar_calib.nodes.common import FASTDDS_USER_SETTINGS

    kept = {}
    for case in ("package", "rmw"):
        env = {k: v for k, v in os.environ.items() if k not in FASTDDS_USER_SETTINGS}
        if case == "rmw":
            env["RMW_FASTRTPS_USE_QOS_FROM_XML"] = "0"
        out = subprocess.run([sys.executable, str(HERE / "helpers" / "reader_pool.py")], env=env,
                             capture_output=True, text=True, timeout=120)
        assert out.returncode == 0 and "XMLPARSER" not in out.stderr, out.stderr[-2000:]  # the profile parses
        kept[case] = json.loads(out.stdout.strip().splitlines()[-1])
    assert kept["package"]["taken"] == kept["rmw"]["taken"] == 31, kept
    assert kept["package"]["profile"] and kept["rmw"]["profile"] is None, kept
    assert kept["rmw"]["kept_mb"] > 20 and kept["package"]["kept_mb"] < 5, kept


def test_the_processes_that_hold_the_estimate_free_their_payloads(monkeypatch):
    """calibration_node and calibration_stack start with the profile; the BEV and trajectory nodes
    (20 Hz clouds: new pages for every 4 MB payload cost CPU) keep rmw_fastrtps's memory policies
    (the package's transport only)."""
    from radar_lidar_calib.nodes import calibration_node, calibration_stack, lidar_bev_node, radar_bev_node, trajectory_node

    for module, frees in ((calibration_node, True), (calibration_stack, True), (lidar_bev_node, False),
                          (radar_bev_node, False), (trajectory_node, False)):
        seen = {}
        monkeypatch.setattr(module, "main_for", lambda *a, **k: seen.update(k) or 0)
        assert module.main([]) == 0 and seen.get("free_payloads", False) is frees, module.__name__


@pytest.mark.parametrize("free_payloads", [True, False])
def test_main_for_sets_the_profile_before_rclpy_init_only_when_asked(monkeypatch, free_payloads):
    """What rclpy.init (where the participant is made) sees: the package's profile, or its transport
    alone."""
    from radar_lidar_calib.nodes import common

    for key in common.FASTDDS_USER_SETTINGS:  # none set by the user; restored after the test
        monkeypatch.setenv(key, "x")
        monkeypatch.delenv(key)
    seen = {}
    monkeypatch.setattr(rclpy, "init", lambda args=None: seen.update(
        {k: os.environ.get(k) for k in common.FASTDDS_USER_SETTINGS}))

    fixed, held = [], []
    monkeypatch.setattr(common, "fixed_mmap_threshold", lambda: fixed.append(True))
    monkeypatch.setattr(common, "held_working_set", lambda: held.append(True))

    class Refuses:
        def __init__(self):
            raise ConfigError("stop here")

    assert common.main_for(Refuses, ["x"], "test", free_payloads=free_payloads) == 2
    # the fixed mmap threshold only where the estimate is held (elsewhere it doubled the CPU); the
    # per-scan work holds its memory
    assert fixed == ([True] if free_payloads else []) and held == ([] if free_payloads else [True])
    profile = seen["FASTRTPS_DEFAULT_PROFILES_FILE"]
    if free_payloads:
        assert Path(profile).name == "fastdds_profiles.xml" and seen["RMW_FASTRTPS_USE_QOS_FROM_XML"] == "1", seen
    else:  # the transport only: rmw_fastrtps's own QoS and memory policies
        assert Path(profile).name == "fastdds_transport.xml" and seen["RMW_FASTRTPS_USE_QOS_FROM_XML"] is None, seen
    assert "<segment_size>33554432</segment_size>" in Path(profile).read_text()


def test_in_bev_mode_the_bootstraps_pairs_are_registered_again_with_radar_bev_nodes_held_scans(ros):
    """Every pair counts in the node chain: radar_bev_node holds the scans it could not deskew
    (no mounting yet) and publishes them deskewed once ~/radar_mount comes; the calibration node
    holds the bootstrap's pairs and, when their deskewed radar BEVs arrive, registers them again,
    before the queue's pairs."""
    from radar_lidar_calib.nodes.calibration_node import CalibrationNode
    from radar_lidar_calib.nodes.radar_bev_node import RadarBevNode
    from radar_lidar_calib.pipeline import KEEP_SOURCES

    ros("-p", "node.input:=bev")
    sim = Simulation(SimConfig(scene="parking_lot", duration=3.0, seed=13))
    radar_node, calib = RadarBevNode(), CalibrationNode()
    try:
        published = []
        radar_node.publish_bev = lambda scan, image: published.append((scan.stamp, image))
        times = np.arange(0.0, 3.0, 0.01)  # the trajectory, as trajectory_node publishes it
        for t, T in zip(times, sim.drive.pose(times)):
            radar_node.poses.add(sim.start + t, T)
        scans = [sim.radar_scan(k) for k in range(1, 10)]  # 8 for the bootstrap, one drawn before it ended
        image = np.zeros((300, 300), np.float32)
        for scan in scans:  # covered by the trajectory, but no mounting yet: raw only, and held
            assert radar_node.bev(scan, radar_node.poses.window(*radar_node.span(scan))) == (None, False)
        assert len(radar_node.held) == len(scans) <= KEEP_SOURCES
        mount = calib.types.msg("geometry_msgs/msg/TransformStamped")()
        mount.transform.rotation.w = 1.0
        radar_node.on_extrinsic(mount)  # the mounting: every held scan goes out deskewed, once
        assert [s for s, _ in published] == [s.stamp for s in scans] and not radar_node.held
        # the calibration node: the bootstrap's pairs, their scans kept, wait for those BEVs
        front = calib.bev_in.front
        front.keep_sources = True
        for t, T in zip(times, sim.drive.pose(times)):
            front.add_pose(sim.start + t, T)
        pairs = []
        for scan in scans:
            pairs += front.add_radar_bev(scan.stamp, image, False)
            pairs += front.add_lidar_bev(scan.stamp + 0.01, image)
        pairs += front.flush()
        assert len(pairs) == len(scans) and all(p.source is not None for p in pairs), front.pairer.counts
        with calib.lock:
            for p in pairs:
                calib.cal.take(p, 0.2, 0.0, 3.1, 0.5)
            assert calib.cal.bootstrap is None and len(calib.cal.redo) == len(scans)
            assert calib.bev_in.hold(calib.cal.redo, calib.cal.frontend.keep_sources) == []
            calib.cal.redo = []
        assert sorted(calib.bev_in.held) == [s.stamp for s in scans]
        redo = []
        for stamp, bev in published:  # radar_bev_node's deskewed BEVs arrive: each pair drawn again, none new
            new, again = calib._front_add("radar_bev", (stamp, bev))
            assert new == [] and len(again) == 1
            redo += again
        assert not calib.bev_in.held and [p.stamp for p in redo] == [s.stamp for s in scans]
        assert all(p.radar_deskewed and p.radar_lag == 0.0 and p.mode != "none" for p in redo)
    finally:
        calib.close()
        for n in (calib, radar_node):
            n.destroy_node()


def test_trajectory_node_without_odometry_or_imu_publishes_the_lidars_own_odometry(ros):
    """odometry.source topic, and no /odom and no IMU: after a second of clouds trajectory_node turns to
    KISS-ICP on them and publishes its poses (a trajectory the BEV nodes can deskew with)."""
    from radar_lidar_calib.lidar import pointcloud2_message
    from radar_lidar_calib.messages import message_types
    from radar_lidar_calib.nodes.trajectory_node import TrajectoryNode

    ros()
    sim = Simulation(SimConfig(scene="street_canyon", duration=2.0, seed=11))
    node = TrajectoryNode()
    try:
        batches, single = [], []
        node.pub_batch.publish, node.pub.publish = batches.append, single.append
        types = message_types("rclpy")
        for k in range(sim.lidar_count):
            node.on_cloud(pointcloud2_message(sim.lidar_scan(k), types, "t", organised=(64, 1024)))
        assert node.ego.source == "lidar" and node.clouds is not None
        assert not single  # no one subscribes to trajectory: no Odometry per pose
        sent = [ps for b in batches for ps in b.poses]
        assert len(sent) >= sim.lidar_count - 3 and 1 < len(batches) < len(sent)  # the warm-up in one batch
        stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in sent])
        xy = np.array([[m.pose.position.x, m.pose.position.y] for m in sent])
        speed = np.linalg.norm(np.diff(xy, axis=0), axis=1) / np.diff(stamps)
        assert np.all(np.diff(stamps) > 0) and abs(np.median(speed) - np.median(sim.drive.speed(stamps - sim.start))) < 0.5
        # a rig without IMU and odometry (RADIATE's) is healthy on the LiDAR's own: neither topic is ever stale
        node.started -= 60.0
        got = []
        node.pub_diag.publish = got.append
        node.publish_diagnostics()
        (status,) = got[-1].status
        assert (status.level[0], status.message) == (0, "ok") and node.inputs.stale(time.monotonic() + 60) == \
            ["/lidar/points"]  # only what it takes, once that stops
    finally:
        node.destroy_node()


def test_trajectory_node_that_fell_behind_sends_its_poses_in_order(ros):
    """A node stopped for 2 s drains its backlog one message per subscription at a time: the 20
    odometry messages are taken before the 200 IMU messages of the same 2 s. The odometry's own
    poses go out only when the IMU is silent, not while its messages still come in late, so every
    batch starts after the last one ended and the IMU-rate poses go on. A node blocked for over a
    second takes the IMU for silent and sends the odometry's poses; the IMU's resume after them,
    never behind. A bag loop starts the poses again."""
    from radar_lidar_calib.imu import imu_message, ImuSample
    from radar_lidar_calib.nodes import trajectory_node
    from radar_lidar_calib.odometry import odometry_message, OdometrySample, path_arrays

    ros()
    node = trajectory_node.TrajectoryNode()
    try:
        batches = []
        node.pub_batch.publish = batches.append
        T = node.types

        def imu(t):
            node.on_imu(imu_message(ImuSample(t, np.zeros(3), np.array([0.0, 0.0, 9.80665])), T))

        def odom(t):
            node.on_odom(odometry_message(OdometrySample(t, np.eye(4)), T))

        t0 = 1000.0
        for k in range(300):  # 3 s in order
            imu(t0 + 0.01 * k)
            if k % 10 == 0:
                odom(t0 + 0.01 * k)
        before = len(batches)
        for k in range(300, 500, 10):  # the backlog: the odometry first
            odom(t0 + 0.01 * k)
        for k in range(300, 500):
            imu(t0 + 0.01 * k)
        stamps = [path_arrays(b)[0] for b in batches]
        assert len(batches) > before + 30, len(batches) - before  # the IMU-rate poses went on
        assert all(len(s) > 1 for s in stamps[before:]), [len(s) for s in stamps[before:]]  # no odometry pose alone
        assert all(b[0] > a[-1] for a, b in zip(stamps, stamps[1:])), "a batch went back"
        assert not node.bad.snapshot()
        node.imu_received -= trajectory_node.IMU_SILENT  # the node blocked for over a second, then its backlog
        for k in range(500, 700, 10):
            odom(t0 + 0.01 * k)
        last = path_arrays(batches[-1])[0]
        assert len(last) == 1 and last[0] == pytest.approx(t0 + 6.9)  # taken for silent: the odometry's poses
        n = len(batches)
        for k in range(500, 900):  # the IMU's backlog, then on in real time
            imu(t0 + 0.01 * k)
            if k >= 700 and k % 10 == 0:
                odom(t0 + 0.01 * k)
        stamps = [path_arrays(b)[0] for b in batches]
        assert all(b[0] > a[-1] for a, b in zip(stamps, stamps[1:])), "a batch went back"
        assert len(stamps) > n + 20 and stamps[-1][-1] > t0 + 8.9  # the IMU's poses resumed, at 100 Hz
        assert not node.bad.snapshot()
        for k in range(0, 300):  # a bag loop: the fusion starts again, and so do the poses
            imu(t0 + 0.01 * k)
            if k % 10 == 0:
                odom(t0 + 0.01 * k)
        assert node.estimator.resets == 1 and t0 < path_arrays(batches[-1])[0][-1] < t0 + 3.0
    finally:
        node.destroy_node()


def test_trajectory_node_sends_each_batch_as_one_path_and_odometry_per_pose_only_while_subscribed(ros):
    """The BEV and calibration nodes read trajectory/batch (one nav_msgs/Path per 50 ms); the
    nav_msgs/Odometry per pose on trajectory goes out only while someone subscribes to it."""
    import rclpy

    from radar_lidar_calib.nodes.trajectory_node import TrajectoryNode
    from radar_lidar_calib.odometry import path_arrays

    ros()
    node, listener = TrajectoryNode(), rclpy.create_node("trajectory_listener")
    try:
        batches, single = [], []
        node.pub_batch.publish, publish_single = batches.append, node.pub.publish
        node.pub.publish = single.append
        times = 100.0 + 0.01 * np.arange(5)
        T = np.repeat(np.eye(4)[None], 5, axis=0)
        T[:, 0, 3] = np.arange(5) * 0.1
        node.publish_poses(times, T)
        assert len(batches) == 1 and not single
        stamps, p, _ = path_arrays(batches[0])
        assert np.allclose(stamps, times) and np.allclose(p[:, 0], T[:, 0, 3])
        listener.create_subscription(node.types.msg("nav_msgs/msg/Odometry"), "/trajectory", lambda m: None, 10)
        deadline = time.monotonic() + 5.0
        while not node.pub.get_subscription_count() and time.monotonic() < deadline:
            time.sleep(0.05)
        node.publish_poses(times + 0.05, T)
        assert len(batches) == 2 and len(single) == 5 and node.published == 10 and node.batches == 2
        assert single[3].pose.pose.position.x == pytest.approx(0.3)
        node.pub.publish = publish_single
    finally:
        listener.destroy_node()
        node.destroy_node()


def test_the_node_flags_a_knock_until_the_new_segment_converges_and_takes_the_operators_new_segment(ros):
    """The calibration node on a knock (the Why's +10 cm, -5 cm, +1.5 deg, as registrations): the
    accepted calibration stays the old one, flagged change_pending (ERROR) until the new segment
    converges, and is never a blend of the two; then ~/new_segment starts a bootstrap."""
    import math

    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import Trigger

    from radar_lidar_calib import health
    from radar_lidar_calib.frontend import BevPair
    from radar_lidar_calib.nodes.calibration_node import CalibrationNode
    from radar_lidar_calib.pipeline import PairRegistration

    ros("-p", "node.input:=scans", "-p", "node.debug_images:=false")
    node = CalibrationNode()
    rng, blank = np.random.default_rng(0), np.zeros((300, 300), np.float32)
    old, new = (0.20, 0.02, -3.12), (0.30, -0.03, -3.12 + math.radians(1.5))
    seen = []

    def pairs(n, mount, start):
        for k in range(start, start + n):
            speed = 10 + 2 * np.sin(k / 5)
            deskewed = node.cal.frontend.estimate is not None
            pair = BevPair(100.0 + 0.25 * k, blank, blank, 100.0 + 0.25 * k, 100.0 + 0.25 * k, "imu+odometry",
                           radar_deskewed=deskewed, lidar_twist=np.array([-speed, 0.0, 0.1 * np.sin(k)]))
            x = mount[0] + (0.0 if deskewed else 1.4)
            node._take(pair, PairRegistration(x + 0.01 * rng.normal(), mount[1] + 0.01 * rng.normal(),
                                              mount[2] + math.radians(0.03) * rng.normal(), 0.5, blank), 0.0)
            values = node.diagnostics_values()
            level, _ = health.level(values["converged"], (), "", node.publication.change_pending)
            seen.append((pair.stamp, node.publication.state, level, node.publication.accepted))

    try:
        pairs(120, old, 0)
        first = node.publication.accepted
        assert node.publication.state == "accepted" and abs(first.x - old[0]) < 0.01
        pairs(160, new, 120)
        knock = 100.0 + 0.25 * 120
        pending = [t for t, state, _, _ in seen if state == "change_pending"]
        assert pending and pending[0] - knock <= 10.0  # ERROR within 10 s of the knock
        assert all(level == health.ERROR for t, state, level, _ in seen if state == "change_pending")
        # every accepted calibration after the knock is of one mounting: the one accepted before it,
        # until the new segment converged at the new one
        for t, state, _, acc in seen:
            if t >= knock:
                assert acc is first or (abs(acc.x - new[0]) < 0.03 and abs(acc.y - new[1]) < 0.03  # its se: 1-2 cm
                                        and abs(acc.yaw - new[2]) < math.radians(0.1)), (t, acc)
        assert seen[-1][1] == "accepted" and abs(seen[-1][3].x - new[0]) < 0.01 and first.x != seen[-1][3].x
        values = node.diagnostics_values()
        assert values["segment"] == 1 and "segment 0" in values and "changed" in values["last_change"]
        # the operator: "I re-mounted the radar"
        client_node = rclpy.create_node("operator")
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.add_node(client_node)
        client = client_node.create_client(Trigger, "/radar_lidar_calibration/new_segment")
        assert client.wait_for_service(timeout_sec=10)
        future = client.call_async(Trigger.Request())
        executor.spin_until_future_complete(future, timeout_sec=10)
        assert future.result().success and "operator" in future.result().message
        assert node.cal.bootstrap is not None and len(node.cal.segments) == 2
        assert node.publication.state == "change_pending"
        client_node.destroy_node()
    finally:
        node.close()
        node.destroy_node()
