"""Parameters: one registry of names, defaults and descriptions, read by the CLI and the nodes.

Parameter files are ROS 2 YAML (``/**: ros__parameters: {...}`` or ``<node>: ros__parameters:``);
the CLI also takes the bare mapping. Nested mappings flatten to dotted names
(``radar: {layout: ...}`` is ``radar.layout``). Unknown names and wrong types are errors that
name the file, the parameter and the value.
"""
from __future__ import annotations

from dataclasses import dataclass
import difflib
import math
import os
from pathlib import Path
import sys

import yaml

from .errors import ConfigError

PACKAGE = "radar_lidar_calib"


@dataclass(frozen=True)
class Parameter:
    name: str
    default: object
    description: str
    choices: tuple = ()
    # (low, high) for numbers, checked by validate and the nodes' descriptors (their name for it)
    range: tuple | None = None  # noqa: A003
    dynamic: bool = False  # the nodes accept a change at run time (the others are read-only there)


def _p(name, default, description, choices=(), range=None, dynamic=False):  # noqa: A002
    return Parameter(name, default, description, tuple(choices), range, dynamic)


#: Every parameter the package reads, by its ROS name.
PARAMETERS = {p.name: p for p in [
    _p("bev.size", 300, "BEV image size in pixels (rows = cols)"),
    _p("bev.resolution", 0.5, "BEV metres per pixel"),
    _p("bev.radar_propagation", "forward", "polar to Cartesian: forward (paper) or backward",
       ("forward", "backward")),
    _p("radar.layout", "range_rows", "azimuth_rows: one row per azimuth; range_rows: one row per range bin",
       ("azimuth_rows", "range_rows")),
    _p("radar.metadata_columns", 0, "0, or 11 Navtech metadata columns (time, encoder, flag) per azimuth row",
       (0, 11)),
    _p("radar.range_resolution", 0.0595238, "metres per range bin"),
    _p("radar.range_offset", 0.0, "metres added to every range"),
    _p("radar.scan_period", 0.25, "seconds per sweep"),
    _p("radar.stamp", "end", "where header.stamp falls in the sweep", ("start", "middle", "end")),
    _p("radar.azimuth_direction", "cw", "azimuth order seen from above", ("ccw", "cw")),
    _p("radar.azimuth_offset", math.radians(-0.58),
       "rad, REP 103 angle of the first azimuth (or of encoder 0) from the radar +x axis"),
    _p("radar.min_range", 0.0, "m, bins nearer are zeroed"),
    _p("radar.max_range", 0.0, "m, bins farther are dropped (0: keep all)"),
    _p("radar.encoder_size", 5600, "encoder counts per turn (Navtech metadata)"),
    _p("lidar.scan_period", 0.1, "seconds per LiDAR turn (for clouds without a time field)"),
    _p("lidar.stamp", "start", "where the cloud stamp falls in the turn (clouds without a time field)",
       ("start", "end")),
    _p("lidar.rotation", "cw", "LiDAR spin seen from above (clouds without a time field)", ("ccw", "cw")),
    _p("lidar.start_azimuth", math.pi, "rad, REP 103 angle where a turn starts (clouds without a time field)"),
    _p("lidar.mount", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
       "[x, y, z, roll, pitch, yaw] (m, rad) of the LiDAR in base_frame (T_base_lidar)"),
    _p("imu.mount", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
       "[x, y, z, roll, pitch, yaw] (m, rad) of the IMU in base_frame (T_base_imu)"),
    _p("imu.gyro_noise", 2e-4, "rad/s/sqrt(Hz), gyro white noise density (trajectory fusion)"),
    _p("imu.accel_noise", 2e-3, "m/s^2/sqrt(Hz), accelerometer white noise density"),
    _p("imu.gyro_bias_walk", 2e-5, "rad/s^2/sqrt(Hz), gyro bias random walk"),
    _p("imu.accel_bias_walk", 2e-4, "m/s^3/sqrt(Hz), accelerometer bias random walk"),
    _p("imu.gravity", 9.80665, "m/s^2, along -z of the odometry frame"),
    _p("odometry.rotation_sigma", 0.01, "rad, prior on each odometry pose in the fusion"),
    _p("odometry.translation_sigma", 0.05, "m, prior on each odometry pose in the fusion"),
    _p("deskew.enabled", True, "deskew both sensors along the trajectory (eq. 1); false: use scans as they are"),
    _p("deskew.time_resolution", 1e-4, "s, point times are grouped into bins this wide for deskewing"),
    _p("pairing.t_max", 0.05, "s, largest header-stamp difference of a radar/LiDAR pair"),
    _p("pairing.queue_size", 8, "scans queued per sensor while waiting for a partner"),
    _p("pairing.reorder_window", 1.0, "s, scans wait this long for out-of-order arrivals before pairing (the nodes "
       "get topics out of step by up to about a second under load)"),
    _p("pairing.calibrating_period", 0.0, "s between the pairs the nodes register while calibrating, once the "
       "segment has statistics.min_pairs pairs and no change builds (every pair before; 0: every pair; longer: "
       "less CPU, a slower convergence, or none where the standard errors only just reach their limits)",
       range=(0.0, 3600.0)),
    _p("pairing.watch_period", 0.5, "s between the pairs the nodes register once converged, watching for a "
       "change (0: every pair; longer: less CPU, a later detection)", range=(0.0, 3600.0)),
    _p("pairing.suspect", 4.0, "per-pair scatters off the estimate (on some axis) past which a pair brings every "
       "pair back to a watching node, and holds the accepted calibration", range=(1.0, 1000.0)),
    _p("calibration.initial_guess", [], "[x, y, yaw] (m, rad) of T_lidar_radar from CAD, or [] to search every yaw"),
    _p("calibration.fixed", [], "[z, roll, pitch] (m, rad) of the radar in the LiDAR frame from CAD: the parts of "
       "the published transform that are not estimated; [] unknown (0, variance 1e6)"),
    _p("calibration.fixed_std", [0.02, 0.0087, 0.0087], "[z, roll, pitch] standard deviations (m, rad) of "
       "calibration.fixed, in the published covariance"),
    _p("calibration.yaw_window", math.pi, "rad, yaw search half-width around the initial guess (pi: any yaw)"),
    _p("calibration.search_window", 1.5, "m, half-width of the (x, y) search around the start of each pair"),
    _p("calibration.min_score", 0.05, "pairs whose registration score (NCC) is lower are rejected"),
    _p("calibration.max_lever_arm", 10.0, "m, the bootstrap takes only a mounting with |x| and |y| within this "
       "(the radar and the LiDAR on one vehicle), and phase correlation looks for the translation only within "
       "this plus search_window", range=(0.5, 1000.0)),
    _p("calibration.estimate_time_offset", True, "estimate the radar's time offset (its stamps minus the true "
       "times of its data, on the LiDAR's clock) with x, y, yaw"),
    _p("calibration.time_offset", 0.0, "s, the radar's time offset: the start of the estimate, or its fixed value"),
    _p("calibration.time_offset_window", 0.1, "s, the time offset is believed within +- this of "
       "calibration.time_offset (the estimate's prior standard deviation; outside it is reported, never clamped)",
       range=(1e-3, 10.0)),
    _p("odometry.source", "topic", "ego-motion: topic (the odometry topic; lidar when none arrives within 1 s of "
       "the first LiDAR scan), lidar (KISS-ICP on the LiDAR scans) or none", ("topic", "lidar", "none")),
    _p("odometry.lidar_max_range", 100.0, "m, LiDAR odometry: farther points are not used", range=(5.0, 1000.0)),
    _p("odometry.lidar_voxel_size", 0.0, "m, LiDAR odometry's map voxel (0: lidar_max_range / 80)",
       range=(0.0, 10.0)),
    _p("base_frame", "base_link", "the body frame the odometry describes"),
    _p("lidar_frame", "lidar", "frame of the LiDAR clouds: parent of the published extrinsic"),
    _p("radar_frame", "radar", "frame of the radar images: child of the published extrinsic"),
    _p("lidar.z_min", -1.2, "m, LiDAR frame: points at or below are dropped (ground)"),
    _p("lidar.z_max", 3.0, "m, LiDAR frame: points above are dropped"),
    _p("lidar.min_range", 2.0, "m, horizontal: nearer points are dropped (the vehicle itself)"),
    _p("lidar.max_range", 0.0, "m, horizontal: farther points are dropped (0: keep all)"),
    _p("lidar.bev_mode", "density", "what a LiDAR BEV pixel holds",
       ("density", "occupancy", "intensity", "height")),
    _p("lidar.bev_saturation", 8.0, "points per cell that make a density pixel full scale"),
    # the calibration (CLI options of the same meaning override these)
    _p("calibration.translator", "none", "radar BEV translation before registration",
       ("cyclegan", "none", "median", "gaussian", "cnn", "cfar")),
    _p("calibration.model", "", "TorchScript translator file (cyclegan: empty = the shipped generator; cnn)"),
    _p("calibration.translator_guard", True, "a learned translator's pair that lost the radar's structure is "
       "registered on the raw radar instead (counted: translator_fallbacks)"),
    _p("calibration.method", "mi", "registration: mi (phase correlation, then mutual information) or phase",
       ("mi", "phase")),
    # the watch for a change of the mounting or time offset (change.py, segments.py; docs/design.md)
    _p("change.enabled", True, "watch each pair for a change of the radar's mounting or time offset; a change "
       "closes the segment at its change point and the estimate starts again from the pairs after it"),
    _p("change.threshold", 25.0, "the windowed GLR statistic (chi-square units, per axis) that is a change",
       range=(1.0, 1e6)),
    _p("change.window", 60, "accepted pairs the test looks back over for the change point", range=(5, 10000)),
    _p("change.clip", 6.0, "the largest residual, in per-pair scatters, one pair counts with", range=(1.0, 100.0)),
    _p("change.rejected_threshold", 20.0, "nats of the CUSUM on pairs left out far from the estimate that "
       "is a change too large for the search (back to the full bootstrap)", range=(1.0, 1e6)),
    _p("change.start_pairs", 40, "accepted pairs of a segment before it is tested", range=(5, 10000)),
    _p("change.lags", 20, "pairs of serial correlation in the residuals' long-run variance", range=(1, 1000)),
    _p("change.lag_behind", 40, "the newest pairs left out of that variance", range=(0, 10000)),
    _p("change.long_run", 9.0, "the residuals' long-run variance factor assumed, and the least believed",
       range=(1.0, 1000.0)),
    _p("change.hold", 0.25, "share of the threshold past which the estimate tested against is held (and no "
       "converged estimate is published as accepted)", range=(0.0, 1.0)),
    _p("change.confirm_pairs", 40, "accepted pairs after an alarm that confirm it or undo it", range=(1, 10000)),
    _p("change.known", 1.5, "a pair is tested while the estimate's standard errors are within this many times "
       "the convergence limits (before, a step is not told from the estimate still being found)", range=(0.1, 1e6)),
    _p("change.moving", 0.5, "m/s: pairs slower than this and turning under 0.05 rad/s (standing still: one scene "
       "seen again and again) are not tested", range=(0.0, 100.0)),
    _p("change.confirm", 4.0, "their statistic (chi-square units, per axis) against the estimate before the "
       "alarm below which the alarm is undone and the segments merged again", range=(0.0, 1e6)),
    _p("change.drift_window", 480, "tested pairs the drift test fits its line over", range=(10, 100000)),
    _p("change.drift_min", 240, "tested pairs of a segment before the drift test starts", range=(3, 100000)),
    _p("change.drift_threshold", 25.0, "the drift test's statistic (chi-square units, per axis) that is a drift",
       range=(1.0, 1e6)),
    # the nodes
    _p("node.max_pending_pairs", 2, "pairs waiting for registration; when full the oldest is dropped (counted)",
       range=(1, 100)),
    _p("node.registration_workers", 2, "registration worker processes, each registering one pair at a time",
       range=(1, 8)),
    _p("node.state_file", "", "YAML file the estimate is saved to (on convergence, periodically, on shutdown) "
       "and restored from at start; empty: no state"),
    _p("node.state_period", 30.0, "s between periodic saves of the state file", range=(1.0, 3600.0)),
    _p("node.state_file_policy", "move_aside", "a state file that cannot be read or belongs to another "
       "configuration: move_aside (renamed <file>.unreadable-<UTC time>, said and counted; the node starts "
       "fresh) or strict (the node does not start)", ("move_aside", "strict")),
    _p("node.publish_tf_static", True, "publish /tf_static (when tf2_msgs is importable)"),
    _p("node.publish", "accepted", "what ~/extrinsic, ~/extrinsic_pose and /tf_static carry: accepted (the restored "
       "or CAD calibration, then each converged one that moved by half its standard error) or running (every "
       "estimate)", ("accepted", "running")),
    _p("node.debug_images", True, "publish debug BEV images (radar, translated, LiDAR, overlay)", dynamic=True),
    _p("node.diagnostics_period", 1.0, "s between /diagnostics messages", range=(0.05, 60.0)),
    _p("node.sensor_qos", "sensor_data", "QoS of the sensor subscriptions: sensor_data (best effort) or reliable",
       ("sensor_data", "reliable")),
    _p("node.trajectory_topic", "trajectory",
       "fused odometry topic of trajectory_node (the BEV and calibration nodes read its batches on <topic>/batch)"),
    _p("node.input", "bev", "calibration_node's input: bev (the BEV nodes' images and trajectory_node's poses) "
       "or scans (the raw topics, the whole front end in this node)", ("bev", "scans")),
]}


def defaults() -> dict:
    """Flat {name: default} of every parameter."""
    return {name: p.default for name, p in PARAMETERS.items()}


def flatten(tree: dict, prefix: str = "") -> dict:
    """Nested mapping to dotted names: {'radar': {'layout': x}} -> {'radar.layout': x}."""
    flat = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def _ros_parameters(doc: dict) -> dict:
    """The parameters of a ROS 2 parameter file (all node sections merged, ``/**`` first)."""
    sections = [v["ros__parameters"] for k, v in doc.items()
                if isinstance(v, dict) and "ros__parameters" in v]
    if not sections:
        return doc
    wildcard = [doc[k]["ros__parameters"] for k in doc if k == "/**" and isinstance(doc[k], dict)
                and "ros__parameters" in doc[k]]
    merged = {}
    for section in wildcard + [s for s in sections if all(s is not w for w in wildcard)]:
        merged.update(flatten(section or {}))
    return merged


def validate(params: dict, source: str = "parameters") -> dict:
    """Check names, types and choices of flat ``params``; returns them with ints made floats where due."""
    out = {}
    for name, value in params.items():
        spec = PARAMETERS.get(name)
        if spec is None:
            close = difflib.get_close_matches(name, PARAMETERS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(f"{source}: unknown parameter {name!r}{hint}")
        want = type(spec.default)
        if want is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if want is list and isinstance(value, (list, tuple)):
            value = _number_list(value, len(spec.default), name, source)
        ok = isinstance(value, want) and not (want is not bool and isinstance(value, bool))
        if name == "bev.size" and isinstance(value, list) and len(value) == 2 and all(
                isinstance(v, int) for v in value):
            ok = True
        if not ok:
            raise ConfigError(f"{source}: parameter {name!r} = {value!r} is a {type(value).__name__}; "
                              f"expected a {want.__name__}")
        if spec.choices and value not in spec.choices:
            raise ConfigError(f"{source}: parameter {name!r} = {value!r}; expected one of {list(spec.choices)}")
        if spec.range is not None and not spec.range[0] <= value <= spec.range[1]:
            raise ConfigError(f"{source}: parameter {name!r} = {value!r}; expected {spec.range[0]} .. {spec.range[1]}")
        out[name] = value
    return out


def _number_list(value, length: int, name: str, source: str) -> list:
    if name in ("calibration.initial_guess", "calibration.fixed"):
        length = 0 if len(value) == 0 else 3
    if len(value) != length or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise ConfigError(f"{source}: parameter {name!r} = {list(value)!r}; expected {length} numbers")
    return [float(v) for v in value]


def file_params(path: str | Path) -> dict:
    """The validated flat parameters that the file ``path`` sets (no defaults added)."""
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read parameter file: {exc}") from exc
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}: a parameter file must be a mapping, got {type(doc).__name__}")
    return validate(flatten(_ros_parameters(doc)), str(path))


def load_params(path: str | Path | None = None, overrides: dict | None = None) -> dict:
    """Defaults, updated by the parameter file ``path`` and then by ``overrides`` (flat names)."""
    params = defaults()
    if path is not None:
        params.update(file_params(path))
    if overrides:
        params.update(validate(overrides, "overrides"))
    return params


def nested(params: dict) -> dict:
    """Flat dotted names to the nested mapping of a parameter file (inverse of :func:`flatten`)."""
    tree: dict = {}
    for name, value in params.items():
        node = tree
        *parents, leaf = name.split(".")
        for key in parents:
            node = node.setdefault(key, {})
        node[leaf] = value
    return tree


def write_param_file(path: str | Path, params: dict, comment: str = "") -> Path:
    """Write flat ``params`` (validated) as a ROS 2 parameter file (``/**: ros__parameters:``),
    atomically: a reader sees the old file or the whole new one."""
    path = Path(path)
    params = validate(dict(params), str(path))
    text = "".join(f"# {line}\n" for line in comment.splitlines()) + yaml.safe_dump(
        {"/**": {"ros__parameters": nested(params)}}, sort_keys=False, default_flow_style=None)
    write_text_atomic(path, text)
    return path


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename."""
    write_atomic(path, lambda f: f.write(text.encode()))


def write_atomic(path: str | Path, write) -> Path:
    """Call ``write(f)`` on a binary file that becomes ``path`` by a rename once it is whole (and
    synced): a reader, or a run resumed after a kill, sees the old file or all of the new one."""
    import tempfile

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for stale in path.parent.glob(f".{path.name}.*"):  # left by a writer killed mid-write
        try:
            stale.unlink()
        except OSError:
            pass
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
        dirfd = os.open(path.parent, os.O_RDONLY)  # the rename itself survives a power cut
        try:
            os.fsync(dirfd)
        finally:
            os.close(dirfd)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def share_dir() -> Path:
    """The installed ``share/radar_lidar_calib``, found without needing a sourced ROS environment.

    Looks, in order: in each prefix of ``AMENT_PREFIX_PATH`` (a sourced colcon or ROS install),
    beside the installed module (``<prefix>/lib/pythonX/site-packages/radar_lidar_calib`` ->
    ``<prefix>/share``: colcon, pip --prefix), in ``sys.prefix/share`` (a venv), and finally in
    the source checkout (editable installs).
    """
    here = Path(__file__).resolve().parent
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes += list(here.parents) + [Path(sys.prefix)]
    candidates = [p / "share" / PACKAGE for p in prefixes] + [here.parent]
    for c in candidates:
        if (c / "config").is_dir() and (c / "package.xml").is_file():
            return c
    raise ConfigError(f"cannot find share/{PACKAGE} with config/ (AMENT_PREFIX_PATH unset or stale, "
                      f"and not beside {here} or in {sys.prefix})")


def config_file(name: str) -> Path:
    """Path of an installed config file, e.g. ``config_file('oxford.yaml')``."""
    path = share_dir() / "config" / name
    if not path.is_file():
        raise ConfigError(f"no config file {name!r} in {path.parent}")
    return path
