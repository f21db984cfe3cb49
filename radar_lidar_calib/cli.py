"""The ``radar-lidar-calib`` command: one entry point, one subcommand per job.

It reads the same parameter YAML files as the nodes (``--config``); the ``/**:
ros__parameters:`` wrapper is optional.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from . import __version__
from .bev import BevGrid, to_uint8
from .config import PARAMETERS, defaults, file_params
from .errors import ConfigError, DecodeError
from .lidar import LidarBevStyle, SpinModel, read_lidar_file, scan_bev
from .radar import PRESETS, RadarLayout, polar_to_bev, read_radar_png

RADAR_SUFFIXES = {".png"}
LIDAR_SUFFIXES = {".bin", ".pcd"}


def _radar_layout(args, params, explicit: set) -> RadarLayout | str | None:
    """The radar layout for ``bev``: --radar-preset, else the radar.* of --config, else detect."""
    if args.radar_preset != "auto":
        return PRESETS[args.radar_preset]
    if any(name.startswith("radar.") for name in explicit):
        return RadarLayout.from_params(params)
    return None


def bev_images(inputs, params: dict, layout, propagations) -> list[tuple[str, str, np.ndarray]]:
    """(input, kind, image) for every input file: radar PNGs per propagation, LiDAR .bin/.pcd."""
    grid = BevGrid.from_params(params)
    spin, style = SpinModel.from_params(params), LidarBevStyle.from_params(params)
    out = []
    for path in inputs:
        suffix = Path(path).suffix.lower()
        if suffix in RADAR_SUFFIXES:
            scan = read_radar_png(path, layout)
            for prop in propagations:
                out.append((path, f"radar_{prop}", polar_to_bev(scan, grid, prop)))
        elif suffix in LIDAR_SUFFIXES:
            out.append((path, "lidar", scan_bev(read_lidar_file(path, spin), grid, style)))
        else:
            raise DecodeError(str(path), "extension", suffix or "(none)", "a radar .png or a LiDAR .bin/.pcd")
    return out


def write_bev_pngs(images, out_dir: Path) -> list[Path]:
    """Write each BEV as ``<stem>_<kind>.png`` (8-bit, full scale = 1) in ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for path, kind, image in images:
        target = out_dir / f"{Path(path).stem}_{kind}.png"
        if not cv2.imwrite(str(target), to_uint8(image, 1.0)):
            raise OSError(f"cannot write {target}")
        written.append(target)
    return written


def cmd_bev(args) -> int:
    given = file_params(args.config) if args.config else {}
    params = {**defaults(), **given}
    layout = _radar_layout(args, params, set(given))
    props = ["forward", "backward"] if args.propagation == "both" else [
        args.propagation or params["bev.radar_propagation"]]
    written = write_bev_pngs(bev_images(args.inputs, params, layout, props), Path(args.out))
    for w in written:
        print(w)
    return 0


def cmd_demo(args) -> int:
    from .demo import run_demo

    for line in run_demo(Path(args.out)):
        print(line)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="radar-lidar-calib",
        description="Targetless 3-DOF (x, y, yaw) extrinsic calibration between a spinning imaging "
                    "radar and a spinning LiDAR. Parameters come from the same YAML files as the "
                    "ROS 2 nodes (config/*.yaml).")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("bev", help="draw bird's-eye-view PNGs of radar and LiDAR scan files",
                       description="Draw BEV PNGs (300 x 300 px at 0.5 m/px by default, +x up, +y "
                                   "left, sensor at the centre) of radar polar PNGs (MulRan, "
                                   "Oxford/Boreas, or a layout given by the radar.* parameters) "
                                   "and LiDAR scans (KITTI/MulRan .bin float32 x,y,z,i; .pcd).")
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="radar .png, LiDAR .bin or .pcd files")
    p.add_argument("--config", metavar="PARAMS.yaml", help="parameter file (bev.*, radar.*, lidar.*)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for <stem>_<kind>.png")
    p.add_argument("--propagation", choices=["forward", "backward", "both"],
                   help="radar polar to Cartesian (default: bev.radar_propagation, forward)")
    p.add_argument("--radar-preset", default="auto", choices=["auto", *PRESETS],
                   help="radar layout: a dataset preset; 'auto' uses the radar.* parameters of "
                        "--config when it sets any, else detects the dataset from the image")
    p.set_defaults(func=cmd_bev)

    p = sub.add_parser("demo", help="run the main job on the embedded default scene",
                       description="Decode the embedded synthetic scans (and the real samples in "
                                   "../shared/data when present) and write their BEV images.")
    p.add_argument("--out", default="demo_out", metavar="DIR")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("params", help="list every parameter with its default and meaning")
    p.set_defaults(func=lambda a: print("\n".join(
        f"{n} = {s.default!r}  # {s.description}" for n, s in PARAMETERS.items())) or 0)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (DecodeError, ConfigError, OSError) as exc:
        print(f"radar-lidar-calib {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
