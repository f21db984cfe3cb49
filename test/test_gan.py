"""CycleGAN: the networks of Tables 1-2, training, data parallel, export and the loader's refusals."""
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
import torch

from radar_lidar_calib.bev import BevGrid
from radar_lidar_calib.errors import ConfigError
from radar_lidar_calib.gan.data import align_radar, BevDataset
from radar_lidar_calib.gan.export import export_checkpoint
from radar_lidar_calib.gan.networks import Discriminator, Generator, layer_table, parameter_count, PRESETS, Translator
from radar_lidar_calib.gan.train import content_shift, gan_loss, ImagePool, load_checkpoint, lr_factor, train, TrainConfig
from radar_lidar_calib.translate import load_translator

# Table 1 (generator) and Table 2 (discriminator) of the paper: parameters per layer
TABLE1 = [3200, 73856, 295168] + [1_180_160] * 9 + [295_040, 73_792, 3137]
TABLE2 = [1088, 131_200, 524_544, 2_097_664]


def test_the_paper_preset_has_the_parameters_of_tables_1_and_2():
    g, d = Generator(PRESETS["paper"]), Discriminator(PRESETS["paper"])
    rows = layer_table(g, 256)
    table_rows = [r for r in rows if r[0].count(".") == 1]  # the generator's own layers, blocks whole
    assert [r[2] for r in table_rows] == TABLE1 and parameter_count(g) == sum(TABLE1) == 11_365_633
    shapes = [r[1][1:] for r in table_rows]
    # the real shapes (Table 1 prints some wrongly, see docs/design.md)
    assert shapes[:3] == [(64, 256, 256), (128, 128, 128), (256, 64, 64)]
    assert all(s == (256, 64, 64) for s in shapes[3:12])
    assert shapes[12:] == [(128, 128, 128), (64, 256, 256), (1, 256, 256)]
    drows = layer_table(d, 256)
    assert [r[2] for r in drows[:4]] == TABLE2 and drows[4][2] == 4 * 4 * 512 + 1  # + the 1-channel output
    assert [r[1][1:] for r in drows] == [(64, 128, 128), (128, 64, 64), (256, 32, 32), (512, 31, 31), (1, 30, 30)]
    assert parameter_count(d) == sum(TABLE2) + 8193


def test_any_input_size_comes_back_the_same_size():
    t = Translator(Generator(PRESETS["tiny"])).eval()
    for h, w in ((300, 300), (301, 299), (97, 130)):
        with torch.no_grad():
            y = t(torch.rand(2, 1, h, w))
        assert y.shape == (2, 1, h, w) and float(y.min()) >= 0 and float(y.max()) <= 1


def _toy_dataset(n=12, size=48, seed=0):
    """Speckled radar-like images and clean LiDAR-like lines (the CycleGAN's X and Y)."""
    rng = np.random.default_rng(seed)
    radar = np.zeros((n, size, size), np.uint8)
    lidar = np.zeros((n, size, size), np.uint8)
    for i in range(n):
        r = rng.integers(5, size - 5, 2)
        lidar[i, r[0], :] = 255
        lidar[i, :, r[1]] = 200
        radar[i] = np.clip(rng.exponential(20, (size, size)), 0, 255)
        radar[i, r[0] - 1:r[0] + 2, :] = 180
    return BevDataset(radar, lidar, radar.copy(), np.arange(n, dtype=float), np.zeros(n, np.int64), ["toy"],
                      (size, size, 0.5))


def test_a_short_training_run_lowers_the_cycle_loss_and_resumes(tmp_path):
    ds = _toy_dataset()
    cfg = TrainConfig(preset="tiny", epochs=4, crop=32, iterations_per_epoch=25, seed=1)
    result = train(ds, tmp_path, cfg, progress=False, log=None)
    cycle = [h["cycle"] for h in result["history"]]
    assert cycle[-1] < 0.6 * cycle[0], cycle
    assert [h["lr"] for h in result["history"]] == pytest.approx([2e-4, 2e-4, 2e-4 * 2 / 3, 2e-4 / 3])
    # checkpoints are plain tensors: they load with weights_only=True, and resume carries on
    state = load_checkpoint(tmp_path / "checkpoint_epoch_2.pt")
    assert int(state["epoch"]) == 2
    # resuming epoch 3 of 4 gives the weights of the uninterrupted run: optimisers, pools, schedule
    train(ds, tmp_path / "b", cfg, resume=str(tmp_path / "checkpoint_epoch_3.pt"), progress=False, log=None)
    straight = load_checkpoint(tmp_path / "latest.pt")["generators"]
    resumed = load_checkpoint(tmp_path / "b" / "latest.pt")["generators"]
    assert all(torch.equal(straight[k], resumed[k]) for k in straight)
    # the same seed gives the same weights
    again = train(ds, tmp_path / "c", cfg, progress=False, log=None)
    assert again["history"] == result["history"]


def test_checkpoints_never_unpickle_objects(tmp_path):
    class Evil:
        def __reduce__(self):
            return (os.system, ("echo pwned",))

    torch.save({"generators": Evil()}, tmp_path / "evil.pt")
    with pytest.raises(Exception, match="(?i)weights_only|unsupported|global"):
        load_checkpoint(tmp_path / "evil.pt")


def test_losses_pool_and_schedule():
    pred = torch.zeros(2, 1, 4, 4)
    assert float(gan_loss("lsgan")(pred, True)) == pytest.approx(1.0)
    assert float(gan_loss("log")(pred, True)) == pytest.approx(np.log(2))
    with pytest.raises(ValueError):
        gan_loss("wgan")
    assert [lr_factor(e, 10) for e in range(10)] == pytest.approx([1] * 5 + [5 / 6, 4 / 6, 3 / 6, 2 / 6, 1 / 6])
    import random

    pool = ImagePool(2, random.Random(0))
    first = pool.query(torch.ones(2, 1, 2, 2))
    assert torch.equal(first, torch.ones(2, 1, 2, 2)) and len(pool.images) == 2
    mixed = pool.query(torch.zeros(8, 1, 2, 2))
    assert 0 < float(mixed.sum()) < 8 * 4  # some images from the history, some new


def _moved(image: torch.Tensor, shift) -> torch.Tensor:
    """``image`` (N, 1, H, W) with its content moved by ``shift`` (rows, cols; px, a tensor), bilinear."""
    h, w = image.shape[-2:]
    theta = torch.zeros(1, 2, 3)
    theta[0, 0, 0] = theta[0, 1, 1] = 1.0
    theta = theta + torch.nn.functional.pad(torch.stack([-shift[1] * 2 / w, -shift[0] * 2 / h])[None, :, None],
                                            (2, 0))
    grid = torch.nn.functional.affine_grid(theta, list(image.shape), align_corners=False)
    return torch.nn.functional.grid_sample(image, grid, align_corners=False, padding_mode="border")


def test_the_shift_loss_measures_how_far_a_translation_moves_the_content_and_its_gradient_undoes_it(tmp_path):
    import cv2

    rng = np.random.default_rng(3)
    dots = cv2.GaussianBlur((rng.random((96, 96)) < 0.03).astype(np.float32), (0, 0), 1.5)
    image = torch.from_numpy(dots)[None, None]
    for want in ((0.3, 0.0), (0.0, -0.25), (-0.6, 0.45)):
        got = content_shift(_moved(image, torch.tensor(want)), image)[0].numpy()
        # the parabola through one-pixel samples reads small shifts as about 0.8 of themselves
        assert np.all(np.abs(got - 0.8 * np.array(want)) < 0.05), (want, got)
    assert content_shift(image, image).abs().max() < 1e-4
    # a translation that moves the content is pulled back by the loss's gradient
    shift = torch.tensor([0.5, -0.4], requires_grad=True)
    opt = torch.optim.Adam([shift], lr=0.05)
    for _ in range(80):
        opt.zero_grad()
        content_shift(_moved(image, shift), image).abs().sum().backward()
        opt.step()
    assert shift.detach().abs().max() < 0.1, shift
    # training: off by default (the paper's loss), and recorded per epoch when on
    assert TrainConfig().shift_weight == 0
    ds = _toy_dataset(size=40)
    off = train(ds, tmp_path / "off", TrainConfig(preset="tiny", epochs=1, crop=32, iterations_per_epoch=3),
                progress=False, log=None)["history"][0]
    config = TrainConfig(preset="tiny", epochs=1, crop=32, iterations_per_epoch=3, shift_weight=1.0)
    on = train(ds, tmp_path / "on", config, progress=False, log=None)["history"][0]
    assert off["shift"] == 0 and on["shift"] > 0
    assert on["cycle"] != off["cycle"]  # the term reaches the generators' step


def test_export_load_and_eager_agree_and_the_loader_refuses_what_it_must(tmp_path):
    ds = _toy_dataset(size=40)
    train(ds, tmp_path, TrainConfig(preset="tiny", epochs=1, crop=32, iterations_per_epoch=3), progress=False, log=None)
    model = export_checkpoint(tmp_path / "latest.pt", tmp_path / "model.pt")
    tr = load_translator(model, BevGrid(40, 40, 0.5))
    assert tr.metadata["grid"] == {"rows": 40, "cols": 40, "resolution": 0.5}
    assert tr.metadata["weights"] == "the last step's"
    assert tr.metadata["network"]["width"] == PRESETS["tiny"].width and tr.metadata["data"]["pairs"] == len(ds)
    state = load_checkpoint(tmp_path / "latest.pt")
    gen = Generator(PRESETS["tiny"])
    gen.load_state_dict({k[2:]: v for k, v in state["generators"].items() if k.startswith("G.")})
    x = ds.radar[0].astype(np.float32) / 255
    with torch.no_grad():
        eager = Translator(gen).eval()(torch.from_numpy(x)[None, None])[0, 0].numpy()
    assert np.abs(tr(x) - eager).max() < 1e-5
    with pytest.raises(ConfigError, match="trained for a 40 x 40 BEV at 0.5 m/px.*300 x 300"):
        load_translator(model, BevGrid(300, 300, 0.5))
    with pytest.raises(ConfigError, match="not found"):
        load_translator(tmp_path / "missing.pt", BevGrid(40, 40, 0.5))
    (tmp_path / "corrupt.pt").write_bytes(model.read_bytes()[:5000])
    with pytest.raises(ConfigError, match="not a TorchScript model"):
        load_translator(tmp_path / "corrupt.pt", BevGrid(40, 40, 0.5))
    torch.jit.save(torch.jit.script(Translator(Generator(PRESETS["tiny"]))), str(tmp_path / "bare.pt"))
    with pytest.raises(ConfigError, match="no radar_lidar_calib metadata"):
        load_translator(tmp_path / "bare.pt", BevGrid(40, 40, 0.5))


def test_data_parallel_training_with_two_cpu_processes(tmp_path):
    data = _toy_dataset(n=8, size=40).save(tmp_path / "toy.npz")
    torchrun = Path(sys.executable).with_name("torchrun")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    import socket

    with socket.socket() as s:  # a free port, so that parallel runs do not collide
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.run([str(torchrun), "--nproc_per_node", "2", "--master_port", str(port), "-m",
                           "radar_lidar_calib.cli",
                           "train", str(data), "--out", str(tmp_path / "ddp"), "--preset", "tiny", "--epochs", "2",
                           "--iterations-per-epoch", "3", "--crop", "32", "--quiet", "--device", "cpu"],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "2 process(es)" in proc.stdout  # rank 0 reports; the ranks checked that their weights agree
    state = load_checkpoint(tmp_path / "ddp" / "latest.pt")
    assert int(state["epoch"]) == 2


def test_radar_alignment_into_the_lidar_frame():
    grid = BevGrid(100, 100, 0.5)
    img = np.zeros((100, 100), np.float32)
    r0, c0 = 30, 50
    img[r0, c0] = 1
    centre = grid.cell_centres()[r0, c0]  # (9.75, -0.25) in the radar frame
    out = align_radar(img, grid, 2.0, 1.0, np.pi / 2)  # p_lidar = R(90 deg) p_radar + (2, 1)
    want = np.array([-centre[1] + 2.0, centre[0] + 1.0])
    idx = int(grid.flat_index(want[None])[0])
    assert np.unravel_index(np.argmax(out), out.shape) == divmod(idx, 100) and out.max() > 0.9


def test_commands_refuse_bad_inputs_with_one_line(tmp_path, capsys):
    from radar_lidar_calib.cli import main

    ds = _toy_dataset(size=40)
    data = ds.save(tmp_path / "toy.npz")
    train(ds, tmp_path / "t", TrainConfig(preset="tiny", epochs=1, crop=32, iterations_per_epoch=2), progress=False,
          log=None)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    assert main(["export", str(tmp_path / "junk.pt"), "--out", str(tmp_path / "m.pt")]) == 1
    assert "not a radar_lidar_calib training checkpoint" in capsys.readouterr().err
    partial = {k: v for k, v in load_checkpoint(tmp_path / "t" / "latest.pt").items() if k != "data"}
    torch.save(partial, tmp_path / "partial.pt")  # tensors and numbers, but no data summary
    assert main(["export", str(tmp_path / "partial.pt"), "--out", str(tmp_path / "m.pt")]) == 1
    assert "not a radar_lidar_calib training checkpoint (no data)" in capsys.readouterr().err
    with pytest.raises(ValueError, match="not the .* of --preset small"):
        train(ds, tmp_path / "t2", TrainConfig(preset="small", epochs=2, crop=32, iterations_per_epoch=2),
              resume=str(tmp_path / "t" / "latest.pt"), progress=False, log=None)
    (tmp_path / "bad.npz").write_bytes(b"garbage")
    assert main(["train", str(tmp_path / "bad.npz"), "--out", str(tmp_path / "o"), "--quiet"]) == 1
    assert "cannot build the BEV dataset" in capsys.readouterr().err
    other = BevDataset(ds.radar[:, :32, :32].copy(), ds.lidar[:, :32, :32].copy(), ds.aligned[:, :32, :32].copy(),
                       ds.stamps, ds.source, ds.sources, (32, 32, 0.5)).save(tmp_path / "other.npz")
    assert main(["evaluate-translation", str(other), "--checkpoints", str(tmp_path / "t" / "latest.pt"),
                 "--cnn-train", str(data), "--out", str(tmp_path / "e"), "--quiet"]) == 1
    assert "trained for a 40 x 40 BEV" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # the CNN baseline must not train on the pairs it is scored on
        main(["evaluate-translation", str(data), "--out", str(tmp_path / "e")])


def test_train_with_no_epochs_saves_the_dataset_and_says_it_trained_nothing(tmp_path, capsys):
    """``train --epochs 0 --save-dataset D.npz``: the BEV pairs saved for later runs, no checkpoint,
    and a last line that says so (not the usual "checkpoints: ...")."""
    from radar_lidar_calib.cli import main

    ds = _toy_dataset(size=40)
    data = ds.save(tmp_path / "toy.npz")
    assert main(["train", str(data), "--epochs", "0", "--save-dataset", str(tmp_path / "copy.npz"), "--out",
                 str(tmp_path / "o"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "no epoch trained (--epochs 0), no checkpoint written" in out and "checkpoints:" not in out
    assert np.array_equal(BevDataset.load(tmp_path / "copy.npz").radar, ds.radar)
    assert not list((tmp_path / "o").glob("*.pt"))


def test_table_rows_of_two_runs_with_the_same_epoch_or_file_name_are_both_kept(tmp_path):
    """Two runs' epoch 1 (or two models called e5.pt) are two rows of Table 3, the second named by
    its path; before, the second replaced the first without a word."""
    from radar_lidar_calib.gan.evaluate import generator_rows, row_name

    ds = _toy_dataset(size=40)
    train(ds, tmp_path / "t", TrainConfig(preset="tiny", epochs=1, crop=32, iterations_per_epoch=1), progress=False,
          log=None)
    a, b = tmp_path / "t" / "checkpoint_epoch_1.pt", tmp_path / "t" / "latest.pt"
    rows = generator_rows([a, b], grid=ds.grid)
    assert list(rows) == ["CycleGAN (epoch 1)", f"CycleGAN ({b})"]
    assert row_name(rows, "epoch 2", b) == "CycleGAN (epoch 2)"


def test_training_and_inference_options_default_to_the_paper_and_travel_with_the_export(tmp_path):
    """Discriminator lr / norm, radar window, LiDAR blur at training; floor and turn averaging at
    inference. The defaults are the paper's method; the exported file applies what it was trained with."""
    assert TrainConfig().d_lr == 0 and TrainConfig().radar_window == (0.0, 1.0) and TrainConfig().lidar_blur == 0
    assert PRESETS["tiny"].d_norm == "instance"
    assert not any(isinstance(m, torch.nn.InstanceNorm2d)
                   for m in Discriminator(type(PRESETS["tiny"])(8, 4, 16, 3, "none")).modules())
    ds = _toy_dataset(size=40)
    cfg = TrainConfig(preset="tiny", epochs=1, crop=32, iterations_per_epoch=3, d_lr=4e-4, radar_window=(0.05, 0.6),
                      lidar_blur=1.0, network={"d_norm": "none"})
    train(ds, tmp_path, cfg, progress=False, log=None)
    model = export_checkpoint(tmp_path / "latest.pt", tmp_path / "model.pt", floor=0.1, tta=4)
    tr = load_translator(model, BevGrid(40, 40, 0.5))
    assert tr.metadata["floor"] == 0.1 and tr.metadata["tta"] == 4 and tr.metadata["radar_window"] == [0.05, 0.6]
    state = load_checkpoint(tmp_path / "latest.pt")
    gen = Generator(PRESETS["tiny"]).eval()
    gen.load_state_dict({k[2:]: v for k, v in state["generators"].items() if k.startswith("G.")})
    x = torch.from_numpy(ds.radar[0].astype(np.float32) / 255)[None, None]
    plain = Translator(gen)
    with torch.no_grad():
        views = [torch.rot90(plain(torch.rot90(torch.clamp((x - 0.05) / 0.55, 0, 1), k, [2, 3])), -k, [2, 3])
                 for k in range(4)]
        want = torch.stack(views).mean(0)
        want = torch.where(want > 0.1, want, torch.zeros_like(want))[0, 0].numpy()
    assert np.abs(tr(x[0, 0].numpy()) - want).max() < 1e-5
    with torch.no_grad():  # non-square inputs turn one at a time and come back their own size
        assert Translator(gen, tta=8)(torch.rand(1, 1, 36, 44)).shape == (1, 1, 36, 44)


def test_the_range_channel_is_each_cells_distance_and_travels_with_crops_training_and_export(tmp_path):
    from radar_lidar_calib.gan.networks import NetworkConfig, range_image
    from radar_lidar_calib.gan.train import _batch, dataset_ranges

    r = range_image(5, 5, 10.0, 2.0, 2.0)[0, 0].numpy()  # 10 m/px, the sensor in the middle cell
    assert r[2, 2] == pytest.approx(-1.0) and r[2, 4] == pytest.approx(20.0 / 50 - 1) and r[0, 0] == pytest.approx(
        np.hypot(20, 20) / 50 - 1)
    # the crops of an image and of its range channel are the same crop, turned and flipped alike
    ds = _toy_dataset(n=2, size=40)
    ds.grid = (40, 40, 0.4)  # not the 0.5 m/px default of anything: export must pass the grid's own
    ranges = dataset_ranges(ds)
    encoded = np.round((ranges + 1) * 100).astype(np.uint8)  # an image whose pixels are their range
    rng = np.random.default_rng(3)
    for _ in range(8):
        img, rc = _batch(encoded[None], [0], 24, rng, ranges=ranges)
        back = np.round(((img / 0.9 + 1) / 2 * 255).numpy())
        assert np.array_equal(back, np.round((rc.numpy() + 1) * 100))
    assert not np.array_equal(ranges[:24, :24], ranges[8:32, 8:32])
    # trained with it, exported, loaded: the file makes the channel itself and agrees with eager
    cfg = TrainConfig(preset="tiny", epochs=1, crop=32, iterations_per_epoch=3, network={"range_channel": True})
    train(ds, tmp_path, cfg, progress=False, log=None)
    model = export_checkpoint(tmp_path / "latest.pt", tmp_path / "model.pt", tta=4)
    tr = load_translator(model, BevGrid(40, 40, 0.4))
    assert tr.metadata["network"]["range_channel"] and "range" in tr.metadata["normalisation"]
    state = load_checkpoint(tmp_path / "latest.pt")
    gen = Generator(NetworkConfig(**{**PRESETS["tiny"].to_dict(), "range_channel": True})).eval()
    gen.load_state_dict({k[2:]: v for k, v in state["generators"].items() if k.startswith("G.")})
    assert gen.model[1].in_channels == 2
    x = torch.from_numpy(ds.radar[0].astype(np.float32) / 255)[None, None]
    with torch.no_grad():
        rimg = range_image(40, 40, 0.4, 19.5, 19.5)
        image = Translator(gen, resolution=0.4)._image
        views = [torch.rot90(image(gen(torch.cat([torch.rot90(x * 1.8 - 0.9, k, [2, 3]), rimg], 1))), -k, [2, 3])
                 for k in range(4)]
    assert np.abs(tr(x[0, 0].numpy()) - torch.stack(views).mean(0)[0, 0].numpy()).max() < 1e-5
    with torch.no_grad():  # other sizes: the channel is made for them
        assert Translator(gen, tta=4, resolution=0.4)(torch.rand(1, 1, 36, 42)).shape == (1, 1, 36, 42)
    with pytest.raises(ValueError, match="resolution"):
        Translator(gen)


def test_single_domain_sources_train_unpaired_and_balanced(tmp_path, samples):
    """radar:PATH and lidar:PATH add one domain's BEVs (scan files, folders, RADIATE folders); a
    dataset of them has more LiDAR than radar images, no aligned pairs, and trains; balanced, every
    source's radar images are drawn equally often."""
    from radar_lidar_calib.cli import main
    from radar_lidar_calib.config import defaults
    from radar_lidar_calib.gan.data import domain_dataset, load_inputs
    from radar_lidar_calib.gan.train import source_weights

    assert main(["simulate", "--duration", "1", "--seed", "3", "--format", "mulran", "--out", str(tmp_path / "m"),
                 "--quiet"]) == 0
    pngs = sorted((tmp_path / "m").rglob("*.png"))
    bins = sorted((tmp_path / "m").rglob("*.bin"))
    assert pngs and bins
    radar = domain_dataset(f"radar:{pngs[0].parent}", defaults())  # a folder of MulRan polar PNGs, detected
    lidar = domain_dataset(f"lidar:{bins[0].parent}", defaults())
    assert radar.radar.shape == (len(pngs), 300, 300) and len(radar.lidar) == 0 and radar.radar.max() > 0
    assert lidar.lidar.shape == (len(bins), 300, 300) and len(lidar.radar) == 0 and lidar.lidar.max() > 0
    one = domain_dataset(f"radar:{pngs[0]}", defaults())  # one file
    assert np.array_equal(one.radar[0], radar.radar[0])
    both = load_inputs([f"radar:{pngs[0].parent}", f"radar:{pngs[0]}", f"lidar:{bins[0].parent}"], defaults())
    assert len(both.radar) == len(pngs) + 1 and len(both.lidar) == len(bins) and not both.has_aligned
    assert both.summary()["radar_images"] == len(pngs) + 1 and both.source.tolist() == [0] * len(pngs) + [1]
    w = source_weights(both)
    assert w[both.source == 0].sum() == pytest.approx(0.5) and w[-1] == pytest.approx(0.5)
    cfg = TrainConfig(preset="tiny", epochs=1, crop=32, iterations_per_epoch=3, seed=0, balance_sources=True)
    assert train(both, tmp_path / "run", cfg, progress=False, log=None)["history"][0]["cycle"] > 0
    for bad, say in (("radar:", "radar:PATH or lidar:PATH"), (f"lidar:{pngs[0].parent}", "no lidar scans")):
        with pytest.raises(ValueError, match=say):
            domain_dataset(bad, defaults())
    with pytest.raises(ValueError, match="1 LiDAR|0 LiDAR"):
        train(radar, tmp_path / "none", cfg, progress=False, log=None)
    if samples.get("radiate"):  # real scans: a RADIATE folder's radar alone, KITTI's LiDAR with its preset
        kitti = Path(__file__).resolve().parent.parent / "config" / "kitti.yaml"
        real = load_inputs([f"radar:{samples['radiate'][0]}", f"lidar:{samples['kitti'][0].parent}:config={kitti}"],
                           defaults())
        assert len(real.radar) == 18 and len(real.lidar) == 4 and real.radar.mean() > 5


def test_the_radar_only_sources_take_the_share_given(tmp_path, monkeypatch):
    """--radar-only-share: the radar:PATH sources together get that share of the draws, the recordings
    the rest, each source of a group alike; a share outside [0, 1) is refused by name."""
    from radar_lidar_calib.gan.train import source_weights

    img = np.zeros((10, 32, 32), np.uint8)
    data = BevDataset(img, img[:1], img[:0], np.zeros(10), np.array([0] * 6 + [1] * 2 + [2] + [3]),
                      ["sim:a:0:1", "sim:b:0:1", "radar:oxford", "radar:boreas"], (32, 32, 0.5))
    even = source_weights(data)
    assert [even[data.source == k].sum() for k in range(4)] == pytest.approx([0.25] * 4)
    w = source_weights(data, 0.2)
    assert [w[data.source == k].sum() for k in range(4)] == pytest.approx([0.4, 0.4, 0.1, 0.1])
    assert np.allclose(w[:6], w[0])  # within a source, every image alike
    assert np.array_equal(source_weights(data, 0.0), even)
    import radar_lidar_calib.gan.train as train_module

    asked = []
    monkeypatch.setattr(train_module, "source_weights", lambda d, share=0.0: asked.append(share) or w)
    cfg = TrainConfig(preset="tiny", epochs=1, crop=32, iterations_per_epoch=1, seed=0, radar_only_share=0.2)
    train(data, tmp_path / "run", cfg, progress=False, log=None)  # a share alone draws balanced, with the share
    assert asked == [0.2]
    with pytest.raises(ValueError, match="radar-only-share.* 1.5"):
        train(data, "/nonexistent", TrainConfig(balance_sources=True, radar_only_share=1.5), progress=False, log=None)


def test_randomised_radar_spans_other_radars_and_keeps_the_structure():
    """--radar-randomise: a simulated BEV as another radar might see it. Over many draws the
    background's median covers the real scans' levels (Oxford CTS350-X about 6.5, Boreas-RT RAS6
    about 26 on the 8-bit scale, docs/design.md), a wall stays brighter than the background, and
    many draws carry radial streaks: a 1-degree sector of a ring around the sensor (the image
    centre) well above the ring's median (with the streaks taken out: 1 draw in 100 here)."""
    from radar_lidar_calib.gan.train import randomised_radar

    rng = np.random.default_rng(3)
    n = 200
    bev = rng.integers(1, 30, (n, n)).astype(np.uint8)
    bev[140:143, 60:140] = 120  # a wall 41 px in front of the sensor
    rows, cols = np.indices(bev.shape)
    r = np.hypot(rows - (n - 1) / 2, cols - (n - 1) / 2)
    sector = (np.degrees(np.arctan2(rows - (n - 1) / 2, cols - (n - 1) / 2)) % 360).astype(int)
    ring, wall = (r > 15) & (r < 60) & ((rows < 137) | (rows > 145)), np.zeros(bev.shape, bool)
    wall[140:143, 70:130] = True
    medians, streaky = [], 0
    for _ in range(100):
        out = randomised_radar(bev, rng)
        assert out.shape == bev.shape and np.isfinite(out).all() and out.min() >= 0 and out.max() <= 255
        medians.append(np.median(out[ring]))
        assert out[wall].mean() > medians[-1] + 20
        means = np.bincount(sector[ring], weights=out[ring], minlength=360) / np.bincount(sector[ring], minlength=360)
        streaky += np.max(means - np.median(means)) > 15
    assert min(medians) < 8 and max(medians) > 26
    assert 30 < streaky < 100


def test_the_beam_smear_wraps_round_the_full_circle():
    """A return on the first azimuth of a polar scan smears onto the last ones as onto the second
    ones (0 and 360 deg are neighbours), and along the range as a Gaussian of the bin sigma."""
    from radar_lidar_calib.gan.train import smeared_polar

    polar = np.zeros((720, 50), np.float32)
    polar[0, 25] = 100.0
    out = smeared_polar(polar, beam=2.0, cell=0.6)
    assert out.shape == polar.shape and out.dtype == np.float32
    np.testing.assert_allclose(out[719], out[1], rtol=1e-5)
    np.testing.assert_allclose(out[718], out[2], rtol=1e-5)
    assert out[719, 25] > 0.15 * out[0, 25] and out[360].max() == 0.0
    assert out[0, 24] == pytest.approx(out[0, 26]) and 0.1 < out[0, 24] / out[0, 25] < 0.5
    assert out.sum() == pytest.approx(100.0, rel=1e-3)  # nothing lost at the seam


def test_only_the_recordings_radar_crops_are_randomised(tmp_path, monkeypatch):
    """radar_randomise = 1: every crop of a recording's radar is randomised, none of a radar:PATH
    source's real scans; 0 (the default) randomises none; a share outside [0, 1] is refused by name."""
    import radar_lidar_calib.gan.train as train_module

    seen = []
    real = train_module.randomised_radar
    monkeypatch.setattr(train_module, "randomised_radar", lambda c, rng: seen.append(int(c.max())) or real(c, rng))
    img = np.zeros((4, 32, 32), np.uint8)
    img[:2], img[2:] = 10, 200  # simulated 10, real 200
    data = BevDataset(img, img[:1], img[:0], np.zeros(4), np.array([0, 0, 1, 1]), ["sim:a:0:1", "radar:oxford"],
                      (32, 32, 0.5))
    cfg = {"preset": "tiny", "epochs": 1, "crop": 32, "iterations_per_epoch": 12, "seed": 0, "balance_sources": True}
    train(data, tmp_path / "off", TrainConfig(**cfg), progress=False, log=None)
    assert seen == []
    train(data, tmp_path / "on", TrainConfig(**cfg, radar_randomise=1.0), progress=False, log=None)
    assert 3 <= len(seen) <= 9 and set(seen) == {10}  # about half the draws are of the simulated source
    with pytest.raises(ValueError, match="radar-randomise.* 1.5"):
        train(data, "/nonexistent", TrainConfig(radar_randomise=1.5), progress=False, log=None)


def test_the_moving_average_of_the_generator_is_what_export_and_evaluation_take_and_it_resumes(tmp_path):
    from radar_lidar_calib.gan.evaluate import generator_rows
    from radar_lidar_calib.gan.networks import init_weights
    from radar_lidar_calib.gan.train import Discriminators, Generators, radar_generator_state

    ds = _toy_dataset(size=40)
    d = 0.6
    cfg = TrainConfig(preset="tiny", epochs=3, crop=32, iterations_per_epoch=1, seed=2, ema=d)
    train(ds, tmp_path, cfg, progress=False, log=None)
    torch.manual_seed(2)  # the run's first weights, drawn as train draws them
    gens, _ = Generators(PRESETS["tiny"]), Discriminators(PRESETS["tiny"])
    init_weights(gens)
    g = [gens.G.state_dict()] + [radar_generator_state({"generators": load_checkpoint(
        tmp_path / f"checkpoint_epoch_{i}.pt")["generators"]}) for i in (1, 2, 3)]
    ema = load_checkpoint(tmp_path / "latest.pt")["ema_G"]
    for k, v in ema.items():  # one update per iteration: e_n = d e_(n-1) + (1 - d) G_n, e_0 = G_0
        expected = g[0][k].float()
        for step in g[1:]:
            expected = d * expected + (1 - d) * step[k].float()
        assert torch.allclose(v, expected, atol=1e-6), k
    assert any(not torch.allclose(ema[k], g[3][k]) for k in ema)  # not the last weights
    # export and evaluation run the average
    x = ds.radar[:1].astype(np.float32) / 255
    gen = Generator(PRESETS["tiny"])
    gen.load_state_dict(ema)
    with torch.no_grad():
        eager = Translator(gen).eval()(torch.from_numpy(x)[:, None])[:, 0].numpy()
    model = load_translator(export_checkpoint(tmp_path / "latest.pt", tmp_path / "m.pt"), BevGrid(40, 40, 0.5))
    assert np.abs(model(x[0]) - eager[0]).max() < 1e-5 and model.metadata["weights"].startswith("moving average")
    (row,) = generator_rows([tmp_path / "latest.pt"]).values()
    assert np.abs(row(x) - eager).max() < 1e-5
    # resuming carries the average on: the same as the uninterrupted run
    train(ds, tmp_path / "b", cfg, resume=str(tmp_path / "checkpoint_epoch_2.pt"), progress=False, log=None)
    resumed = load_checkpoint(tmp_path / "b" / "latest.pt")["ema_G"]
    assert all(torch.equal(ema[k], resumed[k]) for k in ema)
    with pytest.raises(ValueError, match="ema"):
        train(ds, tmp_path / "c", TrainConfig(preset="tiny", epochs=1, ema=1.0), progress=False, log=None)


def test_a_teacher_is_followed_on_the_recordings_radar_only_and_must_fit_the_run(tmp_path):
    """--teacher: G is pulled (L1) toward an exported generator's output on the recordings' radar
    crops, not on radar:PATH scans; --teacher-init starts G at the teacher (no gap then); a teacher
    of another network or radar window, or not a model, is refused by name."""
    ds = _toy_dataset(size=40)
    base = {"preset": "tiny", "crop": 32, "seed": 3}
    train(ds, tmp_path / "t", TrainConfig(**base, epochs=1, iterations_per_epoch=5), progress=False, log=None)
    teacher = str(export_checkpoint(tmp_path / "t" / "latest.pt", tmp_path / "teacher.pt"))
    # started at the teacher and not moved: G's output is the teacher's
    same = train(ds, tmp_path / "i", TrainConfig(**base, epochs=1, iterations_per_epoch=4, lr=0.0, teacher=teacher,
                                                 teacher_init=True), progress=False, log=None)
    assert same["history"][0]["teacher"] == 0.0
    # from its own first weights: the loss pulls G toward the teacher, far more than the GAN terms alone
    run = dict(**base, epochs=2, iterations_per_epoch=12, lr=2e-3, teacher=teacher)
    pulled = [h["teacher"] for h in train(ds, tmp_path / "p", TrainConfig(**run, teacher_weight=100.0),
                                          progress=False, log=None)["history"]]
    free = [h["teacher"] for h in train(ds, tmp_path / "f", TrainConfig(**run, teacher_weight=0.0),
                                        progress=False, log=None)["history"]]
    assert pulled[0] > 0 and pulled[-1] < 0.5 * free[-1], (pulled, free)
    # real radar-only scans are not the teacher's to judge
    real = BevDataset(ds.radar, ds.lidar, ds.radar[:0], ds.stamps, ds.source, ["radar:oxford"], ds.grid)
    assert [h["teacher"] for h in train(real, tmp_path / "r", TrainConfig(**run), progress=False,
                                        log=None)["history"]] == [0.0, 0.0]
    for cfg, say in ((TrainConfig(**base, teacher=teacher, network={"range_channel": True}), "network"),
                     (TrainConfig(**base, teacher=teacher, radar_window=(0.1, 0.5)), "radar window"),
                     (TrainConfig(**base, teacher=str(tmp_path / "t" / "latest.pt")), "not a TorchScript")):
        with pytest.raises(ValueError, match=f"--teacher.*{say}"):
            train(ds, tmp_path / "x", cfg, progress=False, log=None)
    coarse = BevDataset(ds.radar, ds.lidar, ds.radar[:0], ds.stamps, ds.source, ds.sources, (40, 40, 1.0))
    with pytest.raises(ValueError, match="--teacher.*0.5 m/px grid.* 1 m/px"):
        train(coarse, tmp_path / "x", TrainConfig(**base, teacher=teacher), progress=False, log=None)
