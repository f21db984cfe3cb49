"""Registration of a (translated) radar BEV onto the LiDAR BEV for T_lidar_radar = (x, y, yaw).

Both images are on the same :class:`~.bev.BevGrid`, each sensor at the centre. The estimate maps
the radar image onto the LiDAR one: ``p_lidar = R(yaw) p_radar + [x, y]`` (ARCHITECTURE.md), so
``warp(radar, x, y, yaw)`` is the radar image redrawn in the LiDAR frame.

- :func:`phase_register`: a rotation search (the azimuth correlation's candidates, or every
  ``yaw_step`` over the window, then finer), each candidate rotation followed by phase
  correlation for the translation (OpenCV's, or its peak looked for within a mounting's reach:
  :func:`bounded_shift`); the score is the normalised cross-correlation of the aligned images
  (-1..1), near 0 when the images share no structure.
- :func:`mi_register`: mutual information (linearly binned joint histogram, continuous in the
  pose; normalised MI as an option) maximised
  over (x, y, yaw) from a start (phase correlation's result or the running estimate) inside a
  bounded window, coarse to fine (a smoothed pass, then a slightly smoothed one), to sub-pixel accuracy.

Each returns a :class:`Registration` with a score and an uncertainty (standard deviations from
the curvature of the cost at the optimum).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np
from scipy.special import entr

from .bev import BevGrid
from .linalg import dot, inverse, matmul


@dataclass
class Registration:
    """T_lidar_radar: x, y (m), yaw (rad, in (-pi, pi]); score (method's own scale, higher is
    better); std (3,) m, m, rad (nan when the cost is flat); method."""

    x: float
    y: float
    yaw: float
    score: float
    std: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    method: str = ""


def wrap_angle(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


@lru_cache(maxsize=16)
def _pixel_metric(grid: BevGrid) -> tuple[np.ndarray, np.ndarray]:
    """The 3 x 3 pixel-from-metric affine of ``grid`` and its inverse (the warps' inner loop)."""
    A = np.vstack([grid.pixel_from_metric(), [0, 0, 1]])
    return A, inverse(A)


def warp_matrix(grid: BevGrid, x: float, y: float, yaw: float) -> np.ndarray:
    """2 x 3 OpenCV affine (pixels) that redraws a radar-frame image in the LiDAR frame."""
    A, A_inv = _pixel_metric(grid)
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.array([[c, -s, x], [s, c, y], [0, 0, 1.0]])
    return matmul(matmul(A, T), A_inv)[:2]


def warp(image: np.ndarray, grid: BevGrid, x: float, y: float, yaw: float,
         interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
    """``image`` (radar frame) redrawn in the LiDAR frame under T_lidar_radar = (x, y, yaw)."""
    return cv2.warpAffine(np.asarray(image, np.float32), warp_matrix(grid, x, y, yaw), (grid.cols, grid.rows),
                          flags=interpolation, borderValue=0)


# --------------------------------------------------------------------------- phase correlation


def ncc(a: np.ndarray, b: np.ndarray) -> float:
    """Zero-mean normalised cross-correlation of two images (-1 .. 1; 0 when either is flat):
    centred in the images' own float type, the sums of products in a fixed order (:func:`.linalg.dot`,
    no BLAS kernel): the yaw search decides between nearly equal scores."""
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype.kind != "f" or b.dtype != a.dtype:
        a, b = a.astype(np.float64), b.astype(np.float64)
    a, b = a.ravel(), b.ravel()
    a = a - a.dtype.type(a.mean(dtype=np.float64))
    b = b - b.dtype.type(b.mean(dtype=np.float64))
    den = np.sqrt(dot(a, a) * dot(b, b))
    return float(np.clip(dot(a, b) / den, -1.0, 1.0)) if den > 0 else 0.0


def _spectrum(img: np.ndarray, window: np.ndarray) -> np.ndarray:
    """The DFT (complex, 2 channels) of a windowed image, for :func:`bounded_shift`."""
    return cv2.dft(img * window, flags=cv2.DFT_COMPLEX_OUTPUT)


@lru_cache(maxsize=8)
def _peak_indices(n: int, limit: int) -> np.ndarray:
    """Indices -limit - 2 .. limit + 2 (wrapped into 0 .. n - 1) of a DFT axis of length ``n``."""
    indices = np.arange(-limit - 2, limit + 3) % n
    indices.flags.writeable = False
    return indices


def bounded_shift(a_spectrum: np.ndarray, b_spectrum: np.ndarray, limit: int) -> tuple[float, float]:
    """Phase correlation's shift (px, columns and rows) of image b against image a from their
    :func:`_spectrum`, its peak looked for only within +- ``limit`` px on each axis; sub-pixel by
    the weighted centroid of the 5 x 5 cells about the peak, as ``cv2.phaseCorrelate`` does."""
    cross = cv2.mulSpectrums(b_spectrum, a_spectrum, 0, conjB=True)
    z = cross.view(np.complex64)  # the same memory: whitened in place (3 x faster than cv2.magnitude on its channels)
    z /= np.abs(z) + np.float32(1e-12)
    surface = cv2.idft(cross, flags=cv2.DFT_REAL_OUTPUT | cv2.DFT_SCALE)
    rows, cols = surface.shape
    near = surface[np.ix_(_peak_indices(rows, limit), _peak_indices(cols, limit))]  # shifts -limit-2 .. limit+2
    inner = near[2:-2, 2:-2]
    i, j = np.unravel_index(int(np.argmax(inner)), inner.shape)
    cells = near[i:i + 5, j:j + 5]
    total = float(cells.sum())
    offsets = np.arange(-2, 3, dtype=np.float64)
    di = dot(offsets, cells.sum(axis=1)) / total if total else 0.0
    dj = dot(cells.sum(axis=0), offsets) / total if total else 0.0
    return j - limit + dj, i - limit + di


def _phase(a: np.ndarray, b: np.ndarray, window: np.ndarray, grid: BevGrid, yaw: float,
           b_spectrum: np.ndarray | None = None, limit: int = 0):
    """Phase correlation's shift of ``b`` against ``a`` (px) and the NCC of the two once aligned:
    OpenCV's response sums a neighbourhood of the peak and can exceed 1 for a smeared peak, so it
    cannot rank rotations; the NCC of the aligned images can. With ``b_spectrum`` (``b``'s
    :func:`_spectrum`) the peak is looked for within +- ``limit`` px only (:func:`bounded_shift`)."""
    if b_spectrum is None:
        (du, dv), _ = cv2.phaseCorrelate(a, b, window)
    else:
        du, dv = bounded_shift(_spectrum(a, window), b_spectrum, limit)
    du, dv = snap(du, SHIFT_QUANTUM), snap(dv, SHIFT_QUANTUM)  # another machine's DFT: the same shift
    aligned = cv2.warpAffine(a, np.array([[1.0, 0.0, du], [0.0, 1.0, dv]]), (grid.cols, grid.rows),
                             flags=cv2.INTER_LINEAR, borderValue=0)
    return du, dv, ncc(aligned, b)


#: the azimuth correlation (:func:`azimuth_correlation`): 1 deg bins, rings from this radius (m) out
AZIMUTH_BINS, AZIMUTH_MIN_RADIUS = 360, 5.0
#: rad: the yaw candidates of :func:`yaw_candidates` are at least this far apart
CANDIDATE_SEPARATION = np.radians(4.0)
#: the lattices the poses an image is resampled at are rounded to (:func:`snap`): phase correlation's
#: shift (px) and the azimuth correlation's candidates (rad), both from a float32 DFT whose last bits
#: differ between processors (by up to 4e-5 px and 1e-8 rad on the simulated road of sparse poles),
#: and every yaw the search scores (rad), each far finer than it is known
SHIFT_QUANTUM, CANDIDATE_QUANTUM, YAW_QUANTUM = 1.0 / 64.0, np.radians(0.01), np.radians(1e-3)


def snap(value, quantum: float):
    """``value`` rounded to a multiple of ``quantum``: a value moved by another machine's last bits
    (its DFT, its ``log``) gives the same one, and the same comparisons after it (a yaw search's, an
    optimiser's), except where it lies within those last bits of a midpoint between two multiples.
    A float for a scalar, else an array."""
    out = np.round(np.asarray(value, float) / quantum) * quantum
    return float(out) if out.ndim == 0 else out


def azimuth_correlation(radar: np.ndarray, lidar: np.ndarray, grid: BevGrid) -> np.ndarray:
    """(AZIMUTH_BINS,) how well the LiDAR image matches the radar image turned by yaw = 2 pi k /
    AZIMUTH_BINS (rad, k the index): both resampled in polar coordinates about their sensor (the
    image centre), each ring from AZIMUTH_MIN_RADIUS out made zero-mean, and the rings' circular
    cross-correlations over azimuth summed, each weighted by its radius (one FFT per ring). A
    turn of the radar image is a shift in azimuth; the translation between the sensors only
    smears it, by about its length over the ring's radius (rad), hence the weights: its peaks are
    the yaw candidates of a full-circle search."""
    n_r = min(grid.rows, grid.cols) // 2
    first = int(np.ceil(AZIMUTH_MIN_RADIUS / grid.resolution))
    weight = np.sqrt(np.arange(first, n_r, dtype=np.float32))[:, None]  # in each image: the product weighs r
    rings = []
    for img in (radar, lidar):
        polar = cv2.warpPolar(np.asarray(img, np.float32), (n_r, AZIMUTH_BINS), (grid.cols / 2, grid.rows / 2),
                              n_r, cv2.INTER_LINEAR + cv2.WARP_POLAR_LINEAR + cv2.WARP_FILL_OUTLIERS)
        # rows: azimuth, columns: radius (px); without WARP_FILL_OUTLIERS the samples whose
        # neighbours fall off the image (the outermost ring at 0 and 90 deg) keep whatever memory
        # the output was given, at times NaN
        ring = np.ascontiguousarray(polar[:, first:].T)
        ring = (ring - ring.mean(axis=1, keepdims=True)) * weight
        rings.append(cv2.dft(ring, flags=cv2.DFT_ROWS | cv2.DFT_COMPLEX_OUTPUT))
    cross = cv2.mulSpectrums(rings[0], rings[1], cv2.DFT_ROWS, conjB=True).sum(axis=0, keepdims=True)
    # warpPolar's azimuth runs clockwise in the image (row 0 forward, column 0 left), which is
    # counterclockwise about the BEV's z: the radar ring a(t - yaw) correlates at index yaw
    return cv2.idft(cross, flags=cv2.DFT_REAL_OUTPUT | cv2.DFT_SCALE).ravel()


def yaw_candidates(radar: np.ndarray, lidar: np.ndarray, grid: BevGrid, n: int = 4, yaw_center: float = 0.0,
                   yaw_window: float = np.pi) -> np.ndarray:
    """The ``n`` best yaws (rad) of :func:`azimuth_correlation` within ``yaw_center +-
    yaw_window``, best first, at least CANDIDATE_SEPARATION apart, each at the vertex of the
    parabola through its bin and the two beside it."""
    from scipy.ndimage import maximum_filter1d

    cc = azimuth_correlation(radar, lidar, grid)
    step = 2 * np.pi / len(cc)
    yaws = np.arange(len(cc)) * step
    inside = np.abs(wrap_angle(yaws - yaw_center)) <= yaw_window + 0.5 * step
    span = max(1, int(round(CANDIDATE_SEPARATION / step)))
    peaks = np.flatnonzero(inside & (cc >= maximum_filter1d(cc, 2 * span + 1, mode="wrap")))
    peaks = peaks[np.argsort(-cc[peaks], kind="stable")][:n]
    fm, f0, fp = cc[(peaks - 1) % len(cc)], cc[peaks], cc[(peaks + 1) % len(cc)]
    curvature = fm - 2 * f0 + fp
    offset = np.where(curvature < 0, 0.5 * (fm - fp) / np.where(curvature < 0, curvature, -1.0), 0.0)
    return snap(wrap_angle(yaws[peaks] + np.clip(offset, -0.5, 0.5) * step), CANDIDATE_QUANTUM)


def phase_register(radar: np.ndarray, lidar: np.ndarray, grid: BevGrid, yaw_center: float = 0.0,
                   yaw_window: float = np.pi, yaw_step: float = np.radians(2.0),
                   search: str = "azimuth", max_shift: float | None = None) -> Registration:
    """Rotation search with phase correlation for the translation (see the module docstring).

    ``yaw_window`` (rad): search ``yaw_center +- yaw_window`` (pi: any yaw, e.g. MulRan's
    backwards LiDAR). ``search`` ``azimuth``: the candidates are the best peaks of
    :func:`azimuth_correlation` in the window (and, in a window, its centre), then from the best
    two ``yaw_step`` at a time while the score rises (a peak the translation smeared, e.g. a
    radar 3 m from the LiDAR among parked cars): about 14-18 phase correlations for any window;
    ``exhaustive``: every ``yaw_step`` over the window (180 for the full circle). The best is
    refined twice, each time at the vertex of the parabola through it and its neighbours at +-
    half and +- an eighth of ``yaw_step``. ``max_shift`` (m): the translation is looked for only
    within +- this on x and y (a mounting's reach from the LiDAR): on a road that repeats itself a
    peak one pole along can outscore the right one at some yaws and not at others, which misleads
    the yaw search; None: anywhere in the image.
    """
    if search not in SEARCHES:
        raise ValueError(f"search {search!r} is not one of {SEARCHES}")
    a = np.asarray(radar, np.float32)
    b = np.asarray(lidar, np.float32)
    window = _hanning(grid.rows, grid.cols)
    limit = 0 if max_shift is None else int(np.ceil(max_shift / grid.resolution))
    bounded = max_shift is not None and limit + 2 < min(grid.rows, grid.cols) // 2
    b_spectrum = _spectrum(b, window) if bounded else None
    best = (-1.0, 0.0, 0.0, 0.0)

    scores: dict[float, float] = {}

    def score(yaw: float) -> float:
        nonlocal best
        yaw = snap(yaw, YAW_QUANTUM)
        if yaw not in scores:
            du, dv, scores[yaw] = _phase(warp(a, grid, 0.0, 0.0, yaw), b, window, grid, yaw, b_spectrum, limit)
            if scores[yaw] > best[0]:
                best = (scores[yaw], yaw, du, dv)
        return scores[yaw]

    full = yaw_window >= np.pi
    if search == "azimuth":
        candidates = yaw_candidates(a, b, grid, 4 if full else 2, yaw_center, yaw_window)
        if not full:  # beside the window's centre (no wrap between them), which competes too
            candidates = np.append(yaw_center + wrap_angle(candidates - yaw_center), yaw_center)
    else:
        n = max(1, int(np.ceil(2 * yaw_window / yaw_step)))
        candidates = yaw_center + np.linspace(-yaw_window, yaw_window, n, endpoint=not full)
    for yaw in candidates:
        score(float(yaw))
    # climb from the best CLIMB_STARTS candidates, a step at a time, while the score rises: where
    # a candidate's own yaw is unlucky (its translation peak flips to another at the next degree),
    # the right one may not score best until it has climbed
    for c in (sorted(scores, key=scores.get, reverse=True)[:CLIMB_STARTS] if search == "azimuth" else []):
        inside = [d for d in (yaw_step, -yaw_step) if full or abs(c + d - yaw_center) <= yaw_window]
        d = max(inside, key=lambda d: score(c + d), default=0.0)
        for _ in range(CLIMB_STEPS if d else 0):
            if (not full and abs(c + d - yaw_center) > yaw_window) or score(c + d) <= score(c):
                break
            c += d
    for d in (yaw_step / 2, yaw_step / 8):  # refine: the vertex of the parabola through the best and +- d
        c = best[1]
        f0, fm, fp = score(c), score(c - d), score(c + d)
        curvature = fm - 2 * f0 + fp
        if curvature < 0:
            score(float(np.clip(c + 0.5 * d * (fm - fp) / curvature, c - d, c + d)))
    response, yaw, du, dv = best
    # the LiDAR image is the rotated radar image shifted by (du, dv) px: back to metres (REP 103 BEV)
    x, y = -dv * grid.resolution, -du * grid.resolution
    # the rotation in warp() is about the sensor (the image centre), so the shift is the translation
    return Registration(float(x), float(y), float(wrap_angle(yaw)), float(response),
                        np.array([grid.resolution / 4, grid.resolution / 4, yaw_step / 20]), "phase")


SEARCHES = ("azimuth", "exhaustive")
#: at most this many steps of ``yaw_step`` climbed from each of the CLIMB_STARTS best azimuth candidates
CLIMB_STEPS, CLIMB_STARTS = 5, 2


@lru_cache(maxsize=8)
def _hanning(rows: int, cols: int) -> np.ndarray:
    window = cv2.createHanningWindow((cols, rows), cv2.CV_32F)
    window.flags.writeable = False
    return window


# --------------------------------------------------------------------------- mutual information


def mutual_information(a: np.ndarray, b: np.ndarray, bins: int = 32, normalized: bool = False,
                       mask: np.ndarray | None = None) -> float:
    """MI (nats) of two 2-D images in [0, 1] (``mask``: the same shape, nonzero = counted) from their
    joint histogram (``bins`` <= 256 per axis, by OpenCV's calcHist: 5 x faster than numpy's
    bincount on 300 x 300); ``normalized``: (H(a) + H(b)) / H(a, b) (1 for independent images, 2
    for identical ones)."""
    m = None if mask is None else (np.asarray(mask) != 0).astype(np.uint8)
    return _mi_of_levels(_levels(a, bins), _levels(b, bins), bins, normalized, m)


def _levels(img: np.ndarray, bins: int) -> np.ndarray:
    """Histogram bin (uint8, 0 .. bins - 1, ``bins`` 2 .. 256) of every pixel of a 2-D image in [0, 1]."""
    if not 2 <= bins <= 256:
        raise ValueError(f"bins = {bins}: 2 .. 256")
    img = np.asarray(img, np.float32)
    if img.ndim != 2:
        raise ValueError(f"mutual_information takes 2-D images, not shape {img.shape}")
    return np.clip(img * bins, 0, bins - 1).astype(np.uint8)


def _entropy(p: np.ndarray) -> float:
    """-sum p log p (nats), by scipy's ``entr`` (the C library's ``log``: numpy's own ``log`` takes
    other last bits on processors with AVX-512)."""
    return float(entr(p).sum())


def _mi_of_levels(la: np.ndarray, lb: np.ndarray, bins: int, normalized: bool, mask=None) -> float:
    """:func:`mutual_information` of two level images (:func:`_levels`)."""
    joint = cv2.calcHist([la, lb], [0, 1], mask, [bins, bins], [0, bins, 0, bins]).astype(np.float64)
    p = joint / max(joint.sum(), 1.0)
    h_ab, h_a = _entropy(p), _entropy(p.sum(1))
    h_b = _entropy(p.sum(0))
    if normalized:
        return float((h_a + h_b) / h_ab) if h_ab > 0 else 1.0
    return float(h_a + h_b - h_ab)


#: nats: the lattice :class:`_MiCost` rounds its value to (:func:`snap`)
COST_QUANTUM = 2.0 ** -36
#: sub-levels per histogram bin in :class:`_MiCost`'s linear binning (a 16-bit histogram): a
#: moving pixel's weight moves between its two bins in steps of 1/256
SUB_LEVELS = 256
#: the share of a sub-level's weight that goes to the upper of its two bins
_UPPER_SHARE = (np.arange(SUB_LEVELS) + 0.5) / SUB_LEVELS
#: the same shares in units of 1 / (2 SUB_LEVELS), as integers: a histogram weighted by them is exact
_UPPER_ODD = 2 * np.arange(SUB_LEVELS, dtype=np.int64) + 1


class _MiCost:
    """-MI(warp(a, x, y, yaw), b) for a fixed ``b``, continuous in the pose: each pixel of the
    moving image counts in the two bins nearest its value, weighted linearly (a first-order
    B-spline Parzen window, as in Thevenaz & Unser 2000). Hard bins (:func:`mutual_information`)
    make the cost a staircase on which a change of the last bit of one warped pixel moves the
    optimum by centimetres (docs/design.md). ``b`` keeps hard levels (it does not move); the joint
    histogram is built on the pixels where ``b`` is lit, and its empty column is the moving image's
    marginal minus them. The moving values are quantised to :data:`SUB_LEVELS` per bin, so the
    marginal is one OpenCV histogram."""

    def __init__(self, a, b, grid, bins, normalized):
        self.a, self.grid, self.bins, self.normalized = a, grid, bins, normalized
        lb = _levels(b, bins).ravel()
        self.lit = np.flatnonzero(lb)
        self.lb_lit = lb[self.lit].astype(np.intp)
        self.n = lb.size
        self.h_b = _entropy(np.bincount(lb, minlength=bins) / self.n)

    def joint(self, moving: np.ndarray) -> np.ndarray:
        """The linearly binned joint histogram (bins x bins, pixel counts; rows: ``moving``, an
        image on b's grid in [0, 1], columns: b's levels)."""
        bins = self.bins
        # bin-centre coordinates: a value at a bin's centre counts fully in it
        v = cv2.max(cv2.min(np.asarray(moving, np.float32) * np.float32(bins) - np.float32(0.5), bins - 1 - 1e-3),
                    0.0)
        sub = (v * SUB_LEVELS).astype(np.uint16)
        h = cv2.calcHist([sub], [0], None, [bins * SUB_LEVELS], [0, bins * SUB_LEVELS]).reshape(bins, SUB_LEVELS)
        # the weight each bin gives the next, in integers (exact, no BLAS kernel's order of summation)
        upper = (h.astype(np.int64) * _UPPER_ODD).sum(axis=1) / (2.0 * SUB_LEVELS)
        marginal = h.sum(axis=1, dtype=np.float64) - upper
        marginal[1:] += upper[:-1]
        s = sub.ravel()[self.lit].astype(np.intp)
        lower, f = s // SUB_LEVELS, _UPPER_SHARE[s % SUB_LEVELS]
        cells = lower * bins + self.lb_lit
        joint = np.bincount(cells, weights=1.0 - f, minlength=bins * bins)
        joint[bins:] += np.bincount(cells, weights=f, minlength=bins * bins)[:-bins]
        joint = joint.reshape(bins, bins)
        joint[:, 0] = marginal - joint[:, 1:].sum(axis=1)
        return np.maximum(joint, 0.0)

    def __call__(self, params) -> float:
        x, y, yaw = params
        p = self.joint(warp(self.a, self.grid, x, y, yaw)) / self.n
        h_ab, h_a = _entropy(p), _entropy(p.sum(1))
        if self.normalized:
            cost = -float((h_a + self.h_b) / h_ab) if h_ab > 0 else -1.0
        else:
            cost = -float(h_a + self.h_b - h_ab)
        # rounded far below what the optimiser resolves (its ftol: 1e-6 of the cost), far above the last
        # bits another machine's arithmetic gives it: Powell then takes the same steps there
        return snap(cost, COST_QUANTUM)


def mi_register(radar: np.ndarray, lidar: np.ndarray, grid: BevGrid, start=(0.0, 0.0, 0.0),
                window=(2.0, 2.0, np.radians(5.0)), bins: int = 32, normalized: bool = False,
                blur=(1.5, 0.75)) -> Registration:
    """Maximise the mutual information of warp(radar) and lidar over (x, y, yaw) within
    ``start +- window`` (m, m, rad), coarse to fine: one bounded-Powell pass per Gaussian ``blur``
    (sigma, px of this grid) of both images, the widest basin first, every pass but the last on
    images of half the resolution (a third faster, as accurate on the held-out drives). The last
    pass keeps a slight blur: the MI of a linearly interpolated image peaks at whole-pixel shifts,
    where the interpolation does not smooth it (Pluim et al. 2000), and splits sparse translated
    pairs between the two pixels around the truth (per-pair std in x 16.9 -> 9.1 cm on the
    held-out street canyon). ``std`` from the cost's curvature (finite differences) at the
    optimum, scaled by the MI's own spread."""
    from scipy.optimize import minimize

    a = np.clip(np.asarray(radar, np.float32), 0, 1)
    b = np.clip(np.asarray(lidar, np.float32), 0, 1)
    start = np.asarray(start, float)
    window = np.asarray(window, float)
    bounds = list(zip(start - window, start + window))
    x0 = start
    for i, sigma in enumerate(blur):
        aa, bb, g = a, b, grid
        if i < len(blur) - 1 and grid.rows % 2 == 0 and grid.cols % 2 == 0:  # a coarse pass: half the pixels
            g = BevGrid(grid.rows // 2, grid.cols // 2, 2 * grid.resolution)
            aa, bb = (cv2.resize(img, (g.cols, g.rows), interpolation=cv2.INTER_AREA) for img in (a, b))
            sigma = sigma / 2
        if sigma:
            aa, bb = cv2.GaussianBlur(aa, (0, 0), sigma), cv2.GaussianBlur(bb, (0, 0), sigma)
        cost = _MiCost(aa, bb, g, bins, normalized)
        res = minimize(cost, x0, method="Powell", bounds=bounds,
                       options={"xtol": 1e-3, "ftol": 1e-6, "maxfev": 400})
        x0 = res.x
    best = -float(res.fun)
    std = _curvature_std(cost, x0,
                         np.array([grid.resolution / 2, grid.resolution / 2, np.radians(0.5)]))
    return Registration(float(x0[0]), float(x0[1]), float(wrap_angle(x0[2])), best, std,
                        "nmi" if normalized else "mi")


def _curvature_std(cost, x0: np.ndarray, step: np.ndarray) -> np.ndarray:
    """Standard deviations from the diagonal curvature of ``cost`` at its minimum ``x0``:
    sigma_i = sqrt(2 * dcost / d2cost_i), dcost = the cost's rise over one step (its noise)."""
    f0 = cost(x0)
    out = np.full(3, np.nan)
    for i in range(3):
        e = np.zeros(3)
        e[i] = step[i]
        fp, fm = cost(x0 + e), cost(x0 - e)
        curv = (fp + fm - 2 * f0) / step[i] ** 2
        if curv > 0:
            rise = max(abs(min(fp, fm) - f0), 1e-6)
            out[i] = float(np.sqrt(2 * rise / curv))
    return out
