"""Export a trained radar-to-LiDAR generator as a TorchScript model file with its metadata."""
from __future__ import annotations

import json
from pathlib import Path

from ..translate import export_translator
from .networks import SCALE, Generator, NetworkConfig, Translator, parameter_count
from .train import load_checkpoint


def export_checkpoint(checkpoint: str | Path, out: str | Path) -> Path:
    """The checkpoint's G (radar -> LiDAR) wrapped in :class:`Translator`, scripted, with metadata:
    the grid it was trained for, the network config, the training config and data summary."""
    state = load_checkpoint(checkpoint)
    net = NetworkConfig(**json.loads(state["network"]))
    gen = Generator(net)
    gen.load_state_dict({k[2:]: v for k, v in state["generators"].items() if k.startswith("G.")})
    data = json.loads(state["data"])
    rows, cols, res = data["grid"]
    meta = {"grid": {"rows": int(rows), "cols": int(cols), "resolution": float(res)},
            "normalisation": f"input x in [0, 1] is mapped to {SCALE} (2 x - 1) for the generator; its tanh "
                             f"output y to (y / {SCALE} + 1) / 2, clamped to [0, 1]; sizes not a multiple of 4 "
                             "are reflect-padded and cropped back",
            "network": {**net.to_dict(), "parameters": parameter_count(gen)},
            "training": {**json.loads(state["config"]), "epoch": int(state["epoch"])},
            "data": data, "checkpoint": str(checkpoint)}
    return export_translator(Translator(gen), out, meta)
