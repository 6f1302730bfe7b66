"""The contract's numbers, generated from ``sdins.dbc`` by ``python -m sdins.protocol.generate``: do
not edit (edit the DBC and generate again; ``tests/test_codec.py`` checks that this file is current).
"""

from enum import IntEnum


class Command(IntEnum):
    """ERECT_Control.Command, from the DBC's value table."""

    NONE = 0
    START = 1
    RESET = 2
    STOP = 3


class State(IntEnum):
    """ERECT_Status.State, from the DBC's value table."""

    WAITING = 0
    ALIGNING = 1
    CONVERGED = 2
    FAULT = 3


class Reason(IntEnum):
    """EMU_EndOfStream.Reason, from the DBC's value table."""

    COMPLETE = 0
    STOPPED = 1


# message IDs (11-bit)
ERECT_CONTROL_ID = 0x080
ERECT_CONTROL_SECURED_ID = 0x081
IMU_DELTA_VELOCITY_ID = 0x100
IMU_DELTA_ANGLE_ID = 0x101
IMU_STATUS_ID = 0x102
IMU_VELOCITY_ACCUM_ID = 0x103
IMU_ANGLE_ACCUM_ID = 0x104
ERECT_ESTIMATE_ID = 0x200
ERECT_SIGMA_ID = 0x201
ERECT_AZIMUTH_ID = 0x202
ERECT_STATUS_ID = 0x203
ERECT_COUNTERS_ID = 0x204
ERECT_AZIMUTH_STATE_ID = 0x205
ERECT_AUTHENTICATOR_ID = 0x206
EMU_TRUTH_ID = 0x300
EMU_TRUTH_AZIMUTH_ID = 0x301
EMU_TRUTH_DRIFT_ID = 0x302
EMU_END_OF_STREAM_ID = 0x303

#: E2E profile 1 alive counter: 0..14, then 0 (Counter's range in the DBC)
COUNTER_MODULO = 15
#: SampleIndex mod this pairs a sample's frames (IMU_DeltaVelocity.SampleTag, 4 bits)
SAMPLE_TAG_MODULO = 16
#: the IMU's sample counter wraps here (IMU_Status.SampleIndex, 28 bits)
SAMPLE_INDEX_MODULO = 268435456
#: the running count sums wrap here (counts) (IMU_VelocityAccum.ACC_DV_X, 16 bits)
ACCUM_MODULO = 65536
#: epoch mod this pairs an epoch's frames (ERECT_Estimate.EpochTag, 4 bits)
EPOCH_TAG_MODULO = 16
#: the epoch on the wire wraps here (ERECT_Status.Epoch, 24 bits)
EPOCH_MODULO = 16777216
#: the receive-path counters wrap here (ERECT_Counters.WrongCrc, 16 bits)
RX_COUNTER_MODULO = 65536
#: SampleIndex mod this pairs the truth with a sample (EMU_Truth.TruthSample, 16 bits)
TRUTH_SAMPLE_MODULO = 65536
#: a freshness value's low bits on the wire wrap here (ERECT_ControlSecured.Freshness, 16 bits)
FRESHNESS_MODULO = 65536
#: the rejected-frame count saturates here (ERECT_Status.Rejected)
REJECTED_MAX = 4095
#: one count of IMU_DeltaVelocity.DV_X, m/s
DV_QUANTUM_MPS = 0.02
#: one count of IMU_DeltaAngle.DTH_X, rad
DTH_QUANTUM_RAD = 1e-07
