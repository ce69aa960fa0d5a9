"""Values of a stamped stream at any stamp between two of its samples (pure numpy, no rclpy).

Cameras that are not hardware-synchronized capture each view of a set at its own time, a few ms
apart. Ground truth (mocap) comes at its own rate too, so a view, or a pose stamped with its set's
time, is compared with the ground truth *at that time*: linear interpolation between the two samples
that bracket it. ``SampleTrack`` keeps the newest samples of one stream in stamp order and answers
``at(stamp)``; it never guesses across a gap wider than ``max_gap`` (a dropped mocap stretch), and
only extrapolates when asked to (``hold``: the last frame of a recording, which has no later sample).
"""

from __future__ import annotations

from bisect import bisect_left, insort
from dataclasses import dataclass

import numpy as np

from mvpose_ros.errors import MvposeError

__all__ = ["Bracket", "SampleTrack", "interpolate"]


def interpolate(stamp_ns: int, t0: int, v0: np.ndarray, t1: int, v1: np.ndarray) -> np.ndarray:
    """The value at ``stamp_ns`` on the line through (t0, v0) and (t1, v1); t0 == t1 gives v0.

    Values of different shapes cannot be blended: the nearer sample is returned. NaN entries stay NaN.
    """
    v0, v1 = np.asarray(v0, dtype=np.float64), np.asarray(v1, dtype=np.float64)
    if t1 == t0:
        return v0.copy()
    w = (stamp_ns - t0) / (t1 - t0)
    if v0.shape != v1.shape:
        return (v0 if w <= 0.5 else v1).copy()
    return v0 + w * (v1 - v0)


@dataclass(frozen=True)
class Bracket:
    """The stamps of the samples around a stamp: t0 at or before it, t1 at or after it (equal for a hit)."""

    t0: int
    t1: int


class SampleTrack:
    """The newest ``max_samples`` samples of one stream, kept in stamp order (ns), each with its value.

    ``max_gap`` (s): two samples further apart than this are not interpolated between (the stamp lies in
    a gap of the stream). Samples may arrive out of order; a stamp seen twice keeps the newer value; one
    more than ``jump_back`` s older than the newest means the source restarted (a bag played again): the
    track starts over from it. Raises MvposeError for a bad setting.
    """

    def __init__(self, max_samples: int = 256, max_gap: float = 1.0, jump_back: float = 1.0) -> None:
        if max_samples < 2:
            raise MvposeError(f"a sample track needs room for >= 2 samples, got {max_samples}")
        if not max_gap > 0:
            raise MvposeError(f"a sample track's max_gap must be > 0 s, got {max_gap}")
        self.max_samples, self.max_gap_ns = int(max_samples), round(max_gap * 1e9)
        self.jump_back_ns = round(jump_back * 1e9)
        self.stamps: list[int] = []
        self.values: dict[int, object] = {}

    def __len__(self) -> int:
        return len(self.stamps)

    @property
    def newest(self) -> int | None:
        return self.stamps[-1] if self.stamps else None

    @property
    def oldest(self) -> int | None:
        return self.stamps[0] if self.stamps else None

    def add(self, stamp_ns: int, value: object) -> list[int]:
        """Keep ``value`` at ``stamp_ns``; returns the stamps of the samples let go.

        Those are the oldest beyond ``max_samples``, or all after a restart.
        """
        stamp_ns = int(stamp_ns)
        gone = []
        if self.stamps and self.stamps[-1] - stamp_ns > self.jump_back_ns:  # a restarted source
            gone, self.stamps = self.stamps, []
            self.values.clear()
        if stamp_ns not in self.values:
            insort(self.stamps, stamp_ns)
        self.values[stamp_ns] = value
        if len(self.stamps) > self.max_samples:
            gone += self.forget_before(self.stamps[-self.max_samples])
        return gone

    def clear(self) -> None:
        self.stamps.clear()
        self.values.clear()

    def bracket(self, stamp_ns: int) -> Bracket | None:
        """The samples at or around ``stamp_ns``, or None when it is outside the track or inside a gap."""
        k = bisect_left(self.stamps, stamp_ns)
        if k < len(self.stamps) and self.stamps[k] == stamp_ns:
            return Bracket(stamp_ns, stamp_ns)
        if k == 0 or k == len(self.stamps):
            return None
        t0, t1 = self.stamps[k - 1], self.stamps[k]
        return Bracket(t0, t1) if t1 - t0 <= self.max_gap_ns else None

    def covers(self, stamp_ns: int) -> bool:
        """Whether a sample at or after ``stamp_ns`` has come (an in-order stream answers it for good)."""
        return bool(self.stamps) and self.stamps[-1] >= stamp_ns

    def at(self, stamp_ns: int, hold: float = 0.0) -> np.ndarray | None:
        """The value at ``stamp_ns``: the sample itself, the blend of the two around it, or None.

        ``hold`` (s): a stamp before the oldest or after the newest sample by at most this much is
        extrapolated from the two samples at that end (held at the end one when there is only one, or
        they are a gap apart).
        """
        b = self.bracket(stamp_ns)
        if b is not None:
            return interpolate(stamp_ns, b.t0, self.values[b.t0], b.t1, self.values[b.t1])
        if not self.stamps or self.stamps[0] <= stamp_ns <= self.stamps[-1]:
            return None  # empty, or inside a gap
        pair = self.stamps[-2:] if stamp_ns > self.stamps[-1] else self.stamps[:2][::-1]
        inner, end = pair[0], pair[-1]  # the end sample and its neighbour (itself when alone)
        if abs(stamp_ns - end) > round(hold * 1e9):
            return None
        if inner != end and abs(end - inner) <= self.max_gap_ns:
            return interpolate(stamp_ns, inner, self.values[inner], end, self.values[end])
        return np.array(self.values[end], dtype=np.float64)

    def edge_interval(self, stamp_ns: int) -> float:
        """The interval (s) between the two samples at the end of the track nearer ``stamp_ns`` (0 with < 2)."""
        if len(self.stamps) < 2:
            return 0.0
        pair = self.stamps[-2:] if stamp_ns >= self.stamps[-1] else self.stamps[:2]
        return (pair[1] - pair[0]) * 1e-9

    def forget_before(self, stamp_ns: int) -> list[int]:
        """Drop the samples older than ``stamp_ns``; returns their stamps."""
        gone = self.stamps[:bisect_left(self.stamps, stamp_ns)]
        for s in gone:
            del self.values[s]
        del self.stamps[:len(gone)]
        return gone
