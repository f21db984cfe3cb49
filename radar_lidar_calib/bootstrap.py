"""The bootstrap: the radar's mounting (T_lidar_radar) before any radar scan can be deskewed.

Its pairs are registered over the full circle of yaw, and some registrations of a place with
little structure, or of one that repeats itself (regular poles, a rail), land anywhere, some of
them on the same wrong place. The mounting is the largest set of registrations that agree with
one of them within the statistics' gate (1 m, 1 m, 5 deg), each moved by its own motion to the
same time (:func:`moved_rows`), among those within ``calibration.max_lever_arm`` of the LiDAR. It
is found once that set holds ``needed`` pairs and at least :data:`DOMINANCE` times as many as any
set of them away from it; its robust fit is the estimate. Wrong early registrations therefore
cannot hold the mounting back, as a gate around the first pairs' fit would, nor can a repeating
place decide it on its own.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .statistics import Measurement, predict, RunningStatistics, StatisticsConfig, wrap

#: agreeing registrations after which the next pairs search +- 10 deg around them, not the full
#: circle, when they are also this share of the registrations so far
NARROW_AFTER, NARROW_SHARE = 4, 0.75
#: the mounting's set must hold this many times the registrations of the largest set beyond twice
#: the gate from it
DOMINANCE = 2.0
#: the latest registrations searched for agreement (a bootstrap that goes on for hours stays O(1))
WINDOW = 256


def moved_rows(rows: np.ndarray) -> np.ndarray:
    """(n, 3) x, y, yaw of accepted rows (n, 10: x, y, yaw, vx, vy, wz, offset, range-bias sensitivity), each moved by its
    own motion to its offset's zero (the first-order motion model of :func:`.statistics.predict`)."""
    own = np.vstack([rows[:, :3].T, np.zeros(len(rows))])  # every row's theta: itself, tau 0
    return 2 * rows[:, :3] - predict(own, rows)


def _gaps(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|a - b| of (..., 3) x, y, yaw, the yaw wrapped."""
    gap = np.abs(a - b)
    gap[..., 2] = np.abs(wrap(gap[..., 2]))
    return gap


def agreeing_rows(moved: np.ndarray, gate) -> np.ndarray:
    """Indices of the largest set of ``moved`` (n, 3) within ``gate`` (m, m, rad) of one of them;
    the earliest such set on a tie."""
    if not len(moved):
        return np.zeros(0, int)
    inside = np.all(_gaps(moved[:, None, :], moved[None, :, :]) <= np.asarray(gate, float), axis=2)
    return np.nonzero(inside[int(np.argmax(inside.sum(axis=1)))])[0]


def _ungated(config: StatisticsConfig) -> RunningStatistics:
    return RunningStatistics(dataclasses.replace(config, gate_after=np.iinfo(np.int64).max))


class Bootstrap:
    """Every bootstrap registration (``registrations``, ungated: the state file keeps them), the fit
    of the largest agreeing set (``agreeing``) and the size of the largest set away from it."""

    def __init__(self, config: StatisticsConfig, needed: int, max_lever_arm: float = 10.0):
        self.config = config
        self.needed = int(needed)
        self.max_lever_arm = float(max_lever_arm)
        self.registrations = _ungated(config)
        self.agreeing = _ungated(config)
        self._members = np.zeros(0, int)
        self.rival = 0  # registrations of the largest set away from the agreeing one
        self.rival_distance = 0.0  # m, between the two

    def add(self, m: Measurement) -> None:
        self.registrations.add(m)
        self._update()

    def load(self, measurements) -> None:
        """Registrations saved during a bootstrap (a state file)."""
        self.registrations.load(measurements)
        self._update()

    def _update(self) -> None:
        rows = self.registrations.accepted
        first = max(len(rows) - WINDOW, 0)
        moved = moved_rows(rows[first:])
        near = np.nonzero(np.all(np.abs(moved[:, :2]) <= self.max_lever_arm, axis=1))[0]
        members = first + near[agreeing_rows(moved[near], self.config.gate)]
        self.rival, self.rival_distance = 0, 0.0
        if len(members):
            centre = np.median(moved[members - first], axis=0)
            away = np.nonzero(np.any(_gaps(moved, centre) > 2 * np.asarray(self.config.gate, float), axis=1))[0]
            rival = away[agreeing_rows(moved[away], self.config.gate)]
            if len(rival):
                self.rival = len(rival)
                self.rival_distance = float(np.hypot(*(np.median(moved[rival, :2], axis=0) - centre[:2])))
        if np.array_equal(members, self._members):
            return
        self._members = members
        accepted = [m for m in self.registrations.measurements if m.accepted]
        self.agreeing = _ungated(self.config)
        for i in members:
            self.agreeing.add(accepted[i])

    @property
    def agree(self) -> int:
        """How many registrations agree on the mounting."""
        return len(self._members)

    @property
    def found(self) -> bool:
        return self.agree >= self.needed and self.agree >= DOMINANCE * self.rival

    @property
    def narrowed(self) -> bool:
        """Whether the next pairs may search around :attr:`estimate` instead of the full circle."""
        return self.agree >= NARROW_AFTER and self.agree >= NARROW_SHARE * self.registrations.used

    @property
    def estimate(self) -> np.ndarray:
        """The agreeing registrations' robust fit (x, y, yaw); nan before any."""
        return self.agreeing.estimate

    def predict(self, m: Measurement) -> np.ndarray:
        return self.agreeing.predict(m)

    def table(self) -> np.ndarray:
        return self.registrations.table()

    def advice(self) -> str:
        """'' until the bootstrap has registered twice the pairs it needs; then why it goes on."""
        n = self.registrations.total
        if self.found or n < 2 * self.needed:
            return ""
        if self.agree >= self.needed:
            why = (f"two mountings {self.rival_distance:.1f} m apart agree about equally ({self.agree} and "
                   f"{self.rival} of {n} registrations): the place repeats itself (regular poles, a rail)")
        else:
            why = (f"at most {self.agree} of {n} registrations agree ({self.needed} needed): the radar and LiDAR "
                   "BEVs do not match here (check radar.* and lidar.*, the translator) or the place has too "
                   "little structure")
        return (f"the radar's mounting is not found yet: {why}; drive on where there is more structure, or "
                "give calibration.initial_guess")
