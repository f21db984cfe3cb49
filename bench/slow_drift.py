"""A slow drift of the radar's mount at image level: does the running estimate follow it?

    .venv/bin/python bench/slow_drift.py [--spec SPEC] [--json F]

The drive's radar mount moves linearly (the simulator's ``mount_drift=T0,T1,DX,DY,DYAW``; default 1 deg
of yaw over 10 minutes, from 60 s into a 12-minute street drive). The samples are calibrated as
``calibrate`` does, streamed (a 12-minute drive does not fit in memory at once); after every pair the
running estimate (``~/estimate``: the current segment's robust estimate) is compared with the mount at
that pair's stamp. Reports the largest error once the first segment has converged, the changes the
watch raised (their stamps after the drift's start and sizes) and the drift rate they tell, and the
share of the drift during which the current segment had not converged (``change_pending``: no accepted
calibration is published then). A spec without ``mount_drift`` is an unchanged drive: its changes
are false alarms, and ``watch`` has the largest statistics.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SPEC = "sim:street_canyon:71:720:mulran:speed=10:mount_drift=60,660,0,0,1"


def run(spec: str) -> dict:
    """The drift's outcome (module docstring); ``rows``: per pair (s after the drift's start, error x m,
    y m, yaw deg of the running estimate, converged, changes so far)."""
    from radar_lidar_calib.bev import BevGrid
    from radar_lidar_calib.config import defaults
    from radar_lidar_calib.datasets.simulator import SimConfig, Simulation
    from radar_lidar_calib.datasets.sources import simulation_samples
    from radar_lidar_calib.pipeline import Calibrator
    from radar_lidar_calib.statistics import wrap
    from radar_lidar_calib.transforms import planar
    from radar_lidar_calib.translate import make_translator

    sim = Simulation(SimConfig.from_spec(spec))
    drifts = [c for c in sim.changes() if c["kind"] == "drift"]  # none: an unchanged drive (false alarms)
    drift = drifts[0] if drifts else {"stamp": sim.start, "end": sim.start + sim.config.duration}
    lateness = sim.radar_time_offset(0.0)
    params = {**defaults(), **sim.parameters()}
    cal = Calibrator(params, make_translator("none", BevGrid.from_params(params)), "mi")
    rows = []
    process = cal.process

    def watched(pair):
        m = process(pair)
        if cal.stats.used >= 3 and m.accepted:
            s = cal.stats.summary()
            truth = np.array(planar(sim.T_lidar_radar(pair.stamp - sim.start - lateness)))
            err = np.asarray(cal.stats.estimate, float) - truth
            rows.append((pair.stamp - drift["stamp"], float(err[0]), float(err[1]), math.degrees(float(wrap(err[2]))),
                         bool(s["converged"]), len(cal.changes)))
        return m

    cal.process = watched
    t0 = time.process_time()
    for sensor, sample in simulation_samples(sim, pairable_only=float(params["pairing.t_max"])):
        cal.add(sensor, sample)
    cal.flush()
    cpu = time.process_time() - t0
    r = cal.result()
    a = np.array(rows, float).reshape(-1, 6)
    first = int(np.argmax(a[:, 4] > 0)) if a[:, 4].any() else len(a)
    after = a[first:]
    span = drift["end"] - drift["stamp"]
    changes = [{"after_start": c["stamp"] - drift["stamp"], "axis": c["axis"], "cause": c["cause"],
                "step": c.get("step"), "rate_per_minute": c.get("rate_per_minute")} for c in r["changes"]]
    seg = [s for s in r["segments"] if s["start"] is not None and np.isfinite(s["yaw"])]
    told = None
    if len(seg) >= 2:  # the rate the segments tell: each is the mean mount over its span, at its middle
        mid = [(s["start"] + s["end"]) / 2 for s in (seg[0], seg[-1])]
        told = math.degrees(float(wrap(seg[-1]["yaw"] - seg[0]["yaw"]))) / max((mid[1] - mid[0]) / 60.0, 1e-9)
    during = after[(after[:, 0] >= 0) & (after[:, 0] <= span)]
    return {"spec": spec, "pairs": int(r["pairs_total"]), "cpu_s": cpu,
            "converged_at": float(a[first, 0]) if first < len(a) else None,
            "max_error_after_convergence": {"x_cm": 100 * float(np.abs(after[:, 1]).max()) if len(after) else None,
                                            "y_cm": 100 * float(np.abs(after[:, 2]).max()) if len(after) else None,
                                            "yaw_deg": float(np.abs(after[:, 3]).max()) if len(after) else None},
            "final_error": {"x_cm": 100 * float(a[-1, 1]), "y_cm": 100 * float(a[-1, 2]), "yaw_deg": float(a[-1, 3])},
            "changes": changes, "segments": len(r["segments"]),
            "drift_rate_deg_per_min": math.degrees(planar(sim.T_lidar_radar(sim.config.mount_drift[1]))[2]
                                                   - planar(sim.T_lidar_radar(sim.config.mount_drift[0]))[2]) / (span / 60)
            if drifts else 0.0, "watch": r["change_watch"],
            "rate_told_deg_per_min": told,
            "not_converged_share_of_drift": float(1.0 - during[:, 4].mean()) if len(during) else None,
            "converged_at_end": bool(r["converged"]), "rows": a.tolist()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spec", default=SPEC)
    ap.add_argument("--json", type=Path, help="write the outcome (with its per-pair rows) here")
    args = ap.parse_args(argv)
    out = run(args.spec)
    if args.json:
        args.json.write_text(json.dumps(out))
    print(json.dumps({k: v for k, v in out.items() if k != "rows"}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
