"""The calibration restarts from its state file saved at any moment, and a state file that cannot be
used (unreadable, truncated, of another configuration) is moved aside: the node starts fresh."""
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy

from radar_lidar_calib.config import defaults
from radar_lidar_calib.datasets.recording import write_recording
from radar_lidar_calib.datasets.simulator import SimConfig, Simulation
from radar_lidar_calib.errors import ConfigError
from radar_lidar_calib.frontend import BevPair
from radar_lidar_calib.pipeline import Calibrator
from radar_lidar_calib.state_file import read_state, write_state

#: node processes at rate 1: run alone (conftest)
pytestmark = pytest.mark.serial

BIN = Path(sys.executable).parent

#: a new process restores a state file and prints what it restored
RESTORE = """
import json, sys
import numpy as np
from radar_lidar_calib.config import defaults
from radar_lidar_calib.pipeline import Calibrator
from radar_lidar_calib.state_file import read_state
cal = Calibrator(defaults())
cal.restore(read_state(sys.argv[1]))
result = cal.result(with_pairs=False)
for key in ("level", "testing", "tested_since"):
    result["change_watch"].pop(key)
print(json.dumps({**result, "mount": cal.frontend.estimate,
                  "bootstrap": None if cal.bootstrap is None else cal.bootstrap.table().tolist(),
                  "compensated": cal.frontend.time_offset}, default=float).replace("NaN", "null"))
"""


def _snapshot(cal):
    result = cal.result(with_pairs=False)
    for key in ("level", "testing", "tested_since"):  # the watch starts again: it tests the restored estimate
        result["change_watch"].pop(key)
    return json.loads(json.dumps({**result, "mount": cal.frontend.estimate,
                                  "bootstrap": None if cal.bootstrap is None else cal.bootstrap.table().tolist(),
                                  "compensated": cal.frontend.time_offset}, default=float).replace("NaN", "null"))


def test_a_state_saved_at_any_moment_restores_in_a_new_process(tmp_path):
    rng = np.random.default_rng(0)
    cal = Calibrator(defaults())
    blank = np.zeros((300, 300), np.float32)
    saved = {}

    def save(name):
        path = write_state(tmp_path / f"{name}.yaml", cal.result(with_pairs=False), cal.state())
        saved[name] = (path, _snapshot(cal))

    def pair(k, score, y=0.02, yaw=-3.12):
        x = 0.2 if cal.frontend.estimate is not None else 1.6  # a raw sweep lags behind, until the mounting is known
        speed = 10 + 2 * np.sin(k / 5)
        p = BevPair(100.0 + 0.25 * k, blank, blank, 100.0 + 0.25 * k, 100.0 + 0.25 * k, "imu+odometry",
                    radar_deskewed=cal.frontend.estimate is not None, lidar_twist=np.array([-speed, 0.0, 0.1 * np.sin(k)]))
        cal.take(p, x + 0.01 * rng.normal(), y + 0.01 * rng.normal(), yaw + 0.0005 * rng.normal(), score)

    save("before_the_first_pair")
    for k in range(3):
        pair(k, 0.01)  # nothing found: rejected by the bootstrap too
    save("after_pairs_all_rejected")
    for k in range(3, 8):
        pair(k, 0.5)
    save("during_the_bootstrap")
    for k in range(8, 20):
        pair(k, 0.5)
    save("while_calibrating")
    for k in range(20, 80):
        pair(k, 0.5)
    save("after_convergence")
    assert saved["after_convergence"][1]["converged"] and not saved["while_calibrating"][1]["converged"]
    assert saved["during_the_bootstrap"][1]["bootstrap"] and saved["during_the_bootstrap"][1]["mount"] is None
    for name, (path, want) in saved.items():
        out = subprocess.run([sys.executable, "-c", RESTORE, str(path)], capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        got = json.loads(out.stdout.strip().splitlines()[-1])
        assert got == want, name


def test_the_bootstrap_goes_on_where_it_stopped():
    cal = Calibrator(defaults())
    blank = np.zeros((300, 300), np.float32)
    for k in range(5):
        cal.take(BevPair(float(k), blank, blank, float(k), float(k), "imu+odometry",
                         lidar_twist=np.array([-10.0, 0.0, 0.0])), 1.6, 0.02, -3.12, 0.5)
    again = Calibrator(defaults())
    again.restore(cal.state())
    for k in range(5, 8):  # three more pairs finish the bootstrap: five were restored
        again.take(BevPair(float(k), blank, blank, float(k), float(k), "imu+odometry",
                           lidar_twist=np.array([-10.0, 0.0, 0.0])), 1.6, 0.02, -3.12, 0.5)
    assert again.bootstrap is None and again.frontend.estimate is not None


@pytest.fixture
def ros():
    def init(*ros_args):
        rclpy.init(args=["test", "--ros-args", *ros_args])

    yield init
    rclpy.try_shutdown()


@pytest.mark.parametrize("content", ["", "hello: [1, 2\n", "truncated"])
def test_an_unreadable_state_file_is_moved_aside_and_the_node_starts_fresh(ros, tmp_path, content, capfd):
    from radar_lidar_calib.nodes.calibration_node import CalibrationNode

    state = tmp_path / "state.yaml"
    if content == "truncated":
        cal = Calibrator(defaults())
        for k in range(30):
            cal.stats.add(__import__("radar_lidar_calib.statistics", fromlist=["Measurement"]).Measurement(
                float(k), 0.2, 0.02, -3.12, 0.5, vx=-10.0, vy=0.0, wz=0.0))
        text = write_state(state, cal.result(with_pairs=False), cal.state()).read_text()
        content = text[: len(text) // 2]
    state.write_text(content)
    ros("-p", f"node.state_file:={state}", "-p", "node.input:=scans")
    node = CalibrationNode()
    try:
        moved = list(tmp_path.glob("state.yaml.unreadable-*"))
        assert len(moved) == 1 and moved[0].read_text() == content and not state.exists()  # nothing deleted
        assert node.diagnostics_values()["state_file_moved_aside"] == str(moved[0])
        assert node.cal.stats.used == 0 and node.cal.bootstrap is not None  # fresh
        err = capfd.readouterr().err
        assert err.count("moved aside to") == 1 and str(state) in err
    finally:
        node.close()
        node.destroy_node()
    assert read_state(state) is not None  # the fresh node saved its own on shutdown


def test_a_foreign_state_file_is_moved_aside_and_strict_refuses_to_start(ros, tmp_path, capfd):
    from radar_lidar_calib.nodes.calibration_node import CalibrationNode

    state = tmp_path / "state.yaml"
    other = Calibrator({**defaults(), "lidar_frame": "os_sensor"})
    write_state(state, other.result(with_pairs=False), other.state())
    ros("-p", f"node.state_file:={state}", "-p", "node.input:=scans", "-p", "node.state_file_policy:=strict")
    with pytest.raises(ConfigError, match="another configuration: lidar_frame 'os_sensor'"):
        CalibrationNode()
    assert state.exists()  # strict: left as it is
    rclpy.try_shutdown()
    ros("-p", f"node.state_file:={state}", "-p", "node.input:=scans")
    node = CalibrationNode()
    try:
        assert len(list(tmp_path.glob("state.yaml.unreadable-*"))) == 1
        assert "lidar_frame 'os_sensor' (this node: 'lidar')" in capfd.readouterr().err
    finally:
        node.close()
        node.destroy_node()


def _run_node(bag, params, state, log, seconds_after=8.0):
    node = subprocess.Popen([str(BIN / "calibration_node"), "--ros-args", "--params-file", str(params),
                             "-p", "node.input:=scans", "-p", "node.sensor_qos:=reliable",
                             "-p", f"node.state_file:={state}", "-p", "node.state_period:=1.0"],
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        time.sleep(6.0)  # rclpy and the worker process start
        if bag is not None:
            subprocess.run([str(BIN / "bag_player"), str(bag), "--rate", "0.5", "--wait-for-subscribers", "30"],
                           check=True, timeout=120, capture_output=True)
        time.sleep(seconds_after)
    finally:
        os.killpg(node.pid, signal.SIGINT)
        assert node.wait(timeout=60) == 0


def test_a_node_stopped_during_its_bootstrap_goes_on_from_it(tmp_path):
    """Real processes: SIGINT while bootstrapping, then a restart on the same file keeps the
    bootstrap's pairs, and the rest of the drive finishes the bootstrap from them."""
    sim = Simulation(SimConfig(scene="street_canyon", duration=2.5, seed=17))  # fewer pairs than the 8 of a bootstrap
    write_recording(sim, tmp_path / "rec", "mcap", progress=False)
    state, log = tmp_path / "state.yaml", open(tmp_path / "node.log", "w")
    _run_node(tmp_path / "rec" / "bag", tmp_path / "rec" / "params.yaml", state, log)
    first = read_state(state)
    boot = first["bootstrap_measurements"]
    assert 2 <= len(boot) < 8 and first["bootstrap_estimate"] is None and not len(first["measurements"])
    _run_node(None, tmp_path / "rec" / "params.yaml", state, log, seconds_after=1.0)  # restored, saved again
    second = read_state(state)
    assert np.array_equal(second["bootstrap_measurements"], boot)
    assert "Traceback" not in (tmp_path / "node.log").read_text()
