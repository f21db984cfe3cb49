"""Time-matched radar/LiDAR pairs under ``t_max``, with message_filters ApproximateTime-like semantics.

Scans first wait in a reorder buffer until the newest stamp seen is ``reorder_window`` s past
them (a LiDAR stamped at the start of its turn arrives a turn later than a radar stamped at the
end of its sweep; executors deliver out of order), then go, in stamp order, into one queue per
sensor. A pair is emitted when its two scans are each
other's nearest partner and no scan still to come can be nearer: the oldest scan overall is paired
with the oldest scan of the other sensor once its own next scan has arrived (or is found to be
nearer to that partner, which drops it). Each scan is used at most once. Scans whose nearest
partner is more than ``t_max`` away are dropped, and everything dropped is counted:

- ``unmatched_radar`` / ``unmatched_lidar``: no partner within ``t_max`` (or a nearer rival);
- ``duplicates``: a stamp already queued or already decided;
- ``late``: a stamp older than scans already released from the reorder buffer (out of order by
  more than ``reorder_window``);
- ``overflow``: the oldest scans pushed out of a full queue (``queue_size``);
- ``resets``: three stamps in a row ``jump_back`` s or more before the newest one of their
  sensor (a bag loop, a restarted recording; a single such stamp is ``late``): both queues are
  cleared, what they held is counted as ``discarded``, and matching starts again.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass, field
import heapq

SENSORS = ("radar", "lidar")


@dataclass
class Pair:
    """A radar scan and a LiDAR scan (any payloads) with their header stamps (s)."""

    radar: object
    lidar: object
    radar_stamp: float
    lidar_stamp: float

    @property
    def dt(self) -> float:
        """LiDAR stamp minus radar stamp, s."""
        return self.lidar_stamp - self.radar_stamp


@dataclass(order=True)
class _Entry:
    stamp: float
    seq: int
    item: object = field(compare=False)


class ApproximateTimePairer:
    """Feed scans with :meth:`add` as they arrive; it returns the pairs that became final."""

    #: a loop is recognised after this many consecutive stamps ``jump_back`` s or more back
    JUMP_COUNT = 3

    def __init__(self, t_max: float = 0.05, queue_size: int = 8, jump_back: float = 1.0,
                 reorder_window: float = 0.2):
        if not t_max >= 0:
            raise ValueError(f"pairing.t_max: {t_max!r} is not >= 0 s")
        if not reorder_window >= 0:
            raise ValueError(f"pairing.reorder_window: {reorder_window!r} is not >= 0 s")
        self.t_max, self.queue_size, self.jump_back = float(t_max), int(queue_size), float(jump_back)
        self.reorder_window = float(reorder_window)
        self.counts = dict.fromkeys(("pairs", "unmatched_radar", "unmatched_lidar", "duplicates", "late",
                                     "overflow", "resets", "discarded"), 0)
        self._seq = 0
        self.reset()

    @classmethod
    def from_params(cls, params: dict) -> "ApproximateTimePairer":
        """From the ``pairing.*`` parameters."""
        return cls(float(params.get("pairing.t_max", 0.05)), int(params.get("pairing.queue_size", 8)),
                   reorder_window=float(params.get("pairing.reorder_window", 0.2)))

    def reset(self) -> None:
        """Clear both queues and what was decided (counts are kept)."""
        self.queues: dict[str, list[_Entry]] = {s: [] for s in SENSORS}
        self._pending: list[tuple[float, int, str, object]] = []  # the reorder buffer (a heap)
        self._watermark = -float("inf")  # everything stamped before it has left the reorder buffer
        self._floor = {s: -float("inf") for s in SENSORS}  # stamp of the newest decided scan
        self._newest = {s: -float("inf") for s in SENSORS}
        self._backward = dict.fromkeys(SENSORS, 0)

    def add(self, sensor: str, stamp: float, item) -> list[Pair]:
        """Queue a scan of ``sensor`` (radar | lidar) stamped ``stamp`` s; returns the new pairs."""
        if sensor not in SENSORS:
            raise ValueError(f"sensor must be one of {SENSORS}, got {sensor!r}")
        stamp = float(stamp)
        if stamp <= self._newest[sensor] - self.jump_back:
            self._backward[sensor] += 1
            if self._backward[sensor] < self.JUMP_COUNT:  # one straggler is late, not a loop
                self.counts["late"] += 1
                return []
            self.counts["resets"] += 1
            self.counts["discarded"] += sum(len(q) for q in self.queues.values()) + len(self._pending)
            self.reset()
        else:
            self._backward[sensor] = 0
        queue = self.queues[sensor]
        if stamp == self._floor[sensor] or any(e.stamp == stamp for e in queue) or any(
                p[0] == stamp and p[2] == sensor for p in self._pending):
            self.counts["duplicates"] += 1
            return []
        if stamp < self._floor[sensor] or stamp < self._watermark:
            self.counts["late"] += 1
            return []
        self._seq += 1
        heapq.heappush(self._pending, (stamp, self._seq, sensor, item))
        self._newest[sensor] = max(self._newest[sensor], stamp)
        pairs = self._release(max(self._newest.values()) - self.reorder_window)
        return pairs + self._match()

    def _release(self, upto: float) -> list[Pair]:
        """Move buffered scans stamped at or before ``upto`` into their queues, in stamp order,
        matching after each one (a long reorder window releases many at once: matching as they
        go keeps the queues from overflowing); returns the pairs made."""
        self._watermark = max(self._watermark, upto)
        pairs = []
        while self._pending and self._pending[0][0] <= upto:
            stamp, seq, sensor, item = heapq.heappop(self._pending)
            queue = self.queues[sensor]
            bisect.insort(queue, _Entry(stamp, seq, item))
            pairs += self._match()
            while len(queue) > self.queue_size:
                self._drop(sensor, "overflow")
        return pairs

    def flush(self) -> list[Pair]:
        """At the end of a stream: take the pairs that waiting could still have changed, drop the rest."""
        pairs = self._release(float("inf"))
        pairs += self._match(final=True)
        for s in SENSORS:
            while self.queues[s]:
                self._drop(s, f"unmatched_{s}")
        return pairs

    def _drop(self, sensor: str, reason: str) -> None:
        entry = self.queues[sensor].pop(0)
        self._floor[sensor] = max(self._floor[sensor], entry.stamp)
        self.counts[reason] += 1

    def _match(self, final: bool = False) -> list[Pair]:
        pairs = []
        radar, lidar = self.queues["radar"], self.queues["lidar"]
        while radar and lidar:
            a_sensor = "radar" if radar[0].stamp <= lidar[0].stamp else "lidar"
            b_sensor = "lidar" if a_sensor == "radar" else "radar"
            A, B = self.queues[a_sensor], self.queues[b_sensor]
            a, b = A[0], B[0]  # a: the oldest scan; b: its nearest partner (every other B is later)
            gap = b.stamp - a.stamp
            if gap > self.t_max + 1e-9:  # inclusive, to the nanosecond
                self._drop(a_sensor, f"unmatched_{a_sensor}")
                continue
            if len(A) > 1 and abs(A[1].stamp - b.stamp) < gap:
                self._drop(a_sensor, f"unmatched_{a_sensor}")  # b prefers a's successor
                continue
            if len(A) == 1 and not final:
                break  # a later scan of a's sensor could still be nearer to b: wait for it
            A.pop(0)
            B.pop(0)
            self._floor[a_sensor] = max(self._floor[a_sensor], a.stamp)
            self._floor[b_sensor] = max(self._floor[b_sensor], b.stamp)
            r, li = (a, b) if a_sensor == "radar" else (b, a)
            pairs.append(Pair(r.item, li.item, r.stamp, li.stamp))
            self.counts["pairs"] += 1
        return pairs
