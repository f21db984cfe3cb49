"""The bootstrap: the radar's mounting (T_lidar_radar) before any radar scan can be deskewed.

Its pairs are registered over the full circle of yaw, and some registrations of a place with
little structure, or of a repeated one, land anywhere. The mounting is the largest set of
registrations that agree with one of them, within the statistics' gate (1 m, 1 m, 5 deg), each
moved by its own motion to the same time (:func:`agreeing_rows`). It is found once that set holds
``needed`` pairs; its robust fit is the estimate. An early wrong registration therefore cannot
hold the mounting back, as a gate around the first pairs' fit would.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .statistics import Measurement, RunningStatistics, StatisticsConfig, predict, wrap

#: agreeing registrations after which the next pairs search +- 10 deg around them, not the full
#: circle, when they are also this share of the registrations so far
NARROW_AFTER, NARROW_SHARE = 4, 0.75
#: the latest registrations searched for agreement (a bootstrap that goes on for hours stays O(1))
WINDOW = 256


def _ungated(config: StatisticsConfig) -> RunningStatistics:
    return RunningStatistics(dataclasses.replace(config, gate_after=np.iinfo(np.int64).max))


def agreeing_rows(rows: np.ndarray, gate) -> np.ndarray:
    """Indices of the largest set of accepted rows (n, 7: x, y, yaw, vx, vy, wz, offset) within
    ``gate`` (m, m, rad) of one of them, each moved by its own motion to its offset's zero (the
    first-order motion model of :func:`.statistics.predict`); the earliest such set on a tie."""
    if not len(rows):
        return np.zeros(0, int)
    own = np.vstack([rows[:, :3].T, np.zeros(len(rows))])  # every row's theta: itself, tau 0
    moved = 2 * rows[:, :3] - predict(own, rows)
    diff = np.abs(moved[:, None, :] - moved[None, :, :])
    diff[..., 2] = np.abs(wrap(diff[..., 2]))
    inside = np.all(diff <= np.asarray(gate, float), axis=2)
    return np.nonzero(inside[int(np.argmax(inside.sum(axis=1)))])[0]


class Bootstrap:
    """Every bootstrap registration (``registrations``, ungated: the state file keeps them) and the
    fit of the largest agreeing set (``agreeing``)."""

    def __init__(self, config: StatisticsConfig, needed: int):
        self.config = config
        self.needed = int(needed)
        self.registrations = _ungated(config)
        self.agreeing = _ungated(config)
        self._members = np.zeros(0, int)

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
        members = first + agreeing_rows(rows[first:], self.config.gate)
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
        return self.agree >= self.needed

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
        return (f"the radar's mounting is not found yet: at most {self.agree} of {n} registrations agree "
                f"({self.needed} needed): the radar and LiDAR BEVs do not match here (check radar.* and lidar.*, "
                "the translator) or the place has too little structure; drive on, or give "
                "calibration.initial_guess")
