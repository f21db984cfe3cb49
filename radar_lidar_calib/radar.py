"""Spinning imaging radar scans: decoding, polar-to-Cartesian BEV, timed 2D points.

A :class:`RadarScan` holds intensity per (azimuth, range bin) in the radar frame (REP 103:
x forward, y left, angles counter-clockwise seen from above), the angle and acquisition time
of every azimuth, and the range geometry. Range bin ``k`` covers
``range_offset + [k, k + 1) * range_resolution``; its sample sits at the bin centre,
``range_offset + (k + 0.5) * range_resolution`` (as the Oxford and Boreas SDKs place it).

Every layout users have goes through one decoder, :func:`scan_from_array`, driven by a
:class:`RadarLayout` whose fields are the ``radar.*`` parameters (a contract shared with the
nodes and the CLI). MulRan, Oxford and Boreas are presets of it (:data:`PRESETS`).
"""
from __future__ import annotations

from collections import OrderedDict
import dataclasses
from dataclasses import dataclass
import math
from pathlib import Path
import re
from typing import NamedTuple

import cv2
import numpy as np

from .bev import BevGrid
from .errors import DecodeError

NAVTECH_METADATA_COLUMNS = 11  # int64 time (8 bytes), uint16 encoder (2), valid/chirp flag (1)
LAYOUTS = ("azimuth_rows", "range_rows")
STAMPS = ("start", "middle", "end")
DIRECTIONS = ("ccw", "cw")
IMAGE_ENCODINGS = {"mono8": np.uint8, "8UC1": np.uint8, "mono16": np.uint16, "16UC1": np.uint16,
                   "32FC1": np.float32}


@dataclass(frozen=True)
class RadarLayout:
    """How a polar radar image is laid out: the ``radar.*`` parameters.

    - ``layout``: ``azimuth_rows`` (one row per azimuth, range along the row) or
      ``range_rows`` (one row per range bin, one column per azimuth; MulRan).
    - ``metadata_columns``: 0, or 11 for the Navtech layout (per row: int64 little-endian
      time in µs or ns, uint16 encoder count, valid/chirp flag), azimuth_rows and 8-bit only.
    - ``range_resolution`` (m per bin), ``range_offset`` (m, added to every range).
    - ``scan_period`` (s), ``stamp``: where the image stamp falls in the sweep
      (``start`` | ``middle`` | ``end``).
    - ``azimuth_direction``: ``ccw`` or ``cw`` seen from above; ``azimuth_offset`` (rad):
      the REP 103 angle (counter-clockwise from the radar's +x axis) of the first azimuth,
      or of encoder count 0 when metadata is present. Azimuth ``k`` of ``A`` lies at
      ``azimuth_offset + s * 2 pi k / A`` (``s`` = +1 for ccw, -1 for cw); with metadata at
      ``azimuth_offset + s * 2 pi encoder / encoder_size``.
    - ``min_range``, ``max_range`` (m): bins nearer are zeroed, bins farther are dropped
      (``max_range`` 0 keeps all).
    """

    layout: str = "range_rows"
    metadata_columns: int = 0
    range_resolution: float = 0.0595238
    range_offset: float = 0.0
    scan_period: float = 0.25
    stamp: str = "end"
    azimuth_direction: str = "cw"
    azimuth_offset: float = math.radians(-0.58)
    min_range: float = 0.0
    max_range: float = 0.0
    encoder_size: int = 5600

    def __post_init__(self):
        checks = [
            ("layout", self.layout in LAYOUTS, LAYOUTS),
            ("metadata_columns", self.metadata_columns in (0, NAVTECH_METADATA_COLUMNS), "0 or 11"),
            ("stamp", self.stamp in STAMPS, STAMPS),
            ("azimuth_direction", self.azimuth_direction in DIRECTIONS, DIRECTIONS),
            ("range_resolution", self.range_resolution > 0, "> 0 m"),
            ("scan_period", self.scan_period > 0, "> 0 s"),
            ("min_range", self.min_range >= 0, ">= 0 m"),
            ("max_range", self.max_range >= 0, ">= 0 m (0: no limit)"),
            ("encoder_size", self.encoder_size > 0, "> 0"),
        ]
        for name, ok, allowed in checks:
            if not ok:
                raise ValueError(f"radar.{name}: {getattr(self, name)!r} is not allowed ({allowed})")
        if self.metadata_columns and self.layout != "azimuth_rows":
            raise ValueError("radar.metadata_columns: 11 needs radar.layout 'azimuth_rows'")

    @classmethod
    def from_params(cls, params: dict) -> "RadarLayout":
        """Layout from flat parameters named ``radar.<field>``; missing ones keep the defaults."""
        kwargs = {}
        for f in dataclasses.fields(cls):
            key = f"radar.{f.name}"
            if key in params:
                kwargs[f.name] = type(f.default)(params[key])
        return cls(**kwargs)

    def to_params(self) -> dict:
        """Flat ``radar.*`` parameters of this layout."""
        return {f"radar.{k}": v for k, v in dataclasses.asdict(self).items()}

    @property
    def direction_sign(self) -> int:
        return 1 if self.azimuth_direction == "ccw" else -1


#: Layouts of the datasets the package knows. Navtech azimuths run clockwise seen from above
#: in all of them (checked on the real Oxford and Boreas-RT samples by the tests).
PRESETS = {
    # MulRan polar PNG: 3360 range rows x 400 azimuth columns, stamp = last azimuth (ns name),
    # first azimuth about 0.58 deg clockwise of +x.
    "mulran": RadarLayout("range_rows", 0, 0.0595238, 0.0, 0.25, "end", "cw", math.radians(-0.58)),
    # Oxford Radar RobotCar (CTS350-X): 400 x (11 + 3768), stamp = start of sweep.
    "oxford": RadarLayout("azimuth_rows", 11, 0.0438, 0.0, 0.25, "start", "cw", 0.0),
    # Boreas before 2021-09-21: 0.0596 m bins, stamp = middle, documented -0.31 m range offset.
    "boreas": RadarLayout("azimuth_rows", 11, 0.0596, -0.31, 0.25, "middle", "cw", 0.0),
    # Boreas from 2021-09-21 and Boreas-RT (RAS6): 0.04381 m bins. The -0.31 m offset was
    # documented for the older radar only, so it is not applied here.
    "boreas_rt": RadarLayout("azimuth_rows", 11, 0.04381, 0.0, 0.25, "middle", "cw", 0.0),
    # MulRan's polar_oxford_form: the Oxford layout with MulRan's bins and ns times.
    "mulran_oxford_form": RadarLayout("azimuth_rows", 11, 0.0595238, 0.0, 0.25, "end", "cw", 0.0),
    # RADIATE (CTS350-X): 576 range rows of 0.173611 m (100 m) x 400 azimuths, no metadata, stamped
    # at arrival, after the sweep (datasets.radiate).
    "radiate": RadarLayout("range_rows", 0, 0.173611, 0.0, 0.25, "end", "cw", 0.0),
}


@dataclass
class RadarScan:
    """One radar sweep in the radar frame.

    intensity: (A, R) float32 >= 0, azimuth rows x range bins; 8- and 16-bit images are scaled
    to [0, 1] by their full scale, float images kept as they are (negatives made 0).
    azimuths: (A,) rad, REP 103 angle of each azimuth. times: (A,) float64 s, acquisition time
    of each azimuth on the stamp's clock. stamp: s, the image's stamp.
    flags: (A,) uint8 valid/chirp column of Navtech metadata, or None.
    """

    intensity: np.ndarray
    azimuths: np.ndarray
    times: np.ndarray
    range_resolution: float
    range_offset: float = 0.0
    stamp: float = 0.0
    flags: np.ndarray | None = None
    frame_id: str = "radar"

    @property
    def ranges(self) -> np.ndarray:
        """Range (m) of each bin centre, shape (R,)."""
        return self.range_offset + (np.arange(self.intensity.shape[1]) + 0.5) * self.range_resolution

    @property
    def max_range(self) -> float:
        return self.range_offset + self.intensity.shape[1] * self.range_resolution


@dataclass
class RadarPoints:
    """Radar samples as 2D points in the radar frame: xy (N, 2) m, times (N,) s, intensity (N,)."""

    xy: np.ndarray
    times: np.ndarray
    intensity: np.ndarray
    stamp: float = 0.0
    frame_id: str = "radar"


# --------------------------------------------------------------------------- decoding


def scan_from_array(image: np.ndarray, layout: RadarLayout, stamp: float | None = None,
                    source: str = "radar image") -> RadarScan:
    """Decode a polar image (2D array) laid out as ``layout`` into a :class:`RadarScan`.

    ``stamp`` (s) is the image's stamp (header stamp or file name). With Navtech metadata the
    per-azimuth times keep the metadata's spacing and are placed on the stamp's clock by
    ``layout.stamp``; without ``stamp`` the metadata clock is used as it is. Without metadata
    the azimuths are spread evenly over ``scan_period`` as ``layout.stamp`` says.
    """
    image = np.asarray(image)
    if image.ndim != 2:
        raise DecodeError(source, "shape", image.shape, "a 2D polar image")
    if layout.layout == "range_rows":
        image = image.T
    flags = None
    if layout.metadata_columns:
        if image.dtype != np.uint8:
            raise DecodeError(source, "dtype", image.dtype, "8-bit with Navtech metadata columns")
        if image.shape[1] <= NAVTECH_METADATA_COLUMNS:
            raise DecodeError(source, "width", image.shape[1], "more than 11 columns (metadata + bins)")
        meta = navtech_metadata(image, source, layout.encoder_size)
        azimuths = layout.azimuth_offset + layout.direction_sign * (
            meta.encoder * (2 * np.pi / layout.encoder_size))
        times, flags = _place_on_stamp(meta.times, stamp, layout.stamp), meta.flags
        bins = image[:, NAVTECH_METADATA_COLUMNS:]
    else:
        n_az = image.shape[0]
        if stamp is None:
            stamp = 0.0
        azimuths = layout.azimuth_offset + layout.direction_sign * (2 * np.pi / n_az) * np.arange(n_az)
        times = sweep_times(n_az, layout.scan_period, stamp, layout.stamp)
        bins = image
    intensity = normalised_intensity(bins)
    if layout.max_range > 0:
        keep = int(np.ceil((layout.max_range - layout.range_offset) / layout.range_resolution))
        intensity = intensity[:, : max(keep, 0)]
    if layout.min_range > 0:
        centres = layout.range_offset + (np.arange(intensity.shape[1]) + 0.5) * layout.range_resolution
        intensity[:, centres < layout.min_range] = 0
    if stamp is None:
        stamp = stamp_in_sweep(times, layout.stamp)
    return RadarScan(intensity, azimuths.astype(np.float64), times.astype(np.float64),
                     layout.range_resolution, layout.range_offset, float(stamp), flags)


class NavtechMetadata(NamedTuple):
    """Per-row metadata: times (s), encoder counts unwrapped across the seam, flags, time unit (s)."""

    times: np.ndarray
    encoder: np.ndarray
    flags: np.ndarray
    unit: float


def navtech_metadata(image: np.ndarray, source: str = "radar image", encoder_size: int = 5600) -> NavtechMetadata:
    """:class:`NavtechMetadata` from the 11 Navtech metadata columns of each row.

    Times are int64 little-endian in µs (Oxford, Boreas) or ns (MulRan's oxford form): the
    unit is the one that makes a full turn (time per encoder count x ``encoder_size``) last
    between 20 ms and 10 s, so partial sweeps and short images are read right too.
    """
    meta = np.ascontiguousarray(image[:, :NAVTECH_METADATA_COLUMNS])
    raw = meta[:, 0:8].copy().view("<i8").ravel()
    encoder = meta[:, 8:10].copy().view("<u2").ravel().astype(np.int64)
    flags = meta[:, 10].copy()
    diffs = np.diff(raw)
    if raw.size > 1 and not np.all(diffs > 0):
        bad = int(np.argmin(diffs > 0)) + 1
        raise DecodeError(source, "metadata timestamp", int(raw[bad]),
                          f"strictly increasing per-azimuth times (row {bad} follows {int(raw[bad - 1])})")
    if raw.size < 2:
        raise DecodeError(source, "height", raw.size, "at least 2 azimuth rows with metadata")
    encoder = unwrap_encoder(encoder, encoder_size, source)
    counts = abs(int(encoder[-1] - encoder[0]))
    if counts == 0:
        raise DecodeError(source, "metadata encoder", int(encoder[0]), "counts that advance over the sweep")
    turn = float(raw[-1] - raw[0]) / counts * encoder_size
    for unit in (1e-6, 1e-9):
        if 0.02 <= turn * unit <= 10.0:
            break
    else:
        raise DecodeError(source, "metadata timestamp", f"{turn:g} per turn",
                          "µs or ns times with a turn of 20 ms to 10 s")
    return NavtechMetadata(raw.astype(np.float64) * unit, encoder, flags, unit)


def unwrap_encoder(encoder: np.ndarray, encoder_size: int, source: str = "radar image") -> np.ndarray:
    """Encoder counts made monotonic across the seam (a wrap from ~size-1 back to ~0).

    Works in either counting direction: any jump larger than half a turn is a wrap.
    """
    encoder = np.asarray(encoder, dtype=np.int64)
    if encoder.size and (encoder.min() < 0 or encoder.max() >= encoder_size):
        raise DecodeError(source, "metadata encoder", int(encoder.max()),
                          f"counts in [0, {encoder_size})")
    steps = np.diff(encoder)
    wraps = -np.round(steps / encoder_size).astype(np.int64)
    return encoder + encoder_size * np.concatenate([[0], np.cumsum(wraps)])


def sweep_times(n: int, period: float, stamp: float, where: str) -> np.ndarray:
    """Times (s) of ``n`` evenly spread azimuths of a ``period`` s sweep stamped at its ``where``.

    ``start``: azimuth 0 at the stamp; ``end``: the last azimuth at the stamp (MulRan);
    ``middle``: the stamp halfway between the first and the last azimuth.
    """
    dt = period / n
    times = dt * np.arange(n)
    return stamp + times - stamp_in_sweep(times, where)


def stamp_in_sweep(times: np.ndarray, where: str) -> float:
    """The time that a stamp at the sweep's ``where`` (start | middle | end) stands for."""
    return float({"start": times[0], "end": times[-1], "middle": 0.5 * (times[0] + times[-1])}[where])


def _place_on_stamp(meta_times: np.ndarray, stamp: float | None, where: str) -> np.ndarray:
    """Metadata times moved onto the stamp's clock, keeping their spacing."""
    return meta_times if stamp is None else stamp + (meta_times - stamp_in_sweep(meta_times, where))


def normalised_intensity(bins: np.ndarray) -> np.ndarray:
    """Bins as float32: 8/16-bit integers scaled to [0, 1] by their full scale; floats kept, but
    negatives (and NaN) made 0, because 0 means "no return" in every BEV."""
    if np.issubdtype(bins.dtype, np.integer):
        return bins.astype(np.float32) * np.float32(1.0 / np.iinfo(bins.dtype).max)
    return np.nan_to_num(np.maximum(bins.astype(np.float32), 0), nan=0.0, posinf=0.0)


def image_array(msg, topic: str = "radar image") -> np.ndarray:
    """2D array of a ``sensor_msgs/Image`` (rclpy or rosbags message), honouring step and endianness."""
    encoding = str(msg.encoding)
    if encoding not in IMAGE_ENCODINGS:
        raise DecodeError(topic, "encoding", encoding, "one of " + ", ".join(IMAGE_ENCODINGS))
    dtype = np.dtype(IMAGE_ENCODINGS[encoding]).newbyteorder(">" if msg.is_bigendian else "<")
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height <= 0 or width <= 0:
        raise DecodeError(topic, "height x width", f"{height} x {width}", "a non-empty image")
    if step < width * dtype.itemsize:
        raise DecodeError(topic, "step", step, f">= width * {dtype.itemsize} = {width * dtype.itemsize}")
    data = np.frombuffer(msg.data, dtype=np.uint8)
    if data.size < step * height:
        raise DecodeError(topic, "data", f"{data.size} bytes", f"step * height = {step * height} bytes")
    rows = data[: step * height].reshape(height, step)[:, : width * dtype.itemsize]
    return np.ascontiguousarray(rows).view(dtype).astype(dtype.newbyteorder("="), copy=False)


def compressed_image_array(msg, topic: str = "radar image") -> np.ndarray:
    """2D uint8 or uint16 array of a ``sensor_msgs/CompressedImage`` (image_transport's
    ``compressed``: PNG, lossless, or JPEG, lossy), as OpenCV decodes it."""
    fmt = str(msg.format)
    if "compressedDepth" in fmt:
        raise DecodeError(topic, "format", fmt, "image_transport's compressed (png or jpeg), not compressedDepth")
    data = np.frombuffer(msg.data, dtype=np.uint8)
    try:
        image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    except cv2.error:  # OpenCV raises for some malformed headers instead of returning None
        image = None
    if image is None:
        raise DecodeError(topic, "data", f"{data.size} bytes of format {fmt!r}", "a PNG or JPEG image")
    if image.ndim == 3:  # a mono scan saved as colour keeps equal channels; anything else is not a scan
        if not all(np.array_equal(image[..., 0], image[..., c]) for c in range(1, min(image.shape[2], 3))):
            raise DecodeError(topic, "format", f"{fmt!r} ({image.shape[2]} different channels)",
                              "a one-channel (mono8 or mono16) image")
        image = np.ascontiguousarray(image[..., 0])
    return image


def polar_image_array(msg, topic: str = "radar image") -> np.ndarray:
    """2D array of a ``sensor_msgs/Image`` or ``sensor_msgs/CompressedImage`` (told apart by its
    ``format`` field)."""
    if hasattr(msg, "format") and not hasattr(msg, "encoding"):
        return compressed_image_array(msg, topic)
    return image_array(msg, topic)


def scan_from_image_msg(msg, layout: RadarLayout, topic: str = "/radar/polar") -> RadarScan:
    """Decode a ``sensor_msgs/Image`` or ``sensor_msgs/CompressedImage`` polar scan laid out as ``layout``."""
    from .messages import stamp_seconds

    fmt = str(getattr(msg, "format", "")).lower()
    jpeg = "jpeg" in fmt or "jpg" in fmt or bytes(msg.data[:2]) == b"\xff\xd8"  # the JPEG SOI marker
    if layout.metadata_columns and hasattr(msg, "format") and jpeg:
        raise DecodeError(topic, "format", str(msg.format),
                          "png: JPEG is lossy and garbles the Navtech metadata columns (radar.metadata_columns)")
    scan = scan_from_array(polar_image_array(msg, topic), layout, stamp_seconds(msg.header.stamp), topic)
    scan.frame_id = str(msg.header.frame_id) or scan.frame_id
    return scan


def stamp_from_filename(path: str | Path) -> float | None:
    """Stamp (s) in a file name made of digits: 19 digits are ns, 16 µs, 13 ms, 10 s."""
    match = re.fullmatch(r"(\d+)", Path(path).stem)
    if not match:
        return None
    digits = match.group(1)
    if len(digits) == 19:
        from .messages import ns_seconds

        return ns_seconds(int(digits))  # the same float a message header of this stamp reads as
    unit = {16: 1e-6, 13: 1e-3, 10: 1.0}.get(len(digits))
    return None if unit is None else int(digits) * unit


def detect_preset(image: np.ndarray) -> str | None:
    """Name of the :data:`PRESETS` entry an image looks like, or None when it matches none."""
    if image.ndim != 2 or image.dtype != np.uint8:
        return None
    if image.shape == (3360, 400):
        return "mulran"
    if image.shape == (576, 400):
        return "radiate"
    if image.shape[1] > NAVTECH_METADATA_COLUMNS and image.shape[0] >= 2:
        try:
            ns = navtech_metadata(image).unit == 1e-9
        except DecodeError:
            return None
        bins = image.shape[1] - NAVTECH_METADATA_COLUMNS
        if bins == 3768:
            return "oxford"
        if bins == 6848:
            return "boreas_rt"
        if bins == 3360:
            return "mulran_oxford_form" if ns else "boreas"
    return None


def read_radar_png(path: str | Path, layout: RadarLayout | str | None = None) -> RadarScan:
    """Read a polar radar PNG (MulRan, Oxford, Boreas, or ``layout``) into a :class:`RadarScan`.

    ``layout`` may be a :class:`RadarLayout`, a preset name, or None to detect the preset from
    the image. The stamp comes from a numeric file name (ns, µs, ms or s by digit count).
    """
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DecodeError(str(path), "file", "unreadable", "a PNG image")
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if layout is None:
        layout = detect_preset(image)
        if layout is None:
            raise DecodeError(str(path), "layout", f"{image.shape[0]} x {image.shape[1]} {image.dtype}",
                              "a known dataset layout; give the radar.* parameters with --config")
    if isinstance(layout, str):
        layout = PRESETS[layout]
    stamp = stamp_from_filename(path)
    if layout.metadata_columns:
        stamp = None  # the metadata clock is the file's clock
    return scan_from_array(image, layout, stamp, str(path))


def polar_image(scan: RadarScan, layout: RadarLayout, dtype=np.uint8, time_unit: float = 1e-6) -> np.ndarray:
    """The polar image (2D array) that decodes back to ``scan`` under ``layout``.

    Inverse of :func:`scan_from_array` for writing files and messages: intensities are scaled
    to the full range of ``dtype``; with metadata columns the rows carry the azimuth times
    (int64 in ``time_unit`` s: 1e-6 as Oxford and Boreas, 1e-9 as MulRan) and encoder counts.
    """
    dtype = np.dtype(dtype)
    bins = np.clip(scan.intensity, 0, 1) if dtype.kind in "ui" else scan.intensity
    if dtype.kind in "ui":
        bins = np.round(bins * np.iinfo(dtype).max)
    bins = bins.astype(dtype)
    if layout.metadata_columns:
        if dtype != np.uint8:
            raise ValueError("Navtech metadata columns need an 8-bit image")
        turns = layout.direction_sign * (scan.azimuths - layout.azimuth_offset) / (2 * np.pi)
        encoder = np.mod(np.round(turns * layout.encoder_size), layout.encoder_size).astype("<u2")
        meta = np.zeros((bins.shape[0], NAVTECH_METADATA_COLUMNS), np.uint8)
        meta[:, 0:8] = np.round(scan.times / time_unit).astype("<i8")[:, None].view(np.uint8)
        meta[:, 8:10] = encoder[:, None].view(np.uint8)
        meta[:, 10] = 255 if scan.flags is None else scan.flags
        bins = np.concatenate([meta, bins], axis=1)
    return np.ascontiguousarray(bins.T if layout.layout == "range_rows" else bins)


# --------------------------------------------------------------------------- geometry


def radar_points(scan: RadarScan, min_intensity: float = 0.0) -> RadarPoints:
    """Samples brighter than ``min_intensity`` as 2D points (radar frame, m) with their times (s)."""
    az_idx, bin_idx = np.nonzero(scan.intensity > min_intensity)
    r = scan.ranges[bin_idx]
    theta = scan.azimuths[az_idx]
    xy = np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1)
    return RadarPoints(xy, scan.times[az_idx], scan.intensity[az_idx, bin_idx], scan.stamp, scan.frame_id)


def points_bev(points: RadarPoints, grid: BevGrid) -> np.ndarray:
    """Radar points back to a BEV image (max intensity per cell), e.g. after deskewing."""
    return grid.image_from_points(points.xy, points.intensity, reduce="max")


def polar_to_bev(scan: RadarScan, grid: BevGrid, propagation: str = "forward") -> np.ndarray:
    """Cartesian BEV (grid.shape, float32, radar frame) of a polar scan.

    ``forward`` (the paper's choice, §3.1): every polar sample goes to the one cell that holds
    its centre; cells that several samples reach keep the largest (a target's peak is not
    averaged away by the noise floor around it); far out, where the arc between azimuths is
    wider than a cell, cells between azimuths stay empty. ``backward``: every cell samples the
    polar image at its own range and angle (bilinear, azimuth wrap-around at the seam): dense,
    but it smears speckle over the gaps.
    """
    if propagation == "forward":
        return _forward_bev(scan, grid)
    if propagation == "backward":
        return _backward_bev(scan, grid)
    raise ValueError(f"propagation must be 'forward' or 'backward', got {propagation!r}")


class _GeometryCache:
    """Small LRU of per-geometry lookup tables (scans of one sensor share their geometry)."""

    def __init__(self, size: int = 8):
        self.size = size
        self.items: OrderedDict = OrderedDict()

    def get(self, key, build):
        if key in self.items:
            self.items.move_to_end(key)
            return self.items[key]
        value = build()
        self.items[key] = value
        if len(self.items) > self.size:
            self.items.popitem(last=False)
        return value


_FORWARD_TABLES = _GeometryCache()
_BACKWARD_MAPS = _GeometryCache()


def _geometry_key(scan: RadarScan, grid: BevGrid, n_bins: int):
    return (scan.azimuths.tobytes(), n_bins, scan.range_resolution, scan.range_offset, grid)


def bins_in_grid(scan: RadarScan, grid: BevGrid) -> int:
    """Number of leading bins whose centre can fall inside the grid."""
    reach = (grid.max_radius - scan.range_offset) / scan.range_resolution
    return int(np.clip(np.ceil(reach), 0, scan.intensity.shape[1]))


def _forward_table(scan: RadarScan, grid: BevGrid, n_bins: int):
    """Sample order sorted by target cell, segment starts and the cells they fill."""
    ranges = scan.range_offset + (np.arange(n_bins) + 0.5) * scan.range_resolution
    idx = grid.flat_index_xy(np.multiply.outer(np.cos(scan.azimuths), ranges),
                             np.multiply.outer(np.sin(scan.azimuths), ranges)).ravel()
    # the same arithmetic as radar_points -> points_bev, so both give the same cells
    samples = np.nonzero(idx >= 0)[0]
    order = samples[np.argsort(idx[samples], kind="stable")]
    cells_sorted = idx[order]
    starts = np.concatenate([[0], np.nonzero(np.diff(cells_sorted))[0] + 1])
    return order.astype(np.intp), starts.astype(np.intp), cells_sorted[starts]


def _forward_bev(scan: RadarScan, grid: BevGrid) -> np.ndarray:
    n_bins = bins_in_grid(scan, grid)
    out = np.zeros(grid.rows * grid.cols, np.float32)
    if n_bins == 0 or scan.intensity.shape[0] == 0:
        return out.reshape(grid.shape)
    order, starts, cells = _FORWARD_TABLES.get(_geometry_key(scan, grid, n_bins),
                                               lambda: _forward_table(scan, grid, n_bins))
    values = np.ascontiguousarray(scan.intensity[:, :n_bins]).ravel()
    if order.size:
        out[cells] = np.maximum.reduceat(values[order], starts)
    return out.reshape(grid.shape)


def _backward_maps(scan: RadarScan, grid: BevGrid, n_bins: int):
    """cv2.remap maps from BEV cells to (bin, azimuth row + 1) of the wrap-padded polar image."""
    centres = grid.cell_centres()
    r = np.hypot(centres[..., 0], centres[..., 1])
    theta = np.arctan2(centres[..., 1], centres[..., 0])
    az = scan.azimuths
    sign = 1.0 if az.size < 2 or az[-1] >= az[0] else -1.0
    rel = sign * (az - az[0])  # increasing, from 0
    beta = np.mod(sign * (theta - az[0]), 2 * np.pi)
    step = float(np.median(np.diff(rel))) if az.size > 1 else 2 * np.pi
    if _closes_the_turn(scan):
        ext_angle = np.concatenate([[rel[-1] - 2 * np.pi], rel, [rel[0] + 2 * np.pi]])
    else:  # a partial sweep: the padding rows are zeros, one step beyond each end
        ext_angle = np.concatenate([[rel[0] - step], rel, [rel[-1] + step]])
    ext_row = np.arange(-1, az.size + 1, dtype=np.float64) + 1.0  # +1: padded image
    map_y = np.interp(beta, ext_angle, ext_row).astype(np.float32)
    map_x = ((r - scan.range_offset) / scan.range_resolution - 0.5).astype(np.float32)
    return map_x, map_y


def _closes_the_turn(scan: RadarScan) -> bool:
    """Whether the last azimuth is within 1.5 steps of the first one turn on (wrap at the seam)."""
    az = scan.azimuths
    if az.size < 2:
        return False
    rel = np.abs(az[-1] - az[0])
    step = np.median(np.abs(np.diff(az)))
    return bool(2 * np.pi - rel <= 1.5 * step)


def _backward_bev(scan: RadarScan, grid: BevGrid) -> np.ndarray:
    n_bins = bins_in_grid(scan, grid)
    if n_bins == 0 or scan.intensity.shape[0] == 0:
        return np.zeros(grid.shape, np.float32)
    map_x, map_y = _BACKWARD_MAPS.get(_geometry_key(scan, grid, n_bins),
                                      lambda: _backward_maps(scan, grid, n_bins))
    polar = scan.intensity[:, :n_bins]
    if _closes_the_turn(scan):
        padded = np.concatenate([polar[-1:], polar, polar[:1]], axis=0)
    else:
        zero = np.zeros((1, n_bins), polar.dtype)
        padded = np.concatenate([zero, polar, zero], axis=0)
    return cv2.remap(padded, map_x, map_y, interpolation=cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=0)


# --------------------------------------------------------------------------- statistics

#: range bands (m) of :func:`scan_statistics`
STAT_BANDS = ((0, 3), (3, 10), (10, 30), (30, 60), (60, 100), (100, 160))


def scan_statistics(scan: RadarScan) -> dict:
    """How a scan's 8-bit intensities are spread: mean, percentiles, fractions of zero and bright
    cells (> 64, > 128 counts), and the mean per range band (:data:`STAT_BANDS`, m)."""
    counts = np.round(scan.intensity * 255)
    p = np.percentile(counts, [50, 90, 99, 99.9])
    out = {"mean": float(counts.mean()), "median": float(p[0]), "p90": float(p[1]), "p99": float(p[2]),
           "p99.9": float(p[3]), "max": float(counts.max()), "zero": float((counts == 0).mean()),
           "bright64": float((counts > 64).mean()), "bright128": float((counts > 128).mean())}
    r = scan.ranges
    for lo, hi in STAT_BANDS:
        band = (r >= lo) & (r < hi)
        out[f"mean {lo}-{hi} m"] = float(counts[:, band].mean()) if band.any() else float("nan")
    return out
