"""Registration time and accuracy per pair, and calibrate throughput (goal: a whole pair,
translation included, under 250 ms on 2 CPU cores).

    .venv/bin/python bench/bench_calibrate.py [--duration S] [--pairs N]

On deskewed pairs of a held-out simulated drive (``street_canyon``, seed 7, the MulRan rig), each
pair registered from the same CAD-like start (the truth off by 0.3 m, -0.2 m, 1 deg):

- ``phase``: the package's rotation search (+- 10 deg) with phase correlation;
- ``mi``: phase, then the package's mutual information;
- ``cv2.phaseCorrelate`` alone: the radar image rotated by the start's yaw, translation only;
- SimpleITK Mattes-MI: a 2D Euler transform from the start, regular-step gradient descent
  (needs ``pip install SimpleITK``; skipped without it);

with the raw radar BEV and with the shipped CycleGAN's translation. Then **a whole pair in
steady state**: the ``Calibrator`` fed the drive's samples in memory (gtsam fusion, pairing,
deskew, BEVs, translation, registration from the running estimate, statistics; no bag reading, the
mounting known from the start, so no bootstrap), its time per pair: what the 250 ms goal is about.
Last ``calibrate``'s whole loop on a bag of the same drive (bag reading and the bootstrap's
full-circle yaw search included): pairs per second and milliseconds per pair.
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cv2  # noqa: E402, I100

from radar_lidar_calib.config import defaults  # noqa: E402
from radar_lidar_calib.datasets.simulator import SimConfig, Simulation  # noqa: E402
from radar_lidar_calib.datasets.sources import feed, simulation_samples  # noqa: E402
from radar_lidar_calib.frontend import MotionFrontEnd  # noqa: E402
from radar_lidar_calib.register import mi_register, phase_register, warp, wrap_angle  # noqa: E402
from radar_lidar_calib.transforms import planar  # noqa: E402
from radar_lidar_calib.translate import make_translator  # noqa: E402


def package_phase(radar, lidar, grid, start):
    return phase_register(radar, lidar, grid, yaw_center=start[2], yaw_window=np.radians(10.0))


def package_mi(radar, lidar, grid, start):
    c = package_phase(radar, lidar, grid, start)
    return mi_register(radar, lidar, grid, start=(c.x, c.y, c.yaw), window=(1.5, 1.5, np.radians(3.0)))


def opencv_phase_alone(radar, lidar, grid, start):
    rotated = warp(radar, grid, 0.0, 0.0, start[2])
    (du, dv), _ = cv2.phaseCorrelate(rotated, np.asarray(lidar, np.float32))
    return type("R", (), {"x": -dv * grid.resolution, "y": -du * grid.resolution, "yaw": start[2]})


def simpleitk_mattes(radar, lidar, grid, start):
    import SimpleITK as sitk

    A = grid.pixel_from_metric()  # [u, v] = M [x, y] + c
    Minv = np.linalg.inv(A[:, :2])

    def image(a):  # physical coordinates = the sensor's metric (x, y)
        img = sitk.GetImageFromArray(np.asarray(a, np.float32))
        img.SetSpacing((grid.resolution, grid.resolution))
        img.SetDirection(tuple((Minv / grid.resolution).ravel()))
        img.SetOrigin(tuple(-Minv @ A[:, 2]))
        return img

    fixed, moving = image(lidar), image(radar)
    # ITK maps fixed (LiDAR) points to moving (radar) points: p_radar = R(-yaw) p_lidar - R(-yaw) t
    c, s = np.cos(start[2]), np.sin(start[2])
    R = np.array([[c, -s], [s, c]])
    tf = sitk.Euler2DTransform()
    tf.SetAngle(float(-start[2]))
    tf.SetTranslation(tuple(float(v) for v in -R.T @ np.array(start[:2])))
    reg = sitk.ImageRegistrationMethod()
    reg.SetMetricAsMattesMutualInformation(numberOfHistogramBins=32)
    reg.SetMetricSamplingStrategy(reg.RANDOM)
    reg.SetMetricSamplingPercentage(0.25, seed=1)
    reg.SetInterpolator(sitk.sitkLinear)
    reg.SetOptimizerAsRegularStepGradientDescent(learningRate=0.5, minStep=1e-4, numberOfIterations=200)
    reg.SetOptimizerScales([1.0 / np.radians(1.0), 1.0 / 0.5, 1.0 / 0.5])
    reg.SetShrinkFactorsPerLevel([2, 1])
    reg.SetSmoothingSigmasPerLevel([1.0, 0.0])
    reg.SetInitialTransform(tf, inPlace=True)
    reg.Execute(fixed, moving)
    yaw = -tf.GetAngle()
    c, s = np.cos(yaw), np.sin(yaw)
    t = -np.array([[c, -s], [s, c]]) @ np.array(tf.GetTranslation())
    return type("R", (), {"x": t[0], "y": t[1], "yaw": float(yaw)})


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=12.0)
    ap.add_argument("--pairs", type=int, default=20)
    args = ap.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, numpy {np.__version__}, opencv {cv2.__version__}")
    sim = Simulation(SimConfig(scene="street_canyon", seed=7, duration=args.duration))
    params = {**defaults(), **sim.parameters()}
    truth = np.array(planar(sim.rig.T_lidar_radar))
    fe = MotionFrontEnd(params, tuple(truth))
    pairs = list(feed(fe, simulation_samples(sim, pairable_only=float(params["pairing.t_max"]))))[2:2 + args.pairs]
    start = truth + np.array([0.3, -0.2, np.radians(1.0)])
    grid = fe.grid
    methods = {"phase (package)": package_phase, "mi (package)": package_mi,
               "cv2.phaseCorrelate alone": opencv_phase_alone}
    try:
        import SimpleITK  # noqa: F401

        methods["SimpleITK Mattes-MI"] = simpleitk_mattes
    except ImportError:
        print("SimpleITK not installed: its row is skipped (pip install SimpleITK)")
    print(f"{len(pairs)} deskewed pairs; start = truth + (0.3 m, -0.2 m, 1 deg)\n")
    print("| input | method | ms / pair | median error x (cm) | y (cm) | yaw (deg) | within 10 cm, 0.5 deg |")
    print("|---|---|---|---|---|---|---|")
    for tname in ("none", "cyclegan"):
        translator = make_translator(tname, grid)
        t0 = time.perf_counter()
        images = [np.asarray(translator(p.radar_bev), np.float32) for p in pairs]
        t_ms = 1e3 * (time.perf_counter() - t0) / len(pairs)
        label = "raw radar" if tname == "none" else f"CycleGAN ({t_ms:.0f} ms translation)"
        for name, fn in methods.items():
            errs, times = [], []
            for img, p in zip(images, pairs):
                t = time.perf_counter()
                r = fn(img, p.lidar_bev, grid, start)
                times.append(time.perf_counter() - t)
                errs.append([r.x - truth[0], r.y - truth[1], float(wrap_angle(r.yaw - truth[2]))])
            e = np.abs(np.array(errs))
            ok = np.mean((e[:, 0] < 0.1) & (e[:, 1] < 0.1) & (e[:, 2] < np.radians(0.5)))
            print(f"| {label} | {name} | {1e3 * np.median(times):.1f} | {100 * np.median(e[:, 0]):.1f} "
                  f"| {100 * np.median(e[:, 1]):.1f} | {np.degrees(np.median(e[:, 2])):.3f} | {100 * ok:.0f} % |",
                  flush=True)
    from radar_lidar_calib.pipeline import Calibrator

    samples = list(simulation_samples(sim, pairable_only=float(params["pairing.t_max"])))
    for tname in ("none", "cyclegan"):  # a whole pair in steady state: everything the Calibrator does
        cal = Calibrator({**params, "calibration.initial_guess": [float(v) for v in start]},
                         make_translator(tname, grid), "mi")
        t = time.perf_counter()
        out = [m for sensor, sample in samples for m in cal.add(sensor, sample)] + cal.flush()
        wall = time.perf_counter() - t
        print(f"whole pair, steady state, --translator {tname}: {1e3 * wall / len(out):.0f} ms per pair "
              f"({len(out)} pairs in {wall:.1f} s; fusion, pairing, deskew, BEVs, translation, registration, "
              "statistics)", flush=True)
    import json

    from radar_lidar_calib.cli import main as cli

    with tempfile.TemporaryDirectory() as tmp:  # the whole loop on a bag
        cli(["simulate", "--scene", "street_canyon", "--seed", "7", "--duration", str(args.duration),
             "--out", f"{tmp}/drive", "--quiet"])
        for tname in ("none", "cyclegan"):
            t = time.perf_counter()
            cli(["calibrate", f"{tmp}/drive/bag", "--config", f"{tmp}/drive/params.yaml", "--translator", tname,
                 "--output", f"{tmp}/r.json", "--quiet"])
            wall = time.perf_counter() - t
            n = json.loads(Path(f"{tmp}/r.json").read_text())["pairs_total"]
            print(f"calibrate --translator {tname}: {n} pairs in {wall:.1f} s = {n / wall:.2f} pairs/s, "
                  f"{1e3 * wall / n:.0f} ms per pair (the whole loop, bag reading and bootstrap included); "
                  f"the radar gives 4 pairs/s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
