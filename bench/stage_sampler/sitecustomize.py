"""bench/cpu_budget.py's stage sampler, in every Python process started with this folder on
PYTHONPATH and ``RLC_STAGE_SAMPLES=DIR`` (the nodes and, spawned from them, their workers; nothing
of the package changes). A thread samples every other thread's Python stack each 20 ms and, each
second, appends to ``DIR/PID.txt`` one line per (thread, stage): ``t cpu_s stage``, where ``t`` is
CLOCK_MONOTONIC (the same in every process), ``cpu_s`` that thread's CPU in the second (from
/proc/self/task) split over the stages of its busy samples (:func:`stage_of` in cpu_budget.py's
terms). Threads with no Python frame (Fast DDS's, BLAS pools) go to ``native threads``."""
import os
import sys
import threading
import time

OUT = os.environ.get("RLC_STAGE_SAMPLES")
#: leaf frames of a thread waiting, not working
IDLE = {"wait", "sleep", "_wait_for_ready_callbacks", "select", "poll", "get", "recv_bytes", "_recv", "accept",
        "join", "acquire", "result", "_recv_bytes", "read", "_worker", "_sleep", "__enter__"}
STAGES = (
    ("start-up (imports)", ("<frozen",)),
    ("registration", ("register.py",)),
    ("translation", ("translate.py", "gan/networks.py", "torch/")),
    ("statistics", ("statistics.py", "change.py", "segments.py", "publication.py", "range_bias.py", "pipeline.py")),
    ("worker IPC", ("connection.py", "queues.py")),
    ("deskew", ("deskew.py",)),
    ("BEV", ("bev.py", "polar_to_bev", "lidar_bev", "radar_bev")),
    ("trajectory", ("trajectory.py", "imu.py", "odometry.py", "lidar_odometry.py")),
    ("pairing", ("pairing.py", "frontend.py")),
    ("decode", ("messages.py", "_decode", "scan_from_pointcloud2", "radar.py", "lidar.py")),
    ("DDS transport (Python)", ("rclpy/",)),
)


def stage_of(frames) -> str:
    """The first stage of :data:`STAGES` a frame (leaf first) matches; 'other' if none."""
    for name, path in frames:
        for stage, marks in STAGES:
            if any(m in path or m == name for m in marks):
                return stage
    return "other"


def _thread_cpu(tid: int) -> float:
    try:
        with open(f"/proc/self/task/{tid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def _run():
    me = threading.get_ident()
    samples: dict = {}  # native id -> {stage: count}
    cpu_before: dict = {}
    last = time.monotonic()
    while True:
        time.sleep(0.02)
        natives = {t.ident: t.native_id for t in threading.enumerate()}
        for ident, frame in sys._current_frames().items():
            if ident == me or ident not in natives:
                continue
            frames = []
            while frame is not None:
                frames.append((frame.f_code.co_name, frame.f_code.co_filename))
                frame = frame.f_back
            stage = "idle" if frames and frames[0][0] in IDLE else stage_of(frames)
            if stage == "other" and os.environ.get("RLC_STAGE_OTHERS"):  # what "other" is, by hand
                stage = "other " + "<".join(f"{n}@{os.path.basename(f)}" for n, f in frames[:4])
            by = samples.setdefault(natives[ident], {})
            by[stage] = by.get(stage, 0) + 1
        now = time.monotonic()
        if now - last < 1.0:
            continue
        lines, python = [], set(samples)
        try:
            tids = [int(t) for t in os.listdir("/proc/self/task")]
        except OSError:
            tids = []
        native_cpu = 0.0
        for tid in tids:
            cpu = _thread_cpu(tid)
            used, cpu_before[tid] = cpu - cpu_before.get(tid, 0.0), cpu  # the first: all since the start
            if tid == threading.get_native_id():
                lines.append(f"{now:.3f} {used:.5f} sampler (the bench's own)\n")
                continue
            if tid not in python:
                native_cpu += used
                continue
            busy = {s: n for s, n in samples[tid].items() if s != "idle"}
            total = sum(busy.values())
            for stage, n in (busy.items() if total else [("other", 1)]):
                lines.append(f"{now:.3f} {used * n / max(total, 1):.5f} {stage}\n")
        lines.append(f"{now:.3f} {native_cpu:.5f} native threads\n")
        with open(os.path.join(OUT, f"{os.getpid()}.txt"), "a") as f:
            f.writelines(lines)
        samples.clear()
        last = now


if OUT:
    threading.Thread(target=_run, name="stage_sampler", daemon=True).start()
