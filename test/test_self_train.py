"""self-train: calibrate on the raw radar, train on the recording deskewed by that, choose the
checkpoint on held-out pairs, export, calibrate again; every stage resumable."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from radar_lidar_calib.cli import main
from radar_lidar_calib.errors import ConfigError
from radar_lidar_calib.gan.self_train import combined, HOLDOUT, more_precise, registration_spread, split


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    out = tmp_path_factory.mktemp("st") / "drive"
    assert main(["simulate", "--scene", "open_campus", "--duration", "6", "--seed", "31", "--out", str(out),
                 "--quiet"]) == 0
    return out


def test_combined_weighs_by_the_inverse_covariances_across_pi():
    a = {"x": 1.0, "y": 0.0, "yaw": math.pi - 0.01, "covariance": np.diag([1.0, 1.0, 1e-4]).tolist(),
         "converged": True, "pairs_used": 10}
    b = {"x": 2.0, "y": 1.0, "yaw": -math.pi + 0.01, "covariance": np.diag([3.0, 1.0, 1e-4]).tolist(),
         "converged": False, "pairs_used": 5}
    c = combined([a, b, {"x": None, "y": None, "yaw": None, "covariance": None, "converged": False, "pairs_used": 0}])
    assert c["x"] == pytest.approx(1.25) and c["y"] == pytest.approx(0.5)
    assert abs(abs(c["yaw"]) - math.pi) < 1e-9 and not c["converged"] and c["pairs_used"] == 15
    assert np.diag(c["covariance"])[0] == pytest.approx(0.75)
    assert math.isnan(combined([])["x"])


def test_self_train_says_which_calibration_is_the_more_precise():
    def result(sx, syaw):
        return {"covariance": np.diag([sx ** 2, sx ** 2, syaw ** 2]).tolist()}

    tight, loose = result(0.02, 1e-3), result(0.04, 2e-3)
    line = more_precise({"raw": loose, "cyclegan": tight})
    assert "CycleGAN's calibration is the more precise" in line and "2.8 cm against the raw radar's 5.7" in line
    assert "keep calibration.translator:=none" in more_precise({"raw": tight, "cyclegan": loose})
    assert "neither" in more_precise({"raw": result(0.02, 2e-3), "cyclegan": result(0.04, 1e-3)})
    assert "no standard errors" in more_precise({"raw": result(float("nan"), 1e-3), "cyclegan": tight})
    # the same standard errors are no gain; a model that fell back on most pairs gave the raw radar's calibration
    assert "neither" in more_precise({"raw": tight, "cyclegan": dict(tight)})
    misfit = {**tight, "translator_fallbacks": 247, "translator_guarded": 247}
    line = more_precise({"raw": tight, "cyclegan": misfit})
    assert "does not fit this radar: 247 of 247" in line and "keep calibration.translator:=none" in line
    assert "CycleGAN's" in more_precise({"raw": loose, "cyclegan": {**tight, "translator_fallbacks": 3,
                                                                    "translator_guarded": 40}})


def test_self_train_runs_every_stage_and_goes_on_where_it_stopped(drive, tmp_path, capsys):
    from radar_lidar_calib.bev import BevGrid
    from radar_lidar_calib.datasets.recording import read_ground_truth
    from radar_lidar_calib.gan.data import BevDataset
    from radar_lidar_calib.guard import misfit_advice
    from radar_lidar_calib.translate import load_translator, TorchTranslator

    out = tmp_path / "st"
    args = ["self-train", str(drive / "bag"), "--config", str(drive / "params.yaml"), "--out", str(out),
            "--iterations-per-epoch", "4", "--preset", "tiny"]
    assert main(args + ["--epochs", "1"]) == 0
    printed = capsys.readouterr().out
    assert "raw radar" in printed and "CycleGAN" in printed and f"calibration.model:={out / 'generator.pt'}" in printed
    assert "precision: " in printed
    summary = json.loads((out / "summary.json").read_text())
    truth = read_ground_truth(drive / "ground_truth.yaml").planar
    assert summary["epoch"] == 1 and summary["model"] == str(out / "generator.pt")
    for key in ("raw", "cyclegan"):
        r = summary[key]
        assert r["pairs_used"] > 0 and np.hypot(r["x"] - truth[0], r["y"] - truth[1]) < 0.5
        assert abs(math.degrees(math.remainder(r["yaw"] - truth[2], 2 * math.pi))) < 1.0
    # the dataset is the recording deskewed by the raw estimate; a fifth of it was held out
    data = BevDataset.load(out / "dataset.npz")
    train, held = split(data)
    assert len(held) == len(data) // HOLDOUT and len(train) + len(held) == len(data) and data.has_aligned
    translator = load_translator(out / "generator.pt", BevGrid(300, 300, 0.5))
    assert str(drive / "bag") in " ".join(translator.metadata["data"]["sources"])
    assert translator.metadata["tta"] == 4
    choice = json.loads((out / "checkpoint_choice.json").read_text())
    assert set(choice["held_out_ncc"]) == {"1"} and np.isfinite(choice["raw_radar_ncc"])
    assert set(choice["held_out_spread_ratio"]) == {"1"} and len(choice["raw_radar_spread"]) == 3
    # the choice's measure: a translator that shifts each pair's radar by +-2 cells spreads the registrations
    rng = np.random.default_rng(0)
    params = {"calibration.method": "mi"}
    start = (summary["raw"]["x"], summary["raw"]["y"], summary["raw"]["yaw"])
    plain, none = registration_spread(lambda bev: bev, held, start, BevGrid(300, 300, 0.5), params)
    shifted, _ = registration_spread(lambda bev: np.roll(bev, rng.choice([-2, 2]), axis=int(rng.integers(2))), held,
                                     start, BevGrid(300, 300, 0.5), params)
    assert np.hypot(*shifted[:2]) > np.hypot(*plain[:2]) + 0.3 and plain[2] < np.radians(1.0) and none == 0
    # and it counts the pairs the guard registered on the raw radar: a learned translator that blanks
    # every image falls back on each, and so spreads exactly as the raw radar (why the choice skips it)
    blank = TorchTranslator(lambda t: t * 0, {}, out / "blank.pt")
    copied, fell = registration_spread(blank, held, start, BevGrid(300, 300, 0.5), params)
    assert fell == len(held) and np.allclose(copied, plain)
    # again with more epochs: the raw calibration and the dataset are kept, training resumes at epoch 2
    raw_file, first = out / "raw" / "result_0.json", out / "train" / "checkpoint_epoch_1.pt"
    stamps = (raw_file.stat().st_mtime_ns, (out / "dataset.npz").stat().st_mtime_ns, first.stat().st_mtime_ns)
    assert main(args + ["--epochs", "2"]) == 0
    assert stamps == (raw_file.stat().st_mtime_ns, (out / "dataset.npz").stat().st_mtime_ns, first.stat().st_mtime_ns)
    history = json.loads(__import__("torch").load(out / "train" / "latest.pt", weights_only=True)["history"])
    assert [h["epoch"] for h in history] == [1, 2]
    choice = json.loads((out / "checkpoint_choice.json").read_text())
    assert set(choice["held_out_ncc"]) == {"1", "2"}
    ratio, fell = choice["held_out_spread_ratio"], choice["held_out_fallbacks"]
    fits = [e for e in ratio if not misfit_advice(fell[e], choice["held_out_pairs"])]
    want = min(fits, key=ratio.get) if fits else min(fell, key=lambda e: (fell[e], ratio[e]))
    assert choice["epoch"] == int(want)
    # nothing left to do: nothing is done again
    model_stamp = (out / "generator.pt").stat().st_mtime_ns
    assert main(args + ["--epochs", "2"]) == 0
    assert (out / "generator.pt").stat().st_mtime_ns == model_stamp
    assert "raw radar" in capsys.readouterr().out


def test_self_train_says_what_is_wrong_in_one_line(tmp_path, capsys):
    from radar_lidar_calib.datasets.bag import BagWriter
    from radar_lidar_calib.gan.self_train import self_train

    with pytest.raises(ConfigError, match="not found"):
        self_train([tmp_path / "nothing"], tmp_path / "out", {})
    with BagWriter(tmp_path / "empty", "mcap"):
        pass  # a bag without a message
    assert main(["self-train", str(tmp_path / "empty"), "--out", str(tmp_path / "out"), "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "empty: radar topic = /radar/polar; expected one of the bag's topics: none" in err[0]


def test_a_file_killed_mid_write_leaves_the_last_whole_one(tmp_path):
    """The dataset, checkpoints and models that a resumed self-train reads are written whole or not at
    all: a writer that dies half-way leaves the previous file and no partial one beside it."""
    import torch

    from radar_lidar_calib.config import write_atomic
    from radar_lidar_calib.gan.data import BevDataset

    rng = np.random.default_rng(0)
    data = BevDataset(rng.integers(0, 255, (3, 8, 8), dtype=np.uint8), rng.integers(0, 255, (3, 8, 8), dtype=np.uint8),
                      np.zeros((0, 8, 8), np.uint8), np.zeros(3), np.zeros(3, int), ["a"], (8, 8, 0.5))
    path = data.save(tmp_path / "dataset.npz")
    assert np.array_equal(BevDataset.load(path).radar, data.radar)

    def dies(f):
        f.write(b"PK\x03\x04 half a zip")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_atomic(path, dies)
    assert np.array_equal(BevDataset.load(path).lidar, data.lidar)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dataset.npz"]
    write_atomic(tmp_path / "state.pt", lambda f: torch.save({"epoch": torch.tensor(3)}, f))
    assert int(torch.load(tmp_path / "state.pt", weights_only=True)["epoch"]) == 3


def test_checkpoints_and_exported_models_are_written_atomically(tmp_path, monkeypatch):
    """Training's checkpoints and the exported model go through write_atomic (a plain torch.save
    there would leave half a file to a resumed self-train)."""
    from radar_lidar_calib import config
    from radar_lidar_calib.gan import train as train_module
    from radar_lidar_calib.gan.data import BevDataset
    from radar_lidar_calib.gan.export import export_checkpoint

    written, atomic = [], config.write_atomic

    def recorded(path, write):
        written.append(Path(path).name)
        return atomic(path, write)

    monkeypatch.setattr(train_module, "write_atomic", recorded)
    monkeypatch.setattr(config, "write_atomic", recorded)
    rng = np.random.default_rng(1)
    data = BevDataset(rng.integers(0, 255, (2, 40, 40), dtype=np.uint8), rng.integers(0, 255, (2, 40, 40), dtype=np.uint8),
                      np.zeros((0, 40, 40), np.uint8), np.zeros(2), np.zeros(2, int), ["a"], (40, 40, 0.5))
    config = train_module.TrainConfig(preset="tiny", epochs=1, crop=32, iterations_per_epoch=1)
    train_module.train(data, tmp_path / "run", config, progress=False, log=None)
    export_checkpoint(tmp_path / "run" / "checkpoint_epoch_1.pt", tmp_path / "model.pt")
    assert sorted(written) == ["checkpoint_epoch_1.pt", "latest.pt", "model.pt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.pt", "run"]
