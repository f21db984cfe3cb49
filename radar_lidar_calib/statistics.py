"""Running statistics of the per-pair estimates (Table 4, plus what an online user needs).

Each registered pair gives a measurement of T_lidar_radar = (x, y, yaw) with a score. A
measurement is **accepted** when its score reaches ``min_score`` and, once ``gate_after`` pairs
are in, when it lies within ``gate`` (m, m, rad) of the running robust estimate (yaw compared on
the circle). Over the accepted ones:

- the robust estimate: the median of x and y, and the circular median of yaw (the angle that
  minimises the summed absolute angular distance), so a few wrong pairs do not move it;
- mean and std of x, y and yaw (yaw: circular mean, and the std of the deviations from it), as
  Table 4; standard errors (std / sqrt(n)); the 3 x 3 covariance of (x, y, yaw deviations) /
  n, i.e. of the mean;
- **converged** (documented rule): at least ``min_pairs`` accepted and the standard errors
  below ``converge_se`` (default 2 cm, 2 cm, 0.1 deg), and the robust estimate moved less than
  those over the last ``stable_pairs`` accepted pairs.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np


def wrap(a):
    return (np.asarray(a, float) + np.pi) % (2 * np.pi) - np.pi


def circular_mean(angles: np.ndarray) -> float:
    angles = np.asarray(angles, float)
    return float(np.arctan2(np.sin(angles).mean(), np.cos(angles).mean())) if len(angles) else float("nan")


def circular_median(angles: np.ndarray, reference_size: int = 256) -> float:
    """The angle (rad, wrapped to [-pi, pi)) that minimises the summed absolute angular distance
    to ``angles`` (rad): the median of the deviations from a reference angle, the sample medoid of
    at most ``reference_size`` quantiles of them. O(n log n) in time (a sort), O(n) in memory (a full
    medoid would be O(n^2): 1.6 GB of temporaries after an hour of 4 Hz pairs)."""
    a = wrap(np.ravel(angles))
    if not len(a):
        return float("nan")
    ref = np.sort(a)
    if len(ref) > reference_size:  # quantiles keep the reference where the mass is
        ref = ref[np.linspace(0, len(ref) - 1, reference_size).round().astype(int)]
    ref = ref[np.argmin(np.abs(wrap(ref[:, None] - ref[None, :])).sum(axis=1))]
    m = float(wrap(ref + np.median(wrap(a - ref))))
    return -np.pi if m >= np.pi else m  # wrap's rounding can give +pi


def robust_estimate(values: np.ndarray) -> np.ndarray:
    """(x, y, yaw) of n x 3 accepted values (m, m, rad): the medians, circular for yaw."""
    return np.array([np.median(values[:, 0]), np.median(values[:, 1]), circular_median(values[:, 2])])


@dataclass(slots=True)
class Measurement:
    """One pair's estimate of T_lidar_radar: stamp (s), x, y (m), yaw (rad), score; whether it
    was accepted, and why not."""

    stamp: float
    x: float
    y: float
    yaw: float
    score: float
    accepted: bool = False
    reason: str = ""

    def to_dict(self) -> dict:
        return {"stamp": self.stamp, "x": self.x, "y": self.y, "yaw": self.yaw, "score": self.score,
                "accepted": self.accepted, **({"reason": self.reason} if self.reason else {})}


@dataclass
class StatisticsConfig:
    min_score: float = 0.0
    gate: tuple = (1.0, 1.0, np.radians(5.0))
    gate_after: int = 5
    min_pairs: int = 20
    converge_se: tuple = (0.02, 0.02, np.radians(0.1))
    stable_pairs: int = 10


def _with_room(rows: np.ndarray, used: int, n: int) -> np.ndarray:
    """``rows`` (its first ``used`` rows kept) with room for ``n`` rows: itself when it has it,
    else a copy at least twice as long (amortised O(1) per row)."""
    if n <= len(rows):
        return rows
    grown = np.empty((max(n, 2 * len(rows)), rows.shape[1]), rows.dtype)
    grown[:used] = rows[:used]
    return grown


#: the columns of :meth:`RunningStatistics.table` (and of the state file's measurements)
TABLE_COLUMNS = ("stamp", "x", "y", "yaw", "score", "accepted")


@dataclass
class RunningStatistics:
    """Every measurement taken in (a few hundred bytes each), the accepted (x, y, yaw) in one
    array, and the last ``stable_pairs`` robust estimates: O(n log n) per accepted pair (the
    medians), with temporaries of O(n)."""

    config: StatisticsConfig = field(default_factory=StatisticsConfig)
    measurements: list = field(default_factory=list, init=False)  # every one, in order: only through add()

    def __post_init__(self):
        self._values = np.empty((64, 3))  # accepted (x, y, yaw), the first ``used`` rows
        self._used = 0
        self._table = np.empty((64, len(TABLE_COLUMNS)))  # every measurement's row, the first len(measurements)
        self._history = deque(maxlen=max(int(self.config.stable_pairs), 1))  # estimates after accepted pairs
        self._estimate = np.full(3, np.nan)

    def add(self, m: Measurement) -> Measurement:
        """Gate ``m`` and take it in; returns it with ``accepted`` / ``reason`` set."""
        c = self.config
        values = np.array([m.x, m.y, m.yaw, m.score], float)
        if not np.all(np.isfinite(values)):
            m.accepted, m.reason = False, "not finite"
        elif m.score < c.min_score:
            m.accepted, m.reason = False, f"score {m.score:.3g} < {c.min_score:.3g}"
        elif self.used >= c.gate_after:
            est = self.estimate
            off = np.abs([m.x - est[0], m.y - est[1], wrap(m.yaw - est[2])])
            if np.any(off > np.asarray(c.gate)):
                m.accepted, m.reason = False, "outside the gate around the running estimate"
            else:
                m.accepted = True
        else:
            m.accepted = True
        m.yaw = float(wrap(m.yaw))
        self._append_rows([m])
        self.measurements.append(m)
        if m.accepted:
            self._values = _with_room(self._values, self._used, self._used + 1)
            self._values[self._used] = (m.x, m.y, m.yaw)
            self._used += 1
            self._estimate = robust_estimate(self._values[: self._used])
            self._history.append(self._estimate)
        return m

    def load(self, measurements) -> None:
        """Take in ``measurements`` whose ``accepted`` was decided before (a state file), without
        gating them again: O(n log n) in all, where :meth:`add` one by one is O(n^2 log n) (hours
        for a day of 4 Hz pairs). The estimate and the convergence history come out as they would
        from adding them one by one with the gating that accepted them."""
        ms = list(measurements)
        for m in ms:
            m.yaw = float(wrap(m.yaw))
        self._append_rows(ms)
        self.measurements.extend(ms)
        new = np.array([(m.x, m.y, m.yaw) for m in ms if m.accepted], float).reshape(-1, 3)
        if not len(new):
            return
        n = self._used + len(new)
        self._values = _with_room(self._values, self._used, n)
        self._values[self._used: n] = new
        first = max(self._used + 1, n - self._history.maxlen + 1)  # the estimates the history keeps
        self._used = n
        for k in range(first, n + 1):
            self._estimate = robust_estimate(self._values[:k])
            self._history.append(self._estimate)

    def _append_rows(self, ms: list) -> None:
        n, k = len(self.measurements), len(ms)
        self._table = _with_room(self._table, n, n + k)
        self._table[n: n + k] = [(m.stamp, m.x, m.y, m.yaw, m.score, float(m.accepted)) for m in ms]

    def table(self) -> np.ndarray:
        """Every measurement as a row of :data:`TABLE_COLUMNS` (stamp s, x m, y m, yaw rad, score,
        accepted 1/0), in order: a copy, O(n) with no Python object per row (the state file's)."""
        return self._table[: len(self.measurements)].copy()

    def _accepted(self) -> np.ndarray:
        return self._values[: self._used]

    @property
    def used(self) -> int:
        return self._used

    @property
    def rejected(self) -> int:
        return len(self.measurements) - self.used

    @property
    def estimate(self) -> np.ndarray:
        """The robust estimate (x, y, yaw): medians, circular for yaw; nan before any pair."""
        return self._estimate.copy()

    def summary(self) -> dict:
        """Mean, std, standard errors, covariance, counts and the convergence flag."""
        a = self._accepted()
        n = len(a)
        c = self.config
        out = {"pairs_used": n, "pairs_rejected": self.rejected, "pairs_total": len(self.measurements)}
        if n == 0:
            return {**out, "estimate": [np.nan] * 3, "mean": [np.nan] * 3, "std": [np.nan] * 3,
                    "standard_error": [np.nan] * 3, "covariance": np.full((3, 3), np.nan).tolist(), "converged": False}
        yaw_mean = circular_mean(a[:, 2])
        dev = np.column_stack([a[:, 0], a[:, 1], wrap(a[:, 2] - yaw_mean)])
        mean = np.array([a[:, 0].mean(), a[:, 1].mean(), yaw_mean])
        std = dev.std(axis=0, ddof=1) if n > 1 else np.full(3, np.nan)
        se = std / np.sqrt(n)
        cov = np.cov(dev.T) / n if n > 2 else np.full((3, 3), np.nan)
        est = self.estimate
        converged = bool(n >= c.min_pairs and np.all(se < np.asarray(c.converge_se)))
        if converged and len(self._history) >= c.stable_pairs:
            recent = np.array(self._history)
            drift = np.abs([np.ptp(recent[:, 0]), np.ptp(recent[:, 1]), np.ptp(wrap(recent[:, 2] - est[2]))])
            converged = bool(np.all(drift < np.asarray(c.converge_se)))
        elif converged:
            converged = False
        return {**out, "estimate": est.tolist(), "mean": mean.tolist(), "std": std.tolist(),
                "standard_error": se.tolist(), "covariance": cov.tolist(), "converged": converged}
