"""Running statistics of the per-pair estimates: T_lidar_radar and the radar's time offset, jointly.

Each registered pair gives a measurement ``m_i`` of T_lidar_radar = (x, y, yaw) with a score, the
LiDAR's planar twist at the pair's time (``vx``, ``vy`` m/s in the LiDAR frame, ``wz`` rad/s) and
the time offset ``o_i`` (s) the front end compensated the pair with. If the radar's stamps are
``tau`` late (``time_offset``, ARCHITECTURE.md), the radar image is where the radar was
``d_i = tau - o_i`` earlier than the pair assumes, so (to first order in ``d_i``)::

    x_i   = x   + d_i (wz y - vx)
    y_i   = y   - d_i (wz x + vy)          (the LiDAR's motion over d_i, lever arm included)
    yaw_i = yaw - d_i wz

A robust regression over the pairs (Huber-weighted Gauss-Newton on the residuals, each axis
scaled by its median absolute deviation) gives ``theta = (x, y, yaw, tau)`` wherever the speed or
the turn rate varies; with ``estimate_time_offset`` off, ``tau`` stays at ``time_offset`` and this
is a robust (Huber) location estimate. ``tau`` has a prior of ``time_offset +- time_offset_window``
(one standard deviation), so a drive that cannot tell it apart -- straight, at one speed --
shows it as a large along-track variance instead of a number it does not have.

- A measurement is **accepted** when its score reaches ``min_score`` and, once ``gate_after``
  pairs are in, when it lies within ``gate`` (m, m, rad) of the prediction for its own motion.
- **Covariance** (4 x 4 over x, y, yaw, tau; ``covariance`` is its 3 x 3 marginal): the robust
  sandwich ``H^-1 M H^-1`` with the score's serial correlation (Newey-West, Bartlett weights over
  ``hac_lags`` neighbours, or the usual n^(2/9) rule): consecutive pairs see the same scene, and
  their errors are not independent. A per-axis floor is added in quadrature: the registration's
  bias that no number of pairs averages away, ``floor`` (m, m, rad) or ``floor_scatter`` times the
  axis's per-pair scatter (its robust scale), whichever is larger: the same disagreement between
  the two sensors' images that scatters the pairs biases their mean, by up to about the scatter.
  And the radar's range bias: ``range_bias^2 s s^T``, ``s`` the pairs' mean range-bias sensitivity
  (:func:`range_bias_shift`), near 0 where structure surrounds the vehicle, large across the track
  where it lies on one side.
- ``mean`` / ``std`` (Table 4): of the accepted measurements moved to the estimated ``tau``.
- **converged** (documented rule): at least ``min_pairs`` accepted, the standard errors below
  ``converge_se`` (2 cm, 2 cm, 0.1 deg), the estimate steady over the last ``stable_pairs``
  accepted pairs, the time offset inside its window, and the motion of most pairs known. Once it
  holds, a converged estimate stays converged while the standard errors and the drift stay below
  ``converge_release`` times ``converge_se`` (and the rest holds): a standard error hovering at its
  limit does not flip the flag with every pair. Judged after every fit, whoever asks.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from .linalg import dot, gram, inverse, matmul, solve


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
    """(x, y, yaw) of n x 3 values (m, m, rad): the medians, circular for yaw."""
    return np.array([np.median(values[:, 0]), np.median(values[:, 1]), circular_median(values[:, 2])])


@dataclass(slots=True)
class Measurement:
    """One pair's estimate of T_lidar_radar: stamp (s), x, y (m), yaw (rad), score; the LiDAR's
    planar twist at the pair's time (vx, vy m/s in the LiDAR frame, wz rad/s; nan: unknown) and the
    time offset (s) the pair was compensated with; whether it was accepted, and why not; how its
    registration moves per metre the radar reads short (bias_x, bias_y m/m, bias_yaw rad/m:
    :func:`~.range_bias.range_bias_sensitivity`)."""

    stamp: float
    x: float
    y: float
    yaw: float
    score: float
    accepted: bool = False
    reason: str = ""
    vx: float = float("nan")
    vy: float = float("nan")
    wz: float = float("nan")
    offset: float = 0.0
    bias_x: float = 0.0
    bias_y: float = 0.0
    bias_yaw: float = 0.0

    def to_dict(self) -> dict:
        twist = {k: getattr(self, k) for k in ("vx", "vy", "wz") if np.isfinite(getattr(self, k))}
        return {"stamp": self.stamp, "x": self.x, "y": self.y, "yaw": self.yaw, "score": self.score,
                "accepted": self.accepted, **({"reason": self.reason} if self.reason else {}), **twist,
                **({"time_offset": self.offset} if self.offset else {}),
                **({"range_bias_sensitivity": [self.bias_x, self.bias_y, self.bias_yaw]}
                   if self.bias_x or self.bias_y or self.bias_yaw else {})}


@dataclass
class StatisticsConfig:
    min_score: float = 0.0
    gate: tuple = (1.0, 1.0, np.radians(5.0))
    gate_after: int = 5
    min_pairs: int = 20
    converge_se: tuple = (0.02, 0.02, np.radians(0.1))
    stable_pairs: int = 10
    estimate_time_offset: bool = False
    time_offset: float = 0.0          # s: the prior's centre, or the fixed value
    time_offset_window: float = 0.1   # s: the prior's standard deviation, and the range believed
    floor: tuple = (0.0, 0.0, 0.0)    # m, m, rad: added in quadrature to the standard errors ...
    floor_scatter: float = 0.0        # ... or this fraction of each axis's per-pair scatter, if larger
    time_offset_floor: float = 0.0    # s: added in quadrature to the time offset's standard error
    range_bias: float = 0.0           # m: the radar's range bias believed (1 sd, long or short), see covariance()
    hac_lags: int = 0                 # neighbours in the Newey-West covariance (0: 4 (n / 100)^(2/9))
    huber: float = 2.0                # the Huber threshold on a measurement's RMS standardised residual
    require_motion: bool = False      # converged only when most pairs' motion (twist) is known
    refit_pairs: int = 1000           # accepted pairs refitted after every one; beyond, see :func:`refits_after`
    converge_release: float = 1.5     # a converged estimate stays so below this many times converge_se


def refits_after(n, refit_pairs: int):
    """Whether the regression is refitted once the ``n``-th pair is accepted: after every one up to
    ``refit_pairs``, then after every ``n // refit_pairs``-th, so that a pair costs the same after
    hours as after minutes (a refit is O(n)) while the estimate lags by under ``1 / refit_pairs``
    of the pairs. A function of ``n`` alone: a restart refits where the running node did."""
    n = np.asarray(n)
    return n % np.maximum(1, n // max(int(refit_pairs), 1)) == 0


def _with_room(rows: np.ndarray, used: int, n: int) -> np.ndarray:
    """``rows`` (its first ``used`` rows kept) with room for ``n`` rows: itself when it has it,
    else a copy at least twice as long (amortised O(1) per row)."""
    if n <= len(rows):
        return rows
    grown = np.empty((max(n, 2 * len(rows)), rows.shape[1]), rows.dtype)
    grown[:used] = rows[:used]
    return grown


#: the columns of :meth:`RunningStatistics.table` (and of the state file's measurements)
TABLE_COLUMNS = ("stamp", "x", "y", "yaw", "score", "accepted", "vx", "vy", "wz", "offset", "bias_x", "bias_y",
                 "bias_yaw")
_ACCEPTED_COLUMNS = ("x", "y", "yaw", "vx", "vy", "wz", "offset", "bias_x", "bias_y", "bias_yaw")
_BIAS = slice(7, 10)  # the range-bias sensitivity in an accepted row


def padded_table(rows) -> np.ndarray:
    """Measurement rows with fewer columns (older state files: 5 without the decisions, 6 without the
    twist, 10 without the range-bias sensitivity) as :data:`TABLE_COLUMNS` rows: ``accepted`` nan
    when missing (to be gated again), the twist and offset 0 (such a measurement carries no
    time-offset term, as it was taken), the sensitivity 0 (unknown: no range-bias term)."""
    rows = np.asarray(rows, float)
    k = rows.shape[-1] if rows.size else len(TABLE_COLUMNS)
    rows = rows.reshape(-1, k)
    out = np.zeros((len(rows), len(TABLE_COLUMNS)))
    out[:, :k] = rows
    if k < 6:
        out[:, 5] = np.nan
    return out


_SCALE_FLOOR = np.array([1e-3, 1e-3, np.radians(0.01)])  # m, m, rad: the smallest residual scale believed


@dataclass
class Fit:
    """The regression's result: ``theta`` (x, y, yaw, tau: m, m, rad, s), the per-axis residual
    scale (m, m, rad), each measurement's Huber weight, and whether tau was estimated."""

    theta: np.ndarray
    scale: np.ndarray
    weights: np.ndarray
    time_offset_observable: bool = False  # estimated (else held at the prior's centre)


def predict(theta: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The measurements (n, 3) that ``theta`` = (x, y, yaw, tau) predicts for pairs with
    :data:`_ACCEPTED_COLUMNS` ``rows`` (n, 10; unknown twists count as none)."""
    x, y, yaw, tau = theta
    vx, vy, wz = (np.nan_to_num(rows[:, k]) for k in (3, 4, 5))
    d = tau - rows[:, 6]
    return np.column_stack([x + d * (wz * y - vx), y - d * (wz * x + vy), yaw - d * wz])


def _jacobian(theta: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """d predict / d theta, (n, 3, 4)."""
    x, y, _, tau = theta
    vx, vy, wz = (np.nan_to_num(rows[:, k]) for k in (3, 4, 5))
    d = tau - rows[:, 6]
    J = np.zeros((len(rows), 3, 4))
    J[:, 0, 0] = J[:, 1, 1] = J[:, 2, 2] = 1.0
    J[:, 0, 1], J[:, 1, 0] = d * wz, -d * wz
    J[:, 0, 3], J[:, 1, 3], J[:, 2, 3] = wz * y - vx, -(wz * x + vy), -wz
    return J


def _residuals(theta: np.ndarray, rows: np.ndarray) -> np.ndarray:
    r = rows[:, :3] - predict(theta, rows)
    r[:, 2] = wrap(r[:, 2])
    return r


def _hac_meat(u: np.ndarray, lags: int) -> np.ndarray:
    """Newey-West sum of the score contributions ``u`` (n, p) in time order, Bartlett weights."""
    M = gram(u, u)
    for lag in range(1, min(lags, len(u) - 1) + 1):
        G = gram(u[lag:], u[:-lag])
        M += (1.0 - lag / (lags + 1.0)) * (G + G.T)
    return M


def _normal_equations(theta, rows, r, w, scale, free):
    """H = sum J^T W J and the per-pair scores J^T W r (n, p), W = w / scale^2 per axis."""
    n = len(rows)
    J = _jacobian(theta, rows)[:, :, free].reshape(3 * n, -1)
    wr = (w[:, None] / scale[None, :] ** 2).reshape(-1)
    Jw = J * wr[:, None]
    H = gram(Jw, J)
    u = (Jw * r.reshape(-1)[:, None]).reshape(n, 3, -1).sum(axis=1)
    return H, u


def _irls(rows: np.ndarray, config: StatisticsConfig, theta: np.ndarray, free: slice, iterations: int):
    """Huber-weighted Gauss-Newton from ``theta`` over the parameters ``free``; (theta, scale, weights)."""
    n = len(rows)
    tau_free = free.stop == 4
    tau0 = float(config.time_offset)
    prior_var = max(float(config.time_offset_window), 1e-6) ** 2
    theta = theta.copy()
    w, scale = np.ones(n), _SCALE_FLOOR.copy()
    for _ in range(iterations):
        r = _residuals(theta, rows)
        scale = np.maximum(1.4826 * np.median(np.abs(r - np.median(r, axis=0)), axis=0), _SCALE_FLOOR)
        q = np.sqrt(np.mean((r / scale) ** 2, axis=1))
        w = np.minimum(1.0, config.huber / np.maximum(q, 1e-12))
        H, u = _normal_equations(theta, rows, r, w, scale, free)
        g = u.sum(axis=0)
        if tau_free:
            H[3, 3] += 1.0 / prior_var
            g[3] += (tau0 - theta[3]) / prior_var
        step = solve(H, g)
        theta[free] += step
        theta[2] = float(wrap(theta[2]))
        if np.all(np.abs(step[:3]) < 1e-5) and (not tau_free or abs(step[-1]) < 1e-6):  # 0.01 mm, 1 us
            break
    return theta, scale, w


def _sandwich(f: Fit, rows: np.ndarray, config: StatisticsConfig, free: slice, prior: float = 0.0):
    """(H, H^-1 M H^-1) of ``f`` over the parameters ``free``: Newey-West meat, ``prior`` added to the
    time offset's information (both H and M) when it is free."""
    n = len(rows)
    H, u = _normal_equations(f.theta, rows, _residuals(f.theta, rows), f.weights, f.scale, free)
    lags = int(config.hac_lags) or int(np.floor(4 * (n / 100.0) ** (2 / 9)))
    M = _hac_meat(u, lags) * n / max(n - H.shape[0], 1)
    if prior and free.stop == 4:
        H, M = H.copy(), M.copy()
        H[3, 3] += prior
        M[3, 3] += prior
    Hi = inverse(H)
    return H, matmul(matmul(Hi, M), Hi)


def fit(rows: np.ndarray, config: StatisticsConfig, iterations: int = 12) -> Fit:
    """The robust regression (see the module docstring) over accepted ``rows`` (n, 10:
    :data:`_ACCEPTED_COLUMNS`, in time order), from their medians.

    **Observability.** The time offset is estimated only once the pairs' motion tells it: from
    ``min_pairs`` pairs on (the serial-correlation covariance of a handful of pairs is not to be
    trusted), when the data alone (the sandwich covariance without the prior) would know it to
    better than half its window, and never when every pair has the same twist (a speed held
    exactly: the offset is then one unknown with the along-track translation). Until then it stays
    at ``time_offset`` and :func:`covariance` carries the window's uncertainty into x, y and yaw
    through their sensitivity to it, so weak and possibly spurious information (noise in the
    twists, a slow drift of the registrations) cannot move it."""
    n = len(rows)
    tau0 = float(config.time_offset)
    theta = np.r_[robust_estimate(rows[:, :3]), tau0]
    if config.estimate_time_offset and n >= max(config.min_pairs, 5):
        f = Fit(*_irls(rows, config, theta, slice(0, 4), iterations), True)
        H, data_only = _sandwich(f, rows, config, slice(0, 4))
        # what the offset adds beyond x, y, yaw (the Schur complement): nothing when the twist is the
        # same in every pair, and then the pseudo-inverse's finite variance would mean nothing
        told = H[3, 3] - dot(H[3, :3], solve(H[:3, :3], H[:3, 3]))
        if told > 1e-9 * H[3, 3] and data_only[3, 3] < (0.5 * float(config.time_offset_window)) ** 2:
            return f
    theta[3] = tau0
    return Fit(*_irls(rows, config, theta, slice(0, 3), iterations), False)


def covariance(f: Fit, rows: np.ndarray, config: StatisticsConfig) -> np.ndarray:
    """The 4 x 4 covariance (m, m, rad, s) of ``f``, the fit of ``rows``: the robust sandwich with
    Newey-West serial correlation and the floor (module docstring); nan for fewer than 3 rows.
    A time offset held fixed (``estimate_time_offset`` off) has variance 0; one not yet observable
    has the window's variance, carried into x, y, yaw through ``d theta / d tau = -H_aa^-1 H_a,tau``."""
    n = len(rows)
    if n <= 2:
        return np.full((4, 4), np.nan)
    window_var = max(float(config.time_offset_window), 1e-6) ** 2
    cov = np.zeros((4, 4))
    if f.time_offset_observable:
        _, cov = _sandwich(f, rows, config, slice(0, 4), 1.0 / window_var)
    else:
        _, cov[:3, :3] = _sandwich(f, rows, config, slice(0, 3))
        if config.estimate_time_offset:
            H, _ = _normal_equations(f.theta, rows, _residuals(f.theta, rows), f.weights, f.scale, slice(0, 4))
            sens = np.r_[-solve(H[:3, :3], H[:3, 3]), 1.0]  # d (x, y, yaw, tau) / d tau
            cov += np.outer(sens, sens) * window_var
    cov[:3, :3] += np.diag(se_floor(config, f.scale) ** 2)
    shift = float(config.range_bias) * range_bias_shift(f, rows)
    cov[:3, :3] += np.outer(shift, shift)
    if f.time_offset_observable:
        cov[3, 3] += float(config.time_offset_floor) ** 2
    return cov


def range_bias_shift(f: Fit, rows: np.ndarray) -> np.ndarray:
    """(3,) how the estimate moves (m, m, rad) per metre the radar reads short: the pairs' range-bias
    sensitivities, averaged with their weights in the fit. It adds ``range_bias^2 s s^T`` to the
    covariance, which no number of pairs narrows: the same structure on the same side biases every
    pair alike (:mod:`.range_bias`); pairs with structure on the other side (the road driven back)
    cancel it."""
    if not len(rows):
        return np.zeros(3)
    w = np.asarray(f.weights, float)
    return (w[:, None] * rows[:, _BIAS]).sum(axis=0) / max(float(w.sum()), 1e-12)


def se_floor(config: StatisticsConfig, scale: np.ndarray) -> np.ndarray:
    """The standard errors' floor (m, m, rad): ``floor``, or ``floor_scatter`` x the per-pair
    ``scale``, whichever is larger (the registration's own bias, which no number of pairs averages
    away)."""
    return np.maximum(np.asarray(config.floor, float), config.floor_scatter * np.asarray(scale, float))


def unconverged_advice(fitted: int, se: np.ndarray, drift: np.ndarray | None, config: StatisticsConfig,
                       scale: np.ndarray | None = None, one_sided: np.ndarray | None = None) -> str:
    """Why an estimate of ``fitted`` pairs is not converged: too few pairs, standard errors ``se``
    (m, m, rad) above ``converge_se`` (for good where their floor, :func:`se_floor` of the per-pair
    ``scale``, and the range-bias term ``one_sided`` (m, m, rad: ``range_bias`` x
    :func:`range_bias_shift`), in quadrature, are above it: more pairs of the same kind do not narrow
    those; named for the larger of the two), or an estimate that moved by ``drift`` (m, m, rad;
    None: too few fits yet) over the last ``stable_pairs`` fits."""
    limits = np.asarray(config.converge_se)

    def named(values, which):
        return ", ".join(f"{n} {v:.2f} deg" if n == "yaw" else f"{n} {100 * v:.1f} cm"
                         for n, v, o in zip(("x", "y", "yaw"), (*values[:2], np.degrees(values[2])), which) if o)

    over = se >= limits
    floor = se_floor(config, np.zeros(3) if scale is None else scale)
    term = np.zeros(3) if one_sided is None else np.abs(np.asarray(one_sided, float))
    stuck = over & (np.hypot(floor, term) >= limits)
    sided = stuck & (term >= floor)
    floored = stuck & ~sided
    why = []
    if fitted < config.min_pairs:
        why.append(f"{fitted} of the {config.min_pairs} pairs it needs")
    if np.any(over & ~floored & ~sided):
        why.append(f"standard errors {named(se, over & ~floored & ~sided)} above {100 * limits[0]:.0f} cm, "
                   f"{100 * limits[1]:.0f} cm, {np.degrees(limits[2]):.1f} deg: more pairs (driving on, with "
                   "turns and changes of speed, past structure) narrow them")
    if np.any(floored):
        why.append(f"standard errors {named(se, floored)} cannot fall below the limits here: the registrations "
                   f"scatter by {named(scale, floored)} a pair, and {config.floor_scatter:g} of that stands for "
                   "their bias, which more pairs of the same place do not narrow: drive where there is more "
                   "structure (buildings, poles, parked cars)")
    if np.any(sided):
        why.append(f"standard errors {named(se, sided)} cannot fall below the limits here: the structure lies on "
                   f"one side, so a bias of the radar's ranges (some {100 * config.range_bias:.0f} cm, long or short: "
                   f"objects lower than it seen at a slant, surfaces seen obliquely through its wide beam) would move "
                   f"the estimate by "
                   f"{named(one_sided, sided)}: drive the same road the other way too, or where structure "
                   "surrounds the vehicle")
    if drift is not None and np.any(drift >= limits):
        why.append(f"the estimate still moves ({named(drift, drift >= limits)} over the last "
                   f"{config.stable_pairs} fits)")
    return "not converged yet: " + "; ".join(why or ["too few fits to tell it steady"])


@dataclass
class RunningStatistics:
    """Every measurement taken in, as one row of an array (104 bytes; a rejected one's reason
    besides), the accepted ones in another, and the last ``stable_pairs`` estimates. The regression
    (O(n), with temporaries of O(n)) runs after the accepted pairs :func:`refits_after` picks, so a
    pair costs O(``refit_pairs``) amortised however long the node runs; the estimate, its
    covariance, the summary and the gate are of the last fit (``fitted`` pairs), the counts of
    every pair. No Python object is kept per pair: one would hold 540 bytes, and scattered among
    the short-lived ones it keeps the heap of a node that runs for hours from shrinking."""

    config: StatisticsConfig = field(default_factory=StatisticsConfig)

    def __post_init__(self):
        self._values = np.empty((64, len(_ACCEPTED_COLUMNS)))  # accepted rows, the first ``used``
        self._used = 0
        self._table = np.empty((64, len(TABLE_COLUMNS)))  # every measurement's row, the first ``total``
        self._total = 0
        self._reasons: dict[int, str] = {}  # row -> why it was rejected
        self._history = deque(maxlen=max(int(self.config.stable_pairs), 1))  # the estimates of the last fits
        self._fit: Fit | None = None
        self._fitted = 0  # the accepted rows the fit is of
        self._cov: np.ndarray | None = None  # of the current fit, made when asked for
        self._summary: dict | None = None  # of the current fit, made when asked for
        self.converged_since: float | None = None  # the stamp of the pair whose fit first converged, held since

    # ------------------------------------------------------------------ input

    def add(self, m: Measurement) -> Measurement:
        """Gate ``m`` and take it in; returns it with ``accepted`` / ``reason`` set."""
        c = self.config
        values = np.array([m.x, m.y, m.yaw, m.score], float)
        if not np.all(np.isfinite(values)):
            m.accepted, m.reason = False, "not finite"
        elif m.score < c.min_score:
            m.accepted, m.reason = False, f"score {m.score:.3g} < {c.min_score:.3g}"
        elif self.used >= c.gate_after:
            expected = predict(self._fit.theta, self._row(m)[None])[0]
            off = np.abs([m.x - expected[0], m.y - expected[1], wrap(m.yaw - expected[2])])
            if np.any(off > np.asarray(c.gate)):
                m.accepted, m.reason = False, "outside the gate around the running estimate"
            else:
                m.accepted = True
        else:
            m.accepted = True
        m.yaw = float(wrap(m.yaw))
        self._append_rows([m])
        if m.accepted:
            self._values = _with_room(self._values, self._used, self._used + 1)
            self._values[self._used] = self._row(m)
            self._used += 1
            if refits_after(self._used, c.refit_pairs):
                self._refit()
        return m

    def load(self, measurements, converged_since: float | None = None) -> None:
        """Take in ``measurements`` whose ``accepted`` was decided before (a state file), without
        gating them again: one regression per kept history entry, where :meth:`add` one by one would
        refit after every pair it picks. The estimate and the convergence history come out as they
        would from adding them one by one with the gating that accepted them; ``converged_since``: the
        saved :attr:`converged_since` (the fits before the history's are not redone)."""
        ms = list(measurements)
        for m in ms:
            m.yaw = float(wrap(m.yaw))
        self._append_rows(ms)
        new = np.array([self._row(m) for m in ms if m.accepted], float).reshape(-1, len(_ACCEPTED_COLUMNS))
        if not len(new):
            return
        n = self._used + len(new)
        self._values = _with_room(self._values, self._used, n)
        self._values[self._used: n] = new
        ks = np.arange(self._used + 1, n + 1)
        for k in ks[refits_after(ks, self.config.refit_pairs)][-self._history.maxlen:].tolist():  # the history's
            self._used = k
            self._refit()
        self._used = n
        if converged_since is not None and np.isfinite(converged_since) and self._convergence()[1]:
            self.converged_since = float(converged_since)

    @staticmethod
    def row(m: Measurement) -> np.ndarray:
        """``m`` as a row of the accepted pairs' columns (the regression's and :func:`predict`'s)."""
        return np.array([m.x, m.y, m.yaw, m.vx, m.vy, m.wz, m.offset, m.bias_x, m.bias_y, m.bias_yaw], float)

    _row = row

    def _refit(self) -> None:
        # from the medians each time, not from the last fit: the estimate is a function of the
        # measurements alone, so a restart from the state file gives it to the last bit
        self._fit = fit(self._values[: self._used], self.config)
        self._fitted = self._used
        self._cov = self._summary = None
        self._history.append(self._fit.theta.copy())
        strict, relaxed = self._convergence()
        if strict and self.converged_since is None:
            self.converged_since = self.last_stamp
        elif not relaxed:
            self.converged_since = None

    def _append_rows(self, ms: list) -> None:
        n, k = self._total, len(ms)
        self._table = _with_room(self._table, n, n + k)
        self._table[n: n + k] = np.array([(m.stamp, m.x, m.y, m.yaw, m.score, float(m.accepted), m.vx, m.vy, m.wz,
                                           m.offset, m.bias_x, m.bias_y, m.bias_yaw) for m in ms],
                                         float).reshape(k, len(TABLE_COLUMNS))
        self._reasons.update((n + i, m.reason) for i, m in enumerate(ms) if m.reason)
        self._total = n + k

    @property
    def measurements(self) -> list[Measurement]:
        """Every measurement taken in, in order, made from the rows (new objects: O(n))."""
        return [Measurement(t, x, y, yaw, score, bool(ok), self._reasons.get(i, ""), *rest)
                for i, (t, x, y, yaw, score, ok, *rest) in enumerate(self._table[: self._total].tolist())]

    @property
    def total(self) -> int:
        """How many measurements were taken in."""
        return self._total

    @property
    def last_stamp(self) -> float | None:
        """The last measurement's stamp (s), None before any."""
        return float(self._table[self._total - 1, 0]) if self._total else None

    def table(self) -> np.ndarray:
        """Every measurement as a row of :data:`TABLE_COLUMNS` (stamp s, x m, y m, yaw rad, score,
        accepted 1/0, vx vy m/s, wz rad/s, offset s, range-bias sensitivity m/m m/m rad/m), in order:
        a copy, O(n) with no Python object per row (the state file's)."""
        return self._table[: self._total].copy()

    # ------------------------------------------------------------------ output

    @property
    def used(self) -> int:
        return self._used

    @property
    def fit(self) -> Fit | None:
        """The last regression (None before any accepted pair)."""
        return self._fit

    @property
    def fitted(self) -> int:
        """The accepted pairs the estimate is of (the first ones; all of them up to ``refit_pairs``)."""
        return self._fitted

    @property
    def accepted(self) -> np.ndarray:
        """The accepted measurements' rows (n, 10): :data:`_ACCEPTED_COLUMNS` (a copy)."""
        return self._values[: self._used].copy()

    @property
    def rejected(self) -> int:
        return self._total - self.used

    @property
    def estimate(self) -> np.ndarray:
        """The robust estimate (x, y, yaw); nan before any pair."""
        return np.full(3, np.nan) if self._fit is None else self._fit.theta[:3].copy()

    def predict(self, m: Measurement) -> np.ndarray:
        """The (x, y, yaw) the estimate predicts for a pair with ``m``'s twist and compensated offset."""
        if self._fit is None:
            return np.full(3, np.nan)
        return predict(self._fit.theta, self._row(m)[None])[0]

    @property
    def time_offset(self) -> float:
        """The estimated (or fixed) time offset, s."""
        return float(self.config.time_offset) if self._fit is None else float(self._fit.theta[3])

    def _motion_known(self) -> float:
        """The share of the fitted pairs whose motion (twist) is known."""
        return float(np.mean(np.isfinite(self._values[: self._fitted, 5])))

    def _drift(self) -> np.ndarray | None:
        """The spread (m, m, rad) of the last ``stable_pairs`` fits' estimates, None before as many."""
        if len(self._history) < self.config.stable_pairs:
            return None
        recent = np.array(self._history)
        return np.abs([np.ptp(recent[:, 0]), np.ptp(recent[:, 1]), np.ptp(wrap(recent[:, 2] - self._fit.theta[2]))])

    def _convergence(self) -> tuple[bool, bool]:
        """The current fit by the documented rule (module docstring): whether it converges, and
        whether it stays converged (the standard errors and drift within ``converge_release`` times
        their limits)."""
        c = self.config
        rows = self._values[: self._fitted]
        if self._cov is None:
            self._cov = covariance(self._fit, rows, c)
        se = np.sqrt(np.diag(self._cov)[:3])
        drift = self._drift()
        rest = bool(self._fitted >= c.min_pairs and abs(float(self._fit.theta[3]) - c.time_offset) <= c.time_offset_window
                    and (not c.require_motion or self._motion_known() >= 0.5) and drift is not None)
        if not rest:
            return False, False
        limits = np.asarray(c.converge_se, float)
        return bool(np.all(se < limits) and np.all(drift < limits)), \
            bool(np.all(se < c.converge_release * limits) and np.all(drift < c.converge_release * limits))

    def summary(self) -> dict:
        """Estimate, time offset, mean, std, standard errors, covariances (of the ``fitted`` pairs),
        counts (of all), the convergence flag, and ``advice`` when the motion so far cannot tell the
        time offset apart: O(1) between refits."""
        n = self._used
        c = self.config
        out = {"pairs_used": n, "pairs_rejected": self.rejected, "pairs_total": self._total,
               "time_offset_estimated": bool(c.estimate_time_offset), "advice": ""}
        nan3 = [np.nan] * 3
        if n == 0:
            return {**out, "estimate": nan3, "mean": nan3, "std": nan3, "standard_error": nan3,
                    "covariance": np.full((3, 3), np.nan).tolist(), "time_offset": float(c.time_offset),
                    "time_offset_std": np.nan, "covariance_with_time_offset": np.full((4, 4), np.nan).tolist(),
                    "time_offset_in_window": True, "time_offset_observable": False, "motion_known": 0.0,
                    "converged": False, "range_bias_sensitivity": nan3}
        f = self._fit
        if self._summary is None:  # the O(n) part, once per fit
            rows = self._values[: self._fitted]
            moved = rows[:, :3] - (predict(f.theta, rows) - f.theta[None, :3])  # each pair at the estimated tau
            yaw_mean = circular_mean(moved[:, 2])
            dev = np.column_stack([moved[:, 0], moved[:, 1], wrap(moved[:, 2] - yaw_mean)])
            if self._cov is None:
                self._cov = covariance(f, rows, c)
            self._summary = {"mean": [float(moved[:, 0].mean()), float(moved[:, 1].mean()), yaw_mean],
                             "std": dev.std(axis=0, ddof=1) if len(rows) > 1 else np.full(3, np.nan),
                             "known": self._motion_known(), "shift": range_bias_shift(f, rows)}
        mean, std, known, shift = (self._summary[k] for k in ("mean", "std", "known", "shift"))
        cov4 = self._cov
        se = np.sqrt(np.diag(cov4)[:3])
        tau, tau_std = float(f.theta[3]), float(np.sqrt(cov4[3, 3])) if c.estimate_time_offset else 0.0
        in_window = bool(abs(tau - c.time_offset) <= c.time_offset_window)
        drift = self._drift()
        converged = self.converged_since is not None
        advice = []
        if known < 0.5 and c.require_motion:
            advice.append("the ego-motion of most pairs is unknown (no odometry, IMU or LiDAR odometry): "
                          "nothing is deskewed, and the time offset cannot be estimated")
        elif c.estimate_time_offset and not f.time_offset_observable:
            advice.append("the time offset is not yet separable from the along-track translation (the motion so far "
                          "does not tell it): vary the speed, or turn")
        if not in_window:
            advice.append(f"the time offset {1e3 * tau:+.1f} ms lies outside calibration.time_offset +- "
                          f"calibration.time_offset_window ({1e3 * c.time_offset:+.1f} +- "
                          f"{1e3 * c.time_offset_window:.0f} ms): check the clocks, or widen the window")
        if not converged and not advice:
            advice.append(unconverged_advice(self._fitted, se, drift, c, f.scale, c.range_bias * np.abs(shift)))
        return {**out, "estimate": f.theta[:3].tolist(), "mean": list(mean), "std": std.tolist(),
                "standard_error": se.tolist(), "covariance": cov4[:3, :3].tolist(),
                "time_offset": tau, "time_offset_std": tau_std, "covariance_with_time_offset": cov4.tolist(),
                "time_offset_in_window": in_window, "time_offset_observable": bool(f.time_offset_observable),
                "motion_known": known, "converged": converged, "range_bias_sensitivity": shift.tolist(),
                "advice": "; ".join(advice)}
