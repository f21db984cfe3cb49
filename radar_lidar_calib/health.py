"""What /diagnostics says: one rule for every node's level, and the inputs it judges stale.

The rule (docs/nodes.md):

- **OK**: converged (the calibration node; the others: working), inputs fresh, no recent bad input;
- **WARN**: calibrating, a stale input, bad input in the last :data:`~.errors.RECENT_BAD_INPUT` s;
- **ERROR**: a detected change of the mounting not yet converged again, or no ego-motion at all.

Only the topics a node takes now count as stale (:class:`Inputs`), each against the period it now
expects: a topic it stopped taking (the raw radar BEVs once the mounting is known) never does, and
one a rig does not have (no IMU, no odometry: RADIATE) is not stale before its first message.
"""
from __future__ import annotations

import time

OK, WARN, ERROR = 0, 1, 2
#: s: an input taken now is stale once its last message is older than this, or than
#: :data:`STALE_PERIODS` of the period expected of it where that is longer
STALE_AFTER = 2.0
STALE_PERIODS = 3.0


class Inputs:
    """The topics a node takes now (with the period it expects of each, s), and when each last
    delivered a good message (``time.monotonic()``)."""

    def __init__(self):
        self.expected: dict[str, float] = {}
        self.arrived: dict[str, float] = {}
        self.received: dict[str, int] = {}

    def take(self, topic: str, period: float = 0.0) -> None:
        """``topic`` is taken now, a message expected every ``period`` s (0: no rate of its own)."""
        self.expected[topic] = float(period)

    def drop(self, topic: str) -> None:
        """``topic`` is not taken any more: it cannot be stale."""
        self.expected.pop(topic, None)

    def count(self, topic: str) -> None:
        """A message came on ``topic`` (good or bad)."""
        self.received[topic] = self.received.get(topic, 0) + 1

    def arrive(self, topic: str, now: float | None = None) -> None:
        """A good message came on ``topic``."""
        self.arrived[topic] = time.monotonic() if now is None else now

    def limit(self, topic: str) -> float:
        return max(STALE_AFTER, STALE_PERIODS * self.expected.get(topic, 0.0))

    def stale(self, now: float | None = None) -> list[str]:
        """The topics taken now whose last message is older than their :meth:`limit` (never one that
        has not delivered yet)."""
        now = time.monotonic() if now is None else now
        return [t for t in self.expected if t in self.arrived and now - self.arrived[t] > self.limit(t)]

    def values(self, now: float | None = None) -> dict:
        """``age_s TOPIC`` and ``received TOPIC`` of every topic seen."""
        now = time.monotonic() if now is None else now
        return {**{f"age_s {t}": round(now - a, 2) for t, a in self.arrived.items()},
                **{f"received {t}": n for t, n in self.received.items()}}


def level(converged: bool | None = None, stale=(), bad: str = "", change_pending: bool = False,
          no_ego_motion: str = "") -> tuple[int, list[str]]:
    """The level of the rule (module docstring) and its reasons, each a phrase. ``converged``: None
    for a node that does not calibrate; ``stale``: its stale topics; ``bad``: the recent bad input's
    line; ``no_ego_motion``: why there is none ('' when there is)."""
    reasons = []
    if change_pending:
        reasons.append("the mounting changed: the last accepted calibration is still published until the new one "
                       "converges")
    if no_ego_motion:
        reasons.append(no_ego_motion)
    if stale:
        reasons.append(f"no message for over {STALE_AFTER:g} s on {', '.join(stale)}")
    if bad:
        reasons.append(bad)
    if change_pending or no_ego_motion:
        return ERROR, reasons
    return (WARN if stale or bad or converged is False else OK), reasons


def ego_motion_missing(modes: dict, least: int = 5) -> str:
    """'' while the pairs' deskew ``modes`` (mode -> pairs) show some ego-motion, or too few pairs came
    to tell; else why the calibration has none."""
    n = sum(modes.values())
    if n >= least and {k for k, v in modes.items() if v} == {"none"}:
        return (f"no ego-motion: none of {n} pairs had a trajectory (no IMU, odometry or trajectory_node "
                "poses), so nothing is deskewed and the time offset cannot be estimated")
    return ""


def calibration_values(cal, bev_front, decode, publication) -> dict:
    """The calibration node's statistics and counters for /diagnostics (besides its queue's and
    inputs'): the estimate, mean, std, standard errors, time offset, advice, translator guard, pairs,
    deskew modes, pairing, trajectory and decoding counters, and the published calibration's state."""
    import math

    from .pair_rate import cost as pair_rate_cost

    s = cal.stats.summary()
    est, std, mean = s["estimate"], s["std"], s["mean"]
    deg = lambda v: math.degrees(v) if math.isfinite(v) else float("nan")  # noqa: E731
    values = {
        "x": est[0], "y": est[1], "yaw_deg": deg(est[2]), "mean_x": mean[0], "mean_y": mean[1],
        "mean_yaw_deg": deg(mean[2]), "std_x": std[0], "std_y": std[1], "std_yaw_deg": deg(std[2]),
        "time_offset_ms": 1e3 * s["time_offset"], "time_offset_std_ms": 1e3 * s["time_offset_std"],
        "time_offset_compensated_ms": 1e3 * float(cal.frontend.time_offset),
        "time_offset_observable": s["time_offset_observable"], "time_offset_in_window": s["time_offset_in_window"],
        "advice": cal.advice(s), "translator_fallbacks": cal.fallbacks["fallbacks"],
        "translator_guarded": cal.fallbacks["guarded"],
        "standard_error_x": s["standard_error"][0], "standard_error_y": s["standard_error"][1],
        "standard_error_yaw_deg": deg(s["standard_error"][2]),
        "range_bias_sensitivity_x": s["range_bias_sensitivity"][0],
        "range_bias_sensitivity_y": s["range_bias_sensitivity"][1],
        "pairs_used": s["pairs_used"], "pairs_rejected": s["pairs_rejected"], "pairs_bootstrap": len(cal.skipped),
        "converged": s["converged"], "deskew_modes": dict(cal.modes), "calibration_state": publication.state,
        "publish": publication.policy,
        # the pair rate (pairing.*_period): pairs left out on purpose are skipped, never lost
        "pair_mode": cal.rate.mode, "pair_period_s": cal.rate.period,
        "pair_budget": pair_rate_cost(cal.rate.config, cal.stats.config.min_pairs),
        "pairs_skipped_calibrating": cal.rate.skipped["calibrating"], "pairs_skipped_watching": cal.rate.skipped["watching"],
        # the watch for a change, and the segments so far (the current one is the last)
        "segment": len(cal.segments), "change_level": cal.detector.level() if cal.watch else 0.0,
        "change_watch": ("off" if not cal.watch else "testing" if cal.detector.testing else
                         f"waiting for {cal.detector.config.start_pairs} accepted pairs"
                         if cal.detector.accepted < cal.detector.config.start_pairs else
                         "waiting: the estimate is not known well enough to test a pair against"),
    }
    for i, seg in enumerate(cal.segment_records(s)[:-1]):
        values[f"segment {i}"] = (f"{seg['start']:.2f}-{seg['end']:.2f} s: x {seg['x']:.4f} m, y {seg['y']:.4f} m, "
                                  f"yaw {deg(seg['yaw']):.3f} deg, {seg['pairs_used']} pairs, "
                                  f"{'converged' if seg['converged'] else 'not converged'}")
    if cal.changes:
        from .segments import describe

        values["last_change"] = describe(cal.change_records()[-1])
    for k, v in getattr((bev_front or cal.frontend).pairer, "counts", {}).items():
        values[f"pairing_{k}"] = v
    if bev_front is None:  # the node's own trajectory fusion
        traj = cal.frontend.trajectory
        values.update({f"trajectory_dropped_{k}": v for k, v in traj.dropped.items()}, trajectory_resets=traj.resets)
    else:
        values["pose_buffer_resets"] = bev_front.poses.resets
    values.update({f"non-finite points dropped {k}": v for k, v in decode.dropped_points.items()})
    return values
