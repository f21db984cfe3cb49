"""BEV images of scan files: radar polar PNGs, LiDAR ``.bin`` / ``.pcd`` / RADIATE ``.csv`` files and
RADIATE folders, drawn and written as 8-bit PNGs (``radar-lidar-calib bev`` and the demo)."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .bev import BevGrid, to_uint8
from .errors import DecodeError
from .lidar import LidarBevStyle, read_lidar_file, scan_bev, SpinModel
from .radar import polar_to_bev, read_radar_png

RADAR_SUFFIXES = {".png"}
LIDAR_SUFFIXES = {".bin", ".pcd", ".csv"}


def bev_images(inputs, params: dict, layout, propagations,
               sensors=("radar", "lidar")) -> list[tuple[str, str, np.ndarray]]:
    """(input, kind, image) for every input file: radar PNGs per propagation, LiDAR .bin/.pcd; of a
    RADIATE folder only the scans of ``sensors``."""
    from .datasets.radiate import is_radiate, radiate_samples, read_velodyne_csv

    grid = BevGrid.from_params(params)
    spin, style = SpinModel.from_params(params), LidarBevStyle.from_params(params)
    out = []
    for path in inputs:
        if is_radiate(path):  # a RADIATE sequence folder: every scan, named by its stamp
            for sensor, scan in radiate_samples(path, sensors=sensors):
                name = f"{Path(path).name}_{scan.stamp:.6f}"
                if sensor == "radar":
                    out += [(name, f"radar_{prop}", polar_to_bev(scan, grid, prop)) for prop in propagations]
                else:
                    out.append((name, "lidar", scan_bev(scan, grid, style)))
            continue
        suffix = Path(path).suffix.lower()
        if suffix in RADAR_SUFFIXES:
            scan = read_radar_png(path, layout)
            for prop in propagations:
                out.append((path, f"radar_{prop}", polar_to_bev(scan, grid, prop)))
        elif suffix == ".csv":  # RADIATE's Velodyne files: x, y, z, intensity, ring in firing order
            from .radar import stamp_from_filename

            scan = read_velodyne_csv(path, stamp_from_filename(path) or 0.0)
            out.append((path, "lidar", scan_bev(scan, grid, style)))
        elif suffix in LIDAR_SUFFIXES:
            out.append((path, "lidar", scan_bev(read_lidar_file(path, spin), grid, style)))
        else:
            raise DecodeError(str(path), "extension", suffix or "(none)",
                              "a radar .png, a LiDAR .bin/.pcd/.csv (RADIATE) or a RADIATE folder")
    return out


def write_bev_pngs(images, out_dir: Path) -> list[Path]:
    """Write each BEV as ``<stem>_<kind>.png`` (8-bit, full scale = 1) in ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for path, kind, image in images:
        stem = Path(path).stem if Path(path).suffix.lower() in RADAR_SUFFIXES | LIDAR_SUFFIXES else Path(path).name
        target = out_dir / f"{stem}_{kind}.png"
        if not cv2.imwrite(str(target), to_uint8(image, 1.0)):
            raise OSError(f"cannot write {target}")
        written.append(target)
    return written
