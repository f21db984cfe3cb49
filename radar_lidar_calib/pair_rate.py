"""How many pairs are registered: every one while calibrating (or one per ``calibrating_period``
once a segment has started and no change builds), one per ``watch_period`` once the estimate is
converged and only the watch for a change needs pairs (watching).

- **calibrating** (``pairing.calibrating_period``, default 0: every pair): while not converged. With a
  period (a small or busy computer's budget), still **every pair** while the segment is young (its
  bootstrap, then until ``statistics.min_pairs`` pairs are fitted: where one pair adds most), while
  a change is suspected (the newest pair more than ``pairing.suspect`` scatters off the estimate,
  or :mod:`.change`'s statistic past ``change.hold``), confirmed or bootstrapped, and while a
  restored state file's estimate is being tested by the first pairs after a restart.
- **watching** (``pairing.watch_period``, default 0.5 s): the estimate converged and tested by the watch.
  A knock's first pair lies past ``suspect`` and brings every pair back, so the rest of the
  detection runs at the full rate: the delay grows by a watch period and the nodes' latency.

The pairs kept are chosen by their radar scan's stamp alone, the first of each period
(``floor(stamp / period)`` changes), so radar_bev_node picks the same scans as the calibration
node (it reads the period from the calibration node's latched ``~/pair_period``), and
lidar_bev_node draws only the clouds that may pair with them (:func:`lidar_wanted`). A pair left
out on purpose is counted as skipped (by mode), never as lost. ``calibrate`` (offline) registers
every pair: it has no CPU to share.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

MODES = ("calibrating", "watching")
#: s: how far a radar scan's stamp may fall after its period's nominal place (a late scan), in
#: :func:`lidar_wanted`'s margin
STAMP_JITTER = 0.02


@dataclass(frozen=True)
class PairRateConfig:
    """Seconds between registered pairs in each mode (0: every pair), and how far (per-pair
    scatters) the newest pair may lie off the estimate before watching goes back to calibrating."""

    calibrating_period: float = 0.0
    watch_period: float = 0.5
    suspect: float = 4.0

    @classmethod
    def from_params(cls, params: dict) -> "PairRateConfig":
        return cls(float(params.get("pairing.calibrating_period", 0.0)), float(params.get("pairing.watch_period", 0.5)),
                   float(params.get("pairing.suspect", 4.0)))

    def period(self, mode: str) -> float:
        """s between registered pairs in ``mode``."""
        return self.watch_period if mode == "watching" else self.calibrating_period


def cost(config: PairRateConfig, min_pairs: int) -> str:
    """What the pair rate's periods cost, in a line for /diagnostics (``pair_budget``): a later
    convergence for a calibrating period, a later detection for a watch period."""
    parts = []
    if config.calibrating_period > 0:
        parts.append(f"calibrating: one pair per {config.calibrating_period:g} s after a segment's first {min_pairs} "
                     "(every pair while a change builds): less CPU, a later convergence, none where the standard "
                     "errors only just reach their limits")
    else:
        parts.append("calibrating: every pair")
    if config.watch_period > 0:
        parts.append(f"watching: one pair per {config.watch_period:g} s: a knock is found up to "
                     f"{config.watch_period:g} s later (its first pair brings every pair back)")
    else:
        parts.append("watching: every pair")
    return "; ".join(parts)


def slot(stamp: float, period: float) -> int | None:
    """The period a scan stamped ``stamp`` (s) falls in; None with ``period`` 0 (every scan its own)."""
    return None if period <= 0 else math.floor(stamp / period)


def lidar_wanted(stamp: float, period: float, radar_period: float, margin: float) -> bool:
    """Whether a LiDAR scan stamped ``stamp`` (s) may pair with the first radar scan of a period:
    within ``margin`` s (``pairing.t_max`` and :data:`STAMP_JITTER`: the pairing compares header
    stamps) of [k period, k period + radar_period] for the nearest k."""
    if period <= 0:
        return True
    start = math.floor((stamp + margin) / period) * period
    return start - margin <= stamp <= start + radar_period + margin


class PairRate:
    """The mode and the scans kept: :meth:`wants` once per pair (or radar scan), in stamp order."""

    def __init__(self, config: PairRateConfig = PairRateConfig()):
        self.config = config
        self.mode = "calibrating"
        self.every = False  # every pair now (a young segment, a change building), whatever the mode's period
        self.skipped = dict.fromkeys(MODES, 0)
        self._last: int | None = None

    @property
    def period(self) -> float:
        """s between the pairs kept now (0: every pair)."""
        return 0.0 if self.every else self.config.period(self.mode)

    def set_mode(self, mode: str, every: bool = False) -> bool:
        """Switch to ``mode``, at every pair when ``every`` (calibrating only); True when the mode or period changed."""
        if mode not in MODES:
            raise ValueError(f"mode {mode!r} is not one of {MODES}")
        before = (self.mode, self.period)
        self.mode, self.every = mode, bool(every and mode == "calibrating")
        return (self.mode, self.period) != before

    def wants(self, radar_stamp: float) -> bool:
        """Whether the pair of the radar scan stamped ``radar_stamp`` (s) is registered: the first of
        its period (a stamp going back, a replay looping, starts again); else counted as skipped."""
        k = slot(radar_stamp, self.period)
        if k is None or k != self._last:
            self._last = k
            return True
        self.skipped[self.mode] += 1
        return False
