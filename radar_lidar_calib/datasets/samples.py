"""The real sensor samples in ``../shared/data`` (never copied into the repository: licences)."""
from __future__ import annotations

import os
from pathlib import Path


def shared_data_dir() -> Path | None:
    """``$RADAR_LIDAR_CALIB_DATA``, or ``../shared/data`` beside the checkout or the working directory."""
    env = os.environ.get("RADAR_LIDAR_CALIB_DATA")
    candidates = [Path(env)] if env else []
    candidates += [Path(__file__).resolve().parents[2].parent / "shared" / "data",
                   Path.cwd().parent / "shared" / "data"]
    return next((c for c in candidates if (c / "README.md").is_file()), None)


def sample_files() -> dict[str, list[Path]]:
    """The real samples by kind: ``oxford``, ``boreas_rt`` radar PNGs, ``kitti`` LiDAR bins and the
    ``radiate`` sequence folder (a list of one)."""
    root = shared_data_dir()
    if root is None:
        return {}
    return {
        "oxford": sorted((root / "oxford_radar_robotcar" / "radar").glob("*.png")),
        "boreas_rt": sorted((root / "boreas_rt").glob("*.png")),
        "kitti": sorted((root / "kitti").glob("*.bin")),
        "radiate": [root / "radiate"] if (root / "radiate" / "Navtech_Polar").is_dir() else [],
    }
