"""The Calibrator: scans, IMU and odometry in; T_lidar_radar with its statistics out.

It composes the motion front end (trajectory, pairs under ``t_max``, deskew, BEVs), the
translation of the radar BEV, the registration onto the LiDAR BEV and the running statistics.

**Bootstrap.** The radar's mounting is the unknown, and without it the radar cannot be
compensated to the pair's time: a raw sweep sits at its mean pose, about v T / 2 behind its stamp
(1.25 m at 10 m/s), which biases x and y. So the first pairs (without a
``calibration.initial_guess``) are registered with the radar as it is, searching every yaw; the
robust estimate of the first ``bootstrap_pairs`` of them that agree (:mod:`.bootstrap`) becomes the
radar's mounting for deskewing (a mounting error of e m moves a point by only about e x yaw rate x
sweep time), the statistics start again, and from then on every
pair is deskewed with the running estimate. **Every pair counts**: the bootstrap's pairs (and any
drawn before the mounting was known, at most ``KEEP_SOURCES``) are drawn again, deskewed, and
registered like the rest. Each pair: phase correlation (a yaw search, the full circle at first,
then +- 10 deg around the pair's predicted registration) for a start, mutual information from
there inside ``calibration.search_window``.

**Time offset.** The statistics estimate the radar's time offset with x, y and yaw
(:mod:`.statistics`); once it is known to a quarter of its window, the front end compensates the
pairs with it (the LiDAR is drawn at the radar data's true time). The CLI, the bag replay and the
nodes drive the same object.
"""
from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from .bev import BevGrid
from .bootstrap import Bootstrap
from .change import ChangeConfig, ChangeDetector, Confirmation
from .frontend import BevPair, MotionFrontEnd
from .guard import lit_fraction, MIN_LIT, misfit_advice, translation_kept
from .pair_rate import PairRate, PairRateConfig
from .range_bias import range_bias_sensitivity
from .register import mi_register, ncc, phase_register, Registration, warp
from .segments import change_record, describe, Segment
from .statistics import Measurement, padded_table, RunningStatistics, StatisticsConfig, TABLE_COLUMNS

METHODS = ("mi", "phase")
#: pairs drawn before the radar's mounting was known whose scans are kept, to be drawn again deskewed
KEEP_SOURCES = 16
REDRAWN = "; drawn again deskewed"
#: the parameters a state file belongs to: restored only into a calibration with the same
STATE_CONFIGURATION = ("lidar_frame", "radar_frame", "bev.size", "bev.resolution", "calibration.translator",
                       "calibration.model")
#: the standard errors' floor, per axis, in pixels of the BEV grid (x, y) and degrees per 0.5 m
#: pixel (yaw): the registration's own bias, which no number of pairs averages away. Measured on
#: held-out simulated drives (bench/honesty.py, docs/validation.md): up to 0.09 px and 0.07 deg on
#: 12 s drives, 0.07 px and 0.05 deg on 30 s ones.
SE_FLOOR_PX = (0.03, 0.03, 0.025)
#: ... or this fraction of each axis's per-pair scatter, whichever is larger: on those drives the
#: error of the estimate reached 1.2 times the per-pair scatter (a radar 3 m from the LiDAR and 1 m
#: below it, in a parking lot), where the pixel floor alone left a converged estimate 5.8 cm off.
#: 0.4, not 0.3: the continuous MI cost (register._MiCost) has less registration noise in the
#: scatter (Table 4's per-pair std 1.2-1.5 x smaller) and the same bias (a country road with a rail
#: on one side: 19 cm across it, at an across-track standard error of 1.9 cm with 0.3;
#: docs/design.md)
SE_FLOOR_SCATTER = 0.4
#: s, in quadrature on the time offset's standard error: the estimate takes in any along-track bias of
#: the registrations that grows with the speed; on those drives it differed from the true offset by
#: up to 4 ms (14 ms on a 12 s one) where x and y stayed within their standard errors
TIME_OFFSET_FLOOR = 0.003
#: m, one standard deviation: the bias of the radar's ranges to the structure it registers on, long or
#: short (slant range of objects lower than the radar, a wide beam on surfaces seen obliquely; :mod:`.range_bias`)
RANGE_BIAS = 0.1
#: s: the compensated time offset follows the estimate when they differ by more than this
COMPENSATION_STEP = 0.002


def statistics_config(params: dict, time_offset: bool = True) -> StatisticsConfig:
    """The statistics' settings from the parameters (``time_offset`` False: held at its value)."""
    res = float(params.get("bev.resolution", 0.5))
    floor = (SE_FLOOR_PX[0] * res, SE_FLOOR_PX[1] * res, np.radians(SE_FLOOR_PX[2]) * res / 0.5)
    return StatisticsConfig(min_score=float(params.get("calibration.min_score", 0.05)),
                            estimate_time_offset=bool(time_offset and params.get("calibration.estimate_time_offset", True)),
                            time_offset=float(params.get("calibration.time_offset", 0.0)),
                            time_offset_window=float(params.get("calibration.time_offset_window", 0.1)),
                            floor=floor, floor_scatter=SE_FLOOR_SCATTER, time_offset_floor=TIME_OFFSET_FLOOR,
                            range_bias=RANGE_BIAS, require_motion=True)


class Start(NamedTuple):
    """Where a pair's registration starts: T_lidar_radar x, y (m), yaw (rad); ``hold``: its
    translation is known, so a phase-correlation peak beyond the search window is not taken."""

    x: float
    y: float
    yaw: float
    hold: bool = True


class PairRegistration(NamedTuple):
    """One pair's registration: T_lidar_radar x, y (m), yaw (rad); the coarse score; the radar BEV
    registered (translated, or the raw one where the guard fell back); whether it fell back."""

    x: float
    y: float
    yaw: float
    score: float
    radar: np.ndarray
    fallback: bool = False


def register_pair(translator, grid, method: str, window, yaw_window: float, radar_bev, lidar_bev, start,
                  guard: bool = False, max_shift: float | None = None, min_score: float = 0.0) -> PairRegistration:
    """One pair: translation, phase correlation (every yaw without a ``start``, else +- 10 deg
    around it; a held start keeps its translation, :func:`held`), then MI from there (method
    ``mi``). With ``guard`` (a learned translator), a pair whose translation did not keep the
    radar's structure (its phase correlation's own pose, held or not, against the raw radar's) is
    registered on the raw radar instead (:mod:`.guard`), as is one whose translation scores under
    ``min_score`` (the statistics' floor, which would drop it) where the raw radar reaches it.
    ``max_shift`` (m): phase correlation's translation only within +- this on x and y (a
    calibration's: ``calibration.max_lever_arm`` + ``calibration.search_window``). A pure function
    of its arguments, so it can run in a worker process."""
    radar, raw = np.asarray(translator(radar_bev), np.float32), np.asarray(radar_bev, np.float32)

    def coarse(image):
        return coarse_registration(image, lidar_bev, grid, start, yaw_window, max_shift)

    if guard and lit_fraction(radar) < MIN_LIT:  # nothing drawn: nothing to register
        return _refined(raw, lidar_bev, grid, method, window, held(coarse(raw), start, window, raw, lidar_bev, grid),
                        fallback=True)
    translated = coarse(radar)
    kept = held(translated, start, window, radar, lidar_bev, grid)
    reg = _refined(radar, lidar_bev, grid, method, window, kept)
    if guard:
        pose = reg[:3] if kept is translated else (translated.x, translated.y, translated.yaw)
        raw_coarse = coarse(raw)
        raw_kept = held(raw_coarse, start, window, raw, lidar_bev, grid)
        if (not translation_kept(radar, pose, (raw_coarse.x, raw_coarse.y, raw_coarse.yaw), raw, lidar_bev, grid)
                or reg.score < min_score <= raw_kept.score):
            return _refined(raw, lidar_bev, grid, method, window, raw_kept, fallback=True)
    return reg


def coarse_registration(radar_bev, lidar_bev, grid: BevGrid, start, yaw_window: float,
                        max_shift: float | None = None) -> Registration:
    """Phase correlation of a radar BEV (raw or translated) onto the LiDAR BEV: every yaw without a
    ``start``, else +- 10 deg (at most ``yaw_window``) around its yaw; the translation within
    ``max_shift`` (m, None: anywhere)."""
    if start is None:
        return phase_register(radar_bev, lidar_bev, grid, max_shift=max_shift)
    return phase_register(radar_bev, lidar_bev, grid, yaw_center=float(start[2]),
                          yaw_window=min(yaw_window, np.radians(10.0)), max_shift=max_shift)


def held(coarse: Registration, start, window, radar_bev, lidar_bev, grid: BevGrid) -> Registration:
    """``coarse``, unless ``start`` holds its translation (:class:`Start`; a plain (x, y, yaw) does)
    and the peak lies farther than ``window`` (m, m, ...) from it (a place that repeats itself: the
    next pole, 20 m along): then the start's translation at the peak's yaw, scored by the NCC of
    the images so aligned."""
    if start is None or not getattr(start, "hold", True) or \
            (abs(coarse.x - start[0]) <= window[0] and abs(coarse.y - start[1]) <= window[1]):
        return coarse
    x, y = float(start[0]), float(start[1])
    score = ncc(warp(radar_bev, grid, x, y, coarse.yaw), np.asarray(lidar_bev, np.float32))
    return Registration(x, y, coarse.yaw, score, coarse.std, "phase at the start")


def _refined(radar, lidar_bev, grid, method, window, coarse, fallback: bool = False) -> PairRegistration:
    """MI from the coarse registration (method ``mi``), else the coarse one."""
    reg = coarse
    if method == "mi":
        reg = mi_register(radar, lidar_bev, grid, start=(coarse.x, coarse.y, coarse.yaw), window=window)
    return PairRegistration(reg.x, reg.y, reg.yaw, coarse.score, radar, fallback)


class Registrar:
    """:func:`register_pair` with its settings from the parameters, for a worker process: it
    builds its own translator (a TorchScript model does not pickle) on first use."""

    def __init__(self, params: dict):
        self.params = dict(params)
        self._translator = None

    def __call__(self, radar_bev, lidar_bev, start):
        p = self.params
        if self._translator is None:
            from .translate import make_translator

            self._translator = make_translator(p["calibration.translator"], BevGrid.from_params(p),
                                               p["calibration.model"] or None)
        return calibration_registration(p, self._translator, BevGrid.from_params(p), radar_bev, lidar_bev, start)


def calibration_registration(params: dict, translator, grid, radar_bev, lidar_bev, start) -> PairRegistration:
    """:func:`register_pair` with the settings a calibration takes from ``params``: the method, the
    search windows, and the guard of a learned translator."""
    cal = _settings(params)
    return register_pair(translator, grid, params["calibration.method"], cal["window"], cal["yaw_window"],
                         radar_bev, lidar_bev, start, guarded(params, translator), cal["max_shift"],
                         float(params.get("calibration.min_score", 0.05)))


def guarded(params: dict, translator) -> bool:
    """Whether pairs translated by ``translator`` are guarded: a learned (TorchScript) one, with
    ``calibration.translator_guard``."""
    from .translate import TorchTranslator

    return bool(params.get("calibration.translator_guard", True)) and isinstance(translator, TorchTranslator)


def _settings(params: dict) -> dict:
    search = float(params.get("calibration.search_window", 1.5))
    return {"yaw_window": float(params.get("calibration.yaw_window", np.pi)),
            # phase correlation's translation: a mounting's reach, and the motion a pair may add
            "max_shift": float(params.get("calibration.max_lever_arm", 10.0)) + search,
            "window": (search, search, np.radians(3.0))}


class Calibrator:
    def __init__(self, params: dict, translator=None, method: str = "mi", keep_pairs: int = 0,
                 bootstrap_pairs: int = 8):
        if method not in METHODS:
            raise ValueError(f"method {method!r} is not one of {METHODS}")
        self.params = params
        guess = list(params.get("calibration.initial_guess", []) or [])
        self.initial = np.array(guess, float) if len(guess) == 3 else None
        self.frontend = MotionFrontEnd(params, tuple(self.initial) if self.initial is not None else None)
        self.bootstrap_pairs = 0 if self.initial is not None else int(bootstrap_pairs)
        self.rebootstrap_pairs = int(bootstrap_pairs)  # a change too large for the search: bootstrapped again
        self.bootstrap = self._new_bootstrap(self.bootstrap_pairs) if self.bootstrap_pairs else None
        self.frontend.keep_sources = self.bootstrap is not None  # the bootstrap's pairs are drawn again
        self.grid = self.frontend.grid
        self.translator = translator or (lambda bev: bev)
        self.guard = guarded(params, self.translator)
        self.fallbacks = {"guarded": 0, "fallbacks": 0}  # the guard's pairs, and those registered on the raw radar
        self.misfit_reported = False
        self.method = method
        settings = _settings(params)
        self.yaw_window, self.window, self.max_shift = settings["yaw_window"], settings["window"], settings["max_shift"]
        self.stats = RunningStatistics(statistics_config(params))
        self.modes: dict[str, int] = {}
        self.keep_pairs = keep_pairs
        self.last_pairs: list[tuple[BevPair, np.ndarray]] = []
        self.skipped: list[Measurement] = []  # the bootstrap pairs
        self.sources: list = []  # (measurement, scans) of pairs drawn before the mounting was known
        self.redo: list = []  # their scans, to be drawn again (deskewed) and registered
        self.boot_estimate = None
        self.restored = {"outside": 0, "bootstrap": 0, "redrawn": 0}  # the counts of pairs before a restart
        self.last_translated = None
        self.best_pair = None  # (lidar BEV, registered radar BEV, score) of the best accepted pair: Fig. 8
        # the watch for a change of the mounting or time offset (:mod:`.change`, :mod:`.segments`)
        self.watch = bool(params.get("change.enabled", True))
        self.detector = ChangeDetector(ChangeConfig.from_params(params))
        self.segments: list[Segment] = []  # the closed ones, oldest first
        self.changes: list[dict] = []  # the change that closed each (stamp, start, cause, axis, step)
        self.checking_restored = 0  # accepted pairs after a restart still testing the restored estimate
        self.restored_pairs = 0  # the current segment's pairs that came from the state file
        self.confirming: Confirmation | None = None  # the last change, until the pairs after it confirm it
        self.undone: list[dict] = []  # alarms the pairs after them did not confirm (merged back)
        self.alarms = 0  # changes ever detected or started, the undone ones included
        self.rate = PairRate(PairRateConfig.from_params(params))  # the nodes' pairs: every one, or watching

    def _new_bootstrap(self, pairs: int) -> Bootstrap:
        return Bootstrap(statistics_config(self.params, time_offset=False), pairs,
                         float(self.params.get("calibration.max_lever_arm", 10.0)))

    # ------------------------------------------------------------------ input

    def add(self, sensor: str, sample) -> list[Measurement]:
        fe = self.frontend
        pairs = {"radar": fe.add_radar, "lidar": fe.add_lidar, "imu": fe.add_imu, "odom": fe.add_odometry}[sensor](sample)
        return self._process_all(pairs)

    def flush(self) -> list[Measurement]:
        return self._process_all(self.frontend.flush())

    def _process_all(self, pairs) -> list[Measurement]:
        out = [self.process(p) for p in pairs]
        while self.redo:
            out += [self.process(p) for p in self.redrawn()]
        return out

    def redrawn(self) -> list[BevPair]:
        """The pairs waiting in :attr:`redo`, drawn again with the radar's mounting (and emptied)."""
        sources, self.redo = self.redo, []
        return [self.frontend.draw(src) for src in sources]

    # ------------------------------------------------------------------ one pair

    def process(self, pair: BevPair) -> Measurement:
        """Translate, register and take in one pair."""
        reg = register_pair(self.translator, self.grid, self.method, self.window, self.yaw_window, pair.radar_bev,
                            pair.lidar_bev, self.start(pair), self.guard, self.max_shift, self.stats.config.min_score)
        return self.take(pair, reg.x, reg.y, reg.yaw, reg.score, reg.radar, reg.fallback)

    def start(self, pair: BevPair | None = None):
        """Where a pair's registration starts (:class:`Start`): the running estimate's prediction for
        the pair's motion (after 3 pairs), the bootstrap's estimate or the initial guess; None: search
        every yaw. The translation is held (``hold``) except around a guess or during the bootstrap."""
        hold = True
        if self.stats.used >= 3:
            est = self.stats.estimate
            if pair is not None and self.bootstrap is None:
                est = self.stats.predict(self._measurement(pair, *est, 1.0))
        elif self.bootstrap is not None and self.bootstrap.narrowed:
            # most of the bootstrap's pairs agree on the mounting: the rest search around it, not the full
            # circle, but find their translation themselves (they are what tells the mounting)
            est = self.bootstrap.estimate if pair is None else self.bootstrap.predict(self._measurement(pair, 0, 0, 0, 1.0))
            hold = False
        else:
            est, hold = (self.boot_estimate, True) if self.boot_estimate is not None else (self.initial, False)
        return None if est is None or not np.all(np.isfinite(est)) else Start(*(float(v) for v in est), hold)

    @staticmethod
    def _measurement(pair: BevPair, x, y, yaw, score) -> Measurement:
        vx, vy, wz = (float(v) for v in pair.lidar_twist)
        # a raw sweep is the radar radar_lag s before the pair's time: as if compensated that much less
        return Measurement(pair.stamp, x, y, yaw, score, vx=vx, vy=vy, wz=wz,
                           offset=float(pair.time_offset - pair.radar_lag))

    def take(self, pair: BevPair, x: float, y: float, yaw: float, score: float, radar=None,
             fallback: bool = False) -> Measurement:
        """Take in one pair's registration (from :func:`register_pair`, here or in a worker process);
        ``fallback``: the guard registered it on the raw radar."""
        self.modes[pair.mode] = self.modes.get(pair.mode, 0) + 1
        if self.guard:
            self.fallbacks["guarded"] += 1
            self.fallbacks["fallbacks"] += bool(fallback)
        self.last_translated = radar
        lidar = pair.lidar_bev
        m = self._measurement(pair, x, y, yaw, score)
        m.bias_x, m.bias_y, m.bias_yaw = (float(v) for v in range_bias_sensitivity(lidar, self.grid))
        if self.bootstrap is not None:  # the radar not yet deskewed: these pairs only find the mounting
            self.bootstrap.add(dataclasses.replace(m))
            m.accepted, m.reason = False, "bootstrap (radar not deskewed yet)"
            self._keep_source(m, pair)
            if self.bootstrap.found:
                self.frontend.estimate = tuple(float(v) for v in self.bootstrap.estimate)
                self.boot_estimate = self.bootstrap.estimate
                self.bootstrap = None
                self.frontend.keep_sources = False
                self._redo_sources()
            self.skipped.append(m)
        elif pair.mode != "none" and not pair.radar_deskewed:
            # drawn before the bootstrap gave the radar's mounting (a queue of pairs): it lags v T / 2
            m.accepted, m.reason = False, "radar not deskewed (drawn before its mounting was known)"
            self._keep_source(m, pair)
            self._redo_sources()
            self.skipped.append(m)
        else:
            fit = self.stats.fit
            # whether the estimate the pair is tested against is known (before the pair: a knock's own
            # pair widens the standard errors), or a change is suspected (its pairs go on widening them)
            known = self.watch and (self._known() or self.suspected())
            self.stats.add(m)
            if self.watch:  # before the estimate is known, a step is not told from it still being found
                self.detector.ready = known
            change = self.detector.update(m.stamp, self.stats.row(m), fit, m.accepted) if self.watch else None
            if self.checking_restored and m.accepted:
                self.checking_restored -= 1
            if change is not None and self.checking_restored:  # the change point is the restart
                self._split(change.stamp, change.start, "restored", change.axis, change.step, self.restored_pairs)
            elif change is not None:
                cause = "rejected" if change.axis == "rejected" else "drift" if change.rate else "detected"
                self._split(change.stamp, change.start, cause, change.axis, change.step, rate=change.rate)
            elif self.confirming is not None:
                confirmed = self.confirming.update(m.stamp, self.stats.row(m), m.accepted)
                if confirmed is False:
                    self._undo(m.stamp)
                elif confirmed:
                    self.changes[-1]["confirmed"] = float(m.stamp)
                    self.confirming = None
            if self.stats.used >= 5:
                self.frontend.estimate = tuple(float(v) for v in self.stats.estimate)  # the radar mount for deskew
                self._compensate()
        if m.accepted and (self.best_pair is None or m.score > self.best_pair[2]):
            self.best_pair = (lidar, radar, m.score)
        if self.keep_pairs:
            self.last_pairs = (self.last_pairs + [(pair, radar)])[-self.keep_pairs:]
        return m

    # ------------------------------------------------------------------ segments

    def _split(self, stamp: float, start: float, cause: str, axis: str, step, at: int | None = None,
               rate=()) -> None:
        """Close the current segment at ``start`` (s, the change point): its pairs from there on go to
        a new segment's statistics, gated again, and its own bootstrap starts around the old estimate
        (``cause`` rejected or operator: the full bootstrap, the change may lie outside any search
        around it). ``at``: the new segment's first pair by its place in the segment's pairs instead
        (a restart's: a recording played again may bring stamps the restored pairs already had);
        ``rate`` a drift's (x, y m/s, yaw rad/s)."""
        ms = self.stats.measurements
        if at is not None:
            before, after = list(ms[:at]), list(ms[at:])
            start = after[0].stamp if after else stamp
        else:
            before, after = [m for m in ms if m.stamp < start], [m for m in ms if m.stamp >= start]
        old = RunningStatistics(self.stats.config)
        since = self.stats.converged_since
        old.load(before, since if since is not None and since < start else None)
        first = before[0].stamp if before else start
        self.segments.append(Segment.of(old, first, before[-1].stamp if before else start, cause))
        self.changes.append({"stamp": float(stamp), "start": float(start if after else stamp), "cause": cause,
                             "axis": axis, "step": [float(v) for v in step],
                             **({"rate": [float(v) for v in rate]} if len(rate) else {})})
        self.alarms += 1
        estimate = old.estimate
        self.stats = RunningStatistics(self.stats.config)
        self.detector.reset()
        self.checking_restored = 0
        self.confirming = Confirmation(old.fit, float(stamp), self.detector.config) \
            if cause != "operator" and old.fit is not None else None
        if cause in ("rejected", "operator") and self.rebootstrap_pairs:
            self.bootstrap = self._new_bootstrap(self.rebootstrap_pairs)
            self.boot_estimate = None  # the full circle, the translation free
            self.frontend.keep_sources = True
            for m in after:  # registered around the old estimate: outside the new segment's statistics
                m.accepted, m.reason = False, "before the bootstrap after a change"
                self.skipped.append(m)
            return
        if np.all(np.isfinite(estimate)):
            self.boot_estimate = estimate  # where the new segment's first pairs start
        for m in after:
            m.accepted, m.reason = False, ""
            self.stats.add(m)

    def _undo(self, stamp: float) -> None:
        """The pairs after the last alarm agree with the estimate before it (:class:`.change.Confirmation`):
        the two segments are one again (their pairs in one statistics, as decided), the alarm is kept
        in :attr:`undone`."""
        seg, change = self.segments.pop(), self.changes.pop()
        merged = RunningStatistics(self.stats.config)
        merged.load(self._measurements(seg.table) + self.stats.measurements)
        self.stats = merged
        self.undone.append({**change, "undone": float(stamp), "statistic": self.confirming.statistic().tolist()})
        self.confirming = None
        self.detector.reset()
        self.detector.arm()  # the merged estimate is tested from the next pair on

    # ------------------------------------------------------------------ the pair rate (the nodes)

    def watching(self) -> bool:
        """Whether only the watch needs pairs (:mod:`.pair_rate`): the segment's estimate converged and
        tested, no change suspected, confirming or bootstrapping, no restored estimate being tested."""
        return bool(self.watch and self.bootstrap is None and self.stats.converged_since is not None
                    and not self.checking_restored and self.confirming is None and self.detector.testing
                    and not self.suspected())

    def suspected(self) -> bool:
        """Whether the watch suspects a change: testing, and the newest pair more than
        ``pairing.suspect`` scatters off the estimate on some axis (or left out far from it), or the
        statistic past ``change.hold`` of its threshold."""
        d = self.detector
        return bool(d.testing and (d.newest_off >= self.rate.config.suspect or d.level() >= d.config.hold))

    def every_pair(self) -> bool:
        """Whether every pair is registered whatever the mode's period (:mod:`.pair_rate`): the segment
        young (bootstrapping, or fewer than ``statistics.min_pairs`` pairs fitted) or a change building."""
        return bool(self.bootstrap is not None or self.stats.fitted < self.stats.config.min_pairs
                    or self.confirming is not None or self.change_building())

    def set_pair_mode(self) -> None:
        """The pair rate's mode (and whether every pair) for the next pair."""
        watching = self.watching()
        self.rate.set_mode("watching" if watching else "calibrating", every=not watching and self.every_pair())

    def wants(self, pair) -> bool:
        """Whether the nodes register ``pair`` (anything with a ``radar_stamp``, s), the mode set first;
        a pair left out is counted in :attr:`rate`'s ``skipped``. ``calibrate`` registers every pair."""
        self.set_pair_mode()
        return self.rate.wants(pair.radar_stamp)

    def new_segment(self, stamp: float | None = None) -> dict:
        """The operator's "I re-mounted the radar": every pair so far closes a segment, and the next
        ones bootstrap a new one. Returns the change record."""
        t = self.stats.last_stamp if stamp is None else float(stamp)
        t = float(t if t is not None else self.last_segment_start() or 0.0)
        self._split(t, np.inf, "operator", "operator", (np.nan, np.nan, np.nan))
        self.changes[-1]["start"] = t
        return self.changes[-1]

    def last_segment_start(self) -> float | None:
        """The current segment's first pair's stamp (s), None before any."""
        table = self.stats.table()
        return float(table[0, 0]) if len(table) else None

    def _known(self) -> bool:
        """Whether the segment's estimate is known well enough to test a pair against: its standard
        errors within :attr:`~.change.ChangeConfig.known` times the convergence limits."""
        se = np.asarray(self.stats.summary()["standard_error"], float)
        limits = self.detector.config.known * np.asarray(self.stats.config.converge_se, float)
        return bool(np.all(np.isfinite(se)) and np.all(se <= limits))

    def change_building(self) -> bool:
        """Whether the watch sees a change building (its statistic past the share of the threshold
        where it holds its reference, or the newest pair suspect: :meth:`suspected`), or the first
        pairs after a restart still test the restored estimate: a converged estimate is not
        published as accepted meanwhile (it may hold pairs of two mountings)."""
        return self.watch and (self.detector.level() >= self.detector.config.hold or self.suspected()
                               or self.checking_restored > 0)

    def watch_record(self) -> dict:
        """The watch's settings and the largest statistics it saw (as shares of their thresholds)."""
        d, c = self.detector, self.detector.config
        return {"enabled": self.watch, "threshold": c.threshold, "rejected_threshold": c.rejected_threshold,
                "alarms": self.alarms, "undone": [dict(u) for u in self.undone],
                "confirming": self.confirming is not None, "testing": bool(self.watch and self.detector.testing),
                "tested_since": self.detector.first_tested,
                "peak": dict(zip(("x", "y", "yaw"), (float(v) / c.threshold for v in d.peak))),
                "peak_rejected": float(d.peak_rejected) / c.rejected_threshold, "level": d.level(),
                "peak_drift": dict(zip(("x", "y", "yaw"), (float(v) / c.drift_threshold for v in d.peak_drift)))}

    def change_records(self) -> list[dict]:
        """Every change (:func:`.segments.change_record`), the segments' difference included."""
        out = []
        for i, c in enumerate(self.changes):
            before = self.segments[i].summary
            after = self.segments[i + 1].summary if i + 1 < len(self.segments) else (
                self.stats.summary() if self.stats.used else None)
            out.append(change_record(c["stamp"], c["start"], c["cause"], c["axis"], c["step"], before, after,
                                     c.get("rate")))
        return out

    def segment_records(self, summary: dict | None = None) -> list[dict]:
        """The closed segments' records and the current one's (the last)."""
        from .segments import segment_record

        summary = self.stats.summary() if summary is None else summary
        table = self.stats.table()
        start, end = (float(table[0, 0]), float(table[-1, 0])) if len(table) else (None, None)
        return [s.record() for s in self.segments] + [segment_record(summary, start, end, "")]

    def translator_advice(self) -> str:
        """'' while the translator fits; else the line that says it does not (:func:`.guard.misfit_advice`)."""
        return misfit_advice(self.fallbacks["fallbacks"], self.fallbacks["guarded"])

    def advice(self, summary: dict) -> str:
        """What the data could not tell (the statistics' ``summary``), after the translator's misfit."""
        boot = "" if self.bootstrap is None else self.bootstrap.advice()
        change = describe(self.change_records()[-1]) if self.changes else ""
        return "; ".join(a for a in (self.translator_advice(), change, boot or summary["advice"]) if a)

    def misfit_once(self) -> str:
        """:meth:`translator_advice` the first time it says something, else '' (the line is told once)."""
        line = "" if self.misfit_reported else self.translator_advice()
        self.misfit_reported = self.misfit_reported or bool(line)
        return line

    def _bootstrap_count(self) -> int:
        return sum(m.reason.startswith("bootstrap") for m in self.skipped) + self.restored["bootstrap"]

    def _redrawn_count(self) -> int:
        return len(self.skipped) - self._outside() + self.restored["redrawn"]

    def _outside(self) -> int:
        """The pairs registered only outside the statistics (not drawn again deskewed)."""
        return sum(not m.reason.endswith(REDRAWN) for m in self.skipped)

    def _keep_source(self, m: Measurement, pair: BevPair) -> None:
        if pair.source is not None and pair.mode != "none":
            self.sources = (self.sources + [(m, pair.source, pair.mode)])[-KEEP_SOURCES:]

    def _redo_sources(self) -> None:
        """Once the mounting is known: the kept scans go to :attr:`redo`; their first registration
        is marked as drawn again."""
        if self.frontend.estimate is None:
            return
        for m, source, mode in self.sources:
            m.reason += REDRAWN
            self.modes[mode] -= 1  # counted again when it is registered again
            self.redo.append(source)
        self.sources = []

    def _compensate(self) -> None:
        """The front end compensates the pairs with the estimated time offset once it is known to a
        quarter of its window (before that, the prior's centre)."""
        c = self.stats.config
        if not c.estimate_time_offset or self.stats.used < 10:
            return
        s = self.stats.summary()
        if s["time_offset_observable"] and s["time_offset_std"] < 0.25 * c.time_offset_window \
                and s["time_offset_in_window"] and abs(s["time_offset"] - self.frontend.time_offset) > COMPENSATION_STEP:
            self.frontend.time_offset = float(s["time_offset"])

    # ------------------------------------------------------------------ state

    def state(self) -> dict:
        """What a restart needs to lose nothing: the estimate, the time offset compensated, every
        measurement taken in, the bootstrap's while it runs, and the configuration they belong to."""
        return {"estimate": [float(v) for v in self.stats.estimate], "converged_since": self.stats.converged_since,
                "time_offset": self.stats.time_offset, "time_offset_compensated": float(self.frontend.time_offset),
                "bootstrap_estimate": None if self.boot_estimate is None else [float(v) for v in self.boot_estimate],
                "measurements": self.stats.table(),  # (n, 13): TABLE_COLUMNS
                "bootstrap_measurements": self.bootstrap.table() if self.bootstrap is not None
                else np.zeros((0, len(TABLE_COLUMNS))),
                "bootstrap_pairs": self._outside() + self.restored["outside"],  # every pair outside the statistics
                "counts": {"bootstrap": self._bootstrap_count(), "redrawn": self._redrawn_count(),
                           "skipped": dict(self.rate.skipped),
                           "deskew_modes": dict(self.modes), "translator": dict(self.fallbacks)},
                "configuration": self.configuration(),
                # the closed segments (their rows one after another in segment_measurements) and their changes
                "segments": [{**seg.record(), "rows": len(seg.table)} for seg in self.segments],
                "changes": [dict(c) for c in self.changes],
                "segment_measurements": self._segment_table(),
                "watch": {"peak": [float(v) for v in self.detector.peak],
                          "peak_rejected": float(self.detector.peak_rejected), "alarms": self.alarms,
                          "undone": [dict(u) for u in self.undone]}}

    def _segment_table(self) -> np.ndarray:
        return np.concatenate([seg.table for seg in self.segments]) if self.segments else \
            np.zeros((0, len(TABLE_COLUMNS)))

    def configuration(self) -> dict:
        """What a saved state belongs to: its frames, BEV grid and translator (a state file of
        another configuration is foreign to this one)."""
        from .config import PARAMETERS

        return {k: self.params.get(k, PARAMETERS[k].default) for k in STATE_CONFIGURATION}

    def restore(self, state: dict) -> None:
        """Take back :meth:`state`, saved at any point: the measurements with the decisions taken on
        them (a state file without those: through the gating again); the radar's mounting from the
        restored estimate or the bootstrap's, else the bootstrap goes on from its saved pairs; the
        front end compensates the saved time offset."""
        rows = padded_table(state.get("measurements", []))
        if np.isfinite(rows[:, 5]).all():
            self.stats.load(self._measurements(rows), state.get("converged_since"))
        else:  # a file without the decisions: gated again, one by one
            for m in self._measurements(rows):
                self.stats.add(m)
        boot = state.get("bootstrap_estimate")
        est = self.stats.estimate if self.stats.used else np.asarray(
            boot if boot is not None else state.get("estimate", [np.nan] * 3), float)
        if np.all(np.isfinite(est)):
            self.boot_estimate = np.asarray(boot if boot is not None else est, float)
            self.frontend.estimate = tuple(float(v) for v in est)
            self.bootstrap = None
            self.frontend.keep_sources = False
        elif self.bootstrap is not None:  # saved during the bootstrap: it goes on from there
            self.bootstrap.load(self._measurements(state.get("bootstrap_measurements", [])))
        self.frontend.time_offset = float(state.get("time_offset_compensated", self.frontend.time_offset) or 0.0)
        counts = state.get("counts") or {}
        self.restored = {"outside": int(state.get("bootstrap_pairs", 0)), "bootstrap": int(counts.get("bootstrap", 0)),
                         "redrawn": int(counts.get("redrawn", 0))}
        for mode, n in (counts.get("skipped") or {}).items():
            if mode in self.rate.skipped:
                self.rate.skipped[mode] += int(n)
        for mode, n in (counts.get("deskew_modes") or {}).items():
            self.modes[mode] = self.modes.get(mode, 0) + int(n)
        for key, n in (counts.get("translator") or {}).items():
            if key in self.fallbacks:
                self.fallbacks[key] += int(n)
        rows, k = padded_table(state.get("segment_measurements", [])), 0
        for record in state.get("segments") or []:
            n = int(record.get("rows", 0))
            self.segments.append(Segment.from_record(record, rows[k: k + n]))
            k += n
        self.changes = [dict(c) for c in state.get("changes") or []][: len(self.segments)]
        watch = state.get("watch") or {}
        self.detector.peak = np.maximum(self.detector.peak, np.asarray(watch.get("peak", [0.0] * 3), float))
        self.detector.peak_rejected = max(self.detector.peak_rejected, float(watch.get("peak_rejected", 0.0)))
        self.undone = [dict(u) for u in watch.get("undone") or []]
        self.alarms = int(watch.get("alarms", len(state.get("changes") or [])))
        if self.stats.used and self.watch:  # the first pairs after the start test the restored estimate
            self.detector.arm()
            self.checking_restored = self.detector.config.start_pairs
            self.restored_pairs = self.stats.total

    @staticmethod
    def _measurements(rows) -> list[Measurement]:
        """Saved rows as measurements: accepted or rejected as decided (``accepted`` nan: not decided)."""
        return [Measurement(t, x, y, yaw, score, ok == 1, "rejected before the restart" if ok == 0 else "", *rest)
                for t, x, y, yaw, score, ok, *rest in padded_table(rows).tolist()]

    # ------------------------------------------------------------------ output

    def result(self, with_pairs: bool = True) -> dict:
        """The result JSON (a contract): T_lidar_radar as x, y, yaw with its statistics, the time
        offset with its std and the 4 x 4 covariance, and every pair (``with_pairs``; the state file
        keeps them in :meth:`state` instead)."""
        from .publication import FixedParts

        s = self.stats.summary()
        est = s["estimate"]
        fixed = FixedParts.from_params(self.params)
        return {
            "x": est[0], "y": est[1], "yaw": est[2],
            # the rig's fixed parts (calibration.fixed; not estimated): the whole T_lidar_radar is
            # Trans(x, y, z) Rz(yaw) Ry(pitch) Rx(roll)
            "z": fixed.z, "roll": fixed.roll, "pitch": fixed.pitch,
            "fixed_std": list(fixed.std) if fixed.known else None,
            "std": dict(zip(("x", "y", "yaw"), s["std"])),
            "covariance": s["covariance"],
            "time_offset": s["time_offset"], "time_offset_std": s["time_offset_std"],
            "covariance_with_time_offset": s["covariance_with_time_offset"],
            "time_offset_estimated": s["time_offset_estimated"], "time_offset_in_window": s["time_offset_in_window"],
            "time_offset_observable": s["time_offset_observable"],
            "pairs_used": s["pairs_used"],
            "pairs_total": s["pairs_total"] + self._outside() + self.restored["outside"]
            + sum(len(seg.table) for seg in self.segments),
            "converged": s["converged"],
            "advice": self.advice(s),
            "translator_fallbacks": self.fallbacks["fallbacks"],
            "translator_guarded": self.fallbacks["guarded"],
            "parent_frame": str(self.params.get("lidar_frame", "lidar")),
            "child_frame": str(self.params.get("radar_frame", "radar")),
            "mean": dict(zip(("x", "y", "yaw"), s["mean"])),
            "standard_error": dict(zip(("x", "y", "yaw"), s["standard_error"])),
            "range_bias_sensitivity": s["range_bias_sensitivity"],
            "method": self.method, "deskew_modes": dict(self.modes),
            "bootstrap_pairs": self._bootstrap_count(),
            "pairs_redrawn": self._redrawn_count(),
            # left out on purpose by the nodes' pair rate (pairing.*_period), by mode: not lost, not in pairs_total
            "pairs_skipped": dict(self.rate.skipped),
            # the segments, oldest first: the top level is the last one's estimate; the changes between them
            "segment": len(self.segments), "segments": self.segment_records(s), "changes": self.change_records(),
            "change_watch": self.watch_record(),
            "changes_undone": [dict(u) for u in self.undone],
            **({"pairs": self.pairs()} if with_pairs else {}),
        }

    def pairs(self) -> list[dict]:
        """Every pair as a dict (:meth:`~.statistics.Measurement.to_dict`) in stamp order, with the
        index of the segment its statistics took it into (``segment``; absent: outside any)."""
        out = [m.to_dict() for m in self.skipped]
        for i, seg in enumerate(self.segments):
            for m in self._measurements(seg.table):
                out.append({**m.to_dict(), "segment": i, **({"reason": "rejected"} if not m.accepted else {})})
        out += [{**m.to_dict(), "segment": len(self.segments)} for m in self.stats.measurements]
        return sorted(out, key=lambda d: d["stamp"])


def calibrate_recording(path, params: dict, translator: str | None = None, model: str | None = None,
                        method: str | None = None, topics: dict | None = None, progress: bool = False) -> Calibrator:
    """A :class:`Calibrator` fed a whole recording (a bag, a MulRan or RADIATE folder): ``translator``,
    ``model`` and ``method`` default to the ``calibration.*`` parameters."""
    from .datasets.sources import recording_samples
    from .translate import make_translator

    name = translator or params["calibration.translator"]
    cal = Calibrator(params, make_translator(name, BevGrid.from_params(params),
                                             model or params["calibration.model"] or None),
                     method or params["calibration.method"])
    samples = recording_samples(path, params, topics)
    if progress:
        from tqdm import tqdm

        samples = tqdm(samples, desc="calibrate", unit="msg")
    for sensor, sample in samples:
        cal.add(sensor, sample)
        _tell_misfit(cal)
    cal.flush()
    _tell_misfit(cal)
    return cal


def _tell_misfit(cal: Calibrator) -> None:
    line = cal.misfit_once()
    if line:
        import sys

        print(line, file=sys.stderr)


# --------------------------------------------------------------------------- worker processes

_WORKER: Registrar | None = None


def init_registration_worker(params: dict) -> None:
    """Initializer of a registration worker process (see :class:`Registrar`)."""
    global _WORKER
    import signal

    from .nodes.common import single_threaded_opencv

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C stops the node, which stops this process
    single_threaded_opencv()
    if params.get("calibration.translator") in ("cyclegan", "cnn"):  # a model: torch
        import torch

        torch.set_num_threads(1)
    # glibc's own mmap threshold: with every large array its own mmap (fixed_mmap_threshold) a pair
    # cost twice the CPU (page faults on every new image)
    _WORKER = Registrar(params)


def warm_registration_worker() -> float:
    """In a worker made by :func:`init_registration_worker`, before the first pair: its translator
    made (a model loaded) and one registration of a synthetic pair, so that the first real pair
    pays no start-up (imports, caches; seconds on a 2-core machine). Returns the s it took."""
    import time

    t = time.perf_counter()
    p = _WORKER.params
    grid = BevGrid.from_params(p)
    rng = np.random.default_rng(0)
    lidar = np.zeros(grid.shape, np.float32)
    lidar[rng.integers(0, grid.rows, 300), rng.integers(0, grid.cols, 300)] = 1.0
    _WORKER(np.roll(lidar, 2, axis=0), lidar, None)
    return time.perf_counter() - t


def register_in_worker(radar_bev, lidar_bev, start):
    """:func:`register_pair` in a worker process made by :func:`init_registration_worker`."""
    return _WORKER(radar_bev, lidar_bev, start)
