"""Generate :mod:`sdins.protocol.contract` from ``sdins.dbc``: the contract's numbers (value tables as
enums, message IDs, counter and tag moduli, field limits, quanta) written once, in the DBC, and read by
both processes from the generated module (static, so type checkers and readers see them).

``python -m sdins.protocol.generate`` rewrites ``protocol/contract.py``; a test fails when the
committed file is not what the DBC generates.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from .dbc import Contract, load_contract

HEADER = '''"""The contract's numbers, generated from ``sdins.dbc`` by ``python -m sdins.protocol.generate``: do
not edit (edit the DBC and generate again; ``tests/test_codec.py`` checks that this file is current).
"""

from enum import IntEnum
'''

# name -> (message, signal, what): 2**length of the signal, the modulus a sender wraps at
MODULI = {
    "SAMPLE_TAG_MODULO": ("IMU_DeltaVelocity", "SampleTag", "SampleIndex mod this pairs a sample's frames"),
    "SAMPLE_INDEX_MODULO": ("IMU_Status", "SampleIndex", "the IMU's sample counter wraps here"),
    "ACCUM_MODULO": ("IMU_VelocityAccum", "ACC_DV_X", "the running count sums wrap here (counts)"),
    "EPOCH_TAG_MODULO": ("ERECT_Estimate", "EpochTag", "epoch mod this pairs an epoch's frames"),
    "EPOCH_MODULO": ("ERECT_Status", "Epoch", "the epoch on the wire wraps here"),
    "RX_COUNTER_MODULO": ("ERECT_Counters", "WrongCrc", "the receive-path counters wrap here"),
    "TRUTH_SAMPLE_MODULO": ("EMU_Truth", "TruthSample", "SampleIndex mod this pairs the truth with a sample"),
    "FRESHNESS_MODULO": ("ERECT_ControlSecured", "Freshness", "a freshness value's low bits on the wire wrap here"),
}
# name -> (message, signal, what): the raw maximum, where a sender saturates
LIMITS = {
    "REJECTED_MAX": ("ERECT_Status", "Rejected", "the rejected-frame count saturates here"),
}
# name -> (message, signal, unit): the scale of one count
QUANTA = {
    "DV_QUANTUM_MPS": ("IMU_DeltaVelocity", "DV_X", "m/s"),
    "DTH_QUANTUM_RAD": ("IMU_DeltaAngle", "DTH_X", "rad"),
}


def _const(name: str) -> str:
    return re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", name).upper()


def generate(contract: Contract) -> str:
    """The text of the generated module."""
    by_name = contract.by_name
    out = [HEADER]
    seen: dict[str, str] = {}
    for m in contract.messages:
        for s in m.signals:
            if not s.choices:
                continue
            if s.name in seen:
                raise ValueError(f"value table {s.name} in {seen[s.name]} and {m.name}: one enum per signal name")
            seen[s.name] = m.name
            doc = f'    """{m.name}.{s.name}, from the DBC\'s value table."""'
            out.append(f"\n\nclass {s.name}(IntEnum):\n{doc}\n\n")
            out += [f"    {label} = {value}\n" for value, label in sorted(s.choices.items())]
    out.append("\n\n# message IDs (11-bit)\n")
    out += [f"{_const(m.name)}_ID = 0x{m.frame_id:03X}\n" for m in contract.messages]
    counter = next(s for m in contract.messages if m.e2e for s in m.signals if s.name == "Counter")
    if counter.maximum is None:
        raise ValueError("the E2E Counter signal needs a maximum in the DBC (the alive counter's last value)")
    out.append(f"\n#: E2E profile 1 alive counter: 0..{int(counter.maximum)}, then 0 (Counter's range in the DBC)\n")
    out.append(f"COUNTER_MODULO = {int(counter.maximum) + 1}\n")
    for name, (msg, sig, what) in MODULI.items():
        out.append(f"#: {what} ({msg}.{sig}, {by_name[msg].signal(sig).length} bits)\n")
        out.append(f"{name} = {1 << by_name[msg].signal(sig).length}\n")
    for name, (msg, sig, what) in LIMITS.items():
        out.append(f"#: {what} ({msg}.{sig})\n{name} = {by_name[msg].signal(sig).raw_max}\n")
    for name, (msg, sig, unit) in QUANTA.items():
        s = by_name[msg].signal(sig)
        if s.unit != unit:
            raise ValueError(f"{msg}.{sig}: expected the unit {unit}, got {s.unit!r}")
        out.append(f"#: one count of {msg}.{sig}, {unit}\n{name} = {s.scale!r}\n")
    return "".join(out)


def module_path() -> Path:
    """The generated module's file in the source tree (through the editable install's link, if any)."""
    return Path(__file__).resolve().with_name("contract.py")


def main(argv: list[str] | None = None) -> int:
    text = generate(load_contract())
    path = module_path()
    path.write_text(text, encoding="utf-8")
    sys.stderr.write(f"wrote {path}\n")  # (this module's own command: python -m sdins.protocol.generate)
    return 0


if __name__ == "__main__":
    sys.exit(main())
