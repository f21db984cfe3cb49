"""Radar BEV -> LiDAR-style BEV: the exported TorchScript generator, and the filter baselines.

A model file is TorchScript (``torch.jit``) with ``metadata.json`` inside: the input
normalisation, the BEV grid it was trained for, the network config and a training-data summary.
:func:`load_translator` refuses a file that is missing, unreadable or made for another grid, with
one clear message. Every translator maps a float32 (H, W) image in [0, 1] to one in [0, 1].
"""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from .bev import BevGrid
from .errors import ConfigError

METADATA = "metadata.json"
FORMAT = "radar_lidar_calib.translator/1"
TRANSLATORS = ("cyclegan", "none", "median", "gaussian", "cnn", "cfar")


def default_model_path() -> Path:
    """The generator shipped with the package (trained on simulated drives, see docs/gan.md)."""
    return Path(__file__).resolve().parent / "models" / "default_generator.pt"


class TorchTranslator:
    """A loaded TorchScript translator: ``translator(bev)`` -> LiDAR-style BEV."""

    def __init__(self, module, metadata: dict, path: Path):
        import torch

        self.module, self.metadata, self.path = module, metadata, path
        self.device = torch.device("cpu")
        self._torch = torch

    def to(self, device: str) -> "TorchTranslator":
        self.device = self._torch.device(device)
        self.module = self.module.to(self.device)
        return self

    def __call__(self, bev: np.ndarray) -> np.ndarray:
        torch = self._torch
        x = torch.from_numpy(np.ascontiguousarray(bev, dtype=np.float32))[None, None].to(self.device)
        with torch.inference_mode():
            y = self.module(x)
        return y[0, 0].float().cpu().numpy().clip(0, 1)

    def batch(self, bevs: np.ndarray) -> np.ndarray:
        torch = self._torch
        x = torch.from_numpy(np.ascontiguousarray(bevs, dtype=np.float32))[:, None].to(self.device)
        with torch.inference_mode():
            return self.module(x)[:, 0].float().cpu().numpy().clip(0, 1)


def export_translator(module, path: str | Path, metadata: dict) -> Path:
    """Script ``module`` (image in [0, 1] -> image in [0, 1]) and save it with ``metadata``."""
    import torch

    module = module.cpu().eval()
    scripted = torch.jit.script(module)
    meta = {"format": FORMAT, "input": "float32 (N, 1, H, W) BEV in [0, 1] (radar intensity, max per cell); "
                                       "output the same size, LiDAR-style, in [0, 1]", **metadata}
    from .config import write_atomic

    return write_atomic(path, lambda f: torch.jit.save(scripted, f, _extra_files={METADATA: json.dumps(meta, indent=1)}))


def read_metadata(path: str | Path) -> dict:
    """The metadata of a model file, checked to be one of ours (:class:`ConfigError` otherwise)."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"model file {path}: not found")
    extra = {METADATA: ""}
    try:
        module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    except Exception as exc:  # torch raises RuntimeError or others for corrupt files
        raise ConfigError(f"model file {path}: not a TorchScript model ({type(exc).__name__}: "
                          f"{str(exc).splitlines()[0][:120]})") from exc
    try:
        meta = json.loads(extra[METADATA] or "{}")
    except json.JSONDecodeError as exc:
        raise ConfigError(f"model file {path}: {METADATA} is not JSON ({exc})") from exc
    if meta.get("format") != FORMAT:
        raise ConfigError(f"model file {path}: no radar_lidar_calib metadata (format = {meta.get('format')!r}; "
                          f"expected {FORMAT!r}); export it with `radar-lidar-calib export`")
    meta["_module"] = module
    return meta


def load_translator(path: str | Path, grid: BevGrid) -> TorchTranslator:
    """Load a model file for ``grid``; refuses one trained for another BEV grid."""
    meta = read_metadata(path)
    module = meta.pop("_module")
    g = meta.get("grid", {})
    want = {"rows": grid.rows, "cols": grid.cols, "resolution": grid.resolution}
    got = {k: g.get(k) for k in want}
    if got["rows"] != want["rows"] or got["cols"] != want["cols"] or \
            not np.isclose(float(got["resolution"] or 0), want["resolution"]):
        raise ConfigError(f"model file {path}: trained for a {got['rows']} x {got['cols']} BEV at "
                          f"{got['resolution']} m/px, but bev.size / bev.resolution configure "
                          f"{want['rows']} x {want['cols']} at {want['resolution']} m/px; train a model for this "
                          "grid or set the parameters to the model's")
    return TorchTranslator(module.eval(), meta, Path(path))


# --------------------------------------------------------------------------- filter baselines


def median_filter(bev: np.ndarray, size: int = 5) -> np.ndarray:
    """The median-filtered radar (Table 3), OpenCV ``medianBlur`` on the 8-bit image."""
    img = np.clip(np.round(bev * 255), 0, 255).astype(np.uint8)
    return cv2.medianBlur(img, size).astype(np.float32) / 255.0


def gaussian_filter(bev: np.ndarray, sigma: float = 1.5) -> np.ndarray:
    """The Gaussian-filtered radar (Table 3)."""
    return cv2.GaussianBlur(bev.astype(np.float32), (0, 0), sigma)


def cfar_filter(bev: np.ndarray, guard: int = 2, train: int = 6, scale: float = 4.5) -> np.ndarray:
    """2D cell-averaging CFAR: a cell stays (its intensity) where it exceeds ``scale`` times the mean
    of the training ring (a (2 train + 2 guard + 1)^2 box minus the guard box), else 0.

    Standard radar practice the paper did not compare against; the mean is over cells with any
    return, so the empty cells of forward propagation do not lower the threshold. For an
    exponential (speckle) floor ``scale`` 4.5 would let e^-4.5 (1 %) of it through; on forward-
    propagated BEVs, whose floor is a max over many samples, far less passes: it keeps isolated
    strong targets (the ``lit`` column of ``evaluate-translation`` shows how few).
    """
    img = bev.astype(np.float32)
    occupied = (img > 0).astype(np.float32)
    outer, inner = 2 * (train + guard) + 1, 2 * guard + 1

    def box(a, k):
        return cv2.boxFilter(a, -1, (k, k), normalize=False, borderType=cv2.BORDER_CONSTANT)

    total = box(img, outer) - box(img, inner)
    count = box(occupied, outer) - box(occupied, inner)
    mean = np.divide(total, count, out=np.zeros_like(total), where=count > 0)
    return np.where(img > scale * mean, img, 0.0).astype(np.float32)


def make_translator(name: str, grid: BevGrid, model: str | Path | None = None):
    """A callable BEV -> BEV for ``--translator`` (cyclegan and cnn load a model file)."""
    if name not in TRANSLATORS:
        raise ConfigError(f"translator {name!r} is not one of {TRANSLATORS}")
    if name == "none":
        return lambda bev: bev.astype(np.float32)
    if name == "median":
        return median_filter
    if name == "gaussian":
        return gaussian_filter
    if name == "cfar":
        return cfar_filter
    if model is None:
        if name == "cnn":
            raise ConfigError("translator 'cnn' needs --model (a CNN filter exported by evaluate-translation)")
        model = default_model_path()
    return load_translator(model, grid)
