"""BEV datasets for the CycleGAN: unpaired radar (X) and LiDAR (Y) images, and aligned pairs for evaluation.

Built from recordings (bags, MulRan and RADIATE folders) or simulations through the same motion
front end as the calibration (deskewed, time-matched under ``t_max``). Every pair keeps the radar BEV in the
radar frame (what the calibration translates), the LiDAR BEV in the LiDAR frame, and, where the
extrinsic is known (a simulation's ground truth, a ``ground_truth.yaml`` beside the recording,
or the one given), the radar BEV warped into the LiDAR frame: the time-matched, aligned pair
that Table 3's PSNR and SSIM compare. Images are stored as uint8 (``np.savez_compressed``, no
pickles).

CycleGAN is unpaired, so a domain may also come alone: ``radar:PATH`` or ``lidar:PATH`` (a scan
file, a folder of them, or a RADIATE folder, optionally ``:config=FILE.yaml`` for that source's
sensor parameters) adds that sensor's BEVs only (not deskewed: no motion is known), e.g. the real
radar scans of a recording without LiDAR. Such a dataset holds a different number of radar and
LiDAR images and no aligned pairs.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..bev import BevGrid, to_uint8


def align_radar(bev: np.ndarray, grid: BevGrid, x: float, y: float, yaw: float) -> np.ndarray:
    """The radar BEV redrawn in the LiDAR frame: ``p_lidar = R(yaw) p_radar + [x, y]`` (bilinear),
    in the image's own dtype."""
    from ..register import warp

    out = warp(bev, grid, x, y, yaw)
    return np.clip(np.round(out), 0, 255).astype(bev.dtype) if bev.dtype == np.uint8 else out.astype(bev.dtype)


@dataclass
class BevDataset:
    """radar (N, H, W) and lidar (M, H, W) uint8 (M = N for time-matched pairs; either may be 0 for a
    single domain); aligned (N, H, W) uint8 or empty (0, H, W); stamps (N,) s; source (N,) int index
    into ``sources`` of each radar image; grid (rows, cols, resolution)."""

    radar: np.ndarray
    lidar: np.ndarray
    aligned: np.ndarray
    stamps: np.ndarray
    source: np.ndarray
    sources: list = field(default_factory=list)
    grid: tuple = (300, 300, 0.5)

    def __len__(self) -> int:
        return len(self.radar)

    @property
    def has_aligned(self) -> bool:
        return len(self.aligned) == len(self.radar) == len(self.lidar) and len(self.radar) > 0

    def save(self, path: str | Path) -> Path:
        from ..config import write_atomic

        return write_atomic(path, lambda f: np.savez_compressed(
            f, radar=self.radar, lidar=self.lidar, aligned=self.aligned, stamps=self.stamps, source=self.source,
            sources=np.array(self.sources, dtype=str), grid=np.array(self.grid, dtype=float)))

    @classmethod
    def load(cls, path: str | Path) -> "BevDataset":
        with np.load(path, allow_pickle=False) as z:
            g = z["grid"]
            return cls(z["radar"], z["lidar"], z["aligned"], z["stamps"], z["source"], [str(s) for s in z["sources"]],
                       (int(g[0]), int(g[1]), float(g[2])))

    @classmethod
    def concatenate(cls, parts: list["BevDataset"]) -> "BevDataset":
        grids = {p.grid for p in parts}
        if len(grids) != 1:
            raise ValueError(f"datasets on different BEV grids cannot be joined: {sorted(grids)}")
        sources, offset, src = [], 0, []
        for p in parts:
            src.append(p.source + offset)
            sources += p.sources
            offset += len(p.sources)
        aligned = [p.aligned for p in parts]
        has = all(p.has_aligned for p in parts)
        shape = parts[0].radar.shape[1:]
        return cls(np.concatenate([p.radar for p in parts]), np.concatenate([p.lidar for p in parts]),
                   np.concatenate(aligned) if has else np.zeros((0, *shape), np.uint8),
                   np.concatenate([p.stamps for p in parts]), np.concatenate(src), sources, parts[0].grid)

    def summary(self) -> dict:
        """What a model was trained on (goes into the exported file's metadata)."""
        return {"pairs": len(self), "radar_images": len(self.radar), "lidar_images": len(self.lidar),
                "sources": list(self.sources), "grid": list(self.grid),
                "radar_mean": float(self.radar.mean() / 255) if len(self.radar) else 0.0,
                "lidar_mean": float(self.lidar.mean() / 255) if len(self.lidar) else 0.0}


def dataset_from_pairs(pairs, grid: BevGrid, name: str, extrinsic=None) -> BevDataset:
    """A dataset of :class:`~..frontend.BevPair` s; ``extrinsic`` (x, y, yaw) aligns the radar."""
    pairs = list(pairs)
    shape = (grid.rows, grid.cols)
    radar = np.array([to_uint8(p.radar_bev, 1.0) for p in pairs], np.uint8).reshape(-1, *shape)
    lidar = np.array([to_uint8(p.lidar_bev, 1.0) for p in pairs], np.uint8).reshape(-1, *shape)
    if extrinsic is not None:
        aligned = np.array([align_radar(r, grid, *extrinsic) for r in radar], np.uint8).reshape(-1, *shape)
    else:
        aligned = np.zeros((0, *shape), np.uint8)
    return BevDataset(radar, lidar, aligned, np.array([p.stamp for p in pairs], float),
                      np.zeros(len(pairs), np.int64), [name], (grid.rows, grid.cols, grid.resolution))


def simulation_dataset(spec: str, params: dict | None = None, progress: bool = False) -> BevDataset:
    """BEV pairs of the simulated drive ``sim:SCENE:SEED:DURATION[:RIG][:KEY=VALUE...]`` (extrinsic: the
    ground truth)."""
    from ..config import defaults
    from ..datasets.simulator import SimConfig, Simulation
    from ..datasets.sources import feed, simulation_samples
    from ..frontend import MotionFrontEnd
    from ..transforms import planar

    sim = Simulation(SimConfig.from_spec(spec))
    params = {**defaults(), **(params or {}), **sim.parameters()}
    truth = tuple(float(v) for v in planar(sim.rig.T_lidar_radar))
    fe = MotionFrontEnd(params, truth)
    samples = simulation_samples(sim, pairable_only=params["pairing.t_max"])
    if progress:
        from tqdm import tqdm

        samples = tqdm(samples, desc=spec, unit="msg", leave=False)
    return dataset_from_pairs(feed(fe, samples), fe.grid, spec, truth)


def recording_dataset(path: str | Path, params: dict, topics: dict | None = None, extrinsic=None,
                      progress: bool = False) -> BevDataset:
    """BEV pairs of a bag or MulRan folder; the extrinsic comes from ``extrinsic`` or a
    ``ground_truth.yaml`` beside the recording (else no aligned images)."""
    from ..datasets.sources import feed, recording_samples
    from ..frontend import MotionFrontEnd

    path = Path(path)
    if extrinsic is None:
        for gt in (path / "ground_truth.yaml", path.parent / "ground_truth.yaml"):
            if gt.is_file():
                from ..datasets.recording import read_ground_truth

                extrinsic = read_ground_truth(gt).planar
                break
    if extrinsic is None:
        import warnings

        warnings.warn(f"{path}: no extrinsic known (no ground_truth.yaml): the radar scans are not deskewed "
                      "and no aligned pairs are kept for evaluation", stacklevel=2)
    fe = MotionFrontEnd(params, tuple(extrinsic) if extrinsic is not None else None)
    samples = recording_samples(path, params, topics)
    if progress:
        from tqdm import tqdm

        samples = tqdm(samples, desc=path.name, unit="msg", leave=False)
    return dataset_from_pairs(feed(fe, samples), fe.grid, str(path), extrinsic)


DOMAINS = ("radar", "lidar")


def domain_files(path: str | Path, domain: str) -> list[Path]:
    """The scan files of ``domain`` at ``path``: the file itself, a RADIATE folder, or every radar
    ``.png`` (LiDAR ``.bin`` / ``.pcd`` / ``.csv``) under a folder, sorted."""
    from ..bev_files import LIDAR_SUFFIXES, RADAR_SUFFIXES
    from ..datasets.radiate import is_radiate

    path = Path(path)
    if path.is_file() or is_radiate(path):
        return [path]
    suffixes = RADAR_SUFFIXES if domain == "radar" else LIDAR_SUFFIXES
    return sorted(p for p in path.rglob("*") if p.is_file() and p.suffix.lower() in suffixes) if path.is_dir() else []


def domain_dataset(spec: str, params: dict) -> BevDataset:
    """The BEVs of one domain, ``radar:PATH[:config=FILE]`` or ``lidar:PATH[:config=FILE]``: the
    parameters, then a RADIATE folder's own, then FILE's. A radar layout is detected from the image
    unless FILE gives ``radar.*``. Raises ValueError for an empty source or a bad spec."""
    from ..bev import BevGrid
    from ..bev_files import bev_images
    from ..config import file_params
    from ..datasets.radiate import is_radiate, with_own_parameters
    from ..radar import RadarLayout

    domain, _, rest = spec.partition(":")
    path, _, option = rest.partition(":config=")
    if domain not in DOMAINS or not path:
        raise ValueError(f"{spec!r}: a single-domain source is radar:PATH or lidar:PATH[:config=FILE]")
    given = file_params(option) if option else {}
    params = {**with_own_parameters(params, path), **given}
    explicit = is_radiate(path) or any(k.startswith("radar.") for k in given)
    layout = RadarLayout.from_params(params) if explicit else None
    files = domain_files(path, domain)
    images = [img for _, kind, img in bev_images(files, params, layout, [params["bev.radar_propagation"]], (domain,))
              if kind.startswith(domain)]
    if not images:
        raise ValueError(f"{spec}: no {domain} scans found")
    grid = BevGrid.from_params(params)
    stack = np.array([to_uint8(img, 1.0) for img in images], np.uint8)
    empty = np.zeros((0, grid.rows, grid.cols), np.uint8)
    radar, lidar = (stack, empty) if domain == "radar" else (empty, stack)
    return BevDataset(radar, lidar, empty.copy(), np.zeros(len(radar)), np.zeros(len(radar), np.int64), [spec],
                      (grid.rows, grid.cols, grid.resolution))


def load_inputs(inputs, params: dict, progress: bool = False, extrinsic=None) -> BevDataset:
    """One dataset from ``.npz`` datasets, ``sim:...`` specs, bags, MulRan and RADIATE folders, and
    single-domain ``radar:...`` / ``lidar:...`` sources; ``extrinsic`` (x, y, yaw) aligns the pairs of
    recordings (else their ``ground_truth.yaml``)."""
    parts = []
    for item in inputs:
        item = str(item)
        if item.split(":", 1)[0] in DOMAINS:
            parts.append(domain_dataset(item, params))
        elif item.startswith("sim:"):
            parts.append(simulation_dataset(item, params, progress))
        elif item.endswith(".npz"):
            parts.append(BevDataset.load(item))
        else:
            from ..datasets.radiate import with_own_parameters

            parts.append(recording_dataset(item, with_own_parameters(params, item), extrinsic=extrinsic,
                                           progress=progress))
    return BevDataset.concatenate(parts)
