"""sdins: SDINS initial axes erection on a swaying pad: an IMU emulator, the erection Kalman filter
service, and the CAN contract between them.

One import name, the repository's folders under it: :mod:`sdins.protocol` (the contract: frames and
units, the DBC, codecs, transports), :mod:`sdins.emulator` (the pad's truth and the IMU),
:mod:`sdins.filter_service` (the filter and the service), :mod:`sdins.tools` (the ``sdins`` command).
The model: ``docs/model.md``.
"""

__version__ = "0.1.0"
