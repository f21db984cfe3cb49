"""The CycleGAN networks of Tables 1-2: a ResNet generator and a 70 x 70 PatchGAN, one channel in and out.

Generator (Table 1): c7s1-k, d2k, d4k, n x R4k, u2k, uk, c7s1-1 with instance norm (no affine, as
the CycleGAN reference), reflection padding and a tanh output; ``k`` = ``width`` (the paper: 64)
and ``n`` = ``blocks`` (9). Discriminator (Table 2): C64-C128-C256-C512 (4 x 4 convolutions,
LeakyReLU 0.2, instance norm from C128 on), stride 2 except C512, then a 4 x 4 convolution to one
channel: each output cell sees a 70 x 70 patch. Where the tables contradict themselves (see
docs/design.md): the parameter counts are the truth, and these networks reproduce them exactly.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn


@dataclass(frozen=True)
class NetworkConfig:
    """Sizes: generator ``width`` (filters of c7s1) and residual ``blocks``, discriminator ``d_width``."""

    width: int = 64
    blocks: int = 9
    d_width: int = 64
    d_layers: int = 3
    #: normalisation of the discriminator's C128.. layers: "instance" (the paper / reference) or
    #: "none" (instance norm makes the PatchGAN almost blind to how bright the drawn structure is)
    d_norm: str = "instance"
    #: a second input channel for every network: the cell's distance from the sensor (see
    #: :func:`range_image`). Off in the paper. Trained on random crops, a fully convolutional
    #: network cannot know how far a cell is from the sensor, and near-range radar clutter becomes
    #: false LiDAR structure; with it, G and the discriminators see the range.
    range_channel: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


#: the paper's size, and smaller ones a CPU can train and run
PRESETS = {
    "paper": NetworkConfig(64, 9, 64, 3),
    "small": NetworkConfig(16, 6, 32, 3),
    "tiny": NetworkConfig(8, 4, 16, 3),
}


#: range (m) that :func:`range_image` maps to +1 (0 m to -1)
RANGE_SCALE = 100.0


def range_image(h: int, w: int, resolution: float, row: float, col: float, scale: float = RANGE_SCALE) -> torch.Tensor:
    """(1, 1, h, w): each cell's distance (m) from the sensor at pixel (``row``, ``col``), mapped
    linearly from [0, ``scale``] m (:data:`RANGE_SCALE`) to [-1, 1]; ``resolution`` m per pixel."""
    i = torch.arange(h, dtype=torch.float32)[:, None] - row
    j = torch.arange(w, dtype=torch.float32)[None, :] - col
    return (torch.sqrt(i * i + j * j) * (resolution * 2.0 / scale) - 1.0)[None, None]


class ResidualBlock(nn.Module):
    """Rk: two 3 x 3 convolutions with instance norm, ReLU between, added to the input."""

    def __init__(self, channels: int):
        super().__init__()
        self.body = nn.Sequential(
            nn.ReflectionPad2d(1), nn.Conv2d(channels, channels, 3), nn.InstanceNorm2d(channels), nn.ReLU(True),
            nn.ReflectionPad2d(1), nn.Conv2d(channels, channels, 3), nn.InstanceNorm2d(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.body(x)


class Generator(nn.Module):
    """The ResNet generator: (N, 1, H, W) in [-1, 1] -> (N, 1, H, W) in [-1, 1]; H, W multiples of 4.
    With ``config.range_channel`` the input is (N, 2, H, W): the image and its :func:`range_image`."""

    def __init__(self, config: NetworkConfig = PRESETS["paper"], in_channels: int = 1, out_channels: int = 1):
        super().__init__()
        self.range_channel = bool(config.range_channel)
        in_channels += int(self.range_channel)
        k = config.width
        layers = [nn.ReflectionPad2d(3), nn.Conv2d(in_channels, k, 7), nn.InstanceNorm2d(k), nn.ReLU(True)]
        for mult in (1, 2):  # d2k, d4k
            layers += [nn.Conv2d(k * mult, k * mult * 2, 3, stride=2, padding=1), nn.InstanceNorm2d(k * mult * 2),
                       nn.ReLU(True)]
        layers += [ResidualBlock(4 * k) for _ in range(config.blocks)]
        for mult in (4, 2):  # u2k, uk
            layers += [nn.ConvTranspose2d(k * mult, k * mult // 2, 3, stride=2, padding=1, output_padding=1),
                       nn.InstanceNorm2d(k * mult // 2), nn.ReLU(True)]
        layers += [nn.ReflectionPad2d(3), nn.Conv2d(k, out_channels, 7), nn.Tanh()]
        self.model = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.model(x)


class Discriminator(nn.Module):
    """The 70 x 70 PatchGAN: (N, 1, H, W) -> (N, 1, H', W') real/fake scores per patch (logits);
    (N, 2, H, W) with ``config.range_channel`` (the image and its :func:`range_image`)."""

    def __init__(self, config: NetworkConfig = PRESETS["paper"], in_channels: int = 1):
        super().__init__()
        in_channels += int(config.range_channel)
        k = config.d_width
        layers = [nn.Conv2d(in_channels, k, 4, stride=2, padding=1), nn.LeakyReLU(0.2, True)]
        mult = 1
        for n in range(1, config.d_layers + 1):
            prev, mult = mult, min(2 ** n, 8)
            stride = 2 if n < config.d_layers else 1
            norm = [nn.InstanceNorm2d(k * mult)] if config.d_norm == "instance" else []
            if config.d_norm not in ("instance", "none"):
                raise ValueError(f"d_norm {config.d_norm!r} is not 'instance' or 'none'")
            layers += [nn.Conv2d(k * prev, k * mult, 4, stride=stride, padding=1), *norm,
                       nn.LeakyReLU(0.2, True)]
        layers += [nn.Conv2d(k * mult, 1, 4, stride=1, padding=1)]
        self.model = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.model(x)


def init_weights(module: nn.Module, std: float = 0.02) -> None:
    """N(0, 0.02) for every convolution's weights, zero biases (the CycleGAN reference's ``normal`` init)."""
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
            nn.init.normal_(m.weight, 0.0, std)
            if m.bias is not None:
                nn.init.zeros_(m.bias)


#: images in [0, 1] are trained as [-SCALE, SCALE]
SCALE = 0.9


class Translator(nn.Module):
    """What the calibration runs: a BEV image in [0, 1] of any size -> a LiDAR-style BEV in [0, 1].

    Maps [0, 1] to [-SCALE, SCALE] (:data:`SCALE` = 0.9: an empty cell, which is most of a LiDAR
    BEV, then sits where the tanh still has a gradient, not in its saturation at -1), pads
    (reflect) to a multiple of 4, runs the generator, crops back and maps back to [0, 1].
    ``floor`` (default 0: off): output cells at or below it are set to 0. LiDAR BEVs are ~99 %
    exactly empty cells, and a generator's faint haze there (a few % of full scale, which no
    discriminator cares about) is what PSNR / SSIM and mutual information see most. TorchScript-able.

    ``window`` (lo, hi) (default (0, 1): off): the input is first levelled to clip((x - lo) / (hi - lo), 0, 1),
    the radar normalisation the generator was trained with (``TrainConfig.radar_window``).

    ``resolution`` (m per pixel): the grid's, for a generator with a range channel (required then).

    ``tta`` (default 1: off): 4 averages the outputs of the four 90-degree turns of the input (turned
    back), 8 also of their mirror images (the turns and flips the generator was trained on). What
    the generator draws from radar-only returns changes with the turn and averages down; what the
    LiDAR would also see stays, so a ``floor`` then keeps it. Costs ``tta`` generator runs.
    """

    def __init__(self, generator: Generator, scale: float = SCALE, floor: float = 0.0,
                 window: tuple[float, float] = (0.0, 1.0), tta: int = 1, resolution: float = 0.0):
        super().__init__()
        self.range_channel = generator.range_channel
        if self.range_channel and not resolution > 0:
            raise ValueError("a generator with a range channel needs the grid's resolution (m per pixel)")
        self.resolution = float(resolution)  # m per pixel, for the range channel (the sensor at the image centre)
        if tta not in (1, 4, 8):
            raise ValueError(f"tta {tta}: 1, 4 or 8")
        self.tta = int(tta)
        self.generator = generator
        self.scale = float(scale)
        self.floor = float(floor)
        self.lo, self.hi = float(window[0]), float(window[1])
        if not self.hi > self.lo:
            raise ValueError(f"radar window {window}: hi must exceed lo")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2], x.shape[-1]
        ph, pw = (4 - h % 4) % 4, (4 - w % 4) % 4
        if self.lo != 0.0 or self.hi != 1.0:
            x = torch.clamp((x - self.lo) / (self.hi - self.lo), 0.0, 1.0)
        y = (x * 2.0 - 1.0) * self.scale
        if ph > 0 or pw > 0:
            y = torch.nn.functional.pad(y, [0, pw, 0, ph], mode="reflect")
        if self.range_channel:  # the image and its range as two channels, turned and flipped together
            r = range_image(y.shape[-2], y.shape[-1], self.resolution, (h - 1) / 2.0, (w - 1) / 2.0)
            y = torch.cat([y, r.to(y.device, y.dtype).expand(y.shape[0], 1, y.shape[-2], y.shape[-1])], 1)
        if self.tta == 1:
            out = self._image(self.generator(y))
        elif y.shape[-2] == y.shape[-1]:  # square: the turns (and flips) in one batch
            n = y.shape[0]
            views = [torch.rot90(y, k, [2, 3]) for k in range(4)]
            if self.tta == 8:
                views = views + [torch.flip(v, [3]) for v in views]
            g = self._image(self.generator(torch.cat(views, 0)))
            out = torch.zeros_like(y[:, :1])
            for i in range(self.tta):
                gi = g[i * n:(i + 1) * n]
                if i >= 4:
                    gi = torch.flip(gi, [3])
                out = out + torch.rot90(gi, -(i % 4), [2, 3])
            out = out / float(self.tta)
        else:
            out = torch.zeros_like(y[:, :1])
            for k in range(4):
                for flip in range(2 if self.tta == 8 else 1):
                    t = torch.rot90(y, k, [2, 3])
                    if flip == 1:
                        t = torch.flip(t, [3])
                    g = self._image(self.generator(t))
                    if flip == 1:
                        g = torch.flip(g, [3])
                    out = out + torch.rot90(g, -k, [2, 3])
            out = out / float(self.tta)
        out = out[..., :h, :w]
        if self.floor > 0.0:
            out = torch.where(out > self.floor, out, torch.zeros_like(out))
        return out

    def _image(self, y: torch.Tensor) -> torch.Tensor:
        return torch.clamp((y / self.scale + 1.0) * 0.5, 0.0, 1.0)


def parameter_count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def layer_table(module: nn.Module, size: int = 256) -> list[tuple[str, tuple, int]]:
    """(layer, output shape, parameters) of every convolution of ``module`` for a ``size`` x ``size`` input."""
    rows = []
    hooks = []
    for name, m in module.named_modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d, ResidualBlock)):
            hooks.append(m.register_forward_hook(
                lambda mod, inp, out, name=name: rows.append((name, tuple(out.shape), parameter_count(mod)))))
    first = next(m for m in module.modules() if isinstance(m, nn.Conv2d))
    with torch.no_grad():
        module(torch.zeros(1, first.in_channels, size, size))
    for h in hooks:
        h.remove()
    return rows
