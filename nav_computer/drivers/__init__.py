"""Wire drivers of the navigation computer, one module per wire (PX4's sensor drivers):
decode with the shared codec, check counters / CRCs / checksums through it, count every rejected
frame by reason, and time-tag each measurement with its measurement time (GPS seconds).

- ``can_imu``: CAN frames -> ``ImuSample`` (``archytas.contracts.imu_can.ImuCanDecoder``)
- ``ubx``: the rover's UBX byte stream -> RXM-RAWX / NAV-PVT / NAV-SAT / NAV-CLOCK / AID-HUI
  (RXM-SFRBX subframes are accepted and ignored: ephemerides come from the base's 1019)
- ``rtcm``: the base's RTCM 3 byte stream -> 1005 / 1019 / 1004

The GNSS wires are treated as byte streams (as a UART would carry them): the driver reassembles
frames from whatever chunks arrive (``framing.StreamFramer``), so one Zenoh sample per frame live
and one file per run in replay yield exactly the same frames, broken ones included.
"""
