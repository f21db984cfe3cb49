"""Spinning LiDAR scans: PointCloud2 <-> numpy, scan files, per-point time, LiDAR BEV.

A :class:`LidarScan` holds points in the LiDAR frame (REP 103, m), their intensity and their
absolute acquisition times (s, on the stamp's clock). PointCloud2 decoding is one
``np.frombuffer`` over the data with a structured dtype built from the message's fields, so
padding bytes, extra fields, row padding and big-endian clouds cost nothing per point.

Per-point time, in the forms drivers publish it:
- ``t``: uint32 ns after the stamp (Ouster);
- ``time``: float32 s relative to the stamp (Velodyne; may be negative when stamped at the end);
- ``timestamp``: float64 s, absolute (Hesai and others; taken relative when below 1e8 s);
- absent: derived from each point's azimuth and the scan period (:class:`SpinModel`).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .bev import BevGrid
from .errors import DecodeError
from .messages import MessageTypes, stamp_seconds

# sensor_msgs/PointField datatypes
POINTFIELD_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
DTYPE_POINTFIELD = {np.dtype(v).str[1:]: k for k, v in POINTFIELD_DTYPES.items()}
TIME_FIELDS = ("t", "time", "timestamp")
#: s: the farthest a point's time may lie from its cloud's stamp (a turn takes 0.05-0.2 s; farther,
#: the time field is on another clock or garbage, and deskewing with it would be wrong)
MAX_POINT_TIME_OFFSET = 1.0
BEV_MODES = ("density", "occupancy", "intensity", "height")


@dataclass
class LidarScan:
    """xyz (N, 3) float64 m, intensity (N,) float32, times (N,) float64 s, stamp s."""

    xyz: np.ndarray
    intensity: np.ndarray
    times: np.ndarray
    stamp: float = 0.0
    frame_id: str = "lidar"

    def __len__(self) -> int:
        return int(self.xyz.shape[0])

    def select(self, keep: np.ndarray) -> "LidarScan":
        """The scan with the points where the boolean mask ``keep`` (N,) is true."""
        return LidarScan(np.compress(keep, self.xyz, axis=0), self.intensity[keep], self.times[keep], self.stamp,
                         self.frame_id)


def finite_points(xyz: np.ndarray, times: np.ndarray | None = None) -> np.ndarray:
    """Mask (N,) of the points whose x, y, z (and time) are all finite: one sum per point, since a
    NaN or inf anywhere makes it non-finite (coordinates beyond 1e307 m count as non-finite)."""
    total = xyz[:, 0] + xyz[:, 1]
    total += xyz[:, 2]
    if times is not None:
        total += times
    return np.isfinite(total)


@dataclass(frozen=True)
class SpinModel:
    """How to derive point times from azimuth when a cloud carries none (``lidar.*`` params).

    The head turns ``rotation`` (``ccw`` | ``cw`` seen from above) once per ``scan_period`` s,
    starting at the REP 103 angle ``start_azimuth`` (rad); the stamp marks the ``start`` or
    the ``end`` of that turn. The default is an Ouster's: clockwise from the back (the Ouster
    SDK's XYZ table puts column v at encoder angle 2 pi - 2 pi v / W of the lidar frame, which
    faces the connector, and the sensor frame turns it by pi). KITTI's HDL-64E stores its
    points counter-clockwise from the front (checked on the samples by the tests).
    """

    scan_period: float = 0.1
    stamp: str = "start"
    rotation: str = "cw"
    start_azimuth: float = np.pi

    @classmethod
    def from_params(cls, params: dict) -> "SpinModel":
        return cls(float(params.get("lidar.scan_period", 0.1)), str(params.get("lidar.stamp", "start")),
                   str(params.get("lidar.rotation", "cw")), float(params.get("lidar.start_azimuth", np.pi)))

    def __post_init__(self):
        if self.stamp not in ("start", "end"):
            raise ValueError(f"lidar.stamp: {self.stamp!r} is not 'start' or 'end'")
        if self.rotation not in ("ccw", "cw"):
            raise ValueError(f"lidar.rotation: {self.rotation!r} is not 'ccw' or 'cw'")
        if not self.scan_period > 0:
            raise ValueError(f"lidar.scan_period: {self.scan_period!r} is not > 0 s")

    def times(self, xyz: np.ndarray, stamp: float) -> np.ndarray:
        """Absolute time (s) of each point from its azimuth."""
        phi = np.arctan2(xyz[:, 1], xyz[:, 0])
        sign = 1.0 if self.rotation == "ccw" else -1.0
        frac = np.mod(sign * (phi - self.start_azimuth), 2 * np.pi) / (2 * np.pi)
        start = stamp if self.stamp == "start" else stamp - self.scan_period
        return start + frac * self.scan_period


# --------------------------------------------------------------------------- PointCloud2


def _field_dtype(field, big_endian: bool, topic: str) -> np.dtype:
    """numpy dtype of one scalar PointField (the fields this package reads have count 1)."""
    code = POINTFIELD_DTYPES.get(int(field.datatype))
    if code is None:
        raise DecodeError(topic, f"fields[{field.name}].datatype", int(field.datatype),
                          "a sensor_msgs/PointField datatype 1..8")
    if int(field.count) != 1:
        raise DecodeError(topic, f"fields[{field.name}].count", int(field.count), "1")
    return np.dtype(("<" if not big_endian else ">") + code)


def cloud_array(msg, names: tuple[str, ...], topic: str = "/lidar/points") -> np.ndarray:
    """Structured array (height * width,) of the fields ``names`` present in a PointCloud2."""
    fields = {str(f.name): f for f in msg.fields}
    big = bool(msg.is_bigendian)
    point_step, row_step = int(msg.point_step), int(msg.row_step)
    height, width = int(msg.height), int(msg.width)
    present = [n for n in names if n in fields]
    dtypes = [_field_dtype(fields[n], big, topic) for n in present]
    for f in msg.fields:  # every field of a known type must fit in the point, read or not
        code = POINTFIELD_DTYPES.get(int(f.datatype))
        if code and int(f.offset) + np.dtype(code).itemsize * max(int(f.count), 1) > point_step:
            raise DecodeError(topic, f"fields[{f.name}].offset", int(f.offset),
                              f"a field that fits in point_step {point_step}")
    if point_step <= 0:
        raise DecodeError(topic, "point_step", point_step, "> 0")
    dtype = np.dtype({"names": present, "formats": dtypes,
                      "offsets": [int(fields[n].offset) for n in present], "itemsize": point_step})
    if row_step < width * point_step:
        raise DecodeError(topic, "row_step", row_step, f">= width * point_step = {width * point_step}")
    data = np.frombuffer(msg.data, dtype=np.uint8)
    if data.size < row_step * height:
        raise DecodeError(topic, "data", f"{data.size} bytes",
                          f"row_step * height = {row_step * height} bytes")
    if height * width == 0:
        return np.zeros(0, dtype)
    if row_step == width * point_step:
        return np.frombuffer(data[: row_step * height], dtype=dtype)
    rows = data[: row_step * height].reshape(height, row_step)[:, : width * point_step]
    return np.ascontiguousarray(rows).view(dtype).reshape(-1)


def scan_from_pointcloud2(msg, spin: SpinModel | None = None, topic: str = "/lidar/points",
                          keep_invalid: bool = False) -> LidarScan:
    """Decode a ``sensor_msgs/PointCloud2`` (rclpy or rosbags) into a :class:`LidarScan`.

    Points with a non-finite coordinate (non-dense clouds) are dropped unless
    ``keep_invalid``. Without a time field the times come from ``spin`` (default SpinModel()).
    """
    names = {str(f.name) for f in msg.fields}
    missing = [n for n in ("x", "y", "z") if n not in names]
    if missing:
        raise DecodeError(topic, "fields", sorted(names), f"x, y and z (missing {', '.join(missing)})")
    time_name = next((n for n in TIME_FIELDS if n in names), None)
    wanted = ("x", "y", "z", "intensity") + ((time_name,) if time_name else ())
    arr = cloud_array(msg, wanted, topic)
    return scan_from_fields(arr, stamp_seconds(msg.header.stamp), spin, str(msg.header.frame_id) or "lidar",
                            keep_invalid)


def scan_from_fields(arr: np.ndarray, stamp: float, spin: SpinModel | None = None, frame_id: str = "lidar",
                     keep_invalid: bool = False) -> LidarScan:
    """A :class:`LidarScan` from a structured array with x, y, z and optional intensity and time fields.

    The time field is the first of :data:`TIME_FIELDS` present (see the module docstring);
    without one the times come from ``spin``. Non-finite points are dropped unless ``keep_invalid``.
    """
    names = arr.dtype.names
    xyz = np.stack([arr["x"], arr["y"], arr["z"]], axis=1).astype(np.float64)
    intensity = arr["intensity"].astype(np.float32) if "intensity" in names else np.zeros(len(arr), np.float32)
    time_name = next((n for n in TIME_FIELDS if n in names), None)
    if time_name == "t":
        times = stamp + arr["t"].astype(np.float64) * 1e-9
    elif time_name == "time":
        times = stamp + arr["time"].astype(np.float64)
    elif time_name == "timestamp":
        ts = arr["timestamp"].astype(np.float64)
        times = ts if ts.size and np.nanmax(np.abs(ts)) > 1e8 else stamp + ts
    else:
        times = (spin or SpinModel()).times(xyz, stamp)
    scan = LidarScan(xyz, intensity, times, stamp, frame_id)
    if not keep_invalid:
        ok = finite_points(xyz)
        if not ok.all():
            scan = scan.select(ok)
    return scan


def pointcloud2_message(scan: LidarScan, types: MessageTypes, time_field: str | None = "t",
                        point_step: int | None = None, big_endian: bool = False,
                        organised: tuple[int, int] | None = None):
    """A ``sensor_msgs/PointCloud2`` of ``scan``, with x, y, z, intensity (float32) and a time field.

    ``time_field``: ``t`` (uint32 ns after the stamp), ``time`` (float32 s after the stamp),
    ``timestamp`` (float64 s, absolute) or None. ``point_step`` larger than the packed size
    leaves padding bytes (as Ouster drivers do). ``organised`` = (height, width) for an
    organised cloud; it is non-dense when any point is NaN.
    """
    formats = [("x", "f4"), ("y", "f4"), ("z", "f4"), ("intensity", "f4")]
    rel = scan.times - scan.stamp
    if time_field == "t":
        if rel.size and rel.min() < 0:
            raise ValueError("time field 't' is uint32 ns after the stamp: the stamp must be the sweep start")
        formats.append(("t", "u4"))
        tvals = np.round(rel * 1e9)
    elif time_field == "time":
        formats.append(("time", "f4"))
        tvals = rel
    elif time_field == "timestamp":
        formats.append(("timestamp", "f8"))
        tvals = scan.times
    elif time_field is not None:
        raise ValueError(f"time_field must be one of {TIME_FIELDS} or None, got {time_field!r}")
    order = ">" if big_endian else "<"
    offsets, off = [], 0
    for _, code in formats:
        offsets.append(off)
        off += np.dtype(code).itemsize
    step = off if point_step is None else int(point_step)
    if step < off:
        raise ValueError(f"point_step {step} is smaller than the packed point ({off} bytes)")
    dtype = np.dtype({"names": [n for n, _ in formats], "formats": [order + c for _, c in formats],
                      "offsets": offsets, "itemsize": step})
    arr = np.zeros(len(scan), dtype)
    for axis, name in enumerate("xyz"):
        arr[name] = scan.xyz[:, axis]
    arr["intensity"] = scan.intensity
    if time_field is not None:
        arr[time_field] = tvals
    height, width = organised if organised else (1, len(scan))
    if height * width != len(scan):
        raise ValueError(f"organised {height} x {width} does not hold {len(scan)} points")
    fields = [types.PointField(name=n, offset=o, datatype=DTYPE_POINTFIELD[np.dtype(c).str[1:]], count=1)
              for (n, c), o in zip(formats, offsets)]
    return types.PointCloud2(
        header=types.header(scan.stamp, scan.frame_id), height=height, width=width, fields=fields,
        is_bigendian=big_endian, point_step=step, row_step=step * width,
        data=types.byte_array(arr.tobytes()), is_dense=bool(np.isfinite(scan.xyz).all()))


# --------------------------------------------------------------------------- files


def read_lidar_file(path: str | Path, spin: SpinModel | None = None, stamp: float | None = None) -> LidarScan:
    """Read a KITTI/MulRan ``.bin`` (float32 x, y, z, intensity) or a ``.pcd`` file.

    The stamp is ``stamp`` or a numeric file name (see radar.stamp_from_filename), else 0.
    Point times come from the file's time field (``.pcd``) or from ``spin``.
    """
    from .radar import stamp_from_filename

    path = Path(path)
    if stamp is None:
        stamp = stamp_from_filename(path) or 0.0
    if path.suffix == ".bin":
        raw = np.fromfile(path, dtype="<f4")
        if raw.size % 4:
            raise DecodeError(str(path), "size", f"{raw.size * 4} bytes", "a multiple of 16 (float32 x, y, z, i)")
        pts = raw.reshape(-1, 4)
        xyz = pts[:, :3].astype(np.float64)
        ok = finite_points(xyz)
        xyz, intensity = np.compress(ok, xyz, axis=0), pts[ok, 3].astype(np.float32)
        return LidarScan(xyz, intensity, (spin or SpinModel()).times(xyz, stamp), stamp, "lidar")
    if path.suffix == ".pcd":
        return _read_pcd(path, spin, stamp)
    raise DecodeError(str(path), "extension", path.suffix, ".bin or .pcd")


_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4",
              ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4", ("U", 8): "u8", ("I", 8): "i8"}


def _read_pcd(path: Path, spin: SpinModel | None, stamp: float) -> LidarScan:
    """PCD v0.7, DATA ascii or binary (binary_compressed is refused with a clear message)."""
    blob = path.read_bytes()
    header, pos = {}, 0
    while True:
        end = blob.find(b"\n", pos)
        if end < 0:
            raise DecodeError(str(path), "header", "truncated", "a PCD header ending in a DATA line")
        line = blob[pos:end].decode("ascii", "replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        header[key.upper()] = vals
        if key.upper() == "DATA":
            break
    names = header.get("FIELDS", [])
    sizes = [int(s) for s in header.get("SIZE", [])]
    kinds = header.get("TYPE", [])
    counts = [int(c) for c in header.get("COUNT", ["1"] * len(names))]
    n_points = int(header.get("POINTS", header.get("WIDTH", ["0"]))[0])
    mode = header["DATA"][0].lower()
    formats = []
    for name, size, kind, count in zip(names, sizes, kinds, counts):
        code = _PCD_TYPES.get((kind.upper(), size))
        if code is None:
            raise DecodeError(str(path), f"TYPE/SIZE of {name}", f"{kind}{size}", "F4/F8/U1-8/I1-8")
        formats.append((name if name != "_" else f"_pad{len(formats)}", "<" + code, (count,) if count > 1 else ()))
    dtype = np.dtype(formats)
    if mode == "binary":
        if len(blob) - pos < n_points * dtype.itemsize:
            raise DecodeError(str(path), "data", f"{len(blob) - pos} bytes",
                              f"POINTS x point size = {n_points * dtype.itemsize} bytes (truncated file?)")
        arr = np.frombuffer(blob, dtype=dtype, count=n_points, offset=pos)
    elif mode == "ascii":
        try:
            table = np.loadtxt(blob[pos:].decode("ascii", "replace").splitlines(), ndmin=2)
        except ValueError as exc:
            raise DecodeError(str(path), "data", str(exc).split("\n")[0], "rows of numbers") from None
        widths = [int(np.prod(dtype[name].shape)) or 1 for name in dtype.names]  # values per field
        if table.size and table.shape[1] != sum(widths):
            raise DecodeError(str(path), "data", f"{table.shape[1]} values per point",
                              f"{sum(widths)} (the FIELDS' COUNTs)")
        arr = np.zeros(table.shape[0], dtype)
        col = 0
        for name, width in zip(dtype.names, widths):
            arr[name] = table[:, col] if width == 1 else table[:, col:col + width]
            col += width
    else:
        raise DecodeError(str(path), "DATA", mode, "ascii or binary (re-save binary_compressed files as binary)")
    missing = [n for n in "xyz" if n not in arr.dtype.names]
    if missing:
        raise DecodeError(str(path), "FIELDS", names, "x, y and z")
    wide = [n for n in ("x", "y", "z", "intensity", *TIME_FIELDS) if n in arr.dtype.names and arr.dtype[n].shape]
    if wide:
        raise DecodeError(str(path), f"COUNT of {wide[0]}", int(np.prod(arr.dtype[wide[0]].shape)), "1")
    return scan_from_fields(arr, stamp, spin)


# --------------------------------------------------------------------------- BEV


@dataclass(frozen=True)
class LidarBevStyle:
    """What a LiDAR BEV pixel holds (``lidar.*`` BEV parameters).

    Points with ``z_min < z <= z_max`` (m, LiDAR frame) and horizontal range in
    ``[min_range, max_range]`` (0: unlimited) are kept: the band drops the ground and the
    overhanging canopy and keeps the vertical structure that a radar also sees. ``mode``:
    - ``density`` (default): ``log(1 + n) / log(1 + saturation)`` clipped to 1, with ``n`` the
      points in the cell. Walls, poles and trunks stack many beams in one cell and come out
      bright; a stray return comes out dim. This is the sparse, clean structure of the paper's
      Fig. 6, and it does not depend on a sensor's intensity calibration.
    - ``occupancy``: 1 where any point falls; ``intensity``: the largest intensity;
      ``height``: the largest height above ``z_min``, divided by ``z_max - z_min``.
    """

    z_min: float = -1.2
    z_max: float = 3.0
    min_range: float = 2.0
    max_range: float = 0.0
    mode: str = "density"
    saturation: float = 8.0

    @classmethod
    def from_params(cls, params: dict) -> "LidarBevStyle":
        names = {"z_min": "lidar.z_min", "z_max": "lidar.z_max", "min_range": "lidar.min_range",
                 "max_range": "lidar.max_range", "mode": "lidar.bev_mode",
                 "saturation": "lidar.bev_saturation"}
        d = cls()
        return cls(**{k: type(getattr(d, k))(params[p]) for k, p in names.items() if p in params})

    def __post_init__(self):
        if self.mode not in BEV_MODES:
            raise ValueError(f"lidar.bev_mode: {self.mode!r} is not one of {BEV_MODES}")
        if not self.z_max > self.z_min:
            raise ValueError(f"lidar.z_max ({self.z_max}) must be above lidar.z_min ({self.z_min})")
        if not self.saturation > 0:
            raise ValueError(f"lidar.bev_saturation: {self.saturation} must be > 0 points")


def lidar_bev(xyz: np.ndarray, grid: BevGrid, style: LidarBevStyle = LidarBevStyle(),
              intensity: np.ndarray | None = None) -> np.ndarray:
    """LiDAR BEV image (grid.shape, float32 in [0, 1]) of points ``xyz`` (N x 3, m, LiDAR frame)."""
    z = xyz[:, 2]
    r2 = xyz[:, 0] ** 2 + xyz[:, 1] ** 2
    keep = (z > style.z_min) & (z <= style.z_max) & (r2 >= style.min_range ** 2)
    if style.max_range > 0:
        keep &= r2 <= style.max_range ** 2
    xy = xyz[keep, :2]
    if style.mode == "density":
        count = grid.image_from_points(xy, reduce="count")
        return np.minimum(np.log1p(count) / np.log1p(style.saturation), 1.0).astype(np.float32)
    if style.mode == "occupancy":
        return (grid.image_from_points(xy, reduce="count") > 0).astype(np.float32)
    if style.mode == "intensity":
        if intensity is None:
            raise ValueError("lidar.bev_mode 'intensity' needs point intensities")
        return grid.image_from_points(xy, np.maximum(intensity[keep], 0), reduce="max")
    height = (z[keep] - style.z_min) / (style.z_max - style.z_min)
    return grid.image_from_points(xy, height, reduce="max")


def scan_bev(scan: LidarScan, grid: BevGrid, style: LidarBevStyle = LidarBevStyle()) -> np.ndarray:
    """LiDAR BEV of a scan (see :func:`lidar_bev`)."""
    return lidar_bev(scan.xyz, grid, style, scan.intensity)
