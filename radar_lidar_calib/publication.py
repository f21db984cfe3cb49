"""What fusion stacks receive: the whole T_lidar_radar, and which estimate is published as accepted.

**The whole transform.** The registration estimates x, y and yaw; the radar's z, roll and pitch in
the LiDAR frame are the rig's fixed parts, from CAD (``calibration.fixed``, with their stated
standard deviations ``calibration.fixed_std``; not given: 0 with variance 1e6). The BEVs live in the
LiDAR's own frame, so ``T_lidar_radar = Trans(x, y, z) Rz(yaw) Ry(pitch) Rx(roll)``
(:func:`~.transforms.matrix_from_xyzrpy`'s order).

**Two promises.** The *running* estimate moves with every pair. The *accepted* calibration is what
``~/extrinsic``, ``~/extrinsic_pose`` and ``/tf_static`` carry (policy ``accepted``, the default):

- at start, the state file's accepted calibration if there is one, else ``calibration.initial_guess``
  if given, else nothing;
- replaced when the estimate first converges, and after that only when the converged estimate
  moves from the accepted one by more than half its standard error on an axis (x, y, yaw, the time
  offset), so a static transform is not republished with every pair;
- after a detected change of the mounting (:meth:`Publication.change`), the last accepted one stays,
  flagged ``change_pending``, until the estimate converges again.

Policy ``running`` publishes every running estimate instead (what the nodes did before). The
:attr:`Publication.state` is one of :data:`STATES`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .statistics import wrap
from .transforms import matrix_from_xyzrpy

#: the calibration state a fusion stack reads: nothing yet; pairs coming in, nothing accepted; an
#: accepted calibration published; a change detected, the last accepted one still published
STATES = ("none", "calibrating", "accepted", "change_pending")
POLICIES = ("accepted", "running")
#: variance of a part that is neither estimated nor given (the 6 x 6 covariance's "unknown")
UNKNOWN_VARIANCE = 1e6
#: a converged estimate replaces the accepted one when it moved by more than this many standard errors
REPUBLISH_SE = 0.5


@dataclass(frozen=True)
class FixedParts:
    """The radar's z (m), roll and pitch (rad) in the LiDAR frame, from CAD, with their standard
    deviations; ``known`` False: not given (0, variance :data:`UNKNOWN_VARIANCE`)."""

    z: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    std: tuple = (0.0, 0.0, 0.0)
    known: bool = False

    @classmethod
    def from_params(cls, params: dict) -> "FixedParts":
        fixed = list(params.get("calibration.fixed", []) or [])
        if len(fixed) != 3:
            return cls()
        std = tuple(float(v) for v in params.get("calibration.fixed_std", [0.02, 0.0087, 0.0087]))
        return cls(*(float(v) for v in fixed), std=std, known=True)

    @property
    def variance(self) -> np.ndarray:
        return np.square(self.std) if self.known else np.full(3, UNKNOWN_VARIANCE)


@dataclass(frozen=True)
class Calibration:
    """A whole T_lidar_radar: ``x``, ``y`` (m), ``yaw`` (rad) estimated and ``fixed`` the rig's; the 3 x 3
    covariance of (x, y, yaw); the radar's time offset (s) with its std; where it comes from
    (``converged``, ``state_file``, ``initial_guess``, ``running``); the data stamp (s) it is of."""

    x: float
    y: float
    yaw: float
    covariance: np.ndarray = field(default_factory=lambda: np.full((3, 3), np.nan))
    time_offset: float = 0.0
    time_offset_std: float = float("nan")
    source: str = "running"
    stamp: float = 0.0
    fixed: FixedParts = FixedParts()

    @property
    def xyzrpy(self) -> np.ndarray:
        """[x, y, z, roll, pitch, yaw] (m, rad) of T_lidar_radar."""
        f = self.fixed
        return np.array([self.x, self.y, f.z, f.roll, f.pitch, self.yaw], float)

    def matrix(self) -> np.ndarray:
        """T_lidar_radar, 4 x 4: Trans(x, y, z) Rz(yaw) Ry(pitch) Rx(roll)."""
        return matrix_from_xyzrpy(self.xyzrpy)

    @property
    def standard_errors(self) -> np.ndarray:
        """(x, y, yaw) standard errors (m, m, rad); nan where unknown."""
        d = np.diag(np.asarray(self.covariance, float))
        return np.sqrt(np.where(d >= 0, d, np.nan))

    def covariance6(self) -> np.ndarray:
        """6 x 6 covariance in ROS order (x, y, z, roll, pitch, yaw): the estimate's x, y, yaw block
        (an unknown variance: :data:`UNKNOWN_VARIANCE`, no correlation), the fixed parts' variances."""
        cov3 = np.asarray(self.covariance, float)
        unknown = ~np.isfinite(np.diag(cov3))
        cov3 = np.nan_to_num(cov3, nan=0.0, posinf=0.0, neginf=0.0)
        cov3[np.diag_indices(3)] = np.where(unknown, UNKNOWN_VARIANCE, np.diag(cov3))
        c = np.zeros((6, 6))
        idx = [0, 1, 5]
        c[np.ix_(idx, idx)] = cov3
        c[[2, 3, 4], [2, 3, 4]] = self.fixed.variance
        return c

    def record(self) -> dict:
        """The values a fusion stack reads with the state (plain floats, m, rad, s)."""
        se = self.standard_errors
        x, y, z, roll, pitch, yaw = (float(v) for v in self.xyzrpy)
        return {"source": self.source, "stamp": float(self.stamp), "x": x, "y": y, "z": z, "roll": roll,
                "pitch": pitch, "yaw": yaw, "standard_error_x": float(se[0]), "standard_error_y": float(se[1]),
                "standard_error_yaw": float(se[2]), "time_offset": float(self.time_offset),
                "time_offset_std": float(self.time_offset_std), "fixed_parts_known": self.fixed.known}


def from_summary(summary: dict, fixed: FixedParts, source: str, stamp: float) -> Calibration | None:
    """The :class:`Calibration` of a statistics ``summary`` (None while it has no estimate)."""
    est = summary["estimate"]
    if not np.all(np.isfinite(est)):
        return None
    return Calibration(float(est[0]), float(est[1]), float(est[2]), np.asarray(summary["covariance"], float),
                       float(summary["time_offset"]), float(summary["time_offset_std"]), source, float(stamp), fixed)


def from_result(result: dict, fixed: FixedParts) -> Calibration | None:
    """The :class:`Calibration` of a result JSON (``Calibrator.result()``), ``converged`` or ``not
    converged``; None without an estimate."""
    summary = {**result, "estimate": [result["x"], result["y"], result["yaw"]]}
    return from_summary(summary, fixed, "converged" if result["converged"] else "not converged", 0.0)


def from_record(record: dict, fixed: FixedParts) -> Calibration | None:
    """A :meth:`Calibration.record` read back (a state file's ``accepted``); None if it is not one."""
    try:
        se = [float(record[f"standard_error_{k}"]) for k in ("x", "y", "yaw")]
        return Calibration(float(record["x"]), float(record["y"]), float(record["yaw"]), np.diag(np.square(se)),
                           float(record.get("time_offset", 0.0)), float(record.get("time_offset_std", np.nan)),
                           "state_file", float(record.get("stamp", 0.0)), fixed)
    except (KeyError, TypeError, ValueError):
        return None


def moved(new: Calibration, old: Calibration, factor: float = REPUBLISH_SE) -> bool:
    """Whether ``new`` lies more than ``factor`` of its standard errors from ``old`` on x, y, yaw or the
    time offset (an axis whose standard error is unknown: any change of it)."""
    se = np.r_[new.standard_errors, new.time_offset_std]
    gap = np.abs([new.x - old.x, new.y - old.y, float(wrap(new.yaw - old.yaw)), new.time_offset - old.time_offset])
    limit = np.where(np.isfinite(se), factor * se, 0.0)
    return bool(np.any(gap > limit))


class Publication:
    """Which calibration the accepted outputs carry, and the state (module docstring). ``initial``:
    the state file's accepted calibration or the CAD guess, published at start."""

    def __init__(self, policy: str = "accepted", fixed: FixedParts = FixedParts(),
                 initial: Calibration | None = None):
        if policy not in POLICIES:
            raise ValueError(f"publish policy {policy!r} is not one of {POLICIES}")
        self.policy = policy
        self.fixed = fixed
        self.accepted = initial
        self.change_pending = False
        self.calibrating = False  # pairs have come in

    @property
    def state(self) -> str:
        if self.change_pending:
            return "change_pending"
        if self.accepted is not None:
            return "accepted"
        return "calibrating" if self.calibrating else "none"

    def update(self, summary: dict, stamp: float, hold: bool = False) -> Calibration | None:
        """After a pair: the calibration to publish now on the accepted outputs, or None (unchanged).
        ``hold``: a change is building (:meth:`~.pipeline.Calibrator.change_building`), so no converged
        estimate replaces the accepted one now (it may hold pairs of two mountings)."""
        self.calibrating = self.calibrating or summary.get("pairs_total", 0) > 0
        if self.policy == "running":
            running = from_summary(summary, self.fixed, "converged" if summary["converged"] else "running", stamp)
            if running is not None:
                self.accepted = running
            return running
        if not summary["converged"] or hold:
            return None
        new = from_summary(summary, self.fixed, "converged", stamp)
        old = self.accepted
        if new is None or (old is not None and old.source == "converged" and not self.change_pending
                           and not moved(new, old)):
            return None
        self.accepted, self.change_pending = new, False
        return new

    def change(self) -> None:
        """A change of the mounting or time offset was detected: the accepted calibration stays, flagged."""
        if self.accepted is not None and self.policy == "accepted":
            self.change_pending = True

    def record(self) -> dict:
        """The machine-readable state: :attr:`state` and the accepted calibration's values."""
        return {"state": self.state, "policy": self.policy,
                **(self.accepted.record() if self.accepted is not None else {})}
