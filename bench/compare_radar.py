"""Simulated radar against the real Oxford and Boreas-RT scans: statistics table and a figure.

    .venv/bin/python bench/compare_radar.py [--figure docs/figures/simulator.png]

Prints a markdown table (intensity statistics of the 8-bit scans) for docs/design.md and draws a
simulated radar scan (polar and BEV) beside a real Oxford scan, with the LiDAR BEV of the same
simulated moment and the intensity histograms. Needs ../shared/data for the real scans.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from radar_lidar_calib.bev import BevGrid, to_uint8  # noqa: E402
from radar_lidar_calib.datasets import samples  # noqa: E402
from radar_lidar_calib.datasets.simulator import SimConfig, Simulation  # noqa: E402
from radar_lidar_calib.datasets.world import SCENES  # noqa: E402
from radar_lidar_calib.lidar import scan_bev  # noqa: E402
from radar_lidar_calib.radar import polar_to_bev, read_radar_png, scan_statistics  # noqa: E402

COLUMNS = ["mean", "median", "p90", "p99", "p99.9", "max", "zero", "bright64", "bright128",
           "mean 0-3 m", "mean 10-30 m", "mean 60-100 m"]


def mean_stats(scans) -> dict:
    stats = [scan_statistics(s) for s in scans]
    return {k: float(np.mean([s[k] for s in stats])) for k in stats[0]}


def table(rows: dict) -> str:
    fmt = lambda k, v: f"{100 * v:.2f} %" if k in ("zero", "bright64", "bright128") else f"{v:.1f}"  # noqa: E731
    lines = ["| scans | " + " | ".join(COLUMNS) + " |", "|---" * (len(COLUMNS) + 1) + "|"]
    for name, st in rows.items():
        lines.append(f"| {name} | " + " | ".join(fmt(k, st[k]) for k in COLUMNS) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--figure", default="docs/figures/simulator.png")
    ap.add_argument("--scans", type=int, default=4, help="simulated scans per scene")
    args = ap.parse_args(argv)
    found = samples.sample_files()
    if not found:
        print("../shared/data is not beside the checkout: nothing to compare with", file=sys.stderr)
        return 1
    rows = {}
    sims = {}
    for scene in SCENES:
        sim = Simulation(SimConfig(scene=scene, duration=8.0, seed=0))
        sims[scene] = sim
        rows[f"simulated {scene}"] = mean_stats([sim.radar_scan(8 + 4 * k) for k in range(args.scans)])
    oxford = [read_radar_png(p) for p in found["oxford"]]
    rows[f"Oxford CTS350-X ({len(oxford)})"] = mean_stats(oxford)
    boreas = [read_radar_png(p) for p in found["boreas_rt"]]
    rows[f"Boreas-RT RAS6 ({len(boreas)})"] = mean_stats(boreas)
    print(table(rows))
    if args.figure:
        draw(sims["street_canyon"], oxford[0], boreas[0], Path(args.figure))
        print(f"\nfigure: {args.figure}")
    return 0


def draw(sim: Simulation, oxford, boreas, target: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = 12
    radar = sim.radar_scan(k)
    lidar_k = int(round((sim.radar_stamp(k) - sim.config.radar.scan_period / 2) / sim.config.lidar.scan_period))
    lidar = sim.lidar_scan(lidar_k)
    ok = np.isfinite(lidar.xyz[:, 0])
    lidar.xyz, lidar.intensity, lidar.times = lidar.xyz[ok], lidar.intensity[ok], lidar.times[ok]
    grid = BevGrid(300, 300, 0.5)
    panels = [
        ("simulated radar, polar (0-100 m)", radar.intensity[:, : int(100 / radar.range_resolution)].T, "auto"),
        ("simulated radar BEV (forward)", to_uint8(polar_to_bev(radar, grid), 1.0), None),
        ("simulated LiDAR BEV, same moment", to_uint8(scan_bev(lidar, grid), 1.0), None),
        ("Oxford radar, polar (0-100 m)", oxford.intensity[:, : int(100 / oxford.range_resolution)].T, "auto"),
        ("Oxford radar BEV (forward)", to_uint8(polar_to_bev(oxford, grid), 1.0), None),
    ]
    fig, axes = plt.subplots(2, 3, figsize=(15, 10))
    for ax, (title, img, aspect) in zip(axes.ravel(), panels):
        ax.imshow(img, cmap="gray", vmin=0, vmax=255 if img.dtype == np.uint8 else 1.0, aspect=aspect or "equal",
                  origin="lower" if aspect else "upper")
        ax.set_title(title, fontsize=10)
        ax.set_xticks([]), ax.set_yticks([])
    ax = axes[1, 2]
    for name, scan in (("simulated", radar), ("Oxford", oxford), ("Boreas-RT", boreas)):
        counts = np.round(scan.intensity * 255).ravel()
        ax.hist(counts, bins=np.arange(257) - 0.5, histtype="step", density=True, label=name, log=True)
    ax.set_xlabel("8-bit intensity"), ax.set_ylabel("fraction of cells"), ax.legend()
    ax.set_title("intensity histograms", fontsize=10)
    fig.suptitle(f"simulated {sim.config.scene} (seed {sim.config.seed}) beside a real Oxford scan", fontsize=12)
    fig.tight_layout()
    target.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(target, dpi=70)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
