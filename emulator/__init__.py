"""sdins emulator: the IMU and launch-pad truth that stands in for the real IMU on the pad.

Frames and units are defined once in :mod:`protocol`. Nothing here imports :mod:`filter_service`.
"""
