"""Evidence for radar preset facts, from the real samples in ../shared/data.

    .venv/bin/python bench/check_presets.py

1. **The Oxford CTS350-X bin size** (the dataset SDK's code: 0.0432 m; its paper's text: 4.38 cm).
   The scans' range scale sets how far two scans seem apart. The dataset's ground-truth radar
   odometry (radar_odometry.csv: from GPS/INS and visual odometry, not from the radar's bins) gives
   how far they are, between the sweeps' middles (its own timestamps), which is where a sweep drawn
   as it is sits. Scan pairs 2 to 6 sweeps apart are registered (backward-propagated BEVs of 0.25 m
   pixels: forward propagation's empty cells between azimuths, fixed to the sensor, pull phase
   correlation to no shift at this pixel size; phase correlation, then mutual information), and the
   least-squares scale of the registered translations against the odometry's is the bin size's
   error: 1.000 for the right one, 0.0438 / 0.0432 = 1.014 when 0.0438 is 0.0432.
2. **Where a Navtech's first azimuth points** (at the beam's centre or at its edge: half an azimuth
   step, 0.45 deg). The radar's yaw against the LiDAR on RADIATE, with the azimuths at the centre of
   each step and at its edge, beside the dataset's published rotation (about 0: the LiDAR frame has x
   to the right, y forward, so the forward radar is at +90 deg).
3. **RADIATE's radar stamps are arrival times**: how far they stray from the line through them
   (what ``datasets.radiate.regular_stamps`` stamps each sweep on).
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
import sys

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from radar_lidar_calib.bev import BevGrid  # noqa: E402
from radar_lidar_calib.datasets.samples import shared_data_dir  # noqa: E402
from radar_lidar_calib.radar import polar_to_bev, PRESETS, read_radar_png  # noqa: E402
from radar_lidar_calib.register import mi_register, phase_register  # noqa: E402
from radar_lidar_calib.transforms import inverse, matrix_from_planar, planar  # noqa: E402


def oxford_odometry(root: Path, stamps_us: list[int]):
    """(times s, T (n, 4, 4)) of the consecutive scans ``stamps_us``, REP 103 (the SDK's y right, z down flipped),
    at the odometry's own times (mid-sweep)."""
    rows = np.genfromtxt(root / "radar_odometry.csv", delimiter=",", names=True)
    src = rows["source_radar_timestamp"].astype(np.int64)
    dst = rows["destination_radar_timestamp"].astype(np.int64)
    T, times = [np.eye(4)], []
    for a, b in zip(stamps_us, stamps_us[1:]):
        k = int(np.nonzero((src == b) & (dst == a))[0][0])
        if not times:
            times.append(rows["destination_timestamp"][k] * 1e-6)
        times.append(rows["source_timestamp"][k] * 1e-6)
        T.append(T[-1] @ matrix_from_planar(rows["x"][k], -rows["y"][k], -rows["yaw"][k]))
    return np.array(times), np.array(T)


def oxford_scale(root: Path, bin_size: float) -> tuple[float, float, int, int]:
    """(scale, its standard error, pairs, pairs left out) of the registered translations against the
    odometry's; a pair more than 10 % off is a failed registration and is left out."""
    files = sorted((root / "radar").glob("*.png"))
    stamps = [int(f.stem) for f in files]
    gaps = np.diff(stamps) * 1e-6
    n = int(np.argmax(gaps > 0.5)) + 1 if np.any(gaps > 0.5) else len(files)  # the consecutive run
    files, stamps = files[:n], stamps[:n]
    _, T = oxford_odometry(root, stamps)
    layout = dataclasses.replace(PRESETS["oxford"], range_resolution=bin_size)
    grid = BevGrid(400, 400, 0.25)
    bevs = [polar_to_bev(read_radar_png(f, layout), grid, "backward") for f in files]
    meas, true = [], []
    for i in range(n):
        for j in range(i + 2, min(i + 7, n)):
            gt = planar(inverse(T[i]) @ T[j])
            # the registration maps image j (the "radar") onto image i (the "LiDAR"): T_i_j
            coarse = phase_register(bevs[j], bevs[i], grid, yaw_center=gt[2], yaw_window=math.radians(3))
            reg = mi_register(bevs[j], bevs[i], grid, start=(coarse.x, coarse.y, coarse.yaw),
                              window=(1.0, 1.0, math.radians(2)))
            meas.append(np.hypot(reg.x, reg.y))
            true.append(np.hypot(gt[0], gt[1]))
    meas, true = np.array(meas), np.array(true)
    ok = np.abs(meas / true - 1) < 0.1  # a registration that failed (locked on the sensor's own pattern)
    meas, true = meas[ok], true[ok]
    scale = float(meas @ true / (true @ true))
    resid = meas - scale * true
    se = float(np.sqrt(resid @ resid / max(len(true) - 1, 1) / (true @ true)))
    return scale, se, len(true), int((~ok).sum())


def radiate_yaws(root: Path) -> dict:
    """The radar's yaw (deg) against the LiDAR on RADIATE with the azimuths at the step's centre or edge."""
    from radar_lidar_calib.config import defaults
    from radar_lidar_calib.datasets import radiate
    from radar_lidar_calib.pipeline import Calibrator

    out = {}
    for name, shift in (("first azimuth at +x (the preset)", 0.0), ("half a step later (clockwise)", -math.pi / 400)):
        cal = Calibrator({**defaults(), **radiate.PARAMETERS}, None, "mi")
        for sensor, sample in radiate.radiate_samples(root / "radiate"):
            if sensor == "radar":
                sample = dataclasses.replace(sample, azimuths=sample.azimuths + shift)
            cal.add(sensor, sample)
        cal.flush()
        r = cal.result()
        out[name] = (math.degrees(r["yaw"]), math.degrees(r["standard_error"]["yaw"]), r["pairs_used"])
    return out


def radiate_stamp_jitter(root: Path) -> tuple[float, float, float]:
    """RADIATE's radar arrival stamps about the line through them: (period s, lowest, highest residual s)."""
    from radar_lidar_calib.datasets import radiate

    times = radiate.read_frame_times(root / "radiate" / f"{radiate.RADAR_DIR}.txt")
    frames = np.array(sorted(times), int)
    arrival = np.array([times[f] for f in frames], float)
    line = radiate.regular_stamps(frames, arrival)
    resid = arrival - line
    return float(np.diff(line).mean()), float(resid.min()), float(resid.max())


def main() -> int:
    root = shared_data_dir()
    if root is None:
        print("../shared/data is not here")
        return 1
    ox = root / "oxford_radar_robotcar"
    print("Oxford CTS350-X: registered scan-to-scan distance / the dataset's odometry")
    for b in (0.0432, 0.0438):
        s, se, n, bad = oxford_scale(ox, b)
        print(f"  bins of {b} m: scale {s:.4f} +- {se:.4f} ({n} pairs, {bad} failed registrations left out): "
              f"the bins are {b / s:.5f} m +- {b * se / s ** 2:.5f}")
    print("RADIATE CTS350-X against the HDL-32E (published: +90 deg, the rotation about 0):")
    for name, (yaw, se, n) in radiate_yaws(root).items():
        print(f"  {name}: yaw {yaw:.2f} +- {se:.2f} deg ({n} pairs)")
    period, lo, hi = radiate_stamp_jitter(root)
    print(f"RADIATE radar arrival stamps about their line: a sweep every {period:.4f} s, "
          f"{1e3 * lo:+.0f} to {1e3 * hi:+.0f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
