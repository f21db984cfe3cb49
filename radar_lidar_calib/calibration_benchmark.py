"""Table 4 on drives with ground truth: every translator x method (x deskew on/off) calibrated
by the same :class:`~.pipeline.Calibrator` the CLI and the nodes use.

A drive is a simulation spec ``sim:SCENE:SEED:DURATION[:RIG]`` (simulated in memory, once, and
replayed into every configuration) or a folder written by ``radar-lidar-calib simulate`` (its
``bag`` or MulRan files, ``params.yaml`` and ``ground_truth.yaml``). Each row: the drive and the
configuration; the pairs used of all; the mean and std over the accepted pairs of x, y (m) and
yaw (deg), as the paper's Table 4; the robust estimate's error against the ground truth; the
registration (translation included) milliseconds per pair; converged; the deskew modes of the
pairs (``table.csv`` only).
"""
from __future__ import annotations

import csv
from dataclasses import asdict, dataclass
import math
from pathlib import Path
import time

import numpy as np

from .bev import BevGrid
from .config import defaults, file_params
from .pipeline import Calibrator
from .statistics import wrap


@dataclass
class Row:
    drive: str
    translator: str
    method: str
    deskew: bool
    pairs_used: int
    pairs_total: int
    mean_x: float
    mean_y: float
    mean_yaw_deg: float
    std_x: float
    std_y: float
    std_yaw_deg: float
    err_x: float
    err_y: float
    err_yaw_deg: float
    ms_per_pair: float
    converged: bool
    deskew_modes: str = ""  # how the pairs were deskewed, e.g. "imu+odometry:14" ("none:14" with deskew off)


def drive_samples(drive: str, params: dict) -> tuple[list, dict, tuple]:
    """(samples in arrival order, parameters that read them, ground-truth (x, y, yaw))."""
    from .datasets.recording import read_ground_truth
    from .datasets.sources import recording_samples, simulation_samples

    if drive.startswith("sim:"):
        from .datasets.simulator import SimConfig, Simulation
        from .transforms import planar

        sim = Simulation(SimConfig.from_spec(drive))
        p = {**params, **sim.parameters()}
        samples = list(simulation_samples(sim, pairable_only=float(p["pairing.t_max"])))
        return samples, p, tuple(float(v) for v in planar(sim.rig.T_lidar_radar))
    folder = Path(drive)
    truth = read_ground_truth(folder / "ground_truth.yaml").planar
    p = {**params, **(file_params(folder / "params.yaml") if (folder / "params.yaml").is_file() else {})}
    source = folder / "bag" if (folder / "bag").exists() else folder
    return list(recording_samples(source, p)), p, truth


def run_configuration(samples, params: dict, translator, method: str) -> tuple[dict, float]:
    """The result JSON of one calibration of ``samples`` and its registration ms per pair."""
    cal = Calibrator(params, translator, method)
    timed = [0.0]
    process = cal.process

    def timed_process(pair):
        t0 = time.perf_counter()
        out = process(pair)
        timed[0] += time.perf_counter() - t0
        return out

    cal.process = timed_process
    for sensor, sample in samples:
        cal.add(sensor, sample)
    cal.flush()
    result = cal.result()
    n = max(result["pairs_total"], 1)
    return result, 1000.0 * timed[0] / n


def row_from_result(drive, translator, method, deskew, result, truth, ms) -> Row:
    deg = math.degrees
    pairs = [p for p in result["pairs"] if p["accepted"]]
    a = np.array([[p["x"], p["y"], p["yaw"]] for p in pairs], float).reshape(-1, 3)
    mean = result["mean"]
    std = result["std"]
    nan = float("nan")
    return Row(drive, translator, method, deskew, result["pairs_used"], result["pairs_total"],
               mean["x"], mean["y"], deg(mean["yaw"]) if len(a) else nan,
               std["x"], std["y"], deg(std["yaw"]) if len(a) > 1 else nan,
               result["x"] - truth[0], result["y"] - truth[1],
               deg(float(wrap(result["yaw"] - truth[2]))) if len(a) else nan, ms, bool(result["converged"]),
               ";".join(f"{k}:{v}" for k, v in sorted(result["deskew_modes"].items())))


def benchmark(drives, translators=("none", "cyclegan"), methods=("mi", "phase"), deskew=(True,),
              model=None, cnn_model=None, config: dict | None = None, progress: bool = True) -> list[Row]:
    """Every drive x translator x method x deskew: one :class:`Row` each."""
    from .translate import make_translator

    base = {**defaults(), **(config or {})}
    rows = []
    for drive in drives:
        samples, params, truth = drive_samples(drive, base)
        grid = BevGrid.from_params(params)
        for name in translators:
            translator = make_translator(name, grid, cnn_model if name == "cnn" else model)
            for method in methods:
                for on in deskew:
                    p = {**params, "deskew.enabled": bool(on)}
                    result, ms = run_configuration(samples, p, translator, method)
                    row = row_from_result(drive, name, method, bool(on), result, truth, ms)
                    rows.append(row)
                    if progress:
                        print(format_row(row), flush=True)
    return rows


def format_row(r: Row) -> str:
    return (f"| {r.drive} | {r.translator} | {r.method} | {'on' if r.deskew else 'off'} | {r.pairs_used}/{r.pairs_total} "
            f"| {r.mean_x:.3f} | {r.mean_y:.3f} | {r.mean_yaw_deg:.3f} | {100 * r.std_x:.1f} | {100 * r.std_y:.1f} "
            f"| {r.std_yaw_deg:.2f} | {100 * r.err_x:+.1f} | {100 * r.err_y:+.1f} | {r.err_yaw_deg:+.3f} "
            f"| {r.ms_per_pair:.0f} | {'yes' if r.converged else 'no'} |")


HEADER = ("| drive | translator | method | deskew | pairs used | mean x (m) | mean y (m) | mean yaw (deg) "
          "| std x (cm) | std y (cm) | std yaw (deg) | error x (cm) | error y (cm) | error yaw (deg) "
          "| ms / pair | converged |\n" + "|---" * 16 + "|")


def write_table(rows: list[Row], out_dir: Path) -> tuple[Path, Path]:
    """``table.md`` (Table 4 of docs/validation.md) and ``table.csv`` in ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    md = out_dir / "table.md"
    md.write_text(HEADER + "\n" + "\n".join(format_row(r) for r in rows) + "\n")
    path = out_dir / "table.csv"
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(asdict(rows[0]).keys()) if rows else ["drive"])
        w.writeheader()
        for r in rows:
            w.writerow(asdict(r))
    return md, path
