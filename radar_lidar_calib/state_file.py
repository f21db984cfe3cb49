"""The calibration state file: the estimate, its statistics and every measurement, in YAML.

Written atomically (a temporary file in the same folder, fsync, rename), so a reader -- or a
restart after SIGKILL -- sees the previous file or the whole new one, never half of one. It also
holds the equivalent ``static_transform_publisher`` command. Read back by :func:`read_state`.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

from .config import write_text_atomic
from .errors import ConfigError

VERSION = 1


# libyaml when PyYAML has it (4x faster than the pure-Python one: 0.4 s for 20 000 measurements), same text
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def static_transform_command(x: float, y: float, yaw: float, parent: str, child: str) -> str:
    """The tf2_ros command that publishes T_parent_child = (x, y, yaw) (Jazzy's flag syntax)."""
    return (f"ros2 run tf2_ros static_transform_publisher --x {x:.6f} --y {y:.6f} --z 0 --yaw {yaw:.8f} "
            f"--pitch 0 --roll 0 --frame-id {parent} --child-frame-id {child}")


def _clean(value):
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_clean(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return None if not math.isfinite(float(value)) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def write_state(path: str | Path, result: dict, state: dict) -> Path:
    """Write the state (``Calibrator.result()`` without its pair list, plus ``Calibrator.state()``)."""
    summary = {k: v for k, v in result.items() if k != "pairs"}
    cmd = None
    if all(result.get(k) is not None and math.isfinite(result[k]) for k in ("x", "y", "yaw")):
        cmd = static_transform_command(result["x"], result["y"], result["yaw"], result["parent_frame"],
                                       result["child_frame"])
    doc = {"version": VERSION, "T_lidar_radar": _clean(summary), "static_transform_publisher": cmd,
           "state": _clean(state)}
    text = "# radar_lidar_calib calibration state (written atomically; restored at start)\n" + yaml.dump(
        doc, Dumper=_DUMPER, sort_keys=False, default_flow_style=None, width=10_000)
    write_text_atomic(path, text)
    return Path(path)


def read_state(path: str | Path) -> dict | None:
    """The saved ``Calibrator.state()`` (None when the file does not exist); a file that is not a
    state file is a :class:`~.errors.ConfigError` naming it."""
    path = Path(path)
    if not path.exists():
        return None
    try:
        doc = yaml.load(path.read_text(), Loader=_LOADER)
        state = doc["state"]
        if doc.get("version") != VERSION or not isinstance(state.get("measurements", []), list):
            raise ValueError(f"version {doc.get('version')!r}")
        for row in state.get("measurements", []):
            if len(row) not in (5, 6):  # stamp, x, y, yaw, score[, accepted] (accepted since stop 13)
                raise ValueError(f"measurement {row!r}")
        state["measurements"] = [[np.nan if v is None else float(v) for v in row] for row in state.get("measurements", [])]
        return state
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError, ValueError) as exc:
        raise ConfigError(f"{path}: not a radar_lidar_calib state file ({type(exc).__name__}: {exc})") from exc
