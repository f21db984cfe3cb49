"""``self-train``: a generator for a new vehicle from its own recordings, in one command.

1. calibrate every recording on the raw radar (``raw/``);
2. build the BEV pairs with the radar deskewed by that estimate (``dataset.npz``: every fifth pair
   held out for choosing the checkpoint);
3. train the CycleGAN on them (``train/``, resumed where it stopped);
4. choose the checkpoint whose translations of the held-out radar register onto their LiDAR BEVs
   with the smallest spread, relative to the raw radar's (:func:`registration_spread`), among the
   epochs the guard does not find misfit (most held-out pairs falling back to the raw radar, which
   would copy the raw radar's spread), and export it (``generator.pt``);
5. calibrate every recording again with it (``cyclegan/``) and compare.

Each stage writes its files under OUT and is skipped when they are there: a run stopped at any
point goes on from where it was (``--fresh`` starts again). Estimates of several recordings are
combined by their inverse covariances.
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from ..errors import ConfigError

#: every HOLDOUT-th pair is kept out of training to choose the checkpoint
HOLDOUT = 5
#: the generator recipe of the shipped model (docs/gan.md) with the ``small`` network (``tiny``
#: trains in a third of the time and adds an along-track bias: docs/gan.md, "self-train")
RECIPE = {"preset": "small", "epochs": 6, "iterations_per_epoch": 300, "crop": 128, "radar_window": (0.12, 0.5),
          "lidar_blur": 1.0, "network": {"range_channel": True}}
EXPORT = {"tta": 4, "floor": 0.15}


def combined(results: list[dict]) -> dict:
    """x, y, yaw and their covariance of several recordings' results (inverse-covariance weighted;
    one recording: its own). Results without an estimate are left out; none: NaNs."""
    est, info, ref = np.zeros(3), np.zeros((3, 3)), None
    for r in results:
        cov = np.array(r.get("covariance") or np.full((3, 3), np.nan), dtype=float)  # JSON: NaN as null
        if r["x"] is None or cov.shape != (3, 3) or not np.all(np.isfinite(cov)):
            continue
        w = np.linalg.pinv(cov)
        v = np.array([r["x"], r["y"], r["yaw"]], float)
        ref = v[2] if ref is None else ref
        v[2] = ref + math.remainder(v[2] - ref, 2 * math.pi)  # yaws next to the first's, not across +-pi
        est, info = est + w @ v, info + w
    if not info.any():
        return {"x": math.nan, "y": math.nan, "yaw": math.nan, "covariance": np.full((3, 3), math.nan).tolist(),
                "converged": False, "pairs_used": 0}
    cov = np.linalg.pinv(info)
    x, y, yaw = cov @ est
    return {"x": float(x), "y": float(y), "yaw": float(math.remainder(yaw, 2 * math.pi)), "covariance": cov.tolist(),
            "converged": all(r["converged"] for r in results),
            "pairs_used": int(sum(r["pairs_used"] for r in results)),
            "translator_fallbacks": int(sum(r.get("translator_fallbacks", 0) for r in results)),
            "translator_guarded": int(sum(r.get("translator_guarded", 0) for r in results))}


def _calibrate_all(recordings, params, translator, model, out: Path, log) -> dict:
    from ..pipeline import calibrate_recording
    from ..report import write_result

    out.mkdir(parents=True, exist_ok=True)
    results = []
    for i, rec in enumerate(recordings):
        target = out / f"result_{i}.json"
        if target.is_file():
            results.append(json.loads(target.read_text()))
            continue
        log(f"calibrating {rec} ({'raw radar' if translator == 'none' else model})")
        result = calibrate_recording(rec, params, translator, model).result()
        if result["pairs_total"] == 0:
            raise ConfigError(f"self-train: {rec} gave no time-matched radar and LiDAR pairs (check the topics, "
                              "--config and pairing.t_max)")
        write_result(result, target)
        results.append(json.loads(target.read_text()))
    return combined(results)


def _dataset(recordings, params, extrinsic, path: Path, log):
    from .data import BevDataset, recording_dataset

    if path.is_file():
        return BevDataset.load(path)
    log("drawing the BEV pairs with the radar deskewed by the raw estimate")
    data = BevDataset.concatenate([recording_dataset(r, params, extrinsic=extrinsic) for r in recordings])
    if len(data) < 2 * HOLDOUT:
        raise ConfigError(f"self-train: {len(data)} BEV pairs in {' '.join(map(str, recordings))}: "
                          f"at least {2 * HOLDOUT} are needed")
    data.save(path)
    return data


def split(data) -> tuple:
    """(training, held-out) datasets: every HOLDOUT-th pair held out."""
    from .data import BevDataset

    keep = np.arange(len(data)) % HOLDOUT != HOLDOUT - 1

    def take(mask):
        return BevDataset(data.radar[mask], data.lidar[mask], data.aligned[mask] if data.has_aligned else data.aligned,
                          data.stamps[mask], data.source[mask], data.sources, data.grid)

    return take(keep), take(~keep)


def checkpoint_score(translator, held, extrinsic, grid) -> float:
    """Mean :func:`.evaluate.blurred_ncc` of the held-out radar, translated and put into the LiDAR
    frame by ``extrinsic``, with their LiDAR BEVs."""
    from ..register import warp
    from .evaluate import blurred_ncc

    return float(np.mean([blurred_ncc(warp(translator(radar.astype(np.float32) / 255.0), grid, *extrinsic),
                                      lidar.astype(np.float32) / 255.0)
                          for radar, lidar in zip(held.radar, held.lidar)]))


def registration_spread(translator, held, extrinsic, grid, params: dict) -> tuple[np.ndarray, int]:
    """Robust spread (1.4826 x the median absolute deviation) of the held-out pairs' registrations
    x, y (m) and yaw (rad), each translated and registered onto its LiDAR BEV as a calibration does
    (:func:`.pipeline.calibration_registration`), started at ``extrinsic``: the spread a calibration
    with this translator averages down, which the NCC of the images does not tell. And how many of
    them the guard registered on the raw radar instead."""
    from ..pipeline import calibration_registration
    from ..register import wrap_angle

    done = [calibration_registration(params, translator, grid, radar.astype(np.float32) / 255.0,
                                     lidar.astype(np.float32) / 255.0, extrinsic)
            for radar, lidar in zip(held.radar, held.lidar)]
    regs = np.array([d[:3] for d in done])
    regs[:, 2] = extrinsic[2] + wrap_angle(regs[:, 2] - extrinsic[2])  # next to the start, not across +-pi
    return 1.4826 * np.median(np.abs(regs - np.median(regs, axis=0)), axis=0), int(sum(d.fallback for d in done))


def self_train(recordings, out, params: dict, preset: str | None = None, epochs: int | None = None,
               iterations: int | None = None, fresh: bool = False, log=print) -> dict:
    """Run the five stages (module docstring) into ``out``; returns the raw and the CycleGAN results,
    the model's path and the chosen epoch."""
    from ..bev import BevGrid
    from ..translate import load_translator
    from .export import export_checkpoint
    from .train import load_checkpoint, train, TrainConfig

    out = Path(out)
    if fresh and out.exists():
        import shutil

        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    recordings = [str(r) for r in recordings]
    for rec in recordings:
        if not Path(rec).exists():
            raise ConfigError(f"self-train: recording {rec}: not found")
    raw = _calibrate_all(recordings, params, "none", None, out / "raw", log)
    if not np.isfinite(raw["x"]):
        raise ConfigError("self-train: the raw radar gave no estimate, so the radar cannot be deskewed for training; "
                          "record more driving with structure both sensors see")
    extrinsic = (raw["x"], raw["y"], raw["yaw"])
    data = _dataset(recordings, params, extrinsic, out / "dataset.npz", log)
    training, held = split(data)
    config = TrainConfig(**{**RECIPE, **({"preset": preset} if preset else {}), **({"epochs": epochs} if epochs else {}),
                            **({"iterations_per_epoch": iterations} if iterations else {})})
    run = out / "train"
    latest = run / "latest.pt"
    done = int(load_checkpoint(latest)["epoch"]) if latest.is_file() else 0
    if done < config.epochs:
        log(f"training the generator ({config.preset}, {config.epochs} epochs of {config.iterations_per_epoch} "
            f"iterations, {len(training)} pairs){f', from epoch {done}' if done else ''}")
        train(training, run, config, resume=str(latest) if done else None, progress=False, log=log)
    grid = BevGrid(*data.grid[:2], data.grid[2])
    model = out / "generator.pt"
    choice = out / "checkpoint_choice.json"
    if done < config.epochs:  # new epochs: the choice, the model and its calibration are made again
        import shutil

        model.unlink(missing_ok=True)
        choice.unlink(missing_ok=True)
        shutil.rmtree(out / "cyclegan", ignore_errors=True)
    if not model.is_file() or not choice.is_file():
        from ..guard import misfit_advice

        raw_spread, _ = registration_spread(lambda bev: bev, held, extrinsic, grid, params)
        floor = np.array([1e-3, 1e-3, np.radians(0.005)])  # m, m, rad: a spread below is none to tell apart
        ncc, spread, ratio, fallbacks = {}, {}, {}, {}
        for e in range(1, config.epochs + 1):
            path = export_checkpoint(run / f"checkpoint_epoch_{e}.pt", out / "candidate.pt", **EXPORT)
            translator = load_translator(path, grid)
            ncc[e] = checkpoint_score(translator, held, extrinsic, grid)
            spread[e], fallbacks[e] = registration_spread(translator, held, extrinsic, grid, params)
            ratio[e] = float(np.mean(np.maximum(spread[e], floor) / np.maximum(raw_spread, floor)))
        fits = [e for e in ratio if not misfit_advice(fallbacks[e], len(held))]
        best = (min(fits, key=ratio.get) if fits else min(fallbacks, key=lambda e: (fallbacks[e], ratio[e])))
        export_checkpoint(run / f"checkpoint_epoch_{best}.pt", model, **EXPORT)
        (out / "candidate.pt").unlink(missing_ok=True)
        choice.write_text(json.dumps({"epoch": best, "held_out_spread_ratio": ratio,
                                      "held_out_spread": {e: v.tolist() for e, v in spread.items()},
                                      "held_out_fallbacks": fallbacks, "held_out_pairs": len(held),
                                      "raw_radar_spread": raw_spread.tolist(), "held_out_ncc": ncc,
                                      "raw_radar_ncc": checkpoint_score(lambda bev: bev, held, extrinsic, grid)},
                                     indent=1) + "\n")
        sx, sy, syaw = spread[best]
        rx, ry, ryaw = raw_spread
        log(f"checkpoint: epoch {best} (held-out registrations spread {100 * sx:.1f} / {100 * sy:.1f} cm, "
            f"{math.degrees(syaw):.3f} deg, {ratio[best]:.2f} x the raw radar's {100 * rx:.1f} / {100 * ry:.1f} cm, "
            f"{math.degrees(ryaw):.3f} deg; {fallbacks[best]} of {len(held)} fell back to the raw radar)")
        if not fits:
            log(f"checkpoint: no epoch fits this radar (at best {fallbacks[best]} of {len(held)} held-out "
                "registrations fell back to the raw radar); keep calibration.translator:=none, or train longer "
                "(--epochs)")
        elif ratio[best] > 1.0:
            log("checkpoint: every epoch registers the held-out pairs more loosely than the raw radar; expect the "
                "raw radar's calibration to be the more precise")
    chosen = json.loads(choice.read_text())
    gan = _calibrate_all(recordings, params, "cyclegan", str(model), out / "cyclegan", log)
    summary = {"raw": raw, "cyclegan": gan, "model": str(model), "epoch": chosen["epoch"],
               "recordings": recordings, "config": dataclasses.asdict(config)}
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float) + "\n")
    return summary


def summary_lines(summary: dict, truth=None) -> list[str]:
    """The two results side by side, and where the model is."""
    def row(name, r):
        std = np.sqrt(np.maximum(np.diag(np.asarray(r["covariance"], float)), 0))
        err = "" if truth is None else (f"  error {100 * (r['x'] - truth[0]):+6.1f} {100 * (r['y'] - truth[1]):+6.1f} cm "
                                        f"{math.degrees(math.remainder(r['yaw'] - truth[2], 2 * math.pi)):+.3f} deg")
        return (f"{name:<10} x {r['x']:+8.4f} m  y {r['y']:+8.4f} m  yaw {math.degrees(r['yaw']):+9.4f} deg  "
                f"std {100 * std[0]:.1f} / {100 * std[1]:.1f} cm, {math.degrees(std[2]):.3f} deg  "
                f"{r['pairs_used']} pairs, converged: {r['converged']}{err}")

    return [row("raw radar", summary["raw"]),
            row("CycleGAN", summary["cyclegan"]) + f"  ({summary['cyclegan'].get('translator_fallbacks', 0)} fallbacks)",
            f"model: {summary['model']} (epoch {summary['epoch']}); the nodes take it as "
            f"calibration.translator:=cyclegan calibration.model:={summary['model']}", more_precise(summary)]


def more_precise(summary: dict) -> str:
    """One line: which of the two calibrations has the smaller standard errors, in position (the
    root of the x and y variances, m) and in yaw, so that a radar the translator does not help is
    told to keep ``calibration.translator:=none``; so is one whose model the guard found misfit
    (most registrations fell back to the raw radar: the two calibrations are then the same)."""
    from ..guard import misfit_advice

    def spread(r):
        var = np.maximum(np.diag(np.asarray(r["covariance"], float)), 0)
        return math.sqrt(var[0] + var[1]), math.sqrt(var[2])

    (rp, ry), (gp, gy) = spread(summary["raw"]), spread(summary["cyclegan"])
    gan = summary["cyclegan"]
    misfit = misfit_advice(int(gan.get("translator_fallbacks", 0)), int(gan.get("translator_guarded", 0)))
    if misfit:
        return (f"precision: {misfit.split(';')[0]}, so its calibration is the raw radar's; keep "
                "calibration.translator:=none")
    said = (f"position {100 * gp:.1f} cm against the raw radar's {100 * rp:.1f}, yaw {math.degrees(gy):.3f} deg "
            f"against {math.degrees(ry):.3f}")
    if not all(map(math.isfinite, (rp, ry, gp, gy))):
        return "precision: one of the calibrations has no standard errors; record more driving to compare them"
    if gp < rp and gy < ry:
        return f"precision: the CycleGAN's calibration is the more precise ({said}): use the model"
    if gp > rp and gy > ry:
        return (f"precision: the raw radar's calibration is the more precise ({said}): this radar needs no "
                "translator; keep calibration.translator:=none")
    return f"precision: neither calibration is the more precise in both position and yaw ({said})"
