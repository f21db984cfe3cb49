"""Translation speed: inference ms per 300 x 300 BEV for each preset, and training iterations per second.

    .venv/bin/python bench/bench_translate.py [--train-iterations 10]

Goal (issue 5): the default preset (tiny, shipped) translates a 300 x 300 image in under 100 ms on
2 CPU cores. Runs on CUDA too when there is one (then both are printed).
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import platform
import sys
import tempfile
import time

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from radar_lidar_calib.gan.data import BevDataset  # noqa: E402
from radar_lidar_calib.gan.networks import Generator, parameter_count, PRESETS, Translator  # noqa: E402
from radar_lidar_calib.gan.train import train, TrainConfig  # noqa: E402


def infer_ms(model, device, n=10) -> float:
    x = torch.rand(1, 1, 300, 300, device=device)
    with torch.inference_mode():
        for _ in range(2):
            model(x)
        if device.type == "cuda":
            torch.cuda.synchronize()
        times = []
        for _ in range(n):
            t = time.perf_counter()
            model(x)
            if device.type == "cuda":
                torch.cuda.synchronize()
            times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train-iterations", type=int, default=10)
    args = ap.parse_args(argv)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads")
    devices = [torch.device("cpu")] + ([torch.device("cuda")] if torch.cuda.is_available() else [])
    rng = np.random.default_rng(0)
    data = BevDataset((rng.uniform(0, 1, (16, 300, 300)) ** 4 * 255).astype(np.uint8),
                      (rng.uniform(0, 1, (16, 300, 300)) > 0.97).astype(np.uint8) * 255,
                      np.zeros((0, 300, 300), np.uint8), np.zeros(16), np.zeros(16, np.int64), ["bench"], (300, 300, 0.5))
    print("| preset | generator parameters | device | ms per 300 x 300 | training it/s (crop 128, batch 1) |")
    print("|---|---|---|---|---|")
    for name, cfg in PRESETS.items():
        model = Translator(Generator(cfg)).eval()
        for device in devices:
            ms = infer_ms(model.to(device), device, n=3 if name == "paper" and device.type == "cpu" else 10)
            # iterations only: the difference of two runs, so model building and checkpoints cancel
            extra = args.train_iterations if not (name == "paper" and device.type == "cpu") else 2
            spent = []
            for its in (1, 1 + extra):
                with tempfile.TemporaryDirectory() as tmp:
                    t = time.perf_counter()
                    train(data, tmp, TrainConfig(preset=name, epochs=1, crop=128, iterations_per_epoch=its),
                          progress=False, device=device.type, log=None)
                    spent.append(time.perf_counter() - t)
            rate = extra / max(spent[1] - spent[0], 1e-9)
            print(f"| {name} | {parameter_count(model.generator):,} | {device.type} | {ms:.1f} | {rate:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
