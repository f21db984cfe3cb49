"""Is ``converged`` ever wrong? Simulated drives with ground truth that vary radar latency, speed,
turning, the rig and the place (down to a country road of sparse poles), calibrated with the default
parameters; a table of the errors against the reported standard errors.

    .venv/bin/python bench/honesty.py [--drives SPEC ...] [--translator none|cyclegan] [--out table.md]
                                      [--dump DIR | --dumped DIR]

A row is honest when it is not converged, or when the truth lies within 5 cm and within 3
standard errors on each axis (and the time offset within 3 of its standard errors); the exit
code is the number of dishonest rows. The default drives are seeds never used for training.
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

from radar_lidar_calib.calibration_benchmark import drive_samples, run_configuration  # noqa: E402
from radar_lidar_calib.config import defaults  # noqa: E402
from radar_lidar_calib.datasets.simulator import SimConfig  # noqa: E402
from radar_lidar_calib.statistics import wrap  # noqa: E402

DRIVES = [
    "sim:street_canyon:21:30:mulran:radar_latency=-0.03",
    "sim:parking_lot:22:30:forward:radar_latency=0.04",
    "sim:open_campus:23:30:sideways:radar_latency=0.08",
    "sim:street_canyon:24:30:large_offset:radar_latency=-0.05",
    "sim:parking_lot:25:20:mulran:radar_latency=0.04:speed=3:stops=0",
    "sim:street_canyon:26:20:forward:radar_latency=0.02:speed=15:max_speed=15",
    "sim:street_canyon:5:15:mulran:radar_latency=0.04:speed=10:stops=0:start=40",
    "sim:open_campus:27:30:mulran:radar_latency=0.06:lidar_latency=0.02",
    "sim:parking_lot:28:30:large_offset",
    "sim:street_canyon:29:12:sideways:radar_latency=0.03",
    "sim:street_canyon:30:30:mulran:radar_latency=0.08:speed=12:accel=2.5",
    "sim:parking_lot:31:30:sideways:radar_latency=-0.02:speed=8",
    "sim:feature_poor_road:32:30:mulran:radar_latency=0.04",
    "sim:feature_poor_road:33:30:forward",
]
#: docs/validation.md's latency drives: 60 s of the MulRan rig at 5-12 m/s with turns and stops
LATENCY_DRIVES = [
    "sim:street_canyon:51:60:mulran:radar_latency=-0.03",
    "sim:street_canyon:54:60:mulran:radar_latency=0.04",
    "sim:open_campus:55:60:mulran:radar_latency=0.04",
    "sim:parking_lot:52:60:mulran:radar_latency=0.04",
    "sim:street_canyon:53:60:mulran:radar_latency=0.08",
    "sim:street_canyon:5:15:mulran:radar_latency=0.04:speed=10:stops=0:start=40",
]


def calibrated(spec: str, translator: str, dump: Path | None = None) -> tuple[dict, float]:
    """``spec``'s result (with ``truth`` and ``time_offset_truth``) and the seconds it took; written
    to ``dump`` if given."""
    from radar_lidar_calib.bev import BevGrid
    from radar_lidar_calib.translate import make_translator

    samples, params, truth = drive_samples(spec, defaults())
    config = SimConfig.from_spec(spec)
    t0 = time.perf_counter()
    r, _ = run_configuration(samples, params, make_translator(translator, BevGrid.from_params(params)), "mi")
    r = {**r, "truth": list(truth), "time_offset_truth": config.radar_time_offset - config.lidar_time_offset}
    if dump is not None:
        dump.mkdir(parents=True, exist_ok=True)
        (dump / dumped_name(spec)).write_text(json.dumps(r, default=float).replace("NaN", "null"))
    return r, time.perf_counter() - t0


def dumped_name(spec: str) -> str:
    """The file name of ``spec``'s result in a ``--dump`` folder."""
    return spec.replace(":", "_") + ".json"


def row(spec: str, r: dict) -> dict:
    """A table row's values of ``spec``'s result ``r`` (:func:`calibrated`)."""
    truth, tau_true = r["truth"], r["time_offset_truth"]
    se = np.array([r["standard_error"][k] for k in ("x", "y", "yaw")], float)
    err = np.array([r["x"] - truth[0], r["y"] - truth[1], float(wrap(r["yaw"] - truth[2]))])
    tau_std = r["time_offset_std"] if r["time_offset_std"] is not None else np.nan
    tau_err = r["time_offset"] - tau_true
    honest = (not r["converged"]) or bool(np.all(np.abs(err[:2]) < 0.05) and np.all(np.abs(err) <= 3 * se)
                                          and abs(tau_err) <= 3 * max(tau_std, 1e-9))
    return {"spec": spec, "pairs": f"{r['pairs_used']}/{r['pairs_total']}", "err": err, "se": se,
            "tau": r["time_offset"], "tau_true": tau_true, "tau_std": tau_std,
            "converged": r["converged"], "honest": honest}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drives", nargs="+", default=DRIVES)
    ap.add_argument("--translator", default="none")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--dump", type=Path, help="write each drive's result JSON (with the truth) here")
    ap.add_argument("--dumped", type=Path, help="the rows of results an earlier --dump wrote here, "
                    "without calibrating")
    args = ap.parse_args(argv)
    head = ("| drive | pairs | error x, y (cm) | error yaw (deg) | se x, y (cm) | se yaw (deg) | z x, y, yaw "
            "| time offset (ms) | truth (ms) | converged | honest |\n" + "|---" * 11 + "|")
    lines = [head]
    print(head, flush=True)
    bad = 0
    for spec in args.drives:
        if args.dumped:
            r = json.loads((args.dumped / dumped_name(spec)).read_text())
        else:
            r, _ = calibrated(spec, args.translator, args.dump)
        q = row(spec, r)
        e, se = q["err"], q["se"]
        z = e / np.where(se > 0, se, np.nan)
        line = (f"| `{spec}` | {q['pairs']} | {100 * e[0]:+.1f}, {100 * e[1]:+.1f} | {math.degrees(e[2]):+.3f} "
                f"| {100 * se[0]:.1f}, {100 * se[1]:.1f} | {math.degrees(se[2]):.3f} "
                f"| {z[0]:+.1f}, {z[1]:+.1f}, {z[2]:+.1f} | {1e3 * q['tau']:+.1f} +- {1e3 * q['tau_std']:.1f} "
                f"| {1e3 * q['tau_true']:+.0f} | {'yes' if q['converged'] else 'no'} | {'yes' if q['honest'] else 'NO'} |")
        bad += not q["honest"]
        lines.append(line)
        print(line, flush=True)
    if args.out:
        args.out.write_text("\n".join(lines) + "\n")
    return bad


if __name__ == "__main__":
    sys.exit(main())
