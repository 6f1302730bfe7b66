"""A made-up IMU nobody shipped ("ACME-1"): its DBC and the feed profile a user writes for it, step
by step as docs/feeds.md says (tests/test_feeds.py, tests/test_feeds_mc.py)."""

USER_DBC = """VERSION ""

NS_ :

BS_:

BU_: ACME HOST

BO_ 1552 ACME_Gyro: 8 ACME
 SG_ Seq : 56|8@1+ (1,0) [0|255] "" HOST
 SG_ Wx : 0|16@1- (0.0005,0) [-16.384|16.3835] "deg/s" HOST
 SG_ Wy : 16|16@1- (0.0005,0) [-16.384|16.3835] "deg/s" HOST
 SG_ Wz : 32|16@1- (0.0005,0) [-16.384|16.3835] "deg/s" HOST

BO_ 1553 ACME_Accel: 8 ACME
 SG_ Seq : 56|8@1+ (1,0) [0|255] "" HOST
 SG_ Ax : 0|16@1- (0.0005,0) [-16.384|16.3835] "m/s^2" HOST
 SG_ Ay : 16|16@1- (0.0005,0) [-16.384|16.3835] "m/s^2" HOST
 SG_ Az : 32|16@1- (0.0005,0) [-16.384|16.3835] "m/s^2" HOST
"""
USER_PROFILE = """# a made-up IMU nobody shipped: the steps of docs/feeds.md, one by one
description = "ACME-1: rates and accelerations, 16 bits, a shared sequence number, 50 Hz"
dbc = "acme.dbc"
ids = "standard"
period_s = 0.02
time = "arrival"
arrival_jitter_s = 0.05   # an adapter and a host: frames up to 50 ms late are not lost
group = "counter"
axes = "x down, y right, z forward"
mount = [-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0]

[counter]
signal = "Seq"
modulo = 256

[gyro]
quantity = "rate"
signals = ["ACME_Gyro.Wx", "ACME_Gyro.Wy", "ACME_Gyro.Wz"]
unit = "deg/s"

[accel]
quantity = "rate"
signals = ["ACME_Accel.Ax", "ACME_Accel.Ay", "ACME_Accel.Az"]
unit = "m/s^2"

[grade]
sigma_drift_meru = 1000.0
"""
