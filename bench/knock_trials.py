"""Knock trials: simulated drives whose radar mount (or latency) changes mid-drive, calibrated as
``calibrate`` does; is the change detected, how late, and does the new segment find the new truth?

    .venv/bin/python bench/knock_trials.py [--kinds NAME ...] [--seeds 61 62 ...] [--knocks 16 22]
        [--after 16] [--drives SPEC ...] [--dump DIR] [--jobs 2] [--results trials.jsonl] [--out table.md] [--cut]

Each trial is ``sim:SCENE:SEED:KNOCK+AFTER:mulran:speed=V[:radar_latency=0.04]`` with the kind's
``mount_change=KNOCK,DX,DY,DYAW`` (the radar's mount on base_link, m and deg) or
``latency_change=KNOCK,STEP``: the images change, not just the registrations. Scenes alternate
between the street canyon and the open campus, speeds between 5, 10 and 15 m/s, every other seed
has a 40 ms radar latency. The delay is data time from the knock's stamp to the detection; an
alarm before the knock is a false alarm. ``--cut`` also calibrates the recording cut to [knock,
knock + AFTER] and compares the new segment with it (the issue's re-convergence check; use
``--after 60``). Results go to ``--results`` (JSON lines, one per trial; trials already there are
not run again).
"""
from __future__ import annotations

import argparse
import json
import math
from multiprocessing import Pool
from pathlib import Path
import sys

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

#: name -> (dx m, dy m, dyaw deg) of the radar's mount on base_link, or ("latency", step s)
KINDS = {"0.5 deg yaw": (0.0, 0.0, 0.5), "5 cm x": (0.05, 0.0, 0.0), "5 cm y": (0.0, 0.05, 0.0),
         "2 deg yaw": (0.0, 0.0, 2.0), "15 cm x": (0.15, 0.0, 0.0), "15 cm y": (0.0, 0.15, 0.0),
         "30 ms latency": ("latency", 0.03), "1.5 m, 10 deg": (1.5, 0.0, 10.0),
         "10 cm, -5 cm, 1.5 deg": (0.10, -0.05, 1.5)}
#: the issue's delays (s) a knock of each kind is to be found within
LIMITS = {"0.5 deg yaw": 5.0, "5 cm x": 15.0, "5 cm y": 15.0, "2 deg yaw": 2.0, "15 cm x": 2.0, "15 cm y": 2.0,
          "30 ms latency": 20.0, "1.5 m, 10 deg": 10.0, "10 cm, -5 cm, 1.5 deg": 10.0}
SCENES = ("street_canyon", "open_campus")
#: the unchanged drives (kind ``none``): every scene, and the rigs
NULL_SCENES = ("street_canyon", "open_campus", "parking_lot", "feature_poor_road")
NULL_RIGS = ("mulran", "forward", "sideways", "large_offset", "mulran")
SPEEDS = (5.0, 10.0, 15.0)


def spec_of(kind: str, seed: int, knock: float, after: float) -> str:
    change = KINDS[kind]
    scene, speed = SCENES[seed % 2], SPEEDS[seed % 3]
    spec = f"sim:{scene}:{seed}:{knock + after:g}:mulran:speed={speed:g}"
    if seed % 4 in (1, 2):
        spec += ":radar_latency=0.04"
    if change[0] == "latency":
        return spec + f":latency_change={knock:g},{change[1]:g}"
    return spec + f":mount_change={knock:g},{change[0]:g},{change[1]:g},{change[2]:g}"


def _samples(sim, t_max: float, start: float | None = None):
    """The simulation's samples in arrival order; from ``start`` (s after the drive's start) on."""
    from radar_lidar_calib.datasets.sources import simulation_samples

    for sensor, sample in simulation_samples(sim, pairable_only=t_max):
        if start is None or sample.stamp >= sim.start + start:
            yield sensor, sample


def stood(sim, t: float, span: float = 5.0, moving: float = 0.5) -> float:
    """s the vehicle stands (slower than ``moving`` m/s, ``change.moving``) in the ``span`` s from drive
    time ``t``: pairs standing still are not tested, so a knock at a stop is found when it moves on."""
    times = t + np.arange(0.0, span + 1e-9, 0.05)
    xy = sim.drive.pose(times)[:, :2, 3]
    speed = np.linalg.norm(np.diff(xy, axis=0), axis=1) / 0.05
    return float((speed < moving).sum() * 0.05)


def trial(job: tuple) -> dict:
    """One trial's outcome (module docstring)."""
    from radar_lidar_calib.bev import BevGrid
    from radar_lidar_calib.calibration_benchmark import run_configuration
    from radar_lidar_calib.config import defaults
    from radar_lidar_calib.datasets.simulator import SimConfig, Simulation
    from radar_lidar_calib.statistics import wrap
    from radar_lidar_calib.translate import make_translator

    kind, seed, knock, after, cut, dump = job
    if kind == "none":
        return null_drive(seed, after, dump=dump)
    if kind == "spec":
        return null_drive(seed, after, spec=knock, dump=dump)
    spec = spec_of(kind, seed, knock, after)
    sim = Simulation(SimConfig.from_spec(spec))
    params = {**defaults(), **sim.parameters()}
    t_max = float(params["pairing.t_max"])
    translator = make_translator("none", BevGrid.from_params(params))
    r, _ = run_configuration(list(_samples(sim, t_max)), params, translator, "mi")
    _dump(dump, spec, r)
    truth_change = sim.changes()[0]
    t_knock = truth_change["stamp"]
    after_changes = [c for c in r["changes"] if c["stamp"] >= t_knock]
    first = after_changes[0] if after_changes else None
    new = truth_change["T_lidar_radar"]
    truth = np.array([new["x"], new["y"], new["yaw"]])
    est = np.array([r["x"], r["y"], r["yaw"]], float)
    err = est - truth
    err[2] = float(wrap(err[2]))
    se = np.array([r["standard_error"][k] for k in ("x", "y", "yaw")], float)
    tau_err = r["time_offset"] - truth_change["time_offset"]
    out = {"kind": kind, "seed": seed, "knock": knock, "after": after, "spec": spec,
           "false_alarms": sum(c["stamp"] < t_knock for c in r["changes"]),
           "detected": first is not None, "delay": None if first is None else first["stamp"] - t_knock,
           "change_point_error": None if first is None else first["start"] - t_knock,
           "axis": None if first is None else first["axis"], "cause": None if first is None else first["cause"],
           "segments": len(r["segments"]), "converged": bool(r["converged"]), "stood": stood(sim, knock),
           # a pair is tested once the estimate is known (change.known): was the first segment tested by the knock?
           "tested_at_knock": bool(r["changes"]) or (r["change_watch"].get("tested_since") or math.inf) <= t_knock,
           "error": err.tolist(), "se": se.tolist(), "time_offset_error": tau_err,
           "time_offset_std": r["time_offset_std"],
           "honest": (not r["converged"]) or bool(np.all(np.abs(err[:2]) < 0.05) and np.all(np.abs(err) <= 3 * se))}
    if cut:
        cut_r, _ = run_configuration(list(_samples(sim, t_max, knock)), params, translator, "mi")
        d = est - np.array([cut_r["x"], cut_r["y"], cut_r["yaw"]], float)
        d[2] = float(wrap(d[2]))
        out["cut_difference"] = d.tolist()
        out["cut_converged"] = bool(cut_r["converged"])
    return out


def _dump(dump, spec: str, result: dict) -> None:
    """The result (its pairs too) as DIR/SPEC.json, for bench/change_detection.py to replay."""
    if dump:
        Path(dump).mkdir(parents=True, exist_ok=True)
        (Path(dump) / (spec.replace(":", "_").replace("=", "-").replace(",", "_") + ".json")).write_text(
            json.dumps(result, default=float))


def null_drive(seed: int, duration: float, spec: str | None = None, dump=None) -> dict:
    """An unchanged drive (the scene, speed and latency by ``seed``, or ``spec``): its alarms, largest
    statistics and the estimate's error (honest as bench/honesty.py has it)."""
    from radar_lidar_calib.bev import BevGrid
    from radar_lidar_calib.calibration_benchmark import run_configuration
    from radar_lidar_calib.config import defaults
    from radar_lidar_calib.datasets.simulator import SimConfig, Simulation
    from radar_lidar_calib.statistics import wrap
    from radar_lidar_calib.translate import make_translator

    key = 0.0 if spec is None else spec  # how --results tells the drive
    if spec is None:
        scene = NULL_SCENES[seed % len(NULL_SCENES)]
        spec = f"sim:{scene}:{seed}:{duration:g}:{NULL_RIGS[seed % len(NULL_RIGS)]}:speed={SPEEDS[seed % 3]:g}"
        if seed % 2:
            spec += ":radar_latency=0.04"
    sim = Simulation(SimConfig.from_spec(spec))
    params = {**defaults(), **sim.parameters()}
    r, _ = run_configuration(list(_samples(sim, float(params["pairing.t_max"]))), params,
                             make_translator("none", BevGrid.from_params(params)), "mi")
    _dump(dump, spec, r)
    first = r["pairs"][0]["stamp"] if r["pairs"] else 0.0
    truth = sim.ground_truth(rate=1.0)
    err = np.array([r["x"], r["y"], r["yaw"]], float) - [truth["T_lidar_radar"][k] for k in ("x", "y", "yaw")]
    err[2] = float(wrap(err[2]))
    se = np.array([r["standard_error"][k] for k in ("x", "y", "yaw")], float)
    honest = (not r["converged"]) or bool(np.all(np.abs(err[:2]) < 0.05) and np.all(np.abs(err) <= 3 * se)
                                          and abs(r["time_offset"] - truth["time_offset"]) <= 3 * r["time_offset_std"])
    return {"kind": "none", "seed": seed, "knock": key, "after": duration, "spec": spec,
            "error": err.tolist(), "se": se.tolist(), "honest": honest,
            "time_offset_error": r["time_offset"] - truth["time_offset"],
            "alarms": [(c["stamp"] - first, c["axis"]) for c in r["changes"]], "watch": r["change_watch"],
            "pairs": r["pairs_total"], "converged": bool(r["converged"]), "span": r["pairs"][-1]["stamp"] - first
            if r["pairs"] else 0.0}


def null_table(rows: list[dict]) -> str:
    lines = ["| drive | pairs | alarms (s after the first pair, axis) | undone | largest statistic / threshold "
             "x, y, yaw | rejected | error x, y (cm), yaw (deg) | converged | honest |", "|---" * 9 + "|"]
    for r in sorted(rows, key=lambda r: (r["seed"], r["spec"])):
        w, e = r["watch"], r["error"]
        lines.append(f"| `{r['spec']}` | {r['pairs']} | {', '.join(f'{t:.1f} {a}' for t, a in r['alarms']) or 'none'} "
                     f"| {len(w['undone'])} | {w['peak']['x']:.2f}, {w['peak']['y']:.2f}, {w['peak']['yaw']:.2f} "
                     f"| {w['peak_rejected']:.2f} | {100 * e[0]:+.1f}, {100 * e[1]:+.1f}, {math.degrees(e[2]):+.3f} "
                     f"| {'yes' if r['converged'] else 'no'} | {'yes' if r['honest'] else 'NO'} |")
    total = sum(r["span"] for r in rows)
    lines.append(f"\n{sum(len(r['alarms']) for r in rows)} alarms ({sum(len(r['watch']['undone']) for r in rows)} "
                 f"undone) in {total / 60:.1f} minutes of driving ({len(rows)} drives)")
    return "\n".join(lines)


def table(rows: list[dict]) -> str:
    nulls = [r for r in rows if r["kind"] == "none"]
    rows = [r for r in rows if r["kind"] != "none"]
    if nulls:
        return null_table(nulls) + ("\n\n" + table(rows) if rows else "")
    lines = ["| knock | trials | at a stop | tested at the knock | detected | delay median (s) | worst (s) "
             "| moving: delay median, worst (s) | within the limit: all, moving | false alarms before it | axes "
             "| new segment converged | honest | error median x, y (cm), yaw (deg) |", "|---" * 14 + "|"]
    for kind in KINDS:
        rs = [r for r in rows if r["kind"] == kind]
        if not rs:
            continue
        d = np.array([r["delay"] for r in rs if r["detected"]], float)
        # standing 1 s or more in the 5 s after the knock: found when the vehicle moves on
        stop = [r.get("stood", 0.0) >= 1.0 for r in rs]
        dm = np.array([r["delay"] for r, at in zip(rs, stop) if r["detected"] and not at], float)
        err = np.array([r["error"] for r in rs], float)
        med = np.median(np.abs(err), axis=0)
        lines.append(f"| {kind} | {len(rs)} | {sum(stop)} | {sum(r.get('tested_at_knock', True) for r in rs)} | {len(d)} "
                     f"| {np.median(d) if len(d) else math.nan:.1f} "
                     f"| {d.max() if len(d) else math.nan:.1f} "
                     f"| {np.median(dm) if len(dm) else math.nan:.1f}, {dm.max() if len(dm) else math.nan:.1f} "
                     f"| {(d <= LIMITS[kind]).sum()} of {len(rs)} ({LIMITS[kind]:g} s), "
                     f"{(dm <= LIMITS[kind]).sum()} of {len(rs) - sum(stop)} "
                     f"| {sum(r['false_alarms'] for r in rs)} "
                     f"| {', '.join(sorted({r['axis'] for r in rs if r['axis']}))} "
                     f"| {sum(r['converged'] for r in rs)} | {sum(r['honest'] for r in rs)} "
                     f"| {100 * med[0]:.1f}, {100 * med[1]:.1f}, {math.degrees(med[2]):.3f} |")
    cut = [r for r in rows if "cut_difference" in r]
    if cut:
        lines += ["", "| trial | new segment - cut recording: x, y (cm), yaw (deg) | both converged |", "|---|---|---|"]
        for r in cut:
            d = r["cut_difference"]
            lines.append(f"| `{r['spec']}` | {100 * d[0]:+.2f}, {100 * d[1]:+.2f}, {math.degrees(d[2]):+.3f} "
                         f"| {r['converged'] and r['cut_converged']} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kinds", nargs="+", default=list(KINDS), choices=[*KINDS, "none"], metavar="KIND",
                    help="the knocks (default: all); none: unchanged drives of --after s each (false alarms)")
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(61, 71)))
    ap.add_argument("--knocks", type=float, nargs="+", default=[16.0, 22.0], help="s after the start")
    ap.add_argument("--after", type=float, default=16.0, help="s of driving after the knock")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--cut", action="store_true")
    ap.add_argument("--dump", type=Path, help="write each trial's result (with its pairs) into this folder")
    ap.add_argument("--drives", nargs="+", default=[], metavar="SPEC",
                    help="unchanged drives of these specs too (as kind none: e.g. the honesty drives)")
    ap.add_argument("--results", type=Path, default=Path("knock_trials.jsonl"))
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    done = [json.loads(line) for line in args.results.read_text().splitlines()] if args.results.exists() else []
    have = {(r["kind"], r["seed"], r["knock"], r["after"]) for r in done}
    jobs = [(k, s, 0.0 if k == "none" else t, args.after, args.cut, args.dump) for k in args.kinds for s in args.seeds
            for t in (args.knocks if k != "none" else [0.0]) if (k, s, 0.0 if k == "none" else t, args.after) not in have]
    jobs += [("spec", 0, d, args.after, False, args.dump) for d in args.drives if ("none", 0, d, args.after) not in have]
    with Pool(args.jobs) as pool, args.results.open("a") as f:
        for r in pool.imap_unordered(trial, jobs):
            f.write(json.dumps(r) + "\n")
            f.flush()
            print(f"{r['kind']} seed {r['seed']} knock {r['knock']}: "
                  + (f"alarms {r['alarms']} peaks {r['watch']}" if r["kind"] == "none" else
                     f"detected {r['detected']} delay {r['delay']} axis {r['axis']} false alarms {r['false_alarms']}"),
                  flush=True)
            done.append(r)
    wanted = {(k, s, 0.0 if k == "none" else t, args.after) for k in args.kinds for s in args.seeds
              for t in args.knocks} | {("none", 0, d, args.after) for d in args.drives}
    text = table([r for r in done if (r["kind"], r["seed"], r["knock"], r["after"]) in wanted])
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
