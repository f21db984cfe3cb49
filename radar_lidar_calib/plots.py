"""Figures of a calibration result (the ``calibrate --plots DIR`` output).

- :func:`pairs_figure`: every pair's x, y, yaw around the mean (the paper's Fig. 7), accepted
  and rejected pairs apart, +- 1 std band, the ground truth when known;
- :func:`overlay_figure`: the LiDAR BEV in pink and the (translated) radar BEV in green, redrawn
  in the LiDAR frame with the estimate (Fig. 8);
- :func:`convergence_figure`: the robust estimate after each accepted pair with its standard
  error, against time.

All take the result JSON (:meth:`~.pipeline.Calibrator.result`) or numpy images; yaw is drawn in
degrees, x and y in metres, in the frames of T_lidar_radar.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .bev import BevGrid, to_uint8
from .register import warp
from .statistics import circular_median, wrap


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _columns(result: dict):
    pairs = result.get("pairs", [])
    stamp = np.array([p["stamp"] for p in pairs], float)
    vals = np.array([[p["x"], p["y"], p["yaw"]] for p in pairs], float).reshape(-1, 3)
    ok = np.array([bool(p["accepted"]) for p in pairs], bool)
    return stamp, vals, ok


def pairs_figure(result: dict, target: Path, truth=None) -> Path:
    """Fig. 7: per-pair (x, y, yaw) against the pair's index, the mean and +- 1 std of the accepted
    (of the last segment), each change before the first pair after it."""
    plt = _pyplot()
    stamp, vals, ok = _columns(result)
    mean = [result["mean"][k] for k in ("x", "y", "yaw")] if "mean" in result else [result[k] for k in ("x", "y", "yaw")]
    std = [result["std"][k] for k in ("x", "y", "yaw")]
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    idx = np.arange(len(vals))
    for i, (ax, name, unit) in enumerate(zip(axes, ("x", "y", "yaw"), ("m", "m", "deg"))):
        scale = np.degrees(1.0) if name == "yaw" else 1.0
        v = vals[:, i]
        if name == "yaw" and mean[i] is not None:  # around the mean on the circle
            v = mean[i] + wrap(v - mean[i])
        ax.plot(idx[ok], v[ok] * scale, "o", ms=3, color="tab:blue", label="accepted")
        ax.plot(idx[~ok], v[~ok] * scale, "x", ms=4, color="tab:gray", label="rejected / bootstrap")
        if mean[i] is not None and np.isfinite(mean[i]):
            m, s = mean[i] * scale, (std[i] or 0.0) * scale
            ax.axhline(m, color="tab:red", lw=1, label=f"mean {m:.3f} {unit}")
            ax.axhspan(m - s, m + s, color="tab:red", alpha=0.15, label=f"+- std {s:.3f} {unit}")
            if ok.any():  # the accepted spread decides the axis, not a few wild pairs
                lo, hi = np.percentile(v[ok] * scale, [1, 99])
                pad = max(hi - lo, 2 * s, 1e-3)
                ax.set_ylim(min(lo, m - s) - 0.3 * pad, max(hi, m + s) + 0.3 * pad)
        if truth is not None:
            ax.axhline(truth[i] * scale, color="k", ls="--", lw=1, label="ground truth (last segment)")
        for j, change in enumerate(result.get("changes", [])):  # the first pair of each new segment
            ax.axvline(float(np.searchsorted(stamp, change["start"])) - 0.5, color="tab:purple", lw=1.2,
                       label=f"change ({change['cause']}, {change['axis']})" if j == 0 else None)
        ax.set_ylabel(f"{name} ({unit})")
        ax.legend(fontsize=7, loc="upper right", ncol=3)
    axes[-1].set_xlabel("pair")
    axes[0].set_title(f"T_{result.get('parent_frame', 'lidar')}_{result.get('child_frame', 'radar')} per pair "
                      f"({result.get('pairs_used', 0)} of {result.get('pairs_total', 0)} used)")
    fig.tight_layout()
    fig.savefig(target, dpi=90)
    plt.close(fig)
    return Path(target)


def overlay_image(lidar_bev: np.ndarray, radar_bev: np.ndarray, grid: BevGrid, estimate) -> np.ndarray:
    """RGB uint8: the LiDAR BEV in pink (red + blue), the radar BEV redrawn in the LiDAR frame
    with ``estimate`` = (x, y, yaw) in green; where both agree the pixel turns white."""
    radar = warp(np.clip(radar_bev, 0, 1), grid, *estimate)
    lid = to_uint8(np.clip(lidar_bev, 0, 1), 1.0)
    rad = to_uint8(radar, 1.0)
    return np.dstack([lid, rad, lid])


def overlay_figure(lidar_bev: np.ndarray, radar_bev: np.ndarray, grid: BevGrid, estimate, target: Path,
                   title: str = "") -> Path:
    """Fig. 8 as a PNG (see :func:`overlay_image`)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.imshow(overlay_image(lidar_bev, radar_bev, grid, estimate))
    ax.set_title(title or "LiDAR (pink) and radar (green) with the estimate", fontsize=9)
    ax.axis("off")
    fig.tight_layout()
    fig.savefig(target, dpi=100)
    plt.close(fig)
    return Path(target)


def running_estimates(result: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(stamps (s), robust estimate (n, 3), standard error (n, 3)) after each accepted pair,
    as :class:`~.statistics.RunningStatistics` computes them (medians; circular for yaw)."""
    stamp, vals, ok = _columns(result)
    segment = np.array([p.get("segment", 0) for p in result.get("pairs", [])], int)[ok]
    stamp, vals = stamp[ok], vals[ok]
    est = np.full((len(vals), 3), np.nan)
    se = np.full((len(vals), 3), np.nan)
    for k in range(len(vals)):  # n is the number of pairs (hundreds), not points; each segment its own
        a = vals[: k + 1][segment[: k + 1] == segment[k]]
        est[k] = [np.median(a[:, 0]), np.median(a[:, 1]), circular_median(a[:, 2])]
        if len(a) >= 2:
            dev = np.column_stack([a[:, 0], a[:, 1], wrap(a[:, 2] - est[k, 2])])
            se[k] = dev.std(axis=0, ddof=1) / np.sqrt(len(a))
    return stamp, est, se


def convergence_figure(result: dict, target: Path, truth=None) -> Path:
    """The running robust estimate +- its standard error against time since the first pair."""
    plt = _pyplot()
    stamp, est, se = running_estimates(result)
    t = stamp - stamp[0] if len(stamp) else stamp
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, (ax, name, unit) in enumerate(zip(axes, ("x", "y", "yaw"), ("m", "m", "deg"))):
        scale = np.degrees(1.0) if name == "yaw" else 1.0
        v = est[:, i]
        if name == "yaw" and len(v):
            v = v[-1] + wrap(v - v[-1])
        ax.plot(t, v * scale, color="tab:blue", label="running estimate")
        ax.fill_between(t, (v - se[:, i]) * scale, (v + se[:, i]) * scale, color="tab:blue", alpha=0.2,
                        label="+- standard error")
        if truth is not None:
            ax.axhline(truth[i] * scale, color="k", ls="--", lw=1, label="ground truth (last segment)")
        for j, change in enumerate(result.get("changes", [])):  # each change at its change point
            ax.axvline(change["start"] - stamp[0], color="tab:purple", lw=1.2,
                       label=f"change ({change['cause']}, {change['axis']})" if j == 0 else None)
        ax.set_ylabel(f"{name} ({unit})")
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("time since the first accepted pair (s)")
    axes[0].set_title(f"convergence (converged: {result.get('converged')})")
    fig.tight_layout()
    fig.savefig(target, dpi=90)
    plt.close(fig)
    return Path(target)


def write_plots(result: dict, out_dir: Path, grid: BevGrid | None = None, pair=None, truth=None) -> list[Path]:
    """``pairs.png``, ``convergence.png`` and, with ``pair`` = (lidar BEV, radar BEV as
    registered), ``overlay.png`` in ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [pairs_figure(result, out_dir / "pairs.png", truth),
             convergence_figure(result, out_dir / "convergence.png", truth)]
    est = (result["x"], result["y"], result["yaw"])
    if pair is not None and grid is not None and all(v is not None and np.isfinite(v) for v in est):
        paths.append(overlay_figure(pair[0], pair[1], grid, est, out_dir / "overlay.png"))
    return paths
