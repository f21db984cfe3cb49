"""Export a trained radar-to-LiDAR generator as a TorchScript model file with its metadata."""
from __future__ import annotations

import json
from pathlib import Path

from .networks import Generator, NetworkConfig, parameter_count, SCALE, Translator
from .train import load_checkpoint, radar_generator_state
from ..translate import export_translator


def export_checkpoint(checkpoint: str | Path, out: str | Path, floor: float = 0.0, tta: int = 1) -> Path:
    """The checkpoint's G (radar -> LiDAR) wrapped in :class:`Translator`, scripted, with metadata:
    the grid it was trained for, the network config, the training config and data summary.
    ``floor`` > 0: output cells at or below it are set to 0; ``tta`` 4 or 8: the outputs of the input's
    turns (and flips) are averaged first (see :class:`Translator`)."""
    state = load_checkpoint(checkpoint)
    net = NetworkConfig(**json.loads(state["network"]))
    gen = Generator(net)
    gen.load_state_dict(radar_generator_state(state))
    data = json.loads(state["data"])
    window = tuple(json.loads(state["config"]).get("radar_window", (0.0, 1.0)))
    rows, cols, res = data["grid"]
    meta = {"grid": {"rows": int(rows), "cols": int(cols), "resolution": float(res)},
            "normalisation": (f"input levelled to clip((x - {window[0]:g}) / ({window[1]:g} - {window[0]:g}), 0, 1); "
                              if tuple(window) != (0.0, 1.0) else "") +
                             f"input x in [0, 1] is mapped to {SCALE} (2 x - 1) for the generator; its tanh "
                             f"output y to (y / {SCALE} + 1) / 2, clamped to [0, 1]; sizes not a multiple of 4 "
                             "are reflect-padded and cropped back" +
                             (f"; the outputs of {tta} turns/flips of the input are averaged" if tta > 1 else "") +
                             (f"; output cells <= {floor:g} are set to 0" if floor > 0 else "") +
                             ("; a second channel, each cell's range from the sensor at the image centre "
                              "(0 .. 100 m to -1 .. 1), is made inside" if net.range_channel else ""),
            "floor": float(floor), "tta": int(tta), "radar_window": list(window),
            "weights": "moving average (--ema)" if "ema_G" in state else "the last step's",
            "network": {**net.to_dict(), "parameters": parameter_count(gen)},
            "training": {**json.loads(state["config"]), "epoch": int(state["epoch"])},
            "data": data, "checkpoint": str(checkpoint)}
    return export_translator(Translator(gen, floor=floor, window=window, tta=tta, resolution=float(res)), out, meta)
