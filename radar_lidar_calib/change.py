"""Whether the radar's mounting or time offset changed: a sequential test on each new pair.

Each pair's registration ``m_i`` is compared with what a reference fit predicts for the pair's own
motion and compensated offset (:func:`.statistics.predict`): ``r_i = m_i - p_i`` (x, y m; yaw rad),
in units of the reference's robust per-pair scatter ``s`` (per axis) and clipped:
``z_i = clip(r_i / s, -clip, clip)``. Over the last ``window`` accepted pairs, a windowed GLR
(generalised likelihood ratio of a mean step of unknown size starting at any of them) per axis,

    T = max_k  (sum_{i>=k} z_i)^2 / (m_k  f  v_k),      m_k = n - k + 1 pairs since k,

alarms when it passes ``threshold`` (2 log-likelihood ratio, chi-square units). ``f`` is the
residuals' long-run variance factor (consecutive pairs see the same scene), at least ``long_run``;
``v_k`` the pairs' own variance since ``k`` in scatters squared, at least 1 (studentised): a step
moves every later pair by the same amount, a turn or a difficult scene scatters them, and such a
stretch counts for less. The clip bounds what one pair adds (``clip^2 / f``), so a single bad pair
never alarms; a stretch that passes is then averaged with the pairs after it and ``T`` falls again.

The window's residuals are taken again against the reference after every pair (O(window)). The
reference is the newest fit while ``T`` stays below ``hold`` of the threshold, then held: a fit
refitted after every pair follows a step (the time offset takes up an along-track one). A change of
the time offset moves each pair by its own motion (along the track, and across it in turns): it
shows on the same statistics. The change point is the maximising ``k``; the step, the median
residual (m, m, rad) since then.

A slow drift (a bracket creeping) moves the reference with it and widens its scatter, so the step
statistic stays low. A third test therefore fits a line to the same standardised residuals over the
last ``drift_window`` tested pairs (from ``drift_min`` on), per axis, against time:

    D = b^2 sum (t - tbar)^2 / (f v),      v = the residuals' variance about the line,

(at least :data:`DRIFT_FLOOR`: the ramp widens the scatter the residuals are scaled by, so ``v`` is
not floored at 1 as in the step test), and alarms past ``drift_threshold``; the rate (m/s, rad/s)
is ``b`` times the scatter. A step inside
the window looks like a trend too and may raise it first; either way the segment closes.

A second test, a Bernoulli CUSUM, watches the share of pairs left out (gated out or scored low)
whose registration is also more than ``clip`` scatters off the reference on some axis (a pair
scored low in a feature-poor stretch but where the reference puts it is no sign of a change), from
the share before its current run ``p0`` (at least :data:`REJECTED_FLOOR`; the run's own pairs would
raise it and slow the test) to ``p1 = (1 + p0) / 2`` (nats against
``rejected_threshold``): a change too large for the search window and the gate makes every pair
land outside it, and nothing would reach the first test. Its alarm sends the calibration back to
the full bootstrap.

Nothing is tested before ``start_pairs`` accepted pairs, while the estimate and the scatter are
still being found: the estimate simply converging is not a change. No BLAS kernel decides here
(docs/design.md, "The same answer on every machine"): elementwise arithmetic and sums only.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, fields
import math

import numpy as np

from .statistics import predict, wrap

AXES = ("x", "y", "yaw")
#: the smallest share of rejected pairs the Bernoulli CUSUM starts from
REJECTED_FLOOR = 0.05
#: the drift test's least variance about its line (scatters squared): a drift widens the reference's
#: scatter with its own ramp, so the residuals about the line fall below 1; this keeps a window of
#: near-identical pairs from counting as certain
DRIFT_FLOOR = 1.0 / 16.0


@dataclass(frozen=True)
class ChangeConfig:
    """The detector's settings (parameters ``change.NAME``): ``threshold`` the windowed GLR's (chi-square
    units), ``window`` the pairs it looks back over, ``clip`` the largest |r / s| one pair counts with,
    ``rejected_threshold`` the Bernoulli CUSUM's (nats), ``start_pairs`` the accepted pairs before any
    test."""

    threshold: float = 25.0
    window: int = 60  # pairs (15 s at 4 pairs a second): the longest a change may build before it is found
    clip: float = 6.0
    rejected_threshold: float = 20.0
    start_pairs: int = 40
    lags: int = 20  # pairs: the serial correlation's reach in the long-run variance (Bartlett weights)
    lag_behind: int = 40  # pairs: the newest left out of that variance, so a change does not widen it
    long_run: float = 9.0  # the long-run variance factor assumed, and the least believed from the pairs
    hold: float = 0.25  # the reference fit is held once the statistic passes this share of the threshold
    confirm_pairs: int = 40  # accepted pairs after an alarm that confirm it (or undo it: :class:`Confirmation`)
    confirm: float = 4.0  # their statistic against the estimate before the alarm below which it is undone
    known: float = 1.5  # a pair is tested while the estimate's standard errors are within this many times the
    # convergence limits (``ready``; or the reference is held): before, the estimate is still being found
    moving: float = 0.5  # m/s: a pair slower (and turning under STILL_YAW_RATE) is not tested: standing still,
    # the radar sees one scene again and again, and its registrations are one measurement, not many
    drift_window: int = 480  # pairs (2 min at 4 a second) the drift test fits its line over
    drift_min: int = 240  # tested pairs before the drift test starts
    drift_threshold: float = 25.0  # its statistic's (chi-square units)

    @classmethod
    def from_params(cls, params: dict) -> "ChangeConfig":
        names = {f.name: type(f.default) for f in fields(cls)}
        return cls(**{f: kind(params[f"change.{f}"]) for f, kind in names.items() if f"change.{f}" in params})


def long_run_factor(z: np.ndarray, lags: int, prior: float) -> np.ndarray:
    """Per axis: the long-run variance of the series ``z`` (n, 3) over its variance, with Bartlett
    weights over ``lags`` neighbours (Newey-West), at least 1; ``prior`` while fewer than ``4 lags``
    pairs give it. (The batch form of what :class:`ChangeDetector` keeps running.)"""
    if len(z) < 4 * lags:
        return np.full(3, float(prior))
    x = z - z.mean(axis=0)
    var = (x * x).mean(axis=0)
    lr = var.copy()
    for j in range(1, lags + 1):
        lr += 2.0 * (1.0 - j / (lags + 1.0)) * (x[j:] * x[:-j]).mean(axis=0)
    return np.maximum(np.where(var > 0, lr / np.where(var > 0, var, 1.0), prior), 1.0)


def trend_statistic(t: np.ndarray, z: np.ndarray, factor) -> tuple[np.ndarray, np.ndarray]:
    """Per axis, the drift test's statistic ``b^2 sum (t - tbar)^2 / (f v)`` of a line fitted to ``z``
    (m, 3) against ``t`` (m,) and its slope ``b`` (per unit of ``t``), with ``factor`` the long-run
    variance factor per axis (module docstring). Sums only, no BLAS."""
    dt = t - t.mean()
    sxx = float((dt * dt).sum())
    if len(t) < 3 or not sxx > 0:
        return np.zeros(z.shape[1]), np.zeros(z.shape[1])
    zc = z - z.mean(axis=0)
    b = (dt[:, None] * zc).sum(axis=0) / sxx
    e = zc - b * dt[:, None]
    v = np.maximum((e * e).sum(axis=0) / (len(t) - 2), DRIFT_FLOOR)
    return b * b * sxx / (np.asarray(factor, float) * v), b


def window_glr(z: np.ndarray, factor) -> tuple[np.ndarray, np.ndarray]:
    """The studentised GLR of a mean step in ``z`` (m, 3), the window's clipped standardised residuals,
    oldest first: per axis (its largest value, the index k of the change point it is at), with
    ``factor`` the long-run variance factor per axis (module docstring)."""
    m = len(z)
    tails = np.cumsum(z[::-1], axis=0)[::-1]  # sum of z[k:]
    squares = np.cumsum((z * z)[::-1], axis=0)[::-1]
    count = np.arange(m, 0, -1, dtype=float)[:, None]  # m_k
    spread = (squares - tails * tails / count) / np.maximum(count - 1.0, 1.0)  # the variance since k
    spread = np.where(count > 1.0, np.maximum(spread, 1.0), 1.0)
    T = tails * tails / (count * np.asarray(factor, float) * spread)
    k = np.argmax(T, axis=0)
    return T[k, np.arange(z.shape[1])], k


@dataclass(frozen=True)
class Change:
    """An alarm: when (``stamp``, s, the pair that raised it), from when (``start``, s, the estimated
    change point), on what (``axis``: x, y, yaw, or ``rejected`` for the share gated out), the step
    (x, y m, yaw rad: the median residual since ``start``; nan for ``rejected``) and the pairs since;
    ``rate`` when the drift test raised it (its change point the window's first pair)."""

    stamp: float
    start: float
    axis: str
    step: tuple
    pairs: int
    rate: tuple = ()  # a drift's (x, y m/s; yaw rad/s), from the drift test; () for a step


#: rad/s: a pair turning slower than this, and slower than :attr:`ChangeConfig.moving`, stands still
STILL_YAW_RATE = 0.05


def standing(row: np.ndarray, config: ChangeConfig) -> bool:
    """Whether a pair's ego-motion (``row``'s vx, vy m/s and wz rad/s; unknown: moving) is standing
    still: its scene is the last pair's again, and it is no new evidence for or against a change."""
    v = np.asarray(row[3:6], float)
    return bool(np.all(np.isfinite(v)) and math.hypot(v[0], v[1]) < config.moving and abs(v[2]) < STILL_YAW_RATE)


@dataclass
class Confirmation:
    """After an alarm: do the pairs that come after it still disagree with the estimate before it?
    ``fit`` is the closed segment's regression; each accepted pair after ``after`` (s, the alarm's
    stamp: not the stretch that raised it) adds its clipped standardised residual against it, and
    after ``confirm_pairs`` of them ``T = (sum z)^2 / (n f)`` per axis (``f`` the long-run factor
    assumed, :attr:`ChangeConfig.long_run`). Below ``confirm`` on every axis the pairs agree with the
    old estimate again: the alarm was a stretch of scenes that biased the registrations (a row of
    parked cars, a feature-poor road), not a change, and is undone. A real step of s scatters
    gives ``T ~ n s^2 / f``: 7 for 5 cm on a street (1.25 scatters), hundreds for 0.5 deg."""

    fit: object
    after: float
    config: ChangeConfig = field(default_factory=ChangeConfig)

    def __post_init__(self):
        self.sum, self.n = np.zeros(3), 0

    def update(self, stamp: float, row: np.ndarray, accepted: bool) -> bool | None:
        """One pair of the new segment: None while undecided, True when the change is confirmed,
        False when the pairs agree with the old estimate (a false alarm)."""
        c = self.config
        row = np.asarray(row, float)
        s = np.asarray(self.fit.scale, float)
        if not accepted or stamp <= self.after or not (np.all(np.isfinite(row[:3])) and np.all(s > 0)) \
                or standing(row, c):
            return None
        r = row[:3] - predict(self.fit.theta, row[None])[0]
        r[2] = float(wrap(r[2]))
        self.sum += np.clip(r / s, -c.clip, c.clip)
        self.n += 1
        if self.n < c.confirm_pairs:
            return None
        return bool(np.any(self.statistic() >= c.confirm))

    def statistic(self) -> np.ndarray:
        """``T`` per axis so far."""
        return self.sum * self.sum / (max(self.n, 1) * float(self.config.long_run))


@dataclass
class ChangeDetector:
    """The sequential test of the module docstring. Feed every pair after the statistics decided it
    (:meth:`update`); an alarm is returned once, then the detector starts again (:meth:`reset`)."""

    config: ChangeConfig = field(default_factory=ChangeConfig)

    def __post_init__(self):
        self.peak = np.zeros(3)  # the largest GLR statistic per axis, over every segment
        self.peak_drift = np.zeros(3)  # the largest drift statistic per axis, over every segment
        self.peak_rejected = 0.0  # the largest of the Bernoulli CUSUM
        # whether the reference is known well enough to test the next pair against (the calibration
        # sets it before each pair, by :attr:`ChangeConfig.known`); a held reference is tested regardless
        self.ready = True
        self.reset()

    def reset(self) -> None:
        """Forget everything: a new segment starts."""
        c = self.config
        self.accepted = 0  # accepted pairs seen
        self.rejected = 0  # gated out or scored low, once testing started
        self.tested = 0  # pairs fed while testing
        self.statistic = np.zeros(3)  # the GLR statistic per axis after the last pair
        self.drift = np.zeros(3)  # the drift test's per axis after the last pair
        self._drift_rows: deque = deque(maxlen=max(int(c.drift_window), 1))
        self._drift_stamps: deque = deque(maxlen=max(int(c.drift_window), 1))
        self.newest_off = 0.0  # the newest tested pair's largest |r / s| (clip: a pair left out far)
        self.bernoulli = 0.0
        self._since_rejected: list = []  # stamps since the Bernoulli CUSUM last stood at 0
        self._before = (0, 0)  # (rejected, tested) when it last stood at 0: the share it tests against
        self._rows: deque = deque(maxlen=max(int(c.window), 1))  # the window's accepted rows
        self._stamps: deque = deque(maxlen=max(int(c.window), 1))
        # the long-run variance, kept running (O(lags) a pair): the residuals against the reference
        # each pair met, entering ``lag_behind`` pairs late
        self._pending: deque = deque()
        self._recent: deque = deque(maxlen=max(int(c.lags), 1))  # the last entered, newest last
        self._n = 0
        self._sum = np.zeros(3)
        self._squares = np.zeros(3)
        self._cross = np.zeros((max(int(c.lags), 1), 3))  # sum of z_t z_(t-j), j = 1..lags
        self._pairs = np.zeros(max(int(c.lags), 1))  # how many products each holds
        self.factor = np.full(3, float(c.long_run))  # the long-run variance factor per axis
        self.reference = None  # the fit the residuals are against
        self.armed = False  # tested whatever ``ready`` says (:meth:`arm`)
        self.first_tested = None  # s: the stamp of the first pair tested since the reset

    def arm(self) -> None:
        """Test from the next pair on, without waiting for ``start_pairs`` or :attr:`ready` (a restored
        estimate: the first pairs after a restart test it)."""
        self.accepted = max(self.accepted, int(self.config.start_pairs))
        self.armed = True

    @property
    def testing(self) -> bool:
        """Whether the next pair is tested: ``start_pairs`` accepted pairs seen, and the reference known
        (:attr:`ready`), held (a change building) or :meth:`arm` ed."""
        c = self.config
        held = self.reference is not None and float(self.statistic.max()) >= c.hold * c.threshold
        return (self.ready or self.armed or held) and self.accepted >= c.start_pairs

    def level(self) -> float:
        """The largest statistic now as a share of its threshold (an alarm above 1)."""
        c = self.config
        return max(float(self.statistic.max()) / c.threshold, self.bernoulli / c.rejected_threshold)

    def update(self, stamp: float, row: np.ndarray, fit, accepted: bool) -> Change | None:
        """One pair, after the statistics decided it: ``row`` its :data:`~.statistics.ACCEPTED_COLUMNS`
        values (:meth:`~.statistics.RunningStatistics.row`), ``fit`` the regression before it (a
        :class:`~.statistics.Fit`, or None), ``accepted`` whether the gate and the score let it in.
        The residuals are against a reference fit: the newest one while the statistic stays below
        ``hold`` of the threshold, held from there on, so the pairs of a change do not pull what they
        are tested against. Returns a :class:`Change` when the test alarms, else None."""
        c = self.config
        testing = self.testing and fit is not None
        if accepted:
            self.accepted += 1
        if not testing or standing(row, c):
            return None
        if self.first_tested is None:
            self.first_tested = float(stamp)
        if self.reference is None or float(self.statistic.max()) < c.hold * c.threshold:
            self.reference = fit
        row = np.asarray(row, float)
        s = np.asarray(self.reference.scale, float)
        usable = bool(np.all(np.isfinite(row[:3])) and np.all(np.isfinite(s)) and np.all(s > 0))
        far = not accepted
        if far and usable:  # a pair left out whose registration agrees with the reference (a low
            r = row[:3] - predict(self.reference.theta, row[None])[0]  # score in a poor scene) is no
            r[2] = float(wrap(r[2]))  # sign of a change
            far = bool(np.any(np.abs(r / s) > c.clip))
        change = self._rejections(stamp, not far)  # against the share before this pair
        if far or not accepted:
            self.newest_off = c.clip if far else 0.0
        if change is not None:
            return change
        self.tested += 1
        self.rejected += far
        if not (accepted and usable):
            return None
        self._rows.append(row)
        self._stamps.append(float(stamp))
        rows = np.array(self._rows)
        r = rows[:, :3] - predict(self.reference.theta, rows)
        r[:, 2] = wrap(r[:, 2])
        z = np.clip(r / s, -c.clip, c.clip)
        self.newest_off = float(np.abs(z[-1]).max())
        self._enter(z[-1])
        self.statistic, first = window_glr(z, self.factor)
        self.peak = np.maximum(self.peak, self.statistic)
        k = int(np.argmax(self.statistic))
        if self.statistic[k] > c.threshold:
            since = int(first[k])
            step = tuple(float(v) for v in np.median(r[since:], axis=0))
            change = Change(float(stamp), self._stamps[since], AXES[k], step, len(r) - since)
            self.reset()
            return change
        return self._drifted(stamp, row, s)

    def _drifted(self, stamp: float, row: np.ndarray, s: np.ndarray) -> Change | None:
        """The drift test (module docstring) with the newest accepted, tested pair ``row``."""
        c = self.config
        self._drift_rows.append(row)
        self._drift_stamps.append(float(stamp))
        if len(self._drift_rows) < c.drift_min:
            return None
        rows = np.array(self._drift_rows)
        r = rows[:, :3] - predict(self.reference.theta, rows)
        r[:, 2] = wrap(r[:, 2])
        t = np.array(self._drift_stamps)
        self.drift, b = trend_statistic(t, np.clip(r / s, -c.clip, c.clip), self.factor)
        self.peak_drift = np.maximum(self.peak_drift, self.drift)
        k = int(np.argmax(self.drift))
        if self.drift[k] <= c.drift_threshold:
            return None
        n = min(len(self._rows), len(r))  # the new segment takes the step window's pairs
        step = tuple(float(v) for v in np.median(r[-n:], axis=0))
        change = Change(float(stamp), self._stamps[0], AXES[k], step, n, tuple(float(v) for v in b * s))
        self.reset()
        return change

    def _enter(self, z: np.ndarray) -> None:
        """The newest pair's residual into the running long-run variance, ``lag_behind`` pairs late."""
        c = self.config
        self._pending.append(z)
        if len(self._pending) <= c.lag_behind:
            return
        z = self._pending.popleft()
        if len(self._recent):
            past = np.array(self._recent)[::-1]  # z_(t-1), z_(t-2), ...
            self._cross[: len(past)] += z * past
            self._pairs[: len(past)] += 1.0
        self._recent.append(z)
        self._n += 1
        self._sum += z
        self._squares += z * z
        if self._n < 4 * c.lags or self._n % max(int(c.lags), 1):
            return
        mean = self._sum / self._n
        var = self._squares / self._n - mean * mean
        j = np.arange(1, len(self._pairs) + 1, dtype=float)[:, None]
        cov = self._cross / np.maximum(self._pairs, 1.0)[:, None] - mean * mean
        lr = var + (2.0 * (1.0 - j / (len(self._pairs) + 1.0)) * cov).sum(axis=0)
        ratio = np.where(var > 0, lr / np.where(var > 0, var, 1.0), c.long_run)
        self.factor = np.maximum(ratio, float(c.long_run))

    def _rejections(self, stamp: float, accepted: bool) -> Change | None:
        """The Bernoulli CUSUM on the pairs left out and off the reference (``accepted`` False)."""
        # the share before the run under test: the run's own pairs would raise it and slow the test
        rejected, tested = self._before
        p0 = max(rejected / tested, REJECTED_FLOOR) if tested else REJECTED_FLOOR
        p0 = min(p0, 0.9)
        p1 = 0.5 * (1.0 + p0)
        step = np.log((1.0 - p1) / (1.0 - p0)) if accepted else np.log(p1 / p0)
        self.bernoulli = max(0.0, self.bernoulli + float(step))
        self.peak_rejected = max(self.peak_rejected, self.bernoulli)
        if self.bernoulli == 0.0:
            self._since_rejected = []
            self._before = (self.rejected + (not accepted), self.tested + 1)
        else:
            self._since_rejected.append(stamp)
        if self.bernoulli > self.config.rejected_threshold:
            change = Change(float(stamp), float(self._since_rejected[0]), "rejected", (np.nan,) * 3,
                            len(self._since_rejected))
            self.reset()
            return change
        return None
