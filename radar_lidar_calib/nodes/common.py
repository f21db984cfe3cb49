"""What every node shares: parameters with descriptors, QoS, bad-input accounting, ``main``.

Parameters are :data:`~..config.PARAMETERS`, declared with their description, choices, range and
read-only flag (only ``dynamic`` ones may change at run time), read back and checked by
:func:`~..config.validate` -- the same names and rules as the CLI. ``--ros-args --params-file F``
and ``-p name:=value`` set them; topics are remapped with ``-r from:=to``.

Every node process spins one SingleThreadedExecutor: the callbacks only decode, deskew and
publish, and the calibration node registers in threads and a process of its own. A
MultiThreadedExecutor's own bookkeeping (a wait set rebuilt and a thread-pool hand-off per
callback, under the GIL) took 40-60 % of each node's CPU samples (py-spy, bench/realtime.py).
"""
from __future__ import annotations

import sys

from ..config import PARAMETERS, validate
from ..errors import BadInput as _BadInput
from ..errors import ConfigError


def check_parameter_files(node, argv=None) -> None:
    """The ``--params-file`` files of the command line, checked as the CLI checks them: rcl
    silently ignores a name no node declares, so a misspelt parameter (``bev.sise``) is one
    ConfigError here, with a did-you-mean. Only the sections for every node (``/**``) and for
    this node are read: other nodes' sections are theirs."""
    import yaml

    from ..config import flatten

    argv = sys.argv if argv is None else argv
    files = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--params-file"]
    for path in files:
        try:
            with open(path) as f:
                doc = yaml.safe_load(f) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ConfigError(f"{path}: cannot read parameter file: {exc}") from exc
        for key, section in (doc.items() if isinstance(doc, dict) else ()):
            if key in ("/**", node.get_name(), f"/{node.get_name()}", node.get_fully_qualified_name()) \
                    and isinstance(section, dict):
                names = {k: v for k, v in flatten(section.get("ros__parameters") or {}).items() if not _ros_own(k)}
                validate(names, f"{path} ({key})")
    for i, a in enumerate(argv[:-1]):  # -p name:=value: the name must be one of ours (or rclpy's own)
        if a in ("-p", "--param") and ":=" in argv[i + 1]:
            name = argv[i + 1].split(":=", 1)[0]
            if ":" in name:  # node:name:=value addresses another node
                continue
            if not _ros_own(name) and name not in PARAMETERS:
                validate({name: None}, f"-p {argv[i + 1]}")


def _ros_own(name: str) -> bool:
    """Parameters rclpy itself declares (or reads) on every node."""
    return name in ("use_sim_time", "start_type_description_service") or name.startswith("qos_overrides.")


def declare_parameters(node) -> dict:
    """Declare every package parameter on ``node``; returns the validated flat values."""
    check_parameter_files(node)
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    from rclpy.exceptions import ParameterUninitializedException
    from rclpy.parameter import Parameter

    values = {}
    for name, spec in PARAMETERS.items():
        text = spec.description + (f" (one of: {', '.join(map(str, spec.choices))})" if spec.choices else "")
        d = ParameterDescriptor(name=name, description=text, read_only=not spec.dynamic)
        if spec.range is not None and isinstance(spec.default, bool) is False:
            lo, hi = spec.range
            if isinstance(spec.default, int):
                d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
            elif isinstance(spec.default, float):
                d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
        if isinstance(spec.default, list):
            # a list parameter is typed (an empty default says nothing): floats, or any type for bev.size
            d.dynamic_typing = name == "bev.size"
            default = Parameter.Type.DOUBLE_ARRAY if not spec.default else [float(v) for v in spec.default]
        else:
            default = spec.default
            d.dynamic_typing = name == "bev.size"  # an int, or [rows, cols]
        try:
            node.declare_parameter(name, default, d)
            value = node.get_parameter(name).value
        except ParameterUninitializedException:
            value = list(spec.default)
        except Exception as exc:  # rclpy's type and range errors: one message naming the parameter
            raise ConfigError(f"node {node.get_name()}: parameter {name!r}: {exc}") from exc
        values[name] = list(value) if isinstance(value, (list, tuple)) or hasattr(value, "tolist") else value
    return validate(values, f"node {node.get_name()}")


def sensor_qos(params: dict, depth: int = 10):
    """The sensors' subscription QoS: sensor data (best effort, volatile) or reliable."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = params.get("node.sensor_qos", "sensor_data") == "reliable"
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, durability=DurabilityPolicy.VOLATILE,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT)


def trajectory_batch_topic(params: dict) -> str:
    """trajectory_node's poses in batches (``nav_msgs/Path``, one per 50 ms of IMU), which the BEV
    and calibration nodes read: ``node.trajectory_topic`` + ``/batch``. A message per pose at IMU rate
    cost each reader about 9 % of a core in the executor alone."""
    return str(params["node.trajectory_topic"]).rstrip("/") + "/batch"


def latched_qos():
    """Depth 1, reliable, transient local: a late subscriber still gets the last message."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


class BadInput(_BadInput):
    """:class:`~..errors.BadInput` saying its lines through a node's logger."""

    def __init__(self, logger):
        super().__init__(logger.error)


def steady_timer(node, period: float, callback):
    """A timer on the steady (wall) clock: it keeps running when /clock pauses under use_sim_time."""
    from rclpy.clock import Clock, ClockType

    return node.create_timer(period, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


def bad_input_warning(bad: "BadInput") -> str:
    """'' without bad input in the last RECENT_BAD_INPUT s, else the line a WARN status says: the
    kinds dropped, each with its topic, field and value."""
    from ..errors import RECENT_BAD_INPUT

    recent = bad.recent()
    return f"bad input dropped in the last {RECENT_BAD_INPUT:g} s: {'; '.join(recent)}" if recent else ""


def publish_node_diagnostics(node, publisher, values: dict, bad: "BadInput", inputs=None, no_ego_motion: str = "") -> None:
    """One DiagnosticStatus named after ``node`` with ``values``, its inputs' ages and its bad-input
    counts, at the level of :func:`~..health.level`: WARN while one of ``inputs`` (a
    :class:`~..health.Inputs`) is stale or bad input came in the last 10 s (:func:`bad_input_warning`),
    ERROR with ``no_ego_motion`` (why there is none), else OK."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    from ..health import level

    stale = inputs.stale() if inputs is not None else []
    values = {**values, **(inputs.values() if inputs is not None else {}),
              **{f"bad_input {k}": v for k, v in bad.snapshot().items()}}
    lvl, reasons = level(None, stale, bad_input_warning(bad), no_ego_motion=no_ego_motion)
    status = DiagnosticStatus(level=bytes([lvl]), name=node.get_name(), message="; ".join(reasons) or "ok",
                              values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
    arr = DiagnosticArray(status=[status])
    arr.header.stamp = node.get_clock().now().to_msg()
    publisher.publish(arr)


def fixed_mmap_threshold(size: int = 128 * 1024) -> bool:
    """glibc only: serve every allocation of ``size`` bytes or more (BEV images, clouds, scans) by
    its own mmap, returned to the system when freed. By default glibc raises that threshold to
    the largest block freed so far, after which such blocks come from the heap, where they can
    fragment it. For the processes that hold the estimate for hours (:func:`main_for`), with a
    trim every :data:`TRIM_PERIOD` s: their statistics' temporaries grow with the pairs, and in a
    heap that keeps them (:func:`held_working_set`) each pair's no longer fits the last one's
    holes (the calibration node grew 0.28 MB/min, without a plateau, in a 30-minute soak). True
    when set; elsewhere nothing happens."""
    return _glibc("mallopt", -3, int(size))  # -3: M_MMAP_THRESHOLD (malloc.h)


#: bytes: arrays under this come from the heap in :func:`held_working_set` (a 131 072-point cloud's are 0.5-3 MB)
HELD_MMAP_THRESHOLD = 32 << 20
#: bytes: the heap gives back its top only when more than this is free there (:func:`held_working_set`)
HELD_TRIM_THRESHOLD = 128 << 20


def held_working_set() -> bool:
    """glibc only: keep the memory of the per-scan work resident. Arrays under
    :data:`HELD_MMAP_THRESHOLD` come from the heap, and the heap gives back its top only when more
    than :data:`HELD_TRIM_THRESHOLD` of it is free. A process that makes the same arrays for every
    scan then reaches its high-water mark and stays there. Trimmed every 30 s instead, with glibc's
    own dynamic threshold, lidar_bev_node's resident memory swung between 200 and 300 MB under
    20 Hz clouds of 131 072 points, which hid any trend. The BEV nodes and trajectory_node start
    with it (:func:`main_for`) and are not trimmed (:func:`release_free_memory` would undo it).
    True when both were set; elsewhere nothing happens."""
    return (_glibc("mallopt", -3, HELD_MMAP_THRESHOLD)  # -3: M_MMAP_THRESHOLD (malloc.h)
            and _glibc("mallopt", -1, HELD_TRIM_THRESHOLD))  # -1: M_TRIM_THRESHOLD


def release_free_memory() -> bool:
    """glibc only: hand the heap's free pages back to the system (malloc_trim(0), every arena, the
    middle of the heap too), every :data:`TRIM_PERIOD` s in the processes that hold the estimate:
    a node that frees and reallocates messages from several executor threads, each with its own
    arena, keeps what they free resident until trimmed. True when something was released;
    elsewhere nothing happens."""
    return _glibc("malloc_trim", 0)


def _glibc(name: str, *args: int) -> bool:
    """glibc's malloc function ``name`` called with ``args``: whether it returned nonzero; False
    where the C library has no such function."""
    import ctypes

    try:
        return bool(getattr(ctypes.CDLL(None), name)(*args))
    except (OSError, AttributeError):
        return False


#: the environment variables by which a user configures Fast DDS; any of them set: :func:`fastdds_profile` does nothing
FASTDDS_USER_SETTINGS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE",
                         "RMW_FASTRTPS_USE_QOS_FROM_XML")


def fastdds_profile(environ=None, free_payloads: bool = True) -> str | None:
    """Before ``rclpy.init``: point Fast DDS at one of the package's profiles, in ``environ``
    (default ``os.environ``). Both give the shared-memory transport a 32 MB segment (Fast DDS's
    is 512 kB): a writer's radar scan (1.3 MB) or cloud (1.6 MB) does not fit the default, and a
    best-effort reader lost three of four of them (``fastdds_transport.xml``; the writer's side
    is what matters: the nodes and bag_player). ``free_payloads``: ``fastdds_profiles.xml``
    besides, rmw_fastrtps's defaults but DataReader histories that free each sample's payload
    once it is taken. rmw_fastrtps keeps every reader's payloads for reuse, as many as its
    history depth, each grown to the largest sample seen: a node starved for 3 s kept 10 MB
    more for the rest of its life (images at 24 Hz), and 30 queued 1 MB images 29 MB. The
    price: each payload's pages are new, about 3.7 ms of CPU per 4 MB message here (pro rata
    0.3 ms per 360 kB BEV), so the calibration node and the stack use it, the BEV nodes (20 Hz
    clouds) not. Nothing happens under another RMW or where the user configured Fast DDS (any
    of :data:`FASTDDS_USER_SETTINGS` set: set ``RMW_FASTRTPS_USE_QOS_FROM_XML=0`` to keep rmw's
    own defaults). Returns the profile file when it was set, else None."""
    import os
    from pathlib import Path

    environ = os.environ if environ is None else environ
    rmw = environ.get("RMW_IMPLEMENTATION") or "rmw_fastrtps_cpp"  # Jazzy's default
    if rmw not in ("rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp") or any(k in environ for k in FASTDDS_USER_SETTINGS):
        return None
    path = Path(__file__).with_name("fastdds_profiles.xml" if free_payloads else "fastdds_transport.xml")
    if not path.is_file():
        return None
    environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(path)
    if free_payloads:
        environ["RMW_FASTRTPS_USE_QOS_FROM_XML"] = "1"  # else rmw sets its own memory policy over the file's
    return str(path)


def single_threaded_opencv() -> None:
    """OpenCV on one thread in this process (it starts one per core), for the registration
    worker: its warps and DFTs of 300 x 300 gain nothing from a second, and on 2 cores shared by
    five processes a pool that waits spinning takes the CPU the others need (the chain went from
    3.4 to 4.1 registered pairs/s, bench/realtime.py). The node processes keep OpenCV's pool:
    there it works beside the GIL (calibration_stack fell from 4.1 to 1.4 pairs/s without it)."""
    import cv2

    cv2.setNumThreads(1)


#: s between :func:`release_free_memory` calls in the processes that hold the estimate
TRIM_PERIOD = 30.0


def main_for(node_class, argv=None, name: str | None = None, free_payloads: bool = False) -> int:
    """Init rclpy with ``argv`` (ROS args included), spin ``node_class``; 0 on a clean stop (a SIGINT
    or SIGTERM while the nodes are still being made included), 2 on a configuration error (one line
    on stderr). First :func:`fastdds_profile`: its transport
    for every node, and ``free_payloads`` (the processes that hold the estimate for hours), which
    also take :func:`fixed_mmap_threshold` and a trim every :data:`TRIM_PERIOD` s. The others do
    the per-scan work and hold it (:func:`held_working_set`: flat, with no page fault per scan;
    with every large array its own mmap that work cost twice the CPU)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    if free_payloads:
        fixed_mmap_threshold()
    else:
        held_working_set()
    fastdds_profile(free_payloads=free_payloads)  # before the participant is made
    rclpy.init(args=sys.argv if argv is None else argv)  # rclpy's own SIGINT / SIGTERM handlers shut it down
    nodes, executor = [], None
    try:
        for c in node_class if isinstance(node_class, (list, tuple)) else [node_class]:
            nodes.append(c())
        if free_payloads:
            steady_timer(nodes[0], TRIM_PERIOD, release_free_memory)  # the node keeps its timers
        executor = SingleThreadedExecutor()  # see the module docstring
        for n in nodes:
            executor.add_node(n)
        executor.spin()
    except ConfigError as exc:
        print(f"{name or 'radar_lidar_calib'}: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise
        # stopped while a node was being made: its publishers and timers fail on the context that
        # rclpy's signal handler shut down, and that is a clean stop, not a fault
    finally:
        for n in nodes:
            close = getattr(n, "close", None)
            if close is not None:
                close()
            n.destroy_node()
        if executor is not None:  # its guard conditions go before the context (else __del__ raises after it)
            executor.shutdown()
            del executor
        rclpy.try_shutdown()
    return 0
