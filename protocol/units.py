"""Unit constants and the paper's physical constants (section 3.1), SI and radians.

Multiply by ``X_TO_Y`` to convert a value in X into Y:

>>> round(1800 * ARCSEC_TO_RAD / DEG_TO_RAD, 12)
0.5
>>> round(0.1 * MERU_TO_RAD_S, 15)
7.2921e-09
"""

import math

DEG_TO_RAD = math.pi / 180.0
RAD_TO_DEG = 180.0 / math.pi
ARCSEC_PER_DEG = 3600.0
ARCSEC_TO_RAD = DEG_TO_RAD / ARCSEC_PER_DEG
RAD_TO_ARCSEC = 1.0 / ARCSEC_TO_RAD

#: Earth rotation rate used by the paper, rad/s.
EARTH_RATE_RAD_S = 7.2918e-5
#: 1 meru = one milli earth rate unit (docs/model.md: 7.2921e-8 rad/s).
MERU_TO_RAD_S = 1e-3 * 7.2921e-5
RAD_S_TO_MERU = 1.0 / MERU_TO_RAD_S
#: Gravity used by the paper, m/s^2.
GRAVITY_MPS2 = 9.806

TWO_PI = 2.0 * math.pi
SECONDS_PER_HOUR = 3600.0
SQRT_SECONDS_PER_HOUR = 60.0  # for random walks given per sqrt(hour)
#: Standard gravity (the 'g' of a sensor's data sheet and of its CAN signals), m/s^2.
STANDARD_GRAVITY_MPS2 = 9.80665
#: 1 micro-g in m/s^2 (with the paper's g).
MICRO_G_TO_MPS2 = 1e-6 * GRAVITY_MPS2

#: The Wiener drift's noise density as a fraction of sigma_d^2 per second (paper eq. 39-41:
#: E{w_d w_d} = sigma_d^2 / 100 delta): the same in the emulator's truth and the filter's model.
WIENER_DRIFT_FRACTION = 0.01
