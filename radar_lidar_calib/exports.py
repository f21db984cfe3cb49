"""The calibration in the forms users paste into a robot's description: a URDF joint, a sensor-kit
calibration YAML (Autoware's ``sensor_kit_calibration.yaml`` form), a ``static_transform_publisher``
line. Each holds the whole transform (:class:`~.publication.Calibration`), lidar -> radar and, through
``lidar.mount``, base_link -> radar (radar joints usually hang off base_link), and the radar's time
offset. ``calibrate`` writes them beside its result, the calibration node beside its state file
once converged (:func:`write_exports`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .config import write_text_atomic
from .publication import Calibration
from .transforms import matrix_from_xyzrpy, xyzrpy_from_matrix

#: the files :func:`write_exports` writes, by suffix after the stem
SUFFIXES = {"urdf": ".urdf.xacro", "yaml": "_sensor_kit_calibration.yaml", "tf": "_static_transform_publisher.sh"}


def joints(cal: Calibration, params: dict) -> list[tuple[str, str, np.ndarray]]:
    """(parent frame, child frame, [x, y, z, roll, pitch, yaw]) of lidar -> radar and base -> radar."""
    lidar, radar, base = (str(params.get(k, d)) for k, d in (("lidar_frame", "lidar"), ("radar_frame", "radar"),
                                                             ("base_frame", "base_link")))
    T_base_lidar = matrix_from_xyzrpy(np.asarray(params.get("lidar.mount", [0.0] * 6), float))
    return [(lidar, radar, cal.xyzrpy), (base, radar, xyzrpy_from_matrix(T_base_lidar @ cal.matrix()))]


def _offset_text(cal: Calibration) -> str:
    std = f" +- {1e3 * cal.time_offset_std:.1f}" if np.isfinite(cal.time_offset_std) else ""
    return (f"radar time offset {1e3 * cal.time_offset:+.1f}{std} ms (its header stamps minus the true time of its "
            "data, on the LiDAR's clock)")


def _num(v: float) -> str:
    return repr(float(v))  # exact: parsed back, the same float


def urdf(cal: Calibration, params: dict) -> str:
    """Two URDF ``<joint>`` elements (fixed), xacro-friendly: a property per joint's origin."""
    lines = ['<?xml version="1.0"?>', f"<!-- radar_lidar_calib: T_lidar_radar ({cal.source}); {_offset_text(cal)} -->",
             '<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="radar_lidar_calibration">']
    for parent, child, v in joints(cal, params):
        xyz, rpy = " ".join(_num(a) for a in v[:3]), " ".join(_num(a) for a in v[3:])
        lines += [f'  <joint name="{parent}_to_{child}" type="fixed">', f'    <parent link="{parent}"/>',
                  f'    <child link="{child}"/>', f'    <origin xyz="{xyz}" rpy="{rpy}"/>', "  </joint>"]
    return "\n".join(lines + ["</robot>", ""])


def sensor_kit_yaml(cal: Calibration, params: dict) -> str:
    """``{parent: {child: {x, y, z, roll, pitch, yaw, time_offset, time_offset_std}}}`` for both joints
    (m, rad, s), as a sensor-kit description includes it."""
    import yaml

    doc: dict = {}
    for parent, child, v in joints(cal, params):
        doc.setdefault(parent, {})[child] = {
            **{k: float(a) for k, a in zip(("x", "y", "z", "roll", "pitch", "yaw"), v)},
            "time_offset": float(cal.time_offset),
            "time_offset_std": float(cal.time_offset_std) if np.isfinite(cal.time_offset_std) else None}
    return f"# radar_lidar_calib ({cal.source}); {_offset_text(cal)}\n" + yaml.safe_dump(doc, sort_keys=False)


def static_transform_publisher(parent: str, child: str, v) -> str:
    """The tf2_ros command that publishes T_parent_child = [x, y, z, roll, pitch, yaw] (Jazzy's flags)."""
    x, y, z, roll, pitch, yaw = (_num(a) for a in v)
    return (f"ros2 run tf2_ros static_transform_publisher --x {x} --y {y} --z {z} --roll {roll} --pitch {pitch} "
            f"--yaw {yaw} --frame-id {parent} --child-frame-id {child}")


def static_transform_lines(cal: Calibration, params: dict) -> str:
    """Both joints' :func:`static_transform_publisher` lines, the time offset as a comment."""
    return "\n".join([f"# radar_lidar_calib ({cal.source}); {_offset_text(cal)}"]
                     + [static_transform_publisher(p, c, v) for p, c, v in joints(cal, params)]) + "\n"


def write_exports(stem: str | Path, cal: Calibration, params: dict) -> list[Path]:
    """The three files beside ``stem`` (``stem`` + :data:`SUFFIXES`), each written atomically."""
    stem = Path(stem)
    out = []
    for key, text in (("urdf", urdf(cal, params)), ("yaml", sensor_kit_yaml(cal, params)),
                      ("tf", static_transform_lines(cal, params))):
        path = stem.with_name(stem.name + SUFFIXES[key])
        write_text_atomic(path, text)
        out.append(path)
    return out
