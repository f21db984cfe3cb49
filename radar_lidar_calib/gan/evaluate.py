"""Table 3: image quality of translated radar against the time-matched LiDAR BEV (PSNR, SSIM).

Rows: the original radar, median- and Gaussian-filtered radar, a CNN-filtered radar (a small
supervised denoising CNN trained on aligned pairs, the paper's "CNN" row), a CFAR-filtered radar
(not in the paper), an empty image (the score of predicting nothing, since LiDAR BEVs are mostly
empty), and the CycleGAN at each checkpoint given. Every image is compared in the
LiDAR frame (the radar BEV warped by the known extrinsic) with scikit-image's
``peak_signal_noise_ratio`` and ``structural_similarity`` at ``data_range=1``.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .data import BevDataset
from ..translate import cfar_filter, gaussian_filter, median_filter


def quality(pred: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """(PSNR dB, SSIM) of images in [0, 1]."""
    from skimage.metrics import peak_signal_noise_ratio, structural_similarity

    pred, target = np.clip(pred.astype(np.float64), 0, 1), target.astype(np.float64)
    return (float(peak_signal_noise_ratio(target, pred, data_range=1.0)),
            float(structural_similarity(target, pred, data_range=1.0)))


def blurred_ncc(pred: np.ndarray, target: np.ndarray, sigma: float = 1.0) -> float:
    """NCC of two images in [0, 1] blurred by ``sigma`` px: how well a translation lines up with the
    LiDAR BEV in the registration's own terms (PSNR and SSIM reward drawing nothing on a 99 %
    empty LiDAR BEV; this does not: an empty image scores 0)."""
    import cv2

    from ..register import ncc

    a, b = (cv2.GaussianBlur(np.asarray(img, np.float32), (0, 0), sigma) for img in (pred, target))
    return float(ncc(a, b))


class DenoiserCNN(nn.Module):
    """The CNN baseline: a few 3 x 3 convolutions, image in [0, 1] -> image in [0, 1]."""

    def __init__(self, width: int = 16, layers: int = 4):
        super().__init__()
        mods, ch = [], 1
        for _ in range(layers - 1):
            mods += [nn.Conv2d(ch, width, 3, padding=1), nn.ReLU(True)]
            ch = width
        mods += [nn.Conv2d(ch, 1, 3, padding=1), nn.Sigmoid()]
        self.net = nn.Sequential(*mods)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def train_cnn_filter(dataset: BevDataset, steps: int = 300, seed: int = 0, crop: int = 128) -> DenoiserCNN:
    """Supervised on aligned pairs: radar (in the LiDAR frame) -> LiDAR, mean squared error (what
    PSNR measures, so the strongest baseline for it; an L1 loss collapses to an empty image on
    LiDAR BEVs, which are 99 % empty), Adam 1e-3."""
    if not dataset.has_aligned:
        raise ValueError("the CNN baseline needs aligned pairs (a known extrinsic)")
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    model = DenoiserCNN()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    h, w = dataset.radar.shape[1:]
    c = min(crop, h, w)
    for _ in range(steps):
        idx = rng.integers(0, len(dataset), 4)
        r0, c0 = rng.integers(0, h - c + 1), rng.integers(0, w - c + 1)
        x = torch.from_numpy(dataset.aligned[idx, r0:r0 + c, c0:c0 + c].astype(np.float32) / 255)[:, None]
        y = torch.from_numpy(dataset.lidar[idx, r0:r0 + c, c0:c0 + c].astype(np.float32) / 255)[:, None]
        loss = nn.functional.mse_loss(model(x), y)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return model.eval()


def _apply(model: nn.Module, images: np.ndarray) -> np.ndarray:
    with torch.inference_mode():
        out = [model(torch.from_numpy(img.astype(np.float32))[None, None])[0, 0].numpy() for img in images]
    return np.array(out)


def evaluate(dataset: BevDataset, models: dict, cnn: nn.Module | None = None) -> list[dict]:
    """Table 3 rows on ``dataset``'s aligned pairs: {"method", "psnr", "ssim", "n"} each.

    ``models``: {row name: callable (N, H, W) -> (N, H, W)} for translated rows (e.g. CycleGAN epochs).
    """
    if not dataset.has_aligned:
        raise ValueError("evaluation needs aligned pairs (radar warped by a known extrinsic)")
    radar = dataset.aligned.astype(np.float32) / 255
    lidar = dataset.lidar.astype(np.float32) / 255
    rows = {"original radar": radar,
            "median-filtered radar": np.array([median_filter(r) for r in radar]),
            "Gaussian-filtered radar": np.array([gaussian_filter(r) for r in radar]),
            "CFAR-filtered radar": np.array([cfar_filter(r) for r in radar])}
    if cnn is not None:
        rows["CNN-filtered radar"] = _apply(cnn, radar)
    # the floor any translator must clear: LiDAR BEVs are mostly empty, and PSNR and SSIM reward that
    rows["empty image (all zeros)"] = np.zeros_like(radar)
    for name, fn in models.items():
        rows[name] = fn(radar)
    table = []
    for name, images in rows.items():
        scores = np.array([quality(p, t) + (blurred_ncc(p, t),) for p, t in zip(images, lidar)])
        table.append({"method": name, "psnr": float(scores[:, 0].mean()), "ssim": float(scores[:, 1].mean()),
                      "ncc": float(scores[:, 2].mean()), "lit": float((np.asarray(images) > 0.1).mean()),
                      "n": len(images)})
    table.append({"method": "LiDAR BEV (the target)", "psnr": float("inf"), "ssim": 1.0, "ncc": 1.0,
                  "lit": float((lidar > 0.1).mean()), "n": len(lidar)})
    return table


def write_table(rows: list[dict], out_dir: str | Path) -> tuple[Path, Path]:
    """``table.md`` (markdown, best in bold) and ``table.csv``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    scored = [r for r in rows if np.isfinite(r["psnr"])]
    best_p, best_s = max(r["psnr"] for r in scored), max(r["ssim"] for r in scored)
    best_n = max((r.get("ncc", -1.0) for r in scored), default=-1.0)
    lines = ["| | PSNR (dB) | SSIM | NCC (blurred 1 px) | lit (% of pixels > 0.1) |", "|---|---|---|---|---|"]
    for r in rows:
        if not np.isfinite(r["psnr"]):
            lines.append(f"| {r['method']} | | | | {100 * r['lit']:.2f} |")
            continue
        p = f"**{r['psnr']:.2f}**" if r["psnr"] == best_p else f"{r['psnr']:.2f}"
        s = f"**{r['ssim']:.4f}**" if r["ssim"] == best_s else f"{r['ssim']:.4f}"
        n = "" if "ncc" not in r else (f"**{r['ncc']:.3f}**" if r["ncc"] == best_n else f"{r['ncc']:.3f}")
        lines.append(f"| {r['method']} | {p} | {s} | {n} | {100 * r['lit']:.2f} |")
    md = out_dir / "table.md"
    md.write_text("\n".join(lines) + "\n")
    csv_path = out_dir / "table.csv"
    with csv_path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["method", "psnr", "ssim", "ncc", "lit", "n"])
        w.writeheader()
        w.writerows(rows)
    return md, csv_path


def figure(dataset: BevDataset, translate, target: str | Path, index: int | None = None) -> Path:
    """Like Fig. 6: radar, LiDAR and translated radar of one aligned pair, side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    i = len(dataset) // 2 if index is None else index
    radar = dataset.aligned[i].astype(np.float32) / 255
    panels = [("radar BEV (in the LiDAR frame)", radar), ("LiDAR BEV", dataset.lidar[i] / 255.0),
              ("translated radar (CycleGAN)", translate(radar[None])[0])]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.6))
    for ax, (title, img) in zip(axes, panels):
        ax.imshow(img, cmap="gray", vmin=0, vmax=1)
        ax.set_title(title, fontsize=10)
        ax.axis("off")
    fig.tight_layout()
    Path(target).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(target, dpi=70)
    plt.close(fig)
    return Path(target)


def row_name(rows: dict, label: str, path) -> str:
    """``CycleGAN (label)``, or ``CycleGAN (path)`` where ``rows`` holds that name already (two runs'
    epoch 5, two models called generator.pt): no row silently replaces another."""
    name = f"CycleGAN ({label})"
    return f"CycleGAN ({path})" if name in rows else name


def generator_rows(checkpoints, device: str = "cpu", grid=None, floor: float = 0.0, tta: int = 1) -> dict:
    """{"CycleGAN (epoch N)": callable} of each checkpoint's radar-to-LiDAR generator; with
    ``grid`` (rows, cols, resolution), checkpoints trained for another BEV grid are refused."""
    from .networks import Generator, NetworkConfig, Translator
    from .train import load_checkpoint, radar_generator_state

    rows = {}
    for path in checkpoints:
        state = load_checkpoint(path)
        trained = json.loads(state["data"])["grid"]
        if grid is not None and (int(trained[0]), int(trained[1])) != (int(grid[0]), int(grid[1])) or \
                grid is not None and not np.isclose(float(trained[2]), float(grid[2])):
            raise ValueError(f"checkpoint {path}: trained for a {trained[0]:g} x {trained[1]:g} BEV at "
                             f"{trained[2]:g} m/px, the data is {grid[0]} x {grid[1]} at {grid[2]} m/px")
        gen = Generator(NetworkConfig(**json.loads(state["network"])))
        gen.load_state_dict(radar_generator_state(state))
        window = tuple(json.loads(state["config"]).get("radar_window", (0.0, 1.0))) if "config" in state else (0.0, 1.0)
        model = Translator(gen, floor=floor, window=window, tta=tta, resolution=float(trained[2])).eval()

        def run(images, model=model):
            with torch.inference_mode():
                return model(torch.from_numpy(images.astype(np.float32))[:, None])[:, 0].numpy()

        rows[row_name(rows, f"epoch {int(state['epoch'])}", path)] = run
    return rows
