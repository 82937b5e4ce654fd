"""GNSS bridge: the GNSS wires on the transports receivers and correction services use, so
standard consumers (u-center, gpsd, RTKLIB's str2str, ArduPilot SITL, an NTRIP client) can read a
live bench.  ``python -m emulators.gnss_bridge`` (started by the launcher when
``scenario.gnss_bridge.enabled``; ``archytas up`` enables it).

| transport | default | what |
| --- | --- | --- |
| UBX over TCP | 127.0.0.1:5101 | the rover's UBX; UBX commands answered (``commands.py``) |
| UBX on a pty | ``RUN/ttyGNSS0`` (symlink) | the same as a serial port (raw 8N1, baud set) |
| RTCM 3 over TCP | 127.0.0.1:5102 | the reference station's RTCM 3 stream |
| NTRIP caster | 127.0.0.1:2101, mountpoint ``ARCHYTAS`` | v1 and v2, sourcetable (``ntrip.py``) |

Each Zenoh sample is one frame; every consumer gets whole frames in order from the next one after
it connects (``server.py``).  The bound addresses are written to ``RUN/gnss_bridge.json`` and the
node's report.
"""
