"""CycleGAN training (paper §3.3, §4.1): G: radar (X) -> LiDAR (Y), F: Y -> X, with PatchGAN D_X, D_Y.

Loss of the generators, per iteration::

    L = L_GAN(G, D_Y) + L_GAN(F, D_X) + cycle_weight * L_cyc + identity_weight * L_identity

- ``L_GAN``: the paper's log form (eq. 2-3, ``gan_mode: log``, binary cross-entropy on logits;
  the generators minimise -log D(G(x)), the usual non-saturating form of eq. 2's min-max) or
  the CycleGAN reference's least squares (``lsgan``, the default);
- ``L_cyc`` (eq. 4): ||F(G(x)) - x||_1 + ||G(F(y)) - y||_1, weight 10 as the paper;
- ``L_identity`` (eq. 5): ||G(y) - y||_1 + ||F(x) - x||_1. The paper says "identity loss is set
  as 2"; we read that as the weight of eq. (5) in L (``identity_weight`` = 2). In the reference
  code's terms (identity weight = lambda_identity x lambda_A) that is lambda_identity = 0.2, not
  its default 0.5.
- ``L_shift`` (ours, ``shift_weight``): |content_shift(G(x), x)| + |content_shift(F(y), y)|, px. A
  translation must draw the scene where the input has it; an unpaired CycleGAN is free to move it
  (a shift in G and the opposite one in F keep the cycle), and any such move is a bias of the
  calibration (docs/gan.md: the self-trained generators' along-track shift).
- ``L_teacher`` (ours, ``teacher``/``teacher_weight``): ||G(x) - T(x)||_1 on the radar crops of
  recordings (not of ``radar:`` sources), T an exported generator (knowledge distillation,
  Hinton et al. 2015). It keeps what T draws for the radar it was trained on while the GAN terms
  fit G to the real scans T was never shown; ``teacher_init`` also starts G from T's weights.

Discriminators: 0.5 (L(D(real), 1) + L(D(fake), 0)) with fakes drawn from a 50-image pool. Adam
(2e-4, betas 0.5 / 0.999), constant for the first half of the epochs, then linearly to zero.
N(0, 0.02) init, seeded. ``ema`` > 0 also keeps an exponential moving average of G's weights
(decay ``ema`` per iteration; Yazici et al. 2019), which export and evaluation then take as the
radar-to-LiDAR generator (:func:`radar_generator_state`). Random crops with random 90-degree
turns and flips. Checkpoints are plain tensors and numbers (``torch.load(weights_only=True)``);
``resume`` continues one. Data-parallel with torch.distributed when launched by ``torchrun``
(gloo on CPU, nccl on CUDA): each rank trains on its share of the radar images and gradients are
averaged (DDP).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
import io
import json
import math
import os
from pathlib import Path
import random

import numpy as np
import torch
from torch import nn

from .data import BevDataset
from .networks import Discriminator, Generator, init_weights, NetworkConfig, PRESETS, range_image, SCALE
from ..config import write_atomic


@dataclass
class TrainConfig:
    preset: str = "tiny"
    epochs: int = 10
    batch_size: int = 1
    crop: int = 128
    lr: float = 2e-4
    d_lr: float = 0.0                  # the discriminators' learning rate (0: ``lr``, as the paper)
    beta1: float = 0.5
    gan_mode: str = "lsgan"
    cycle_weight: float = 10.0
    identity_weight: float = 2.0
    shift_weight: float = 0.0          # weight of L_shift (px): a translation that moves the content (0: off)
    pool_size: int = 50
    seed: int = 0
    iterations_per_epoch: int = 0      # 0: one pass over the radar images
    balance_sources: bool = False      # radar images drawn so that each source is drawn equally often
    radar_only_share: float = 0.0      # > 0: balanced, the radar-only sources' share of the draws (0: as any)
    min_structure: float = 0.02        # LiDAR crops with fewer non-empty pixels are drawn again (up to 10 times)
    lidar_blur: float = 0.0            # px: LiDAR BEVs smoothed by a Gaussian of this sigma for training (0: off)
    radar_window: tuple = (0.0, 1.0)   # radar images levelled to clip((x - lo) / (hi - lo), 0, 1) (kept by export)
    radar_randomise: float = 0.0       # share of the recordings' radar draws given another radar's look (randomised_radar)
    ema: float = 0.0                   # per-iteration decay of a moving average of G's weights (0: off)
    teacher: str = ""                  # exported generator that G follows on the recordings' radar (L_teacher; "": off)
    teacher_weight: float = 10.0       # weight of L_teacher
    teacher_init: bool = False         # G starts from the teacher's weights
    network: dict = field(default_factory=dict)  # overrides of the preset's NetworkConfig

    def network_config(self) -> NetworkConfig:
        if self.preset not in PRESETS:
            raise ValueError(f"preset {self.preset!r} is not one of {tuple(PRESETS)}")
        return NetworkConfig(**{**PRESETS[self.preset].to_dict(), **self.network})


class ImagePool:
    """The reference's history of generated images: half the time a stored one is returned instead."""

    def __init__(self, size: int, rng: random.Random):
        self.size, self.images, self.rng = size, [], rng

    def query(self, images: torch.Tensor) -> torch.Tensor:
        if self.size == 0:
            return images
        out = []
        for img in images.detach():
            img = img[None]
            if len(self.images) < self.size:
                self.images.append(img)
                out.append(img)
            elif self.rng.random() > 0.5:
                k = self.rng.randrange(self.size)
                out.append(self.images[k].clone())
                self.images[k] = img
            else:
                out.append(img)
        return torch.cat(out)


class Generators(nn.Module):
    """G and F in one module, so one data-parallel wrapper runs a whole generator step."""

    def __init__(self, config: NetworkConfig):
        super().__init__()
        self.G, self.F = Generator(config), Generator(config)

    def forward(self, x, y, rx=None, ry=None):
        """x, y: radar and LiDAR crops; rx, ry: their range channels (None without)."""
        G, F = self.G, self.F
        fake_y, fake_x = G(_with(x, rx)), F(_with(y, ry))
        return fake_y, fake_x, F(_with(fake_y, rx)), G(_with(fake_x, ry)), G(_with(y, ry)), F(_with(x, rx))


def _with(image: torch.Tensor, channel) -> torch.Tensor:
    """``image`` with its range channel appended (unchanged when there is none)."""
    return image if channel is None else torch.cat([image, channel], 1)


class Discriminators(nn.Module):
    def __init__(self, config: NetworkConfig):
        super().__init__()
        self.D_X, self.D_Y = Discriminator(config), Discriminator(config)

    def forward(self, x, y):
        return self.D_X(x), self.D_Y(y)


def _smoothed(images: torch.Tensor, sigma: float) -> torch.Tensor:
    """(N, 1, H, W) smoothed by a Gaussian of ``sigma`` px (reflected at the borders)."""
    half = max(1, int(3 * sigma + 0.5))
    t = torch.arange(-half, half + 1, dtype=images.dtype, device=images.device)
    k = torch.exp(-0.5 * (t / sigma) ** 2)
    k = k / k.sum()
    out = nn.functional.pad(images, (half, half, half, half), mode="reflect")
    out = nn.functional.conv2d(out, k.view(1, 1, 1, -1))
    return nn.functional.conv2d(out, k.view(1, 1, -1, 1))


def content_shift(a: torch.Tensor, b: torch.Tensor, sigma: float = 1.0) -> torch.Tensor:
    """Where ``a``'s content lies against ``b``'s, (N, 2) px along rows and columns (a(p) ~ b(p - s)):
    the peak of their normalised cross-correlation over one-pixel shifts, refined by a parabola per
    axis (within +-1 px; it reads small shifts of smooth images as about 0.8 of themselves), after both
    are smoothed by ``sigma`` px. a, b: (N, 1, H, W). Differentiable; zero for a = b."""
    a, b = _smoothed(a.float(), sigma), _smoothed(b.float(), sigma)
    a, b = a - a.mean((2, 3), keepdim=True), b - b.mean((2, 3), keepdim=True)
    norm = torch.sqrt(a.square().sum((1, 2, 3)) * b.square().sum((1, 2, 3))) + 1e-6
    c0 = (a * b).sum((1, 2, 3)) / norm
    out = []
    for axis in (2, 3):  # sum_p a(p) b(p - d) for d = +-1 along the axis, over every pair that exists
        n = a.shape[axis]
        plus = (a.narrow(axis, 1, n - 1) * b.narrow(axis, 0, n - 1)).sum((1, 2, 3)) / norm
        minus = (a.narrow(axis, 0, n - 1) * b.narrow(axis, 1, n - 1)).sum((1, 2, 3)) / norm
        curvature = torch.clamp(2 * c0 - minus - plus, min=1e-3)
        out.append(torch.clamp((plus - minus) / (2 * curvature), -1.0, 1.0))
    return torch.stack(out, 1)


def gan_loss(mode: str):
    """The adversarial loss on logits: ``log`` (eq. 2-3) or ``lsgan``."""
    if mode == "log":
        bce = nn.BCEWithLogitsLoss()
        return lambda pred, real: bce(pred, torch.full_like(pred, 1.0 if real else 0.0))
    if mode == "lsgan":
        mse = nn.MSELoss()
        return lambda pred, real: mse(pred, torch.full_like(pred, 1.0 if real else 0.0))
    raise ValueError(f"gan_mode {mode!r} is not 'log' or 'lsgan'")


def _augment(img: np.ndarray, crop: int, rng: np.random.Generator, extra: np.ndarray | None = None):
    """A random square crop of ``img`` (H, W), turned by a random multiple of 90 degrees and maybe
    mirrored; and the same of ``extra`` (H, W) when given (else None)."""
    h, w = img.shape
    c = min(crop, h, w) // 4 * 4
    r0, c0 = rng.integers(0, h - c + 1), rng.integers(0, w - c + 1)
    turns, flip = rng.integers(4), rng.random() < 0.5

    def view(a):
        out = np.rot90(a[r0:r0 + c, c0:c0 + c], turns)
        return out[:, ::-1] if flip else out

    return view(img), (None if extra is None else view(extra))


def smeared_polar(polar: np.ndarray, beam: float, cell: float) -> np.ndarray:
    """A polar image (rows: azimuths over the full circle, columns: range bins) smoothed by Gaussians
    of ``beam`` rows and ``cell`` columns (sigmas); the azimuth wraps round at 0/360 deg, the range
    is reflected at its ends. Float32, the same shape."""
    import cv2

    pad = int(3 * beam + 0.5)
    wrapped = cv2.copyMakeBorder(np.asarray(polar, dtype=np.float32), pad, pad, 0, 0, cv2.BORDER_WRAP)
    smeared = cv2.GaussianBlur(wrapped, (1 + 2 * int(3 * cell + 0.5), 1 + 2 * pad),
                               sigmaX=max(cell, 1e-3), sigmaY=max(beam, 1e-3), borderType=cv2.BORDER_REFLECT)
    return smeared[pad:pad + polar.shape[0]]


def randomised_radar(bev: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A radar BEV (uint8, 8-bit dB-like intensity, the sensor at the image centre) as another radar
    might have seen it, made in polar coordinates: a random noise floor and gain (a cut and a
    contrast on the dB scale), small discrete scatterers, the smear of a wider beam along the azimuth
    and of a coarser bin along the range, multiplicative speckle, and radial streaks (interference,
    a saturated receiver) fading with range. Float in [0, 255], the same shape."""
    import cv2

    h, w = bev.shape
    centre, radius = ((w - 1) / 2.0, (h - 1) / 2.0), float(np.hypot(h, w) / 2.0)
    bins, beams = int(np.ceil(radius)), 720  # 0.5 deg azimuths
    polar = cv2.warpPolar(bev.astype(np.float32), (bins, beams), centre, radius,
                          cv2.WARP_POLAR_LINEAR | cv2.WARP_FILL_OUTLIERS)
    polar = np.maximum(polar - rng.uniform(-15.0, 30.0), 0.0) * rng.uniform(0.8, 1.5)  # floor, gain
    count = rng.poisson(rng.uniform(0.0, 0.006) * polar.size)
    polar.flat[rng.integers(0, polar.size, count)] += rng.uniform(40.0, 160.0, count).astype(np.float32)
    beam, cell = rng.uniform(0.0, 2.5), rng.uniform(0.0, 0.8)  # sigmas: azimuths (0.5 deg), range bins
    if beam > 0.3 or cell > 0.3:
        polar = smeared_polar(polar, beam, cell)
    polar *= rng.gamma(8.0, 1.0 / 8.0, polar.shape).astype(np.float32) ** rng.uniform(0.0, 1.0)
    streaks = rng.integers(0, rng.integers(1, 60))
    if streaks:
        fade = np.exp(-np.arange(bins, dtype=np.float32) / rng.uniform(20.0, 200.0))
        polar[rng.integers(0, beams, streaks)] += rng.uniform(15.0, 90.0, (streaks, 1)).astype(np.float32) * fade
    return cv2.warpPolar(np.clip(polar, 0.0, 255.0), (w, h), centre, radius,
                         cv2.WARP_POLAR_LINEAR | cv2.WARP_INVERSE_MAP | cv2.WARP_FILL_OUTLIERS)


def _batch(images: np.ndarray, idx, crop: int, rng, min_structure: float = 0.0, window=(0.0, 1.0),
           blur: float = 0.0, ranges: np.ndarray | None = None, randomise=None):
    """Augmented crops (N, 1, c, c) in [-SCALE, SCALE]; with ``min_structure``, crops that are nearly
    empty (a LiDAR BEV's open ground) are drawn again, so that the discriminator sees what LiDAR
    structure looks like and an all-black output cannot pass for a LiDAR image. With ``ranges``
    (H, W, see :func:`.networks.range_image`) also the same crops of it (else None). ``randomise``:
    per image of ``idx``, whether it becomes a :func:`randomised_radar` before it is cropped."""
    crops, rcrops = [], []
    for k, i in enumerate(idx):
        image = randomised_radar(images[i], rng) if randomise is not None and randomise[k] else images[i]
        for _ in range(10):
            c, rc = _augment(image, crop, rng, ranges)
            if min_structure <= 0 or (c > 0).mean() >= min_structure:
                break
        rcrops.append(rc)
        if blur > 0:
            import cv2

            c = cv2.GaussianBlur(np.ascontiguousarray(c, dtype=np.float32), (0, 0), blur,
                                 borderType=cv2.BORDER_REFLECT)
        crops.append(c)
    arr = np.stack(crops).astype(np.float32) / 255.0
    lo, hi = float(window[0]), float(window[1])
    if lo != 0.0 or hi != 1.0:
        arr = np.clip((arr - lo) / (hi - lo), 0.0, 1.0)
    out = (torch.from_numpy(np.ascontiguousarray(arr))[:, None] * 2 - 1) * SCALE
    if ranges is None:
        return out, None
    return out, torch.from_numpy(np.ascontiguousarray(np.stack(rcrops), dtype=np.float32))[:, None]


def dataset_ranges(dataset: BevDataset) -> np.ndarray:
    """(H, W) range channel of the dataset's grid, the sensor at the image centre."""
    rows, cols, res = dataset.grid
    return range_image(int(rows), int(cols), float(res), (rows - 1) / 2.0, (cols - 1) / 2.0)[0, 0].numpy()


def source_weights(dataset: BevDataset, radar_only_share: float = 0.0) -> np.ndarray:
    """Probabilities over the radar images that draw every source equally often (a few real scans
    among many simulated ones); with ``radar_only_share`` in (0, 1), the ``radar:`` sources together
    get that share of the draws and the recordings the rest, each source of a group equally."""
    counts = np.bincount(dataset.source, minlength=max(1, int(dataset.source.max(initial=0)) + 1))
    w = 1.0 / counts[dataset.source]
    only = radar_only(dataset)
    if 0.0 < radar_only_share < 1.0 and only.any() and not only.all():
        w = np.where(only, radar_only_share * w / w[only].sum(), (1.0 - radar_only_share) * w / w[~only].sum())
    return w / w.sum()


def radar_only(dataset: BevDataset) -> np.ndarray:
    """Per radar image: whether it comes from a ``radar:`` (radar-only) source."""
    return np.array([str(name).startswith("radar:") for name in dataset.sources] + [False], bool)[
        np.minimum(dataset.source, len(dataset.sources))]


def _distributed():
    """(rank, world size) from torchrun's environment, initialising the process group."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1
    import torch.distributed as dist

    if not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return dist.get_rank(), world


def lr_factor(epoch: int, epochs: int) -> float:
    """Learning-rate factor of ``epoch`` (0-based): 1 for the first half, then linearly toward 0."""
    half = max(1, epochs // 2)
    return 1.0 if epoch < half else (epochs - epoch) / (epochs - half + 1)


def train(dataset: BevDataset, out_dir: str | Path, config: TrainConfig = TrainConfig(), resume: str | None = None,
          progress: bool = True, device: str | None = None, log=print) -> dict:
    """Train on ``dataset``; writes ``out_dir/checkpoint_epoch_N.pt`` and ``latest.pt``; returns the history."""
    rank, world = _distributed()
    device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
    if device.type == "cuda" and world > 1:
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
        torch.cuda.set_device(device)
    torch.manual_seed(config.seed)
    net_cfg = config.network_config()
    if not 0.0 <= config.radar_only_share < 1.0:
        raise ValueError(f"radar_only_share (--radar-only-share) is {config.radar_only_share:g}: give a share in [0, 1)")
    if not 0.0 <= config.radar_randomise <= 1.0:
        raise ValueError(f"radar_randomise (--radar-randomise) is {config.radar_randomise:g}: give a share in [0, 1]")
    if not 0.0 <= config.ema < 1.0:
        raise ValueError(f"ema (--ema) is {config.ema:g}: give a decay in [0, 1), e.g. 0.999 (0: off)")
    gens, discs = Generators(net_cfg), Discriminators(net_cfg)
    init_weights(gens)
    init_weights(discs)
    teacher = _teacher(config, net_cfg, dataset.grid) if config.teacher else None
    if teacher is not None and config.teacher_init:
        gens.G.load_state_dict(teacher.state_dict())
    opt_g = torch.optim.Adam(gens.parameters(), lr=config.lr, betas=(config.beta1, 0.999))
    d_lr = config.d_lr or config.lr
    opt_d = torch.optim.Adam(discs.parameters(), lr=d_lr, betas=(config.beta1, 0.999))
    start_epoch, history = 0, []
    if resume:
        state = load_checkpoint(resume)
        if NetworkConfig(**json.loads(state["network"])).to_dict() != net_cfg.to_dict():  # older files: defaults
            raise ValueError(f"--resume {resume}: trained with network {json.loads(state['network'])}, "
                             f"not the {net_cfg.to_dict()} of --preset {config.preset}")
        gens.load_state_dict(state["generators"])
        discs.load_state_dict(state["discriminators"])
        opt_g.load_state_dict(state["opt_g"])
        opt_d.load_state_dict(state["opt_d"])
        start_epoch, history = int(state["epoch"]), json.loads(state["history"])
    ema = None
    if config.ema > 0:  # G's moving average, started from G's weights (or the checkpoint's average)
        start = (state.get("ema_G") if resume else None) or gens.G.state_dict()
        ema = {k: v.detach().clone().float() for k, v in start.items()}
    gens.to(device)
    discs.to(device)
    if teacher is not None:
        teacher.to(device)
    g_step, d_step = gens, discs
    if world > 1:
        from torch.nn.parallel import DistributedDataParallel as DDP

        ids = [device.index] if device.type == "cuda" else None
        g_step, d_step = DDP(gens, device_ids=ids), DDP(discs, device_ids=ids)
    use_amp = device.type == "cuda"
    scaler = torch.amp.GradScaler("cuda", enabled=use_amp)
    criterion = gan_loss(config.gan_mode)
    # one history of generated images for the whole run, as the reference keeps (saved with the checkpoints)
    pool_x, pool_y = ImagePool(config.pool_size, random.Random()), ImagePool(config.pool_size, random.Random())
    if resume:
        pool_x.images = list(state.get("pool_x", torch.zeros(0, 1, 1, 1)).to(device)[:, None].unbind(0)) \
            if len(state.get("pool_x", [])) else []
        pool_y.images = list(state.get("pool_y", torch.zeros(0, 1, 1, 1)).to(device)[:, None].unbind(0)) \
            if len(state.get("pool_y", [])) else []
        if "scaler" in state and use_amp:
            scaler.load_state_dict(state["scaler"])
    l1 = nn.L1Loss()
    out_dir = Path(out_dir)
    if rank == 0:
        out_dir.mkdir(parents=True, exist_ok=True)
    n, n_lidar = len(dataset.radar), len(dataset.lidar)
    if n < world or n_lidar == 0:
        raise ValueError(f"the training dataset holds {n} radar and {n_lidar} LiDAR BEVs: it needs at least "
                         f"{world} radar image(s) (one per process) and one LiDAR image")
    per_epoch = config.iterations_per_epoch or math.ceil(n / (config.batch_size * world))
    weights = (source_weights(dataset, config.radar_only_share)
               if config.balance_sources or config.radar_only_share > 0 else None)
    ranges = dataset_ranges(dataset) if net_cfg.range_channel else None
    recorded = ~radar_only(dataset)
    simulated = recorded if config.radar_randomise > 0 else None  # real radar-only scans stay as they are
    for epoch in range(start_epoch, config.epochs):
        factor = lr_factor(epoch, config.epochs)
        for opt, base in ((opt_g, config.lr), (opt_d, d_lr)):
            for group in opt.param_groups:
                group["lr"] = base * factor
        rng = np.random.default_rng([config.seed, epoch, rank])
        pool_x.rng = random.Random(config.seed * 1000 + epoch * 10 + rank)
        pool_y.rng = random.Random(config.seed * 1000 + epoch * 10 + rank + 5)
        shuffle = np.random.default_rng([config.seed, epoch])
        order = (shuffle.permutation(n) if weights is None else
                 shuffle.choice(n, size=per_epoch * config.batch_size * world, p=weights))[rank::world]  # its share
        sums = dict.fromkeys(("G", "D", "cycle", "identity", "shift", "teacher"), 0.0)
        bar = range(per_epoch)
        if progress and rank == 0:
            from tqdm import tqdm

            bar = tqdm(bar, desc=f"epoch {epoch + 1}/{config.epochs}", unit="it", leave=False)
        for it in bar:
            pick = order[(it * config.batch_size + np.arange(config.batch_size)) % len(order)]
            x, rx = _batch(dataset.radar, pick, config.crop, rng, window=config.radar_window, ranges=ranges,
                           randomise=None if simulated is None else
                           simulated[pick] & (rng.random(len(pick)) < config.radar_randomise))
            y, ry = _batch(dataset.lidar, rng.integers(0, n_lidar, config.batch_size), config.crop, rng,
                           config.min_structure, blur=config.lidar_blur, ranges=ranges)  # unpaired
            x, y = x.to(device), y.to(device)
            rx, ry = (None, None) if ranges is None else (rx.to(device), ry.to(device))
            with torch.autocast(device.type, enabled=use_amp):
                fake_y, fake_x, rec_x, rec_y, idt_y, idt_x = g_step(x, y, rx, ry)
                # the discriminators see each image with the range channel of where it lies
                fake_x, fake_y = _with(fake_x, ry), _with(fake_y, rx)
                score_x, score_y = d_step(fake_x, fake_y)
                loss_gan = criterion(score_y, True) + criterion(score_x, True)
                loss_cycle = l1(rec_x, x) + l1(rec_y, y)
                loss_idt = l1(idt_y, y) + l1(idt_x, x)
                loss_g = loss_gan + config.cycle_weight * loss_cycle + config.identity_weight * loss_idt
                loss_shift = torch.zeros((), device=device)
                if config.shift_weight > 0:
                    loss_shift = (content_shift(fake_y[:, :1], x).abs().mean()
                                  + content_shift(fake_x[:, :1], y).abs().mean())
                    loss_g = loss_g + config.shift_weight * loss_shift
                loss_teacher = torch.zeros((), device=device)
                follow = torch.from_numpy(recorded[pick]).to(device) if teacher is not None else None
                if follow is not None and bool(follow.any()):
                    with torch.no_grad():
                        target = teacher(_with(x[follow], None if rx is None else rx[follow]))
                    loss_teacher = l1(fake_y[follow][:, :1], target) * (float(follow.sum()) / len(pick))
                    loss_g = loss_g + config.teacher_weight * loss_teacher
            opt_g.zero_grad(set_to_none=True)
            scaler.scale(loss_g).backward()
            scaler.step(opt_g)
            if ema is not None:
                with torch.no_grad():
                    for k, v in gens.G.state_dict().items():  # G has parameters only (no buffers)
                        ema[k] = ema[k].to(v.device).lerp_(v.float(), 1.0 - config.ema)
            # the generator step's gradients on D are dropped here (D's requires_grad stays on: DDP
            # needs the same parameters in every backward)
            opt_d.zero_grad(set_to_none=True)
            with torch.autocast(device.type, enabled=use_amp):
                px, py = pool_x.query(fake_x), pool_y.query(fake_y)
                real_x, real_y = d_step(torch.cat([_with(x, rx), px.detach()]), torch.cat([_with(y, ry), py.detach()]))
                b = x.shape[0]
                loss_d = 0.5 * (criterion(real_x[:b], True) + criterion(real_x[b:], False)
                                + criterion(real_y[:b], True) + criterion(real_y[b:], False))
            scaler.scale(loss_d).backward()
            scaler.step(opt_d)
            scaler.update()
            for key, v in (("G", loss_gan), ("D", loss_d), ("cycle", loss_cycle), ("identity", loss_idt),
                           ("shift", loss_shift), ("teacher", loss_teacher)):
                sums[key] += float(v.detach())
            if progress and rank == 0 and hasattr(bar, "set_postfix"):
                bar.set_postfix({k: f"{v / (it + 1):.3f}" for k, v in sums.items()})
        record = {"epoch": epoch + 1, "lr": config.lr * factor, **{k: v / per_epoch for k, v in sums.items()}}
        history.append(record)
        if rank == 0:
            state = {"generators": gens.state_dict(), "discriminators": discs.state_dict(),
                     "opt_g": opt_g.state_dict(), "opt_d": opt_d.state_dict(), "epoch": epoch + 1,
                     "history": json.dumps(history), "config": json.dumps(asdict(config)),
                     "network": json.dumps(net_cfg.to_dict()), "data": json.dumps(dataset.summary()),
                     "pool_x": _stack(pool_x.images), "pool_y": _stack(pool_y.images), "scaler": scaler.state_dict()}
            if ema is not None:
                state["ema_G"] = ema
            path = out_dir / f"checkpoint_epoch_{epoch + 1}.pt"
            buffer = io.BytesIO()
            torch.save({k: _cpu(v) for k, v in state.items()}, buffer)
            for target in (path, out_dir / "latest.pt"):  # whole or not there: a kill mid-write leaves the last one
                write_atomic(target, lambda f: f.write(buffer.getbuffer()))
            if log:
                log(f"epoch {epoch + 1}/{config.epochs}: " + ", ".join(f"{k} {v:.4f}" for k, v in record.items()
                                                                       if k not in ("epoch",)))
    if world > 1:
        _check_in_sync(gens)
        _leave_process_group()
    return {"history": history, "rank": rank, "world": world}


def _teacher(config: TrainConfig, net_cfg: NetworkConfig, grid) -> Generator:
    """The radar-to-LiDAR generator of the exported model ``config.teacher``, frozen; it must have
    been trained with the same network, radar window and grid resolution (m per pixel) as this run
    on ``grid`` (rows, cols, resolution) (ValueError otherwise)."""
    from ..errors import ConfigError
    from ..translate import read_metadata

    try:
        meta = read_metadata(config.teacher)
    except ConfigError as exc:
        raise ValueError(f"teacher (--teacher): {exc}") from exc
    net = {k: v for k, v in meta.get("network", {}).items() if k != "parameters"}
    if net != net_cfg.to_dict():
        raise ValueError(f"teacher (--teacher) {config.teacher}: network {net}, not this run's {net_cfg.to_dict()}")
    window = tuple(float(v) for v in meta.get("radar_window", (0.0, 1.0)))
    if window != tuple(float(v) for v in config.radar_window):
        raise ValueError(f"teacher (--teacher) {config.teacher}: radar window {window}, not this run's "
                         f"{tuple(config.radar_window)} (--radar-window)")
    res = float(meta.get("grid", {}).get("resolution", 0.0))
    if abs(res - float(grid[2])) > 1e-9:
        raise ValueError(f"teacher (--teacher) {config.teacher}: trained for a {res:g} m/px grid, this run's "
                         f"BEVs are {float(grid[2]):g} m/px (bev.resolution)")
    gen = Generator(net_cfg)
    gen.load_state_dict(meta["_module"].generator.state_dict())
    gen.requires_grad_(False)
    return gen.eval()


def _leave_process_group() -> None:
    """Wait for every rank, then tear the process group down: left to the interpreter's exit, gloo's
    threads can be killed mid-flight ("terminate called without an active exception")."""
    import torch.distributed as dist

    dist.barrier()
    dist.destroy_process_group()


def _check_in_sync(module: nn.Module) -> None:
    """Data-parallel ranks must hold the same weights; raise if they drifted apart."""
    import torch.distributed as dist

    total = torch.stack([p.detach().double().sum() for p in module.parameters()]).sum().reshape(1)
    lo, hi = total.clone(), total.clone()
    dist.all_reduce(lo, op=dist.ReduceOp.MIN)
    dist.all_reduce(hi, op=dist.ReduceOp.MAX)
    if not torch.allclose(lo, hi, rtol=1e-9, atol=1e-9):
        raise RuntimeError(f"data-parallel ranks diverged: parameter sums {float(lo)} .. {float(hi)}")


def _stack(images) -> torch.Tensor:
    return torch.cat(images).detach().cpu() if images else torch.zeros(0)


def _cpu(v):
    if isinstance(v, dict):
        return {k: _cpu(x) for k, x in v.items()}
    if isinstance(v, torch.Tensor):
        return v.detach().cpu()
    return v


def radar_generator_state(state: dict) -> dict:
    """The weights of the radar-to-LiDAR generator G in a checkpoint ``state``: the moving average
    of its weights where the run kept one (``--ema``), else G's own."""
    if "ema_G" in state:
        return dict(state["ema_G"])
    return {k[2:]: v for k, v in state["generators"].items() if k.startswith("G.")}


def load_checkpoint(path: str | Path) -> dict:
    """A checkpoint with plain types only (``weights_only=True``: nothing arbitrary is unpickled)."""
    state = torch.load(path, map_location="cpu", weights_only=True)
    need = {"generators", "network", "epoch", "config", "data"}  # what train writes and export reads
    if not isinstance(state, dict) or not need <= set(state):
        missing = sorted(need - set(state)) if isinstance(state, dict) else ["everything"]
        raise ValueError(f"{path}: not a radar_lidar_calib training checkpoint (no {', '.join(missing)})")
    return state
