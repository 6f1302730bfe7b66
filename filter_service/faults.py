"""Why the service is in FAULT: each reason a member of :class:`Fault` (its value is what the JSON
lines and the README say), so that a misspelt one is an error where it is written, not a fault that
silently never raises the state.

>>> sorted({Fault.NIS, Fault.LINK_LOST})
[<Fault.LINK_LOST: 'link_lost'>, <Fault.NIS: 'nis'>]
>>> state_of({Fault.NIS}, converged=True).name, state_of(set(), converged=True).name
('FAULT', 'CONVERGED')
"""

from __future__ import annotations

import enum
from collections.abc import Collection

from sdins.protocol.contract import State


class Fault(enum.StrEnum):
    """A reason for FAULT (in an epoch's ``faults``, or an event's)."""

    NIS = "nis"  # innovations beyond the NIS bound for nis_epochs epochs in a row
    MISSING_EPOCH = "missing_epoch"  # no sample of the epoch arrived
    BAD_FRAMES = "bad_frames"  # more than max_bad_fraction of the epoch's frames rejected
    STALE_INPUT = "stale_input"  # no sample for stale_s (also before the first epoch), or most of an epoch lost
    IMU_STATUS = "imu_status"  # an E2E-valid IMU_Status that cannot be used (period, index jump)
    DIVERGED = "diverged"  # beta or gamma beyond MAX_TILT_RAD, where the erection model means nothing
    LINK_LOST = "link_lost"  # the link closed or vanished
    NO_FEED_FRAMES = "no_feed_frames"  # frames come, but none is the feed profile's (wrong profile or bus)
    COARSE_LEVEL = "coarse_level"  # a feed's coarse window cannot be levelled (body x not up: --mount)


def state_of(faults: Collection[Fault], *, converged: bool) -> State:
    """The state an epoch ends in: FAULT for any fault, else CONVERGED when its sigma says so."""
    if faults:
        return State.FAULT
    return State.CONVERGED if converged else State.ALIGNING
