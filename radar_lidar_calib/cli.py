"""The ``radar-lidar-calib`` command: one entry point, one subcommand per job.

It reads the same parameter YAML files as the nodes (``--config``); the ``/**:
ros__parameters:`` wrapper is optional.
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
import sys

import numpy as np

from . import __version__
from .bev_files import bev_images, write_bev_pngs
from .config import defaults, file_params, PARAMETERS
from .errors import ConfigError, DecodeError
from .radar import PRESETS, RadarLayout


def _radar_layout(args, params, explicit: set) -> RadarLayout | str | None:
    """The radar layout for ``bev``: --radar-preset, else the radar.* of --config, else detect."""
    if args.radar_preset != "auto":
        return PRESETS[args.radar_preset]
    if any(name.startswith("radar.") for name in explicit):
        return RadarLayout.from_params(params)
    return None


def cmd_bev(args) -> int:
    given = file_params(args.config) if args.config else {}
    params = {**defaults(), **given}
    layout = _radar_layout(args, params, set(given))
    props = ["forward", "backward"] if args.propagation == "both" else [
        args.propagation or params["bev.radar_propagation"]]
    written = write_bev_pngs(bev_images(args.inputs, params, layout, props), Path(args.out))
    for w in written:
        print(w)
    return 0


def cmd_demo(args) -> int:
    from .demo import run_demo

    for line in run_demo(Path(args.out)):
        print(line)
    return 0


def cmd_simulate(args) -> int:
    from .datasets.recording import write_recording
    from .datasets.simulator import SimConfig, Simulation

    try:
        options = "".join(f":{k}={v}" for k, v in (("radar_latency", args.radar_latency),
                                                   ("lidar_latency", args.lidar_latency), ("speed", args.speed),
                                                   ("stops", args.stops), ("radar_floor", args.radar_floor),
                                                   ("radar_interference", args.radar_interference),
                                                   ("mount_change", args.mount_change),
                                                   ("latency_change", args.latency_change),
                                                   ("mount_drift", args.mount_drift))
                          if v is not None)
        config = dataclasses.replace(SimConfig.from_spec(f"sim:{args.scene}:{args.seed}:{args.duration}:{args.rig}"
                                                         f"{options}"), radar_preset=args.radar_preset or "mulran")
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc
    if args.format == "mulran" and config.radar_preset != "mulran":
        raise ConfigError(f"--format mulran writes MulRan polar PNGs: --radar-preset {config.radar_preset} "
                          "cannot be used with it")
    out = Path(args.out)
    if out.exists() and any(out.iterdir()):
        raise ConfigError(f"--out {out}: the folder exists and is not empty")
    sim = Simulation(config)
    try:
        target = write_recording(sim, out, args.format, progress=not args.quiet)
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc
    truth = sim.ground_truth(rate=1.0)["T_lidar_radar"]
    print(f"{args.format} recording: {target}")
    print(f"parameters: {out / 'params.yaml'}")
    print(f"ground truth: {out / 'ground_truth.yaml'} (T_lidar_radar x = {truth['x']:.4f} m, "
          f"y = {truth['y']:.4f} m, yaw = {truth['yaw_deg']:.4f} deg)")
    return 0


def cmd_to_bag(args) -> int:
    """mulran-to-bag and radiate-to-bag: a dataset folder into OUT/bag and OUT/params.yaml."""
    from .datasets.mulran import mulran_to_bag
    from .datasets.radiate import radiate_to_bag

    out = Path(args.out)
    if (out / "bag").exists():
        raise ConfigError(f"--out {out}: {out / 'bag'} exists already")
    convert = {"mulran-to-bag": mulran_to_bag, "radiate-to-bag": radiate_to_bag}[args.command]
    print(f"bag: {convert(args.folder, out, args.format, progress=not args.quiet)}")
    print(f"parameters: {out / 'params.yaml'}")
    return 0


def _params(args) -> dict:
    """Defaults, then a recording's own (a RADIATE folder's layout), then --config."""
    from .datasets.radiate import is_radiate, PARAMETERS

    inputs = [getattr(args, "input", None)] + list(getattr(args, "inputs", None) or getattr(args, "recordings", None) or [])
    own = PARAMETERS if any(i and is_radiate(i) for i in inputs) else {}
    return {**defaults(), **own, **(file_params(args.config) if getattr(args, "config", None) else {})}


def cmd_train(args) -> int:
    from .gan.train import train, TrainConfig

    params = _params(args)
    dataset = _load_dataset(args.inputs, params, not args.quiet)
    if args.save_dataset:
        print(f"dataset: {dataset.save(args.save_dataset)} ({len(dataset.radar)} radar and {len(dataset.lidar)} "
              "LiDAR images)")
    config = TrainConfig(preset=args.preset, epochs=args.epochs, batch_size=args.batch_size, crop=args.crop,
                         gan_mode=args.gan_mode, cycle_weight=args.cycle_weight,
                         identity_weight=args.identity_weight, shift_weight=args.shift_weight, seed=args.seed,
                         iterations_per_epoch=args.iterations_per_epoch, lr=args.lr, d_lr=args.d_lr,
                         min_structure=args.min_structure, radar_window=tuple(args.radar_window),
                         lidar_blur=args.lidar_blur, balance_sources=args.balance_sources,
                         radar_only_share=args.radar_only_share, radar_randomise=args.radar_randomise,
                         ema=args.ema, teacher=args.teacher or "", teacher_weight=args.teacher_weight,
                         teacher_init=args.teacher_init,
                         network={**({"d_norm": args.d_norm} if args.d_norm != "instance" else {}),
                                  **({"range_channel": True} if args.range_channel else {})})
    try:
        result = train(dataset, args.out, config, resume=args.resume, progress=not args.quiet,
                       device=args.device)
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc
    images = f"{len(dataset.radar)} radar and {len(dataset.lidar)} LiDAR images"
    if result["rank"] == 0:
        print(f"checkpoints: {Path(args.out)}/checkpoint_epoch_N.pt, latest.pt ({images}, {result['world']} "
              "process(es))" if result["history"] else
              f"no epoch trained (--epochs {args.epochs}), no checkpoint written ({images})")
    return 0


def _load_dataset(inputs, params, progress, extrinsic=None):
    from .gan.data import load_inputs

    try:
        return load_inputs(inputs, params, progress=progress, extrinsic=extrinsic)
    except Exception as exc:  # numpy, zip and rosbags errors of unreadable inputs
        if isinstance(exc, (DecodeError, ConfigError)):
            raise
        raise ConfigError(f"cannot build the BEV dataset from {' '.join(map(str, inputs))}: "
                          f"{type(exc).__name__}: {exc}") from exc


def cmd_self_train(args) -> int:
    import time

    from .gan.self_train import self_train, summary_lines
    from .report import ground_truth_beside

    params = _params(args)
    started = time.monotonic()
    summary = self_train(args.recordings, args.out, params, args.preset, args.epochs, args.iterations_per_epoch,
                         args.fresh, log=(lambda line: None) if args.quiet else print)
    truth = ground_truth_beside(args.recordings[0]) if len(args.recordings) == 1 else None
    for line in summary_lines(summary, truth):
        print(line)
    print(f"self-train: {time.monotonic() - started:.0f} s; {Path(args.out) / 'summary.json'}")
    return 0


def cmd_export(args) -> int:
    from .gan.export import export_checkpoint
    from .gan.train import load_checkpoint

    path = Path(args.checkpoint)
    if not path.is_file():
        raise ConfigError(f"checkpoint {path}: not found")
    try:
        load_checkpoint(path)
    except Exception as exc:  # torch raises pickle, zip and runtime errors for files of other kinds
        raise ConfigError(f"checkpoint {path}: not a radar_lidar_calib training checkpoint "
                          f"({type(exc).__name__}: {str(exc).splitlines()[0][:160]})") from exc
    target = export_checkpoint(path, args.out, floor=args.floor, tta=args.tta)  # a failure here is ours: its traceback
    print(f"model: {target}")
    return 0


def cmd_evaluate_translation(args) -> int:
    from .gan.evaluate import evaluate, figure, generator_rows, row_name, train_cnn_filter, write_table
    from .translate import export_translator, load_translator

    params = _params(args)
    extrinsic = None if args.extrinsic is None else (args.extrinsic[0], args.extrinsic[1], np.radians(args.extrinsic[2]))
    dataset = _load_dataset(args.inputs, params, not args.quiet, extrinsic)
    if len(dataset) == 0:
        raise ConfigError(f"evaluate-translation: no time-matched pairs in {' '.join(args.inputs)}")
    if not dataset.has_aligned:
        raise ConfigError("evaluate-translation needs recordings with a known extrinsic (a simulation, or a "
                          "ground_truth.yaml beside the recording)")
    from .bev import BevGrid

    grid = BevGrid(*dataset.grid[:2], dataset.grid[2])
    try:
        models = generator_rows(args.checkpoints, grid=dataset.grid, floor=args.floor, tta=args.tta)
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc
    for path in args.model:
        models[row_name(models, Path(path).name, path)] = load_translator(path, grid).batch
    cnn_data = _load_dataset(args.cnn_train, params, not args.quiet)
    if not cnn_data.has_aligned:
        raise ConfigError("--cnn-train needs recordings with a known extrinsic (aligned pairs)")
    cnn = train_cnn_filter(cnn_data, steps=args.cnn_steps)
    rows = evaluate(dataset, models, cnn)
    md, csv_path = write_table(rows, args.out)
    out = Path(args.out)
    g = dataset.grid
    export_translator(cnn, out / "cnn_filter.pt", {"grid": {"rows": g[0], "cols": g[1], "resolution": g[2]},
                                                   "network": {"kind": "DenoiserCNN"}, "data": cnn_data.summary()})
    if models:
        last = list(models.values())[-1]
        print(f"figure: {figure(dataset, last, out / 'figure.png')}")
    print(md.read_text().rstrip())
    print(f"table: {md}, {csv_path}; CNN filter: {out / 'cnn_filter.pt'}")
    return 0


def cmd_calibrate(args) -> int:
    from .exports import write_exports
    from .pipeline import calibrate_recording
    from .publication import FixedParts, from_result
    from .report import ground_truth_beside, result_lines, write_result

    params = _params(args)
    if args.t_max is not None:
        params["pairing.t_max"] = float(args.t_max)
    if args.no_deskew:
        params["deskew.enabled"] = False
    topics = {k: v for k, v in (("radar", args.radar_topic), ("lidar", args.lidar_topic), ("imu", args.imu_topic),
                                ("odom", args.odom_topic)) if v}
    cal = calibrate_recording(args.input, params, args.translator, args.model, args.method, topics,
                              progress=not args.quiet)
    result = cal.result()
    if not result["deskew_modes"] or set(result["deskew_modes"]) == {"none"}:
        print("no IMU or odometry (or --no-deskew): the scans were used without deskewing", file=sys.stderr)
    if args.output:
        write_result(result, args.output)
    segments = result["segments"]
    truth = ground_truth_beside(args.input, args.ground_truth, segments[-1]["start"] if len(segments) > 1 else None)
    whole = from_result(result, FixedParts.from_params(params)) if args.output else None
    for line in result_lines(result, truth):
        print(line)
    if args.output:
        print(f"result: {args.output}")
    if whole is not None:  # the forms users paste: URDF joint, sensor-kit YAML, static_transform_publisher
        for path in write_exports(Path(args.output).with_suffix(""), whole, params):
            print(f"export: {path}")
    if args.plots:
        from .plots import write_plots

        best = cal.best_pair[:2] if cal.best_pair is not None else None
        for path in write_plots(result, Path(args.plots), cal.grid, best, truth):
            print(f"plot: {path}")
    return 0


def cmd_new_segment(args) -> int:
    """'I re-mounted the radar': a new segment, in a stopped node's state file (``--state-file``) or
    in the running calibration node (its ``~/new_segment`` service)."""
    if args.state_file:
        from .pipeline import Calibrator
        from .state_file import restore, write_state

        params = _params(args)
        cal = Calibrator(params)
        state, _, why = restore(cal, args.state_file, strict=True)
        if state is None:
            raise ConfigError(f"{args.state_file}: no such state file")
        change = cal.new_segment()
        write_state(args.state_file, cal.result(with_pairs=False), {**cal.state(), "accepted": state.get("accepted")})
        print(f"{args.state_file}: segment {len(cal.segments) - 1} closed at {change['stamp']:.2f} s "
              f"({cal.segments[-1].summary['pairs_used']} pairs); the node bootstraps a new one at its next start")
        return 0
    return _call_new_segment(args.node, args.timeout)


def _call_new_segment(node: str, timeout: float) -> int:
    import rclpy
    from std_srvs.srv import Trigger

    rclpy.init()
    try:
        client_node = rclpy.create_node("radar_lidar_calib_new_segment")
        client = client_node.create_client(Trigger, f"{node.rstrip('/')}/new_segment")
        if not client.wait_for_service(timeout_sec=timeout):
            print(f"radar-lidar-calib new-segment: no service {node}/new_segment within {timeout:g} s "
                  "(is the calibration node running?)", file=sys.stderr)
            return 1
        future = client.call_async(Trigger.Request())
        rclpy.spin_until_future_complete(client_node, future, timeout_sec=timeout)
        if future.result() is None:
            print(f"radar-lidar-calib new-segment: {node}/new_segment did not answer within {timeout:g} s",
                  file=sys.stderr)
            return 1
        print(future.result().message)
        return 0 if future.result().success else 1
    finally:
        rclpy.try_shutdown()


def cmd_benchmark_calibration(args) -> int:
    from .calibration_benchmark import benchmark, HEADER, write_table

    deskew = {"on": (True,), "off": (False,), "both": (True, False)}[args.deskew]
    config = file_params(args.config) if args.config else None
    print(HEADER)
    rows = benchmark(args.drives, args.translators.split(","), args.methods.split(","), deskew,
                     args.model, args.cnn_model, config)
    md, csv_path = write_table(rows, Path(args.out))
    print(f"table: {md}, {csv_path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="radar-lidar-calib",
        description="Targetless 3-DOF (x, y, yaw) extrinsic calibration between a spinning imaging "
                    "radar and a spinning LiDAR. Parameters come from the same YAML files as the "
                    "ROS 2 nodes (config/*.yaml).")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("bev", help="draw bird's-eye-view PNGs of radar and LiDAR scan files",
                       description="Draw BEV PNGs (300 x 300 px at 0.5 m/px by default, +x up, +y "
                                   "left, sensor at the centre) of radar polar PNGs (MulRan, "
                                   "Oxford/Boreas, or a layout given by the radar.* parameters) "
                                   "and LiDAR scans (KITTI/MulRan .bin float32 x,y,z,i; .pcd).")
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="radar .png, LiDAR .bin or .pcd files")
    p.add_argument("--config", metavar="PARAMS.yaml", help="parameter file (bev.*, radar.*, lidar.*)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for <stem>_<kind>.png")
    p.add_argument("--propagation", choices=["forward", "backward", "both"],
                   help="radar polar to Cartesian (default: bev.radar_propagation, forward)")
    p.add_argument("--radar-preset", default="auto", choices=["auto", *PRESETS],
                   help="radar layout: a dataset preset; 'auto' uses the radar.* parameters of "
                        "--config when it sets any, else detects the dataset from the image")
    p.set_defaults(func=cmd_bev)

    p = sub.add_parser("demo", help="run the main job on the embedded default scene",
                       description="Decode the embedded synthetic scans (and the real samples in "
                                   "../shared/data when present) and write their BEV images.")
    p.add_argument("--out", default="demo_out", metavar="DIR")
    p.set_defaults(func=cmd_demo)

    from .datasets.recording import FORMATS
    from .datasets.simulator import RIGS
    from .datasets.world import SCENES

    p = sub.add_parser("simulate", help="simulate a drive with ground truth into a ROS 2 bag or a MulRan folder",
                       description="Simulate a drive of the paper's platform (Navtech CIR204-H-like radar, "
                                   "Ouster OS1-64-like LiDAR, IMU, drifting odometry) through a seeded world, "
                                   "and write it to OUT as a ROS 2 bag (OUT/bag, mcap or sqlite3) or a "
                                   "MulRan sequence folder, with OUT/params.yaml (the parameters that read "
                                   "it) and OUT/ground_truth.yaml (T_lidar_radar, mounts, trajectory). The "
                                   "same seed gives the same bytes.")
    p.add_argument("--scene", default="street_canyon", choices=SCENES)
    p.add_argument("--duration", type=float, default=10.0, metavar="S", help="seconds of driving (default 10)")
    p.add_argument("--seed", type=int, default=0, metavar="N")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (new or empty)")
    p.add_argument("--format", default="mcap", choices=FORMATS)
    p.add_argument("--rig", default="mulran", choices=list(RIGS),
                   help="sensor mountings: mulran (the LiDAR faces backwards) or another rig")
    p.add_argument("--radar-preset", choices=list(PRESETS),
                   help="layout of the radar images in a bag (default mulran; a MulRan folder needs mulran)")
    p.add_argument("--radar-latency", type=float, metavar="S",
                   help="the radar's stamps are this much later than its data (s; negative: earlier)")
    p.add_argument("--lidar-latency", type=float, metavar="S", help="the same for the LiDAR's stamps")
    p.add_argument("--speed", type=float, metavar="M/S", help="drive at this constant speed (slowing only for curves)")
    p.add_argument("--stops", type=float, metavar="N", help="stops per minute (default 1)")
    p.add_argument("--radar-floor", type=float, metavar="DB",
                   help="the radar's noise floor at 10 m (default -50 dB; -44 gives about the median and the "
                        "share of empty cells of Boreas-RT's RAS6)")
    p.add_argument("--radar-interference", type=float, metavar="F",
                   help="share of the radar's azimuths with an interference streak (default 0.006)")
    p.add_argument("--mount-change", metavar="T,DX,DY,DYAW",
                   help="at drive time T (s) the radar's mount on the base moves by DX, DY (m) and DYAW (deg), "
                        "as after a knock or a re-mount (ground_truth.yaml lists it under changes)")
    p.add_argument("--latency-change", metavar="T,STEP",
                   help="at drive time T (s) the radar's stamps become STEP s later (a driver restart)")
    p.add_argument("--mount-drift", metavar="T0,T1,DX,DY,DYAW",
                   help="from drive time T0 to T1 (s) the radar's mount moves linearly by DX, DY (m) and DYAW (deg), "
                        "then holds (a creeping bracket)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_simulate)

    for name, what, description in (
            ("mulran-to-bag", "a MulRan sequence folder",
             "Convert a MulRan sequence folder (sensor_data/radar/polar, sensor_data/Ouster, xsens_imu.csv, "
             "data_stamp.csv, global_pose.csv) into OUT/bag with /radar/polar, /lidar/points, /imu/data and "
             "/odom, and OUT/params.yaml."),
            ("radiate-to-bag", "a RADIATE sequence folder",
             "Convert a RADIATE sequence folder (Navtech_Polar/, velo_lidar/*.csv, Navtech_Polar.txt, "
             "velo_lidar.txt) into OUT/bag with /radar/polar and /lidar/points (per-point time from the head's "
             "turn), logged at arrival, and OUT/params.yaml (the RADIATE layout; ego-motion from the LiDAR).")):
        p = sub.add_parser(name, help=f"convert {what} into a ROS 2 bag", description=description)
        p.add_argument("folder", metavar="FOLDER")
        p.add_argument("--out", required=True, metavar="DIR")
        p.add_argument("--format", default="mcap", choices=["mcap", "sqlite3"])
        p.add_argument("--quiet", action="store_true", help="no progress bar")
        p.set_defaults(func=cmd_to_bag)

    inputs_help = ("recordings: ROS 1/2 bags, MulRan or RADIATE folders, sim:SCENE:SEED:DURATION[:RIG][:KEY=VALUE...] "
                   "(simulated on the fly), .npz datasets saved by --save-dataset, or one domain alone: radar:PATH or "
                   "lidar:PATH[:config=FILE.yaml] (scan files, folders of them, RADIATE folders; e.g. the real radar "
                   "scans of another vehicle: the CycleGAN is unpaired)")
    p = sub.add_parser("train", help="train the CycleGAN radar-to-LiDAR translator",
                       description="Train the CycleGAN (paper §3.3) on unpaired radar and LiDAR BEVs of the "
                                   "INPUTs (deskewed, time-matched). Writes OUT/checkpoint_epoch_N.pt and "
                                   "OUT/latest.pt. Runs data-parallel under torchrun (gloo on CPU, nccl on CUDA).")
    p.add_argument("inputs", nargs="+", metavar="INPUT", help=inputs_help)
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--config", metavar="PARAMS.yaml", help="parameter file (bev.*, radar.*, lidar.*, pairing.*)")
    from .gan.networks import PRESETS as NET_PRESETS

    p.add_argument("--preset", default="tiny", choices=list(NET_PRESETS),
                   help="network size: paper (Tables 1-2), small, tiny (the shipped default)")
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--iterations-per-epoch", type=int, default=0, help="0: one pass over the radar images")
    p.add_argument("--batch-size", type=int, default=1)
    p.add_argument("--crop", type=int, default=128, help="random square crops (px) for training")
    p.add_argument("--gan-mode", default="lsgan", choices=["lsgan", "log"], help="lsgan (reference) or log (eq. 2-3)")
    p.add_argument("--cycle-weight", type=float, default=10.0)
    p.add_argument("--identity-weight", type=float, default=2.0, help="weight of eq. (5) in the loss (the paper's 2)")
    p.add_argument("--shift-weight", type=float, default=0.0,
                   help="weight of a loss on how far a translation moves the content, px (default 0: off)")
    p.add_argument("--ema", type=float, default=0.0, metavar="DECAY",
                   help="also keep a moving average of the generator's weights, this decay per iteration "
                        "(e.g. 0.999), which export and evaluate-translation then use (default 0: off)")
    p.add_argument("--teacher", metavar="MODEL.pt",
                   help="an exported generator that G also follows (L1) on the recordings' radar, not on radar:PATH "
                        "scans: keeps what it draws on the radar it knows while G learns the real scans")
    p.add_argument("--teacher-weight", type=float, default=10.0, help="weight of the --teacher loss (default 10)")
    p.add_argument("--teacher-init", action="store_true", help="start G from the --teacher's weights")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--lr", type=float, default=2e-4, help="Adam learning rate (the paper's 2e-4)")
    p.add_argument("--d-lr", type=float, default=0.0, help="the discriminators' learning rate (0: --lr)")
    p.add_argument("--d-norm", default="instance", choices=["instance", "none"],
                   help="discriminator normalisation: instance (the paper) or none")
    p.add_argument("--range-channel", action="store_true",
                   help="give every network each cell's range from the sensor as a second channel (not in the paper)")
    p.add_argument("--radar-window", type=float, nargs=2, default=[0.0, 1.0], metavar=("LO", "HI"),
                   help="train on radar levelled to clip((x - LO) / (HI - LO), 0, 1); export keeps it (default 0 1: off)")
    p.add_argument("--lidar-blur", type=float, default=0.0, metavar="PX",
                   help="train on LiDAR BEVs smoothed by a Gaussian of this sigma in px (default 0: off)")
    p.add_argument("--balance-sources", action="store_true",
                   help="draw the radar images of every INPUT equally often (a few real scans among simulated ones)")
    p.add_argument("--radar-only-share", type=float, default=0.0, metavar="F",
                   help="balanced, but the radar:PATH sources together get this share of the radar draws and the "
                        "recordings the rest (default 0: every source alike)")
    p.add_argument("--radar-randomise", type=float, default=0.0, metavar="F",
                   help="give this share of the recordings' radar draws another radar's look: floor, gain, beam, "
                        "range bin, speckle, scatterers, streaks (radar:PATH scans are kept; default 0: off)")
    p.add_argument("--min-structure", type=float, default=0.02,
                   help="LiDAR crops with fewer non-empty pixels are drawn again")
    p.add_argument("--resume", metavar="CHECKPOINT")
    p.add_argument("--device", help="cpu or cuda (default: cuda when available)")
    p.add_argument("--save-dataset", metavar="DATA.npz", help="also save the BEV pairs for later runs")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("self-train", help="train a generator for a new vehicle on its own recordings, in one command",
                       description="Calibrate the RECORDINGs on the raw radar, train the CycleGAN on them with the "
                                   "radar deskewed by that estimate, choose the checkpoint on held-out pairs, export it "
                                   "(OUT/generator.pt), calibrate again with it and print both results. Resumable: "
                                   "run it again to go on from the last finished stage.")
    p.add_argument("recordings", nargs="+", metavar="RECORDING",
                   help="ROS 1/2 bags, MulRan or RADIATE folders of the vehicle (radar, LiDAR; IMU and odometry help)")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--config", metavar="PARAMS.yaml", help="the vehicle's parameter file (radar.*, lidar.*, topics)")
    p.add_argument("--preset", choices=list(NET_PRESETS),
                   help="network size (default small: about 40 minutes for a 60 s drive on 2 CPU cores; "
                        "tiny: under half of that, less accurate)")
    p.add_argument("--epochs", type=int, help="training epochs (default 6)")
    p.add_argument("--iterations-per-epoch", type=int, help="iterations per epoch (default 300)")
    p.add_argument("--fresh", action="store_true", help="start again: remove what OUT holds")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_self_train)

    p = sub.add_parser("export", help="export a checkpoint's generator as a TorchScript model file",
                       description="Export the radar-to-LiDAR generator of a training checkpoint as TorchScript "
                                   "with its metadata (grid, normalisation, network, training data).")
    p.add_argument("checkpoint", metavar="CHECKPOINT")
    p.add_argument("--out", required=True, metavar="MODEL.pt")
    p.add_argument("--floor", type=float, default=0.0,
                   help="output cells at or below this (in [0, 1]) are set to 0 (default 0: off)")
    p.add_argument("--tta", type=int, default=1, choices=[1, 4, 8],
                   help="average the outputs of 4 turns (8: and flips) of the input (default 1: off)")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("evaluate-translation", help="PSNR / SSIM table of translators (the paper's Table 3)",
                       description="Compare the original, median-, Gaussian-, CNN- and CFAR-filtered radar and "
                                   "the CycleGAN checkpoints against the time-matched LiDAR BEV (PSNR, SSIM) on "
                                   "INPUTs with a known extrinsic. Writes OUT/table.md, table.csv, figure.png.")
    p.add_argument("inputs", nargs="+", metavar="INPUT", help=inputs_help)
    p.add_argument("--checkpoints", nargs="*", default=[], metavar="CHECKPOINT")
    p.add_argument("--model", nargs="+", default=[], metavar="MODEL.pt", help="exported translators to add as rows")
    p.add_argument("--extrinsic", type=float, nargs=3, metavar=("X", "Y", "YAW_DEG"),
                   help="T_lidar_radar that aligns the pairs of recordings without a ground_truth.yaml (say in "
                        "your table how it was obtained)")
    p.add_argument("--cnn-train", nargs="+", required=True, metavar="INPUT",
                   help="training data of the CNN baseline (other drives than the INPUTs it is scored on)")
    p.add_argument("--cnn-steps", type=int, default=300)
    p.add_argument("--floor", type=float, default=0.0,
                   help="for --checkpoints: output cells at or below this are set to 0 (as export --floor)")
    p.add_argument("--tta", type=int, default=1, choices=[1, 4, 8], help="for --checkpoints: as export --tta")
    p.add_argument("--config", metavar="PARAMS.yaml")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_evaluate_translation)

    p = sub.add_parser("calibrate", help="estimate T_lidar_radar (x, y, yaw) from a recording",
                       description="Calibrate a ROS 1/2 bag or a MulRan folder: pairs under t_max, deskew, "
                                   "translation, registration and running statistics. Prints the estimate; "
                                   "--output writes the result JSON (x, y, yaw, std, covariance, pairs, ...).")
    p.add_argument("input", metavar="INPUT", help="a bag (mcap, sqlite3, ROS 1) or a MulRan folder")
    p.add_argument("--config", metavar="PARAMS.yaml")
    p.add_argument("--radar-topic", help="sensor_msgs/Image, or CompressedImage (e.g. /radar/polar/compressed) "
                   "(default /radar/polar)")
    p.add_argument("--lidar-topic")
    p.add_argument("--imu-topic")
    p.add_argument("--odom-topic")
    p.add_argument("--translator", choices=["cyclegan", "none", "median", "gaussian", "cnn", "cfar"],
                   help="radar BEV translation before registration (default: calibration.translator, none)")
    p.add_argument("--model", metavar="MODEL.pt", help="translator model (cyclegan: default the shipped one; cnn)")
    p.add_argument("--method", choices=["mi", "phase"], help="default: calibration.method (mi)")
    p.add_argument("--t-max", type=float, metavar="S")
    p.add_argument("--no-deskew", action="store_true")
    p.add_argument("--output", metavar="result.json")
    p.add_argument("--plots", metavar="DIR", help="write pairs.png (Fig. 7), overlay.png (Fig. 8), convergence.png")
    p.add_argument("--ground-truth", metavar="GROUND_TRUTH.yaml",
                   help="print and plot the error against it (default: ground_truth.yaml beside a simulated bag)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("new-segment", help="'I re-mounted the radar': start a new segment of the calibration",
                       description="The estimate so far closes a segment (kept, with its pairs) and a new one "
                                   "is bootstrapped: in the running calibration node (its ~/new_segment "
                                   "service), or with --state-file in a stopped node's state file.")
    p.add_argument("--state-file", metavar="STATE.yaml", help="a stopped node's node.state_file")
    p.add_argument("--config", metavar="PARAMS.yaml", help="the node's parameter file (with --state-file)")
    p.add_argument("--node", default="/radar_lidar_calibration", help="the running node (default %(default)s)")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S")
    p.set_defaults(func=cmd_new_segment)

    p = sub.add_parser("benchmark-calibration", help="Table 4: every translator x method on drives with ground truth",
                       description="Calibrate drives with ground truth (sim:SCENE:SEED:DURATION[:RIG] specs, "
                                   "simulated in memory, or folders written by `simulate`) with every translator "
                                   "and method; writes OUT/table.md and OUT/table.csv (mean and std of x, y, yaw "
                                   "over the accepted pairs, the error against the ground truth, ms per pair).")
    p.add_argument("drives", nargs="+", metavar="DRIVE")
    p.add_argument("--translators", default="none,median,gaussian,cfar,cyclegan",
                   help="comma-separated (cyclegan, none, median, gaussian, cnn, cfar)")
    p.add_argument("--methods", default="mi,phase", help="comma-separated (mi, phase)")
    p.add_argument("--deskew", default="on", choices=["on", "off", "both"])
    p.add_argument("--model", metavar="MODEL.pt", help="CycleGAN generator (default: the shipped one)")
    p.add_argument("--cnn-model", metavar="CNN.pt", help="the CNN filter from evaluate-translation (for cnn)")
    p.add_argument("--config", metavar="PARAMS.yaml", help="parameters over the defaults (a drive's own win)")
    p.add_argument("--out", required=True, metavar="DIR")
    p.set_defaults(func=cmd_benchmark_calibration)

    p = sub.add_parser("params", help="list every parameter with its default and meaning")
    p.set_defaults(func=lambda a: print("\n".join(
        f"{n} = {s.default!r}  # {s.description}" for n, s in PARAMETERS.items())) or 0)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (DecodeError, ConfigError, OSError) as exc:
        print(f"radar-lidar-calib {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
