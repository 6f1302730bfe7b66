"""What arrival times alone cannot tell, learnt from the stream: the frame a sample starts with, and how
far an IMU's readings move from one sample to the next (``group = "arrival"`` feeds, whose frames carry
no counter).

- :class:`LeaderLearner`: the message whose frames follow a long gap, once it is clear;
- :class:`MeanStep`: each message's (or instrument's) mean change between samples, so that in a
  burst (frames queued by a stall, read at once) a frame again is told from a duplicate by its data.
"""

from __future__ import annotations

from collections import Counter, deque

LEADER_SAMPLES = 20  # long gaps before a message's frames before it is the one samples start with
LEADER_MARGIN = 3.0  # ... and this many times as many as before any other message's
LEADER_WINDOW = 400  # ... over the newest this many frames (a burst after a start or a stall has no long gap)
FASTEST_PACE = 64.0  # a stream at most this many times the profile's rate (an emulator's --speed): a long gap
NEXT_STEPS = 8.0  # in a burst: a frame again within this many of its message's mean step is the next sample's


class LeaderLearner:
    """Which frame a sample starts with (an IMU sends a sample's frames in one order, together).

    It is the message whose frames follow a long gap (longer than the mean frame spacing, the period
    over the frames per sample, and than that at :data:`FASTEST_PACE`: at any pace the gap before a
    sample's first frame is about the period, the others' about a frame's time on the bus)
    :data:`LEADER_SAMPLES` times and :data:`LEADER_MARGIN` times as often as any other message's, over
    the newest :data:`LEADER_WINDOW` frames. A burst (frames queued while the service started or
    stalled, read at once) has no long gap: it says nothing, where a median of its gaps picks a message
    at random.

    Parameters
    ----------
    period_s : float, s
        The profile's sample period.
    n_messages : int
        The messages a sample is made of.

    >>> learner = LeaderLearner(0.01, 2)
    >>> for k in range(40):
    ...     learner.frame("ACCS", 0.01 * k)
    ...     learner.frame("ARI", 0.01 * k + 0.0002)
    >>> learner.leader
    'ACCS'
    """

    def __init__(self, period_s: float, n_messages: int) -> None:
        if not period_s > 0.0 or n_messages < 1:
            raise ValueError(f"expected a period > 0 s and at least one message, got {period_s!r}, {n_messages!r}")
        self.period_s = period_s
        self.n_messages = n_messages
        self.leader: str | None = None  # once learnt (then never changed)
        self._gaps: deque[tuple[str, float]] = deque(maxlen=LEADER_WINDOW)  # (message, gap before it)
        self._last_s: float | None = None

    def frame(self, name: str, t: float) -> None:
        """A frame of message ``name`` received at ``t`` (s)."""
        last, self._last_s = self._last_s, t
        if self.leader is not None or last is None:
            return
        gaps = self._gaps
        gaps.append((name, t - last))
        if len(gaps) < LEADER_SAMPLES * self.n_messages:
            return
        floor = self.period_s / (FASTEST_PACE * self.n_messages)
        mean = max(sum(g for _, g in gaps) / len(gaps), floor)
        long = Counter(n for n, g in gaps if g > mean)
        ranked = [*long.most_common(2), ("", 0), ("", 0)]
        (top, n_top), (_, n_next) = ranked[0], ranked[1]
        if n_top >= LEADER_SAMPLES and n_top >= LEADER_MARGIN * n_next:
            self.leader = top
            gaps.clear()


class MeanStep:
    """Each key's mean change between consecutive samples (a running mean over up to ten times
    ``min_samples`` of them), and whether a change is within :data:`NEXT_STEPS` of it.

    Parameters
    ----------
    min_samples : int
        Changes seen before the mean is trusted.

    >>> steps = MeanStep(2)
    >>> for d in (1.0, 3.0):
    ...     steps.add("gyro", d)
    >>> steps.mean("gyro"), steps.near("gyro", 16.0), steps.near("gyro", 17.0)
    (2.0, True, False)
    """

    def __init__(self, min_samples: int) -> None:
        if min_samples < 1:
            raise ValueError(f"min_samples must be >= 1, got {min_samples!r}")
        self.min_samples = min_samples
        self._mean: dict[str, float] = {}
        self._n: Counter[str] = Counter()

    def add(self, key: str, change: float) -> None:
        """One change between consecutive samples (|differences| summed, physical units)."""
        n = self._n[key] = min(self._n[key] + 1, 10 * self.min_samples)
        prev = self._mean.get(key, 0.0)
        self._mean[key] = prev + (change - prev) / n

    def mean(self, key: str) -> float:
        """The mean change (0 before any)."""
        return self._mean.get(key, 0.0)

    def near(self, key: str, change: float) -> bool:
        """True when the mean is trusted and ``change`` is within :data:`NEXT_STEPS` of it."""
        return self._n[key] >= self.min_samples and change <= NEXT_STEPS * self._mean.get(key, 0.0)
