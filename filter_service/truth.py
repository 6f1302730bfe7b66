"""The emulator's truth side channel as the service keeps it: the last truth samples by
``TruthSample`` (SampleIndex mod :data:`~sdins.protocol.contract.TRUTH_SAMPLE_MODULO`), only to score
the estimate in the outputs; estimation never reads it.

>>> t = TruthStore()
>>> t.add("EMU_Truth", {"TruthSample": 9, "TRUE_BETA": 1.0, "TRUE_GAMMA": 2.0})
>>> t.add("EMU_TruthAzimuth", {"TruthSample": 9, "TRUE_ALPHA": 3.0})
>>> t.add("EMU_TruthDrift", {"TruthSample": 9, "TRUE_DX": 0.1, "TRUE_DY": 0.2, "TRUE_DZ": 0.3})
>>> truth, lag = t.at(11)
>>> truth["beta"], lag
(1.0, 2)
"""

from __future__ import annotations

from collections import deque
from typing import Any

from sdins.protocol.contract import TRUTH_SAMPLE_MODULO

# truth samples kept: 25.6 s of pad time at the emulator's 10 Hz truth, for a truth that comes ahead of
# its samples (a serial line's side channel: UDP is there at once, the datagrams queue in the pty behind
# a loaded reader, up to its 64 KiB: 7 s of a 250 Hz STIM300). Below the modulo at every shipped rate:
# 256 truths 200 samples apart (2000 Hz) span 51200 of TRUTH_SAMPLE_MODULO's 65536, so no key aliases.
KEEP = 256
MAX_LAG = 16  # samples the truth may be older than the epoch's last sample


class TruthStore:
    """Truth angles (arcsec) and drift (meru) by truth sample, as ``EMU_Truth*`` carry them."""

    def __init__(self) -> None:
        self._by_sample: dict[int, dict[str, float]] = {}
        self._order: deque[int] = deque()

    def add(self, name: str, v: dict[str, Any]) -> None:
        """One decoded ``EMU_Truth``, ``EMU_TruthAzimuth`` or ``EMU_TruthDrift``."""
        key = int(v["TruthSample"])
        entry = self._by_sample.setdefault(key, {})
        if key not in self._order or not self._order:
            self._order.append(key)
            while len(self._order) > KEEP:
                self._by_sample.pop(self._order.popleft(), None)
        if name == "EMU_Truth":
            entry["beta"], entry["gamma"] = v["TRUE_BETA"], v["TRUE_GAMMA"]
        elif name == "EMU_TruthAzimuth":
            entry["alpha"] = v["TRUE_ALPHA"]
        else:
            entry["dx"], entry["dy"], entry["dz"] = v["TRUE_DX"], v["TRUE_DY"], v["TRUE_DZ"]

    def at(self, index: int) -> tuple[dict[str, float] | None, int]:
        """The complete truth at sample ``index``, or the latest before it within :data:`MAX_LAG`
        samples, and how many samples older it is."""
        for lag in range(MAX_LAG):
            t = self._by_sample.get((index - lag) % TRUTH_SAMPLE_MODULO)
            if t is not None and len(t) == 6:
                return t, lag
        return None, 0
