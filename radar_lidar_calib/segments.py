"""Segments: stretches of one mounting, and the changes between them.

A detected change (:mod:`.change`), an operator's "I re-mounted the radar" or a restored estimate the
first pairs disagree with closes the current segment at the change point and starts a new one. A
closed :class:`Segment` keeps its estimate, covariance, time offset, pairs and time span; the result,
the state file and /diagnostics carry every one. :func:`change_record` says what changed between two
segments and by how much (x, y m; yaw rad; the time offset s).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .statistics import TABLE_COLUMNS, wrap

#: why a segment started: a detected change on an axis, a drift (the drift test), the share of pairs
#: gated out (a change too large for the search: back to the full bootstrap), the operator, a restored
#: estimate the new pairs disagreed with
CAUSES = ("detected", "drift", "rejected", "operator", "restored")
#: standard errors (of the difference of two segments' estimates) that make an axis "changed"
CHANGED_SE = 3.0
#: the share of the time offset's variance that the translation explains from which the two are one
#: unknown (straight at one speed: an along-track step and a latency step move every pair alike)
SAME_UNKNOWN = 0.9


def same_unknown(cov4) -> np.ndarray | None:
    """m/s: the translation (x, y) that moves with the time offset where the motion so far cannot tell
    them apart, ``C[xy, tau] / C[tau, tau]`` of the (x, y, yaw, time offset) covariance ``cov4``; None
    where they are told apart (the translation explains under :data:`SAME_UNKNOWN` of the offset's
    variance) or the covariance is unknown."""
    C = np.asarray(cov4, float).reshape(4, 4)
    if not np.all(np.isfinite(C)) or not C[3, 3] > 0:
        return None
    cross, block = C[:2, 3], C[:2, :2]
    try:
        explained = float(cross @ np.linalg.solve(block, cross)) / float(C[3, 3])
    except np.linalg.LinAlgError:
        return None
    return cross / C[3, 3] if explained >= SAME_UNKNOWN else None


_SUMMARY_KEYS = ("estimate", "covariance", "standard_error", "std", "time_offset", "time_offset_std",
                 "covariance_with_time_offset", "pairs_used", "pairs_total", "converged", "time_offset_observable")


@dataclass
class Segment:
    """A closed segment: its first and last pairs' stamps (s), the statistics' summary of its pairs
    (:meth:`~.statistics.RunningStatistics.summary`, the keys of :data:`_SUMMARY_KEYS`), their rows
    (:data:`~.statistics.TABLE_COLUMNS`) and what ended it."""

    start: float
    end: float
    summary: dict
    table: np.ndarray
    ended_by: str = ""

    @classmethod
    def of(cls, stats, start: float, end: float, ended_by: str) -> "Segment":
        """The segment of a :class:`~.statistics.RunningStatistics` (its summary and rows)."""
        s = stats.summary()
        return cls(float(start), float(end), {k: _plain(s[k]) for k in _SUMMARY_KEYS}, stats.table(), ended_by)

    def record(self) -> dict:
        """For the result JSON and the state file: the span, x, y, yaw, covariance, time offset, pairs,
        converged (plain floats; m, rad, s)."""
        return segment_record(self.summary, self.start, self.end, self.ended_by)

    @classmethod
    def from_record(cls, record: dict, table: np.ndarray) -> "Segment":
        """A :meth:`record` read back with its rows (a state file)."""
        est = [record.get(k, np.nan) for k in ("x", "y", "yaw")]
        summary = {"estimate": [np.nan if v is None else float(v) for v in est],
                   **{k: record.get(k) for k in _SUMMARY_KEYS if k != "estimate"}}
        return cls(_float(record.get("start")), _float(record.get("end")), summary,
                   np.asarray(table, float).reshape(-1, len(TABLE_COLUMNS)), str(record.get("ended_by", "")))


def segment_record(summary: dict, start, end, ended_by: str = "") -> dict:
    """A segment's values (module docstring) from a statistics ``summary``."""
    est = summary["estimate"]
    return {"start": _plain(start), "end": _plain(end), "x": _plain(est[0]), "y": _plain(est[1]),
            "yaw": _plain(est[2]), **{k: _plain(summary.get(k)) for k in _SUMMARY_KEYS if k != "estimate"},
            "ended_by": ended_by}


def change_record(stamp: float, start: float, cause: str, axis: str, step, before: dict, after: dict | None,
                  rate=None) -> dict:
    """A change for the result JSON: when it was detected (``stamp``, s), the estimated change point
    (``start``), its cause (:data:`CAUSES`) and the axis that alarmed; ``step`` (x, y m, yaw rad) the
    detector's size of it (a drift's ``rate``, m/s and rad/s, goes in as ``rate_per_minute``); and,
    once the new segment has an estimate (``after``, a summary), the difference of the two segments'
    estimates with its standard error and what changed (the axes whose difference exceeds
    :data:`CHANGED_SE` standard errors: ``x``, ``y``, ``yaw``, ``time_offset``). Where the motion
    cannot tell the translation from the time offset (:func:`same_unknown`) and the alarm was on x
    or y, ``what`` says ``x or time_offset`` and ``same_unknown`` gives the change both ways: the
    translation (m) with the offset held, or the offset step (s) with the translation held."""
    out = {"stamp": float(stamp), "start": float(start), "cause": cause, "axis": axis,
           "step": dict(zip(("x", "y", "yaw"), (_finite(v) for v in step))), "what": [], "difference": None}
    if rate is not None and len(rate):  # a drift: per minute (m, m, rad)
        out["rate_per_minute"] = dict(zip(("x", "y", "yaw"), (_finite(60.0 * float(v)) for v in rate)))
    if after is None or not np.all(np.isfinite(after["estimate"])) or not np.all(np.isfinite(before["estimate"])):
        return out
    d = np.array(after["estimate"], float) - np.array(before["estimate"], float)
    d[2] = float(wrap(d[2]))
    d = np.r_[d, float(after["time_offset"]) - float(before["time_offset"])]
    var = np.r_[np.square(np.asarray(after["standard_error"], float)), float(after["time_offset_std"]) ** 2] + \
        np.r_[np.square(np.asarray(before["standard_error"], float)), float(before["time_offset_std"]) ** 2]
    se = np.sqrt(np.where(np.isfinite(var), var, np.nan))
    names = ("x", "y", "yaw", "time_offset")
    out["difference"] = {k: float(v) for k, v in zip(names, d)}
    out["difference_std"] = {k: _plain(v) for k, v in zip(names, se)}
    out["what"] = [k for k, v, s in zip(names, d, se) if np.isfinite(s) and abs(v) > CHANGED_SE * s]
    g = same_unknown(np.asarray(after["covariance_with_time_offset"], float)
                     + np.asarray(before["covariance_with_time_offset"], float))
    if g is not None and axis in ("x", "y"):
        # the data do not change along (g, 1) ds: the translation's difference, moved into the offset
        s_ = -float(d[:2] @ g) / float(g @ g)
        axes = [a for a, v in zip(("x", "y"), g) if abs(v) >= 0.3 * float(np.hypot(*g))]
        out["what"] = [k for k in out["what"] if k not in (*axes, "time_offset")] + [f"{' and '.join(axes)} or time_offset"]
        out["same_unknown"] = {"axes": axes, "translation_per_time_offset": g.tolist(),
                               "translation": d[:2].tolist(), "time_offset": float(d[3] + s_)}
    return out


def describe(change: dict) -> str:
    """One line of a change record for the advice and the logs."""
    when = f"at {change['start']:.2f} s (detected at {change['stamp']:.2f} s)"
    if change["cause"] == "operator":
        head = f"a new segment was started by the operator {when}"
    elif change["cause"] == "restored":
        head = f"the pairs after the restart disagree with the restored estimate ({change['axis']}) {when}"
    elif change["cause"] == "rejected":
        head = f"most pairs fell outside the search around the estimate {when}: the mounting moved far; bootstrapping again"
    elif change["cause"] == "drift":
        rate = change.get("rate_per_minute") or {}
        r = rate.get(change["axis"])
        per = "" if r is None else (f" by {np.degrees(r):+.3f} deg a minute" if change["axis"] == "yaw"
                                    else f" by {100 * r:+.2f} cm a minute")
        head = f"the radar's mounting drifts ({change['axis']}{per}) {when}"
    else:
        head = f"the radar's mounting or time offset changed ({change['axis']}) {when}"
    d = change.get("difference")
    if d:
        parts = [f"x {100 * d['x']:+.1f} cm", f"y {100 * d['y']:+.1f} cm", f"yaw {np.degrees(d['yaw']):+.2f} deg",
                 f"time offset {1e3 * d['time_offset']:+.1f} ms"]
        head += f"; the new segment differs by {', '.join(parts)}"
        beyond = [w for w in change["what"] if " or " not in w]
        if beyond:
            head += f" ({', '.join(beyond)} beyond {CHANGED_SE:g} standard errors)"
    same = change.get("same_unknown")
    if same:
        moved = ", ".join(f"{a} {100 * v:+.1f} cm" for a, v in zip(("x", "y"), same["translation"]) if a in same["axes"])
        head += (f"; driving straight at one speed, a step of {' and '.join(same['axes'])} and one of the time offset "
                 f"are the same unknown: this is {moved} or a time offset {1e3 * same['time_offset']:+.1f} ms "
                 "(turn or vary the speed to tell them apart)")
    return head


def _float(v) -> float:
    return float("nan") if v is None else float(v)


def _finite(v):
    """A float, None where not finite (JSON and YAML have no nan)."""
    return None if v is None or not np.isfinite(float(v)) else float(v)


def _plain(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    return v
