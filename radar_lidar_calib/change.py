"""Whether the radar's mounting or time offset changed: a sequential test on each new pair.

Each pair's registration ``m_i`` is compared with what a reference fit predicts for the pair's own
motion and compensated offset (:func:`.statistics.predict`): ``r_i = m_i - p_i`` (x, y m; yaw rad),
in units of the per-pair scatter the regression knows (its robust residual scale ``s``, per axis),
clipped, and divided by the square root of the residuals' long-run variance factor ``f`` (consecutive
pairs see the same scene: :func:`long_run_factor`): ``z_i = clip(r_i / s, -clip, clip) / sqrt(f)``. A
two-sided CUSUM (Page's test) per axis,

    S+_i = max(0, S+_(i-1) + z_i - drift),    S-_i = max(0, S-_(i-1) - z_i - drift),

alarms when either passes ``threshold``. ``drift`` is about half the smallest step worth finding, in
long-run scatters; the clip bounds what one outlier pair adds, so a single bad pair never alarms. A
stretch of difficult scenes moves the residuals for a few seconds and then gives them back, and the
CUSUM falls again; a change of the mounting moves every later pair the same way. The reference is
the newest fit until a CUSUM passes ``hold`` of the threshold, then held: a fit refitted after
every pair follows a step (on a straight road the time offset takes up an along-track one). A change
of the time offset moves each pair by its own motion (along the track, and across it in turns): it
shows on the same CUSUMs, and the new segment's regression tells which it was. The estimated change
point is the most likely one within the alarming CUSUM's excursion (:func:`change_point`); the step,
the median residual since then.

A second CUSUM (Bernoulli) watches the share of pairs gated out or scored low, from the share seen
so far ``p0`` (at least :data:`REJECTED_FLOOR`) to ``p1 = (1 + p0) / 2``: a change too large for
the search window and the gate makes every pair land outside it, and nothing would reach the first
test. Its alarm sends the calibration back to the full bootstrap.

Nothing is tested before ``start_pairs`` accepted pairs, while the estimate and the scatter are
still being found: the estimate simply converging is not a change. No BLAS kernel decides here
(docs/design.md, "The same answer on every machine"): elementwise arithmetic only.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .statistics import predict, wrap

AXES = ("x", "y", "yaw")
#: the smallest share of rejected pairs the Bernoulli CUSUM starts from
REJECTED_FLOOR = 0.05


@dataclass(frozen=True)
class ChangeConfig:
    """The detector's settings (parameters ``change.NAME``): ``drift`` and ``threshold`` in long-run
    scatters, ``clip`` the largest |r / s| one pair counts with, ``rejected_threshold`` the Bernoulli
    CUSUM's (nats), ``start_pairs`` the accepted pairs before any test."""

    drift: float = 0.5
    threshold: float = 20.0
    clip: float = 6.0
    rejected_threshold: float = 12.0
    start_pairs: int = 40
    lags: int = 20  # pairs: the serial correlation's reach in the long-run variance (Bartlett weights)
    lag_behind: int = 40  # pairs: the newest left out of that variance, so a change does not widen it
    long_run: float = 9.0  # the long-run variance factor assumed until enough pairs give their own
    hold: float = 0.25  # the reference fit is held once a CUSUM passes this share of the threshold

    @classmethod
    def from_params(cls, params: dict) -> "ChangeConfig":
        names = {f: type(getattr(cls, f)) for f in ("drift", "threshold", "clip", "rejected_threshold", "start_pairs",
                                                      "lags", "lag_behind", "long_run", "hold")}
        return cls(**{f: kind(params[f"change.{f}"]) for f, kind in names.items() if f"change.{f}" in params})


def long_run_factor(z: np.ndarray, lags: int, prior: float) -> np.ndarray:
    """Per axis: the long-run variance of the series ``z`` (n, 3) over its variance, with Bartlett
    weights over ``lags`` neighbours (Newey-West), at least 1; ``prior`` while fewer than ``4 lags``
    pairs give it."""
    if len(z) < 4 * lags:
        return np.full(3, float(prior))
    x = z - z.mean(axis=0)
    var = (x * x).mean(axis=0)
    lr = var.copy()
    for j in range(1, lags + 1):
        lr += 2.0 * (1.0 - j / (lags + 1.0)) * (x[j:] * x[:-j]).mean(axis=0)
    return np.maximum(np.where(var > 0, lr / np.where(var > 0, var, 1.0), prior), 1.0)


def change_point(z: np.ndarray) -> int:
    """The index in an alarming CUSUM's excursion ``z`` (its standardised residuals) from which a step
    explains them best: the maximum likelihood change point of a mean step of unknown size."""
    tails = np.cumsum(z[::-1])[::-1]  # sum of z[k:]
    return int(np.argmax(tails * tails / np.arange(len(z), 0, -1)))


@dataclass(frozen=True)
class Change:
    """An alarm: when (``stamp``, s, the pair that raised it), from when (``start``, s, the estimated
    change point), on what (``axis``: x, y, yaw, or ``rejected`` for the share gated out), the step
    (x, y m, yaw rad: the median residual since ``start``; nan for ``rejected``) and the pairs since."""

    stamp: float
    start: float
    axis: str
    step: tuple
    pairs: int


@dataclass
class ChangeDetector:
    """The sequential test of the module docstring. Feed every pair after the statistics decided it
    (:meth:`update`); an alarm is returned once, then the detector starts again (:meth:`reset`)."""

    config: ChangeConfig = field(default_factory=ChangeConfig)

    def __post_init__(self):
        self.peak = np.zeros(3)  # the largest of S+ and S- per axis, over every segment
        self.peak_rejected = 0.0  # the largest of the Bernoulli CUSUM
        self.reset()

    def reset(self) -> None:
        """Forget everything: a new segment starts."""
        self.accepted = 0  # accepted pairs seen
        self.rejected = 0  # gated out or scored low, once testing started
        self.tested = 0  # pairs fed while testing
        self.up = np.zeros(3)  # S+ per axis
        self.down = np.zeros(3)  # S- per axis
        self.bernoulli = 0.0
        self._since_up = [[] for _ in AXES]  # (stamp, residual) since S+ last stood at 0, per axis
        self._since_down = [[] for _ in AXES]
        self._since_rejected: list = []  # stamps since the Bernoulli CUSUM last stood at 0
        self._z: list = []  # the accepted pairs' clipped standardised residuals, for the long-run variance
        self.factor = np.full(3, float(self.config.long_run))  # the long-run variance factor per axis
        self.reference = None  # the fit the residuals are against

    def update(self, stamp: float, row: np.ndarray, fit, accepted: bool) -> Change | None:
        """One pair, after the statistics decided it: ``row`` its :data:`~.statistics.ACCEPTED_COLUMNS`
        values (:meth:`~.statistics.RunningStatistics.row`), ``fit`` the regression before it (a
        :class:`~.statistics.Fit`, or None), ``accepted`` whether the gate and the score let it in.
        The residual is against a reference fit: the newest one while every CUSUM stays below
        ``hold`` of the threshold, held from there on, so the pairs of a change do not pull what they
        are tested against. Returns a :class:`Change` when the test alarms, else None."""
        c = self.config
        testing = self.accepted >= c.start_pairs and fit is not None
        if accepted:
            self.accepted += 1
        if not testing:
            return None
        if self.reference is None or max(float(self.up.max()), float(self.down.max())) < c.hold * c.threshold:
            self.reference = fit
        change = self._rejections(stamp, accepted)  # against the share before this pair
        if change is not None:
            return change
        self.tested += 1
        self.rejected += not accepted
        if not accepted:
            return None
        r = np.asarray(row[:3], float) - predict(self.reference.theta, np.asarray(row, float)[None])[0]
        r[2] = float(wrap(r[2]))
        s = np.asarray(self.reference.scale, float)
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(s)) and np.all(s > 0)):
            return None
        z = np.clip(r / s, -c.clip, c.clip)
        self._z.append(z)
        if len(self._z) % c.lags == 0:
            self.factor = long_run_factor(np.array(self._z[: max(len(self._z) - c.lag_behind, 0)]), c.lags,
                                          c.long_run)
        z = z / np.sqrt(self.factor)
        self.up = np.maximum(0.0, self.up + z - c.drift)
        self.down = np.maximum(0.0, self.down - z - c.drift)
        self.peak = np.maximum(self.peak, np.maximum(self.up, self.down))
        for k in range(3):
            for cusum, since in ((self.up, self._since_up), (self.down, self._since_down)):
                if cusum[k] == 0.0:
                    since[k] = []
                else:
                    since[k].append((stamp, r, z[k]))
        for k in range(3):
            for cusum, since in ((self.up, self._since_up), (self.down, self._since_down)):
                if cusum[k] > c.threshold:
                    first = change_point(np.array([e[2] for e in since[k]]))
                    residuals = np.array([e[1] for e in since[k][first:]])
                    step = tuple(float(v) for v in np.median(residuals, axis=0))
                    change = Change(float(stamp), float(since[k][first][0]), AXES[k], step, len(residuals))
                    self.reset()
                    return change
        return None

    def _rejections(self, stamp: float, accepted: bool) -> Change | None:
        """The Bernoulli CUSUM on the pairs gated out or scored low."""
        p0 = max(self.rejected / self.tested, REJECTED_FLOOR) if self.tested else REJECTED_FLOOR
        p0 = min(p0, 0.9)
        p1 = 0.5 * (1.0 + p0)
        step = np.log((1.0 - p1) / (1.0 - p0)) if accepted else np.log(p1 / p0)
        self.bernoulli = max(0.0, self.bernoulli + float(step))
        self.peak_rejected = max(self.peak_rejected, self.bernoulli)
        if self.bernoulli == 0.0:
            self._since_rejected = []
        else:
            self._since_rejected.append(stamp)
        if self.bernoulli > self.config.rejected_threshold:
            change = Change(float(stamp), float(self._since_rejected[0]), "rejected", (np.nan,) * 3,
                            len(self._since_rejected))
            self.reset()
            return change
        return None
