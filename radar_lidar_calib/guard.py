"""The translator guard: per pair, whether a learned translation kept the radar's structure.

A generator trained on another radar can destroy the structure of a scan (draw nothing, or draw
walls where there are none): its registration then lands metres away, or turned. With the guard,
``pipeline.register_pair`` registers the raw radar BEV too (phase correlation, the same yaw
search), and where the two poses differ by more than :data:`GUARD_PIXELS` / :data:`GUARD_YAW` the
raw radar itself says which pose is right: the mutual information of the raw radar BEV with the
LiDAR BEV at either pose (both images blurred by :data:`GUARD_BLUR` px, so that a pose a pixel off
is not punished). A pair whose translated pose loses, or whose translation is empty, or whose
translation scores under the statistics' floor (``calibration.min_score``) where the raw radar
reaches it, is registered on the raw radar instead and counted (``translator_fallbacks``). A
model that loses on most pairs does not fit the radar (:func:`misfit_advice`).
"""
from __future__ import annotations

import cv2
import numpy as np

from .bev import BevGrid
from .register import _MiCost, wrap_angle

#: px of the BEV grid, rad: a translated pair's pose and the raw radar's own pose within this agree
#: (no further test). Tight, because after the bootstrap a registration is held within
#: ``calibration.search_window`` of its start, and a broken translation ends inside it (a mirrored
#: scene: 1.5 m and 1.7 deg off on a simulated street)
GUARD_PIXELS, GUARD_YAW = 2.0, np.radians(1.5)
#: px: the Gaussian blur of both images for the raw radar's comparison of the two poses
GUARD_BLUR = 1.5
#: fraction of a translated image's cells above 0.05 under which it is empty (nothing drawn)
MIN_LIT = 1e-4
#: after this many guarded registrations, more than MISFIT_SHARE of them falling back: the model does not
#: fit (not fewer: the bootstrap's first 8, searching every yaw, are the hardest, and a model that fits
#: can lose most of them)
MISFIT_PAIRS, MISFIT_SHARE = 16, 0.5


def lit_fraction(image: np.ndarray, level: float = 0.05) -> float:
    """Fraction of the cells of a BEV in [0, 1] above ``level``."""
    return float(np.count_nonzero(np.asarray(image) > level)) / max(1, np.asarray(image).size)


def poses_agree(a, b, resolution: float) -> bool:
    """Whether two poses (x, y, yaw) are within GUARD_PIXELS (of ``resolution`` m) and GUARD_YAW."""
    return bool(np.hypot(a[0] - b[0], a[1] - b[1]) <= GUARD_PIXELS * resolution
                and abs(float(wrap_angle(a[2] - b[2]))) <= GUARD_YAW)


def translation_kept(translated: np.ndarray, translated_pose, raw_pose, radar_bev: np.ndarray,
                     lidar_bev: np.ndarray, grid: BevGrid) -> bool:
    """Whether the translated pair's pose stands: the translation drew something, and its pose agrees
    with the raw radar's or fits the raw radar at least as well (MI, blurred images)."""
    if lit_fraction(translated) < MIN_LIT:
        return False
    if poses_agree(translated_pose, raw_pose, grid.resolution):
        return True
    a = cv2.GaussianBlur(np.clip(np.asarray(radar_bev, np.float32), 0, 1), (0, 0), GUARD_BLUR)
    b = cv2.GaussianBlur(np.clip(np.asarray(lidar_bev, np.float32), 0, 1), (0, 0), GUARD_BLUR)
    cost = _MiCost(a, b, grid, 32, False)
    return cost(np.asarray(translated_pose, float)) <= cost(np.asarray(raw_pose, float))


def misfit_advice(fallbacks: int, guarded: int) -> str:
    """The line that says a model does not fit this radar ('' while it does, or too few pairs tell)."""
    if guarded < MISFIT_PAIRS or fallbacks <= MISFIT_SHARE * guarded:
        return ""
    return (f"the translator does not fit this radar: {fallbacks} of {guarded} registrations fell back to the raw "
            "radar instead; train one with `radar-lidar-calib self-train`")
