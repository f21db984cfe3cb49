"""CPU of the four node processes at rate 1, per node and per stage, in two windows: from the first
pair's data to the first converged /diagnostics (the registration workers' start-up included), and
60 s starting 10 s after it (the converged node only watching). Run by hand:

    .venv/bin/python bench/cpu_budget.py [--scene street_canyon] [--seed 11] [--duration 100]
                                         [--out DIR] [--stages] [-p NAME:=VALUE ...]

The drive is bench/realtime.py's (``simulate``'s defaults, a 4 Hz radar, a 10 Hz 64 x 1024 LiDAR),
longer so that the second window fits. Each node is its process tree, live children included (the
calibration node's registration workers), from /proc every 0.25 s. ``--stages``: every process of
the nodes runs bench/stage_sampler/sitecustomize.py, which splits each thread's CPU by the stage its
Python stack is in (samples every 20 ms; threads with no Python frame, Fast DDS's, are "native
threads"); the sampler's own CPU is counted apart and taken out of the totals.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import threading
import time

sys.path.insert(0, str(Path(__file__).resolve().parent))
from memory_common import children, cpu_seconds, stop_processes  # noqa: E402, I100 (bench/)
from realtime import bag_counts, BIN, CALIBRATION, CHAIN, drive_recording, Listener  # noqa: E402, I100


class ConvergedListener(Listener):
    """bench/realtime.py's listener, and the monotonic time of the first converged /diagnostics."""

    def __init__(self):
        super().__init__()
        self.converged_at = None

    def on_diag(self, msg):
        super().on_diag(msg)
        if self.converged_at is None and self.status.get(CALIBRATION, {}).get("converged") == "True":
            self.converged_at = time.monotonic()

    def reset(self):
        super().reset()
        self.converged_at = None


def tree_cpu(pid: int) -> float:
    """CPU seconds of ``pid`` and its live children."""
    return sum(v for v in (cpu_seconds(p) for p in [pid, *children(pid)]) if v == v)


def stage_cpu(folder: Path, a: float, b: float) -> dict[str, float]:
    """CPU seconds per stage in the sampler's files of ``folder`` (every process of one node), of the
    seconds ending in (a, b]."""
    out: dict[str, float] = {}
    for path in folder.glob("*.txt"):
        for line in path.read_text().splitlines():
            t, cpu, stage = line.split(" ", 2)
            if a < float(t) <= b:
                out[stage] = out.get(stage, 0.0) + float(cpu)
    return out


def run(rec: Path, extra: list[str], listener: ConvergedListener, out: Path, stages: bool) -> dict:
    ros_args = ["--ros-args", "--params-file", str(rec / "params.yaml"), *extra]
    logs = {n: open(out / f"{n}.log", "w") for n in CHAIN}
    env = {n: dict(os.environ) for n in CHAIN}
    if stages:
        sampler = str(Path(__file__).resolve().parent / "stage_sampler")
        for n in CHAIN:
            (out / "stages" / n).mkdir(parents=True, exist_ok=True)
            env[n].update(RLC_STAGE_SAMPLES=str(out / "stages" / n),
                          PYTHONPATH=os.pathsep.join(filter(None, [sampler, os.environ.get("PYTHONPATH")])))
    procs = {n: subprocess.Popen([str(BIN / n), *ros_args], stdout=logs[n], stderr=subprocess.STDOUT,
                                 start_new_session=True, env=env[n]) for n in CHAIN}
    counts, duration, first_pair = bag_counts(rec / "bag")
    samples: list[tuple[float, dict]] = []
    stop = threading.Event()
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not set(CHAIN[:3]) | {CALIBRATION} <= set(listener.status):
            time.sleep(0.2)
        time.sleep(1.0)
        pids = {n: p.pid for n, p in procs.items()}
        listener.reset()

        def sample():
            while not stop.is_set():
                samples.append((time.monotonic(), {n: tree_cpu(pid) for n, pid in pids.items()}))
                stop.wait(0.25)

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        t0 = time.monotonic()
        played = subprocess.run([str(BIN / "bag_player"), str(rec / "bag"), "--wait-for-subscribers", "10", "--quiet"],
                                capture_output=True, text=True, timeout=duration + 120)
        t_end = time.monotonic()
        if played.returncode:
            raise RuntimeError(f"bag_player: {played.stderr.strip()}")
        time.sleep(1.5)  # the samplers' last second
        stop.set()
        sampler.join(timeout=5)
        status = {k: dict(v) for k, v in listener.status.items()}
    finally:
        stop.set()
        stop_processes(procs.values())
        for f in logs.values():
            f.close()
    start_play = t0 + max(0.0, (t_end - t0) - duration)
    t_pair, t_conv = start_play + first_pair, listener.converged_at
    windows = {"A": (t_pair, t_conv if t_conv is not None else t_end)}
    if t_conv is not None and t_conv + 10 < t_end:
        windows["B"] = (t_conv + 10, min(t_conv + 70, t_end))

    def at(t):  # the sample nearest to t
        return min(samples, key=lambda s: abs(s[0] - t))

    result = {"bag_s": duration, "first_pair_s": first_pair,
              "converged_after_first_pair_s": (t_conv - t_pair) if t_conv is not None else None,
              "first_estimate_after_first_pair_s": (listener.first_estimate - t_pair) if listener.first_estimate else None,
              "pairs_processed": int(status.get(CALIBRATION, {}).get("pairs_processed", 0)),
              "radar_scans": counts.get("/radar/polar", 0), "estimate": listener.estimate, "windows": {}}
    for name, (a, b) in windows.items():
        (ta, ca), (tb, cb) = at(a), at(b)
        span = max(tb - ta, 1e-9)
        per_stage = {n: {k: v / span for k, v in stage_cpu(out / "stages" / n, ta, tb).items()} for n in CHAIN} \
            if stages else {}
        own = {n: per_stage.get(n, {}).pop("sampler (the bench's own)", 0.0) for n in CHAIN}
        result["windows"][name] = {"from_s": round(ta - start_play, 2), "to_s": round(tb - start_play, 2),
                                   "cores": {n: (cb[n] - ca[n]) / span - own[n] for n in CHAIN}, "stages": per_stage}
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=100.0)
    ap.add_argument("--scene", default="street_canyon")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--out", type=Path, default=None, help="keep the recording, the logs and the stage samples here")
    ap.add_argument("--stages", action="store_true", help="the CPU of each window split by stage (stage_sampler/)")
    ap.add_argument("-p", dest="params", action="append", default=[], metavar="NAME:=VALUE")
    args = ap.parse_args()
    out, rec = drive_recording(args, "cpu_budget_")
    import rclpy

    listener = ConvergedListener()
    try:
        r = run(rec, [a for p in args.params for a in ("-p", p)], listener, out, args.stages)
    finally:
        listener.close()
        rclpy.try_shutdown()
    print(f"\n{args.scene} seed {args.seed}, {args.duration:.0f} s at rate 1; {os.cpu_count()} cores; parameters: "
          f"defaults{' ' + ' '.join(args.params) if args.params else ''}")
    print(f"first estimate {r['first_estimate_after_first_pair_s']} s and convergence "
          f"{r['converged_after_first_pair_s']} s after the first pair's data; {r['pairs_processed']} pairs registered "
          f"of {r['radar_scans']} radar scans\n")
    print("| window | s of the drive | " + " | ".join(CHAIN) + " | all four |\n|---|---|" + "---|" * (len(CHAIN) + 1))
    for name, w in r["windows"].items():
        cores = w["cores"]
        print(f"| {name} | {w['from_s']:.0f}-{w['to_s']:.0f} | " + " | ".join(f"{cores[n]:.2f}" for n in CHAIN) +
              f" | {sum(cores.values()):.2f} |")
    if args.stages:
        names = sorted({k for w in r["windows"].values() for st in w["stages"].values() for k in st})
        print("\nper stage, cores (the sampler's own CPU taken out)\n")
        print("| window | node | " + " | ".join(names) + " |\n|---|---|" + "---|" * len(names))
        for name, w in r["windows"].items():
            for n in CHAIN:
                print(f"| {name} | {n} | " + " | ".join(f"{w['stages'][n].get(k, 0.0):.3f}" for k in names) + " |")
    (out / "cpu_budget.json").write_text(json.dumps(r, indent=1, default=str))
    print(f"\nresults: {out / 'cpu_budget.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
