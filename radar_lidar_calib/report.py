"""A calibration's result for people and files: the lines ``calibrate`` prints (the estimate, its
standard errors and time offset, advice, the error against a ground truth), the result JSON, and
the ground truth found beside a simulated recording."""
from __future__ import annotations

import json
import math
from pathlib import Path

from .statistics import wrap


def _cm(v) -> str:
    return "nan" if v is None or v != v else f"{100 * v:.1f} cm"


def result_lines(result: dict, truth=None) -> list[str]:
    """What ``calibrate`` prints of ``result`` (and of its error against ``truth`` = (x, y, yaw))."""
    deg = math.degrees(result["yaw"]) if result["yaw"] == result["yaw"] else float("nan")
    se = result["standard_error"]
    lines = [f"T_lidar_radar: x = {result['x']:.4f} m, y = {result['y']:.4f} m, yaw = {deg:.4f} deg "
             f"({result['pairs_used']} of {result['pairs_total']} pairs, converged: {result['converged']})",
             f"standard error: x {_cm(se['x'])}, y {_cm(se['y'])}, yaw {math.degrees(se['yaw'] or math.nan):.3f} deg; "
             f"time offset {1e3 * result['time_offset']:+.1f} ms +- {1e3 * result['time_offset_std']:.1f}"
             + ("" if result["time_offset_estimated"] else " (held)")]
    for seg in result.get("segments", [])[:-1]:  # the closed ones
        yaw = math.degrees(seg["yaw"]) if seg["yaw"] is not None and seg["yaw"] == seg["yaw"] else float("nan")
        lines.append(f"earlier segment {seg['start']:.2f}-{seg['end']:.2f} s: x = {_num(seg['x']):.4f} m, "
                     f"y = {_num(seg['y']):.4f} m, yaw = {yaw:.4f} deg ({seg['pairs_used']} pairs, "
                     f"converged: {seg['converged']}; ended: {seg['ended_by']})")
    if result["advice"]:
        lines.append(f"note: {result['advice']}")
    if truth is not None:
        lines.append(f"ground truth:  x = {truth[0]:.4f} m, y = {truth[1]:.4f} m, yaw = {math.degrees(truth[2]):.4f} deg; "
                     f"error {result['x'] - truth[0]:+.4f} m, {result['y'] - truth[1]:+.4f} m, "
                     f"{math.degrees(float(wrap(result['yaw'] - truth[2]))):+.4f} deg")
    return lines


def _num(v) -> float:
    return float("nan") if v is None else float(v)


def write_result(result: dict, path: str | Path) -> Path:
    """The result JSON (a contract), NaN written as null, atomically."""
    from .config import write_text_atomic

    clean = json.loads(json.dumps(result, default=float).replace("NaN", "null"))
    write_text_atomic(path, json.dumps(clean, indent=1) + "\n")
    return Path(path)


def ground_truth_beside(recording: str | Path, given: str | Path | None = None, stamp: float | None = None):
    """(x, y, yaw) of T_lidar_radar from ``given``, or from a ``ground_truth.yaml`` in or beside
    ``recording`` (a simulated one), at ``stamp`` (absolute s: after the mounting changes it lists up
    to then; None: at the start); None when there is none."""
    from .datasets.recording import read_ground_truth

    if given:
        return read_ground_truth(given).planar_at(stamp)
    inp = Path(recording)
    for cand in (inp / "ground_truth.yaml", inp.parent / "ground_truth.yaml"):
        if cand.is_file():
            return read_ground_truth(cand).planar_at(stamp)
    return None
