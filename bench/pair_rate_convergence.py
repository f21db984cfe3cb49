"""What the calibrating pair rate costs in convergence, without the nodes' timing: each recording
is calibrated in one process with the nodes' pair selection (:meth:`Calibrator.wants`, the front
end's ``select`` hook), once per ``pairing.calibrating_period``. Run by hand:

    .venv/bin/python bench/pair_rate_convergence.py REC [REC ...] [--periods 0 0.5 1.0] [-p NAME:=VALUE ...]

REC: a folder made by ``radar-lidar-calib simulate`` (bag/, params.yaml, ground_truth.yaml). For
each period: the pairs registered and skipped, the data time (s after the first pair's radar
stamp) of the first estimate and of convergence, the final estimate's error against the truth and
its standard errors, and the CPU the process took (registration included, one core).
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path
import sys
import time

import numpy as np


def run(rec: Path, params: dict) -> dict:
    from radar_lidar_calib.bev import BevGrid
    from radar_lidar_calib.datasets.recording import read_ground_truth
    from radar_lidar_calib.datasets.sources import recording_samples
    from radar_lidar_calib.pipeline import Calibrator
    from radar_lidar_calib.translate import make_translator

    cal = Calibrator(params, make_translator(params["calibration.translator"], BevGrid.from_params(params),
                                             params["calibration.model"] or None), params["calibration.method"])
    first, stamps = [None], {"estimate": None, "converged": None}

    def select(pair):
        first[0] = pair.radar_stamp if first[0] is None else first[0]
        return cal.wants(pair)

    cal.frontend.select = select
    cpu0, seen = time.process_time(), 0
    for sensor, sample in recording_samples(rec / "bag", params):
        cal.add(sensor, sample)
        n = len(cal.stats.measurements)
        if n == seen:
            continue
        seen, s = n, cal.stats.summary()
        t = cal.stats.measurements[-1].stamp - first[0]
        if stamps["estimate"] is None and s.get("estimate") is not None and np.all(np.isfinite(s["estimate"])):
            stamps["estimate"] = t
        if stamps["converged"] is None and s["converged"]:
            stamps["converged"] = t
    cal.flush()
    s = cal.stats.summary()
    truth = read_ground_truth(rec / "ground_truth.yaml").planar
    e = np.array(s["estimate"][:3], float) - truth
    e[2] = math.remainder(e[2], 2 * math.pi)
    r = cal.result()
    return {"registered": r["pairs_total"], "skipped": sum(r["pairs_skipped"].values()), **stamps,
            "error": e, "se": np.array(s["standard_error"][:3], float), "converged_at_end": s["converged"],
            "cpu_s": time.process_time() - cpu0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("recordings", nargs="+", type=Path)
    ap.add_argument("--periods", nargs="+", type=float, default=[0.0, 0.5, 1.0])
    ap.add_argument("-p", dest="params", action="append", default=[], metavar="NAME:=VALUE")
    args = ap.parse_args()
    import yaml

    from radar_lidar_calib.config import defaults, file_params

    extra = {a.split(":=", 1)[0]: yaml.safe_load(a.split(":=", 1)[1]) for a in args.params}

    print("| recording | calibrating period (s) | registered | skipped | first estimate (s) | converged (s) | "
          "converged at the end | error x, y (cm), yaw (deg) | standard error x, y (cm), yaw (deg) | CPU s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for rec in args.recordings:
        base = {**defaults(), **file_params(rec / "params.yaml"), **extra}
        for period in args.periods:
            r = run(rec, {**base, "pairing.calibrating_period": period})
            fmt = lambda v: f"{100 * v[0]:.1f}, {100 * v[1]:.1f}, {math.degrees(v[2]):.3f}"  # noqa: E731
            show = lambda t: "-" if t is None else f"{t:.1f}"  # noqa: E731
            print(f"| {rec.name} | {period:g} | {r['registered']} | {r['skipped']} | {show(r['estimate'])} | "
                  f"{show(r['converged'])} | {r['converged_at_end']} | {fmt(r['error'])} | {fmt(r['se'])} | {r['cpu_s']:.0f} |",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
