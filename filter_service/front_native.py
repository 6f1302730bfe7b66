"""The contract's own front end: the IMU frames of ``sdins.dbc`` (what the emulator sends) in, samples out.

A :class:`~.front_end.FrontEnd` like a feed profile's: it :meth:`~NativeFront.takes` the IMU's frames
(by ID), :meth:`~NativeFront.read` s each through the contract's E2E check (the service's
:class:`~sdins.protocol.receive.ReceiveClassifier`, which also checks the contract's other frames), and
pairs what passed into samples. ``IMU_Status`` (index, period, restart), ``IMU_DeltaVelocity`` /
``IMU_DeltaAngle`` (one sample's pulse counts, by tag) and the running sums ``IMU_VelocityAccum`` /
``IMU_AngleAccum`` are paired into :class:`~.samples.Sample` s by :class:`~.pairing.SamplePairer`:
lost data imputed, then recovered from the sums. An ``IMU_Status`` that passed E2E but cannot be used
is refused here, by kind (and told to ``refused``: the service counts it).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Mapping

import can

from sdins.protocol.codec import Codec
from sdins.protocol.receive import FrameClass, ReceiveClassifier

from .front_end import Read
from .pairing import SamplePairer
from .samples import Sample

#: What :meth:`NativeFront.read` gives :meth:`NativeFront.samples`: an E2E-valid IMU frame's name and values.
FrameValues = tuple[str, Mapping[str, float]]

#: The contract's messages this front end reads (the rest are the service's: control, truth, end).
IMU_MESSAGES = frozenset({"IMU_Status", "IMU_DeltaVelocity", "IMU_DeltaAngle", "IMU_VelocityAccum", "IMU_AngleAccum"})


class NativeFront:
    """The front end of the contract's IMU frames.

    Parameters
    ----------
    q_dv, q_dth : float, m/s and rad
        The wire's quanta of a velocity and an angle count (the DBC's scales).
    dt_s : float, s
        The epoch: a stream's period must divide it.
    max_index_jump_s : float, s
        An ``IMU_Status`` whose index jumps further ahead is refused (a corrupted frame past the CRC).
    rx : ReceiveClassifier, optional
        The contract's E2E check, shared with the service (:meth:`read`; None: :meth:`frame` alone).
    ids : set of int
        The IMU frames' IDs (:meth:`takes`).
    refused : callable, optional
        Told of each ``IMU_Status`` refused by :meth:`samples` (the service counts it in the epoch).
    """

    def __init__(
        self,
        q_dv: float,
        q_dth: float,
        dt_s: float,
        max_index_jump_s: float,
        rx: ReceiveClassifier | None = None,
        ids: frozenset[int] = frozenset(),
        refused: Callable[[], None] | None = None,
    ) -> None:
        self.q_dv, self.q_dth = q_dv, q_dth
        self.rx, self.ids, self.refused = rx, ids, refused
        self.dt_s = dt_s
        self.max_index_jump_s = max_index_jump_s
        self.status_problems: Counter[str] = Counter()  # refused IMU_Status by kind (index_jump, period_*)
        self.last_status_problem: dict[str, str] = {}  # the last one's text, by kind
        self.reset()

    @classmethod
    def from_codec(
        cls,
        codec: Codec,
        quantum_mps: float | None,
        dt_s: float,
        max_index_jump_s: float,
        rx: ReceiveClassifier | None = None,
        refused: Callable[[], None] | None = None,
    ) -> NativeFront:
        """The front end of the contract's frames as ``codec`` lays them out (``rx``, ``refused``: as
        the class's).

        Raises
        ------
        ValueError
            When ``quantum_mps`` (the filter's: R and the imputed-loss noise) is given and is not the
            wire's count of velocity.
        """
        q_dv = codec["IMU_DeltaVelocity"].spec.signal("DV_X").scale
        q_dth = codec["IMU_DeltaAngle"].spec.signal("DTH_X").scale
        if quantum_mps is not None and not math.isclose(quantum_mps, q_dv, rel_tol=1e-12):
            raise ValueError(
                f"quantum_mps = {quantum_mps:g} m/s in the filter config, but the wire (sdins.dbc) "
                f"carries counts of {q_dv:g} m/s: set quantum_mps = {q_dv:g}"
            )
        ids = frozenset(codec[n].frame_id for n in IMU_MESSAGES)
        return cls(q_dv, q_dth, dt_s, max_index_jump_s, rx, ids, refused)

    def reset(self) -> None:
        """A new stream: sample 0 is the next one received."""
        self.pairer = SamplePairer(q_dv=self.q_dv, q_dth=self.q_dth)
        self.running = False  # the stream's period is taken (the service started its strapdown on it)

    # -- the FrontEnd ---------------------------------------------------------------------------------
    def takes(self, item: object) -> bool:
        """True for a frame on one of the IMU frames' IDs (E2E judges it in :meth:`read`)."""
        return isinstance(item, can.Message) and item.arbitration_id in self.ids

    def read(self, item: object) -> Read[FrameValues]:
        """One IMU frame through the contract's E2E check: its values if it passed (a repeat is not
        used, nor refused), else refused.

        Raises
        ------
        ValueError
            Without the ``rx`` to check it, or for an item that is no CAN frame.
        """
        if self.rx is None or not isinstance(item, can.Message):
            raise ValueError(f"NativeFront.read: a CAN frame and the contract's rx, got a {type(item).__name__}")
        r = self.rx.classify(item)
        if not r.frame_class.accepted or r.values is None or r.message is None:
            return Read([], 1, 0 if r.frame_class is FrameClass.REPEATED else 1, item.timestamp)
        return Read([(r.message, r.values)], 1, 0, item.timestamp)

    def samples(self, readings: list[FrameValues]) -> list[Sample]:
        """The samples the frames completed (:meth:`frame`); a refused ``IMU_Status`` told to
        ``refused``, the E2E sequence begun again where the IMU restarted."""
        if len(readings) == 1:  # (an item is one frame: the usual case, on every frame's path)
            name, v = readings[0]
            samples, status = self.frame(name, v)
            if status is not None:
                self._said(status)
            return samples
        out: list[Sample] = []
        for name, v in readings:
            samples, status = self.frame(name, v)
            if status is not None:
                self._said(status)
            out += samples
        return out

    def _said(self, status: str) -> None:
        """What :meth:`frame` said of an ``IMU_Status``: a restart, or why it cannot be used."""
        if status == "restarted":  # the IMU restarted behind the last sample: its E2E sequence too
            if self.rx is not None:
                self.rx.reset_sequence()
        elif self.refused is not None:  # passed E2E but cannot be used
            self.refused()

    def flush_readings(self) -> list[Sample]:
        """The end of the stream: the samples still waiting for frames (imputed)."""
        return self.flush()

    def flush_losses(self) -> list[Sample]:
        """Nothing more: the pairer found its losses in :meth:`flush_readings`."""
        return []

    @property
    def period_s(self) -> float | None:
        """The stream's sample period, s (None until an ``IMU_Status`` said it)."""
        return self.pairer.period_s

    def frame(self, name: str, v: Mapping[str, float]) -> tuple[list[Sample], str | None]:
        """One E2E-valid IMU frame's values: the samples it completed, and what became of it when it was
        an ``IMU_Status``: the kind of problem when it cannot be used (then refused, counted here, and no
        sample), ``"restarted"`` when the IMU restarted behind the last sample (the E2E sequence begins
        again)."""
        if name == "IMU_Status":
            if (problem := self._status_problem(v)) is not None:
                kind, text = problem
                self.status_problems[kind] += 1
                self.last_status_problem[kind] = text
                return [], kind
            latest = self.pairer.latest
            behind = bool(v["Restarted"]) and latest is not None and v["SampleIndex"] < latest
            samples = self.pairer.status(int(v["SampleIndex"]), float(v["SamplePeriod"]), bool(v["Restarted"]))
            return samples, "restarted" if behind else None
        if name == "IMU_DeltaVelocity":
            return self.pairer.velocity(int(v["SampleTag"]), (v["DV_X"], v["DV_Y"], v["DV_Z"])), None
        if name == "IMU_DeltaAngle":
            return self.pairer.angle(int(v["SampleTag"]), (v["DTH_X"], v["DTH_Y"], v["DTH_Z"])), None
        if name == "IMU_VelocityAccum":
            raw = [round(v[a] / self.q_dv) for a in ("ACC_DV_X", "ACC_DV_Y", "ACC_DV_Z")]
            return self.pairer.accumulated(int(v["SampleTag"]), "dv", raw), None
        if name == "IMU_AngleAccum":
            raw = [round(v[a] / self.q_dth) for a in ("ACC_DTH_X", "ACC_DTH_Y", "ACC_DTH_Z")]
            return self.pairer.accumulated(int(v["SampleTag"]), "dtheta", raw), None
        return [], None

    def flush(self) -> list[Sample]:
        """The end of the stream: the samples still waiting for frames (imputed)."""
        return self.pairer.flush()

    def _status_problem(self, v: Mapping[str, float]) -> tuple[str, str] | None:
        """Why an E2E-valid ``IMU_Status`` cannot be used (a kind and a sentence), or None.

        Before the stream starts its period must divide the epoch; once it runs the period must stay
        the same (the strapdown and the epoch are built on it: a new rate needs a RESET). Its index
        may not jump ahead by more than ``max_index_jump_s``.
        """
        period = float(v["SamplePeriod"])
        index = int(v["SampleIndex"])
        latest = self.pairer.latest
        if latest is not None and period > 0 and index - latest > self.max_index_jump_s / period:
            return "index_jump", (
                f"IMU_Status SampleIndex {index} jumps {index - latest} samples ahead of {latest} "
                f"(more than max_index_jump_s = {self.max_index_jump_s} s)"
            )
        established = self.pairer.period_s if self.running else None
        if established is not None:
            if abs(period - established) > 1e-9 * established:
                return "period_changed", (
                    f"IMU_Status SamplePeriod {period} s differs from the stream's {established} s (RESET to change)"
                )
            return None
        if not (period > 0):
            return "period_not_positive", f"IMU_Status SamplePeriod {period} s is not > 0"
        n = self.dt_s / period
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            return "period_not_dividing", (
                f"IMU_Status SamplePeriod {period} s: the epoch ({self.dt_s} s) is not whole samples of it"
            )
        return None
