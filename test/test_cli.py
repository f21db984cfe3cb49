import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from radar_lidar_calib.bev import BevGrid
from radar_lidar_calib.cli import main
from radar_lidar_calib.demo import write_synthetic_inputs


def test_help_explains_the_subcommands(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "bev" in out and "demo" in out and "extrinsic" in out
    with pytest.raises(SystemExit):
        main(["bev", "--help"])
    assert "--config" in capsys.readouterr().out


def test_bev_on_synthetic_mulran_and_bin(tmp_path, capsys):
    inputs = write_synthetic_inputs(tmp_path / "in")
    assert main(["bev", *map(str, inputs), "--out", str(tmp_path / "out"), "--propagation", "both"]) == 0
    stem = inputs[0].stem
    radar = cv2.imread(str(tmp_path / "out" / f"{stem}_radar_forward.png"), cv2.IMREAD_UNCHANGED)
    lidar = cv2.imread(str(tmp_path / "out" / f"{stem}_lidar.png"), cv2.IMREAD_UNCHANGED)
    assert radar.shape == lidar.shape == (300, 300) and radar.dtype == np.uint8
    assert (tmp_path / "out" / f"{stem}_radar_backward.png").is_file()
    # the demo scene's wall along y = +12 m, x in [-60, 8]: both sensors draw it in the same column
    grid = BevGrid()
    col = int(grid.y_left - 12.0) * 2
    rows = slice(int((grid.x_top - 5) * 2), int((grid.x_top + 55) * 2))
    for img in (radar, lidar):
        assert img[rows, col - 1:col + 1].max(axis=1).mean() > 2 * img[rows, col + 20:col + 40].mean()


def test_bev_with_a_config_layout(tmp_path):
    inputs = write_synthetic_inputs(tmp_path / "in")
    cfg = tmp_path / "p.yaml"
    cfg.write_text("/**:\n  ros__parameters:\n    bev: {size: 128, resolution: 1.0}\n"
                   "    radar: {layout: range_rows, range_resolution: 0.0595238, stamp: end}\n")
    assert main(["bev", str(inputs[0]), "--config", str(cfg), "--out", str(tmp_path / "o")]) == 0
    assert cv2.imread(str(tmp_path / "o" / f"{inputs[0].stem}_radar_forward.png")).shape[:2] == (128, 128)


def test_bad_inputs_give_one_clear_message(tmp_path, capsys):
    (tmp_path / "odd.png").write_bytes(cv2.imencode(".png", np.zeros((7, 9), np.uint8))[1].tobytes())
    (tmp_path / "x.txt").write_text("hello")
    assert main(["bev", str(tmp_path / "odd.png"), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert "odd.png: layout = 7 x 9 uint8" in err and "--config" in err and "Traceback" not in err
    assert main(["bev", str(tmp_path / "x.txt"), "--out", str(tmp_path / "o")]) == 1
    assert "extension = .txt" in capsys.readouterr().err


def test_bev_on_the_real_samples(samples, tmp_path):
    files = samples["oxford"][:1] + samples["boreas_rt"] + samples["kitti"][:1]
    assert main(["bev", *map(str, files), "--out", str(tmp_path)]) == 0
    written = sorted(p.name for p in tmp_path.glob("*.png"))
    assert len(written) == 3
    for p in tmp_path.glob("*.png"):
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        assert img.shape == (300, 300) and 0.002 < np.count_nonzero(img) / img.size < 0.99


def test_demo_runs_as_a_console_script(tmp_path):
    exe = __import__("shutil").which("radar-lidar-calib") or str(
        __import__("pathlib").Path(sys.executable).parent / "radar-lidar-calib")
    out = subprocess.run([exe, "demo", "--out", str(tmp_path)], capture_output=True, text=True, timeout=480)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "overview.png").is_file() and len(list((tmp_path / "bev").glob("*.png"))) >= 3
    # the online story: the knock detected, and a new segment
    knock = json.loads((tmp_path / "result_knock.json").read_text())
    assert len(knock["segments"]) == 2 and knock["changes"][0]["cause"] == "detected", knock["changes"]
    assert "after the knock" in out.stdout and (tmp_path / "plots_knock" / "convergence.png").is_file()
