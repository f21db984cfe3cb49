"""The change detector (radar_lidar_calib/change.py) on the per-pair registrations of calibrated drives,
replayed: its largest statistics where nothing changed (false alarms), and its delays when a step is
added to every pair after a knock time (detection). Run by hand, on results ``bench/honesty.py --dump``
(or ``bench/kernels.py --keep``) wrote:

    .venv/bin/python bench/change_detection.py DIR [--knocks 0.5 0.7] [--shortest 25] [--out table.md]

Each drive's pairs go through :class:`~radar_lidar_calib.statistics.RunningStatistics` in their
order (the bootstrap's undeskewed pairs left out, as the calibration leaves them), and after each the
detector sees the pair's residual against the estimate of the pairs before it. An injected step is
added to the registrations themselves: a mounting step moves x, y, yaw by its size; a time-offset
step moves each pair by its own motion (statistics.predict's model). It is a step of the
measurements, not of the images: the registration's own response to a moved radar (which pairs
then score low or leave the gate) is not in it.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from radar_lidar_calib.change import ChangeConfig, ChangeDetector  # noqa: E402
from radar_lidar_calib.config import defaults  # noqa: E402
from radar_lidar_calib.pipeline import statistics_config  # noqa: E402
from radar_lidar_calib.statistics import Measurement, RunningStatistics, wrap  # noqa: E402

#: (name, dx m, dy m, dyaw deg, dtau s): the steps of the issue's knock trials
STEPS = [("0.5 deg yaw", 0.0, 0.0, 0.5, 0.0), ("5 cm x", 0.05, 0.0, 0.0, 0.0), ("5 cm y", 0.0, 0.05, 0.0, 0.0),
         ("2 deg yaw", 0.0, 0.0, 2.0, 0.0), ("15 cm x", 0.15, 0.0, 0.0, 0.0), ("15 cm y", 0.0, 0.15, 0.0, 0.0),
         ("30 ms latency", 0.0, 0.0, 0.0, 0.03), ("1.5 m, 10 deg", 1.5, 0.0, 10.0, 0.0)]


def measurements(result: dict) -> list[Measurement]:
    """The registrations a result JSON holds, as the statistics took them (no bootstrap duplicates)."""
    out = []
    for p in result["pairs"]:
        if p.get("reason", "").startswith("bootstrap"):
            continue
        bias = p.get("range_bias_sensitivity", [0.0, 0.0, 0.0])
        out.append(Measurement(p["stamp"], p["x"], p["y"], p["yaw"], p["score"], False, "",
                               p.get("vx", np.nan), p.get("vy", np.nan), p.get("wz", np.nan),
                               p.get("time_offset", 0.0), *bias))
    return out


def stepped(ms: list[Measurement], t_knock: float, dx: float, dy: float, dyaw: float, dtau: float):
    """``ms`` with a step added to every pair from ``t_knock`` on (module docstring)."""
    out = []
    for m in ms:
        m = Measurement(m.stamp, m.x, m.y, m.yaw, m.score, False, "", m.vx, m.vy, m.wz, m.offset,
                        m.bias_x, m.bias_y, m.bias_yaw)
        if m.stamp >= t_knock:
            vx, vy, wz = (0.0 if not np.isfinite(v) else v for v in (m.vx, m.vy, m.wz))
            m.x += dx + dtau * (wz * m.y - vx)
            m.y += dy - dtau * (wz * m.x + vy)
            m.yaw = float(wrap(m.yaw + math.radians(dyaw) - dtau * wz))
        out.append(m)
    return out


def replay(ms: list[Measurement], config: ChangeConfig):
    """(the first alarm or None, the detector) after feeding ``ms`` through fresh statistics."""
    stats = RunningStatistics(statistics_config(defaults()))
    det = ChangeDetector(config)
    limits = config.known * np.asarray(stats.config.converge_se, float)
    for m in ms:
        fit = stats._fit
        m = stats.add(m)
        se = np.asarray(stats.summary()["standard_error"], float)  # as the calibration sets it
        det.ready = bool(np.all(np.isfinite(se)) and np.all(se <= limits))
        change = det.update(m.stamp, stats._row(m), fit, m.accepted)
        if change is not None:
            return change, det
    return None, det


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dumps", type=Path)
    ap.add_argument("--knocks", type=float, nargs="+", default=[0.5, 0.7],
                    help="knock times, as shares of each drive's span")
    ap.add_argument("--shortest", type=float, default=25.0, help="s: drives shorter than this get no knock "
                    "(the detector needs its start pairs and some before the knock)")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    config = ChangeConfig()
    lines = ["| drive | pairs | alarm without a change | largest GLR x, y, yaw / threshold (to the alarm) "
             "| rejected CUSUM | drift test x, y, yaw / threshold | largest statistic / threshold |",
             "|---|---|---|---|---|---|---|"]
    results = {f.name: json.loads(f.read_text()) for f in sorted(args.dumps.glob("*.json"))}
    alarms, worst = 0, (0.0, "")
    for name, r in results.items():
        ms = measurements(r)
        change, det = replay(ms, config)
        alarms += change is not None
        alarm = "no" if change is None else f"{change.axis} at {change.stamp - ms[0].stamp:.1f} s"
        ratio = max(float(det.peak.max()) / config.threshold, det.peak_rejected / config.rejected_threshold,
                    float(det.peak_drift.max()) / config.drift_threshold)
        worst = max(worst, (ratio, name[:-5]))
        lines.append(f"| `{name[:-5]}` | {len(ms)} | {alarm} | {', '.join(f'{v:.1f}' for v in det.peak)} "
                     f"/ {config.threshold:g} | {det.peak_rejected:.1f} / {config.rejected_threshold:g} "
                     f"| {', '.join(f'{v:.1f}' for v in det.peak_drift)} / {config.drift_threshold:g} | {ratio:.2f} |")
    lines += ["", f"False alarms: {alarms} of {len(results)} drives; the largest statistic / threshold without a "
              f"change: {worst[0]:.2f} (`{worst[1]}`)."]
    lines += ["", "| step | places | knocks | detected | within 2 / 5 / 15 / 20 s | delay median (s) | worst (s) "
              "| axes |",
              "|---|---|---|---|---|---|---|---|"]
    for step in STEPS:
        for places in (("street_canyon", "open_campus"), ("parking_lot",)):
            delays, axes, n = [], [], 0
            for name, r in results.items():
                ms = measurements(r)
                t0, t1 = ms[0].stamp, ms[-1].stamp
                if not any(f"sim_{p}_" in name for p in places) or t1 - t0 < args.shortest:
                    continue
                for share in args.knocks:
                    t_knock = t0 + share * (t1 - t0)
                    n += 1
                    change, _ = replay(stepped(ms, t_knock, *step[1:]), config)
                    if change is not None and change.stamp >= t_knock:
                        delays.append(change.stamp - t_knock)
                        axes.append(change.axis)
            d = np.array(delays)
            within = " / ".join(str(int((d <= lim).sum())) for lim in (2, 5, 15, 20))
            lines.append(f"| {step[0]} | {', '.join(places)} | {n} | {len(d)} | {within} "
                         f"| {np.median(d) if len(d) else float('nan'):.1f} | {d.max() if len(d) else float('nan'):.1f} "
                         f"| {', '.join(sorted(set(axes)))} |")
    print("\n".join(lines))
    if args.out:
        args.out.write_text("\n".join(lines) + "\n")
    return alarms


if __name__ == "__main__":
    sys.exit(main())
