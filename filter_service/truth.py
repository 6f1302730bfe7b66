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
from collections.abc import Mapping

from sdins.protocol.contract import TRUTH_SAMPLE_MODULO

# How far back truth is kept, in samples: half the TruthSample modulo (131 s at 250 Hz, 16 s at 2000 Hz),
# so a key never aliases one kept. A serial line's truth comes beside it over UDP at once, while its
# datagrams may queue behind a loaded reader for the whole of a short fast run (a 40 s demo at 8x on a
# busy host: every truth had come before the 15th second's datagrams); on CAN it comes in the stream.
KEEP_SAMPLES = TRUTH_SAMPLE_MODULO // 2
MAX_LAG = 16  # samples the truth may be older than the epoch's last sample


class TruthStore:
    """Truth angles (arcsec) and drift (meru) by truth sample, as ``EMU_Truth*`` carry them."""

    def __init__(self) -> None:
        self._by_sample: dict[int, dict[str, float]] = {}
        self._order: deque[int] = deque()

    def add(self, name: str, v: Mapping[str, float]) -> None:
        """One decoded ``EMU_Truth``, ``EMU_TruthAzimuth`` or ``EMU_TruthDrift``."""
        key = int(v["TruthSample"])
        new = key not in self._by_sample
        entry = self._by_sample.setdefault(key, {})
        if new:
            self._order.append(key)
            while (key - self._order[0]) % TRUTH_SAMPLE_MODULO >= KEEP_SAMPLES:  # (a restart's jump back too)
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
