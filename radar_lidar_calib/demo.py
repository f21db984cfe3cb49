"""``make demo``: the whole job on a simulated drive, and the BEVs of an embedded scene and the real samples.

First a held-out drive (``street_canyon``, seed 7, 15 s, the paper's MulRan rig) is simulated into
a ROS 2 bag with its ground truth and calibrated with the shipped CycleGAN generator, exactly as a
user runs ``radar-lidar-calib simulate`` and ``calibrate``; the estimate is printed beside the
ground truth (and, for comparison, the raw radar's) and the plots are written. Then the online
story: a drive whose radar mount is knocked mid-drive, the change detected, and the new segment
(:func:`run_online_demo`).

Writes the embedded synthetic scene as a MulRan radar PNG and an OS1-64-like ``.bin``, decodes
them through the same readers users' files go through, draws their BEV images and translates the
radar BEV with the shipped CycleGAN generator; the real
Oxford, Boreas-RT and KITTI samples too when ``../shared/data`` is present. An overview figure
puts them side by side.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .bev import to_uint8
from .config import defaults
from .datasets import samples, synthetic
from .radar import polar_image, PRESETS


def write_synthetic_inputs(folder: Path, stamp_ns: int = 1_600_000_000_250_000_000) -> list[Path]:
    """The demo scene as a MulRan polar PNG (``<ns>.png``) and a LiDAR ``.bin`` in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    scene = synthetic.demo_scene()
    layout = PRESETS["mulran"]
    radar = synthetic.radar_scan(scene, layout, stamp=stamp_ns * 1e-9)
    radar_png = folder / f"{stamp_ns}.png"
    cv2.imwrite(str(radar_png), polar_image(radar, layout))
    lidar = synthetic.lidar_scan(scene, stamp=stamp_ns * 1e-9)
    lidar_bin = folder / f"{stamp_ns}.bin"
    np.hstack([lidar.xyz, lidar.intensity[:, None]]).astype("<f4").tofile(lidar_bin)
    return [radar_png, lidar_bin]


def run_demo(out: Path):
    """Run the demo into ``out``; yields one line per result for the terminal."""
    from .bev_files import bev_images, write_bev_pngs

    yield from run_calibration_demo(out)
    yield from run_online_demo(out)
    params = defaults()
    inputs = write_synthetic_inputs(out / "input")
    yield f"synthetic scene written: {', '.join(str(p) for p in inputs)}"
    images = bev_images(inputs, params, None, ["forward", "backward"])
    found = samples.sample_files()
    if found:
        real = found["oxford"][:1] + found["boreas_rt"][:1] + found["kitti"][:1]
        images += bev_images(real, params, None, ["forward", "backward"])
        yield f"real samples from {samples.shared_data_dir()}: {len(real)} files"
    else:
        yield "no ../shared/data beside the checkout: real samples skipped"
    from .bev import BevGrid
    from .translate import default_model_path, make_translator

    translator = make_translator("cyclegan", BevGrid.from_params(params))
    images += [(path, f"{kind}_translated", translator(image)) for path, kind, image in list(images)
               if kind == "radar_forward" and Path(path).parent.name == "input"]
    yield f"radar BEV translated to LiDAR style with {default_model_path().name} (trained on simulated drives)"
    for path in write_bev_pngs(images, out / "bev"):
        yield f"BEV: {path}"
    yield f"overview: {write_overview(images, out / 'overview.png')}"


def run_calibration_demo(out: Path, scene: str = "street_canyon", seed: int = 7, duration: float = 15.0):
    """Simulate a drive into ``out/drive`` and calibrate it (shipped generator, then raw radar), as
    ``radar-lidar-calib simulate`` and ``calibrate`` do."""
    import shutil

    from .config import file_params
    from .datasets.recording import write_recording
    from .datasets.simulator import SimConfig, Simulation
    from .pipeline import calibrate_recording
    from .plots import write_plots
    from .report import ground_truth_beside, result_lines, write_result

    drive = out / "drive"
    if drive.exists():
        shutil.rmtree(drive)  # the demo's own folder from an earlier run
    yield f"simulating {duration:g} s of {scene} (seed {seed}) into {drive} ..."
    write_recording(Simulation(SimConfig(scene=scene, seed=seed, duration=duration)), drive, "mcap")
    params = {**defaults(), **file_params(drive / "params.yaml")}
    truth = ground_truth_beside(drive / "bag")
    for translator in ("cyclegan", "none"):
        yield f"calibrating with --translator {translator} ..."
        cal = calibrate_recording(drive / "bag", params, translator, progress=True)
        result = cal.result()
        yield f"result: {write_result(result, out / f'result_{translator}.json')}"
        yield from result_lines(result, truth)
        best = cal.best_pair[:2] if cal.best_pair is not None else None
        for path in write_plots(result, out / f"plots_{translator}", cal.grid, best, truth):
            yield f"plot: {path}"


def run_online_demo(out: Path, seed: int = 7, duration: float = 50.0, knock: float = 32.0,
                    change=(0.10, -0.05, 1.5)):
    """The online story: a drive whose radar mount is knocked mid-drive (``change``: dx, dy m and
    dyaw deg on base_link, at ``knock`` s) simulated into ``out/knock``, calibrated with the raw radar:
    the first segment, the change detected, the new segment, each beside its truth, and the
    convergence plot with the change marked."""
    import math
    import shutil

    from .config import file_params
    from .datasets.recording import read_ground_truth, write_recording
    from .datasets.simulator import SimConfig, Simulation
    from .pipeline import calibrate_recording
    from .plots import write_plots
    from .report import write_result
    from .segments import describe

    drive = out / "knock"
    if drive.exists():
        shutil.rmtree(drive)
    yield (f"simulating {duration:g} s of street_canyon (seed {seed}) whose radar mount is knocked at {knock:g} s "
           f"by {100 * change[0]:+.0f} cm, {100 * change[1]:+.0f} cm, {change[2]:+.1f} deg into {drive} ...")
    write_recording(Simulation(SimConfig(scene="street_canyon", seed=seed, duration=duration,
                                         mount_change=(knock, *change))), drive, "mcap")
    params = {**defaults(), **file_params(drive / "params.yaml")}
    truth = read_ground_truth(drive / "ground_truth.yaml")
    t_knock = truth.doc["changes"][0]["stamp"]
    yield "calibrating it with --translator none ..."
    cal = calibrate_recording(drive / "bag", params, "none", progress=True)
    result = cal.result()
    yield f"result: {write_result(result, out / 'result_knock.json')}"
    for i, seg in enumerate(result["segments"]):
        want = truth.planar_at(seg["start"])
        yield (f"segment {i} ({seg['start'] - truth.doc['start_time']:.2f}-{seg['end'] - truth.doc['start_time']:.2f} s"
               f", {seg['pairs_used']} pairs, converged: {seg['converged']}): x = {seg['x']:.4f} m, y = {seg['y']:.4f} m, "
               f"yaw = {math.degrees(seg['yaw']):.4f} deg; truth {want[0]:.4f} m, {want[1]:.4f} m, "
               f"{math.degrees(want[2]):.4f} deg")
    for c in result["changes"]:
        yield f"change, {c['stamp'] - t_knock:.2f} s of driving after the knock: {describe(c)}"
    if not result["changes"]:
        yield "no change was detected"
    best = cal.best_pair[:2] if cal.best_pair is not None else None
    for path in write_plots(result, out / "plots_knock", cal.grid, best, truth.planar_at(result["segments"][-1]["start"])):
        yield f"plot: {path}"


def write_overview(images, target: Path) -> Path:
    """One figure with every BEV, titled by file and kind."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 3
    rows = int(np.ceil(len(images) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 4 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, (path, kind, image) in zip(axes.ravel(), images):
        ax.imshow(to_uint8(image, 1.0), cmap="gray", vmin=0, vmax=255)
        ax.set_title(f"{Path(path).parent.name}/{Path(path).stem[:16]}\n{kind}", fontsize=9)
    fig.tight_layout()
    fig.savefig(target, dpi=80)
    plt.close(fig)
    return target
