"""The navigation computer's MAVLink rooms: ``endpoints`` (udpout / udpin / tcpin, peers, where the
list comes from), ``inbound`` (everything a ground station sends: guarded handlers,
authorisation), ``gcs`` (what a ground-station library asks for on connecting: identity, home,
autopilot version, message requests and intervals, the empty mission, MSL heights),
``telemetry`` (one encoder per message), ``types`` (``NavStatus``, ``GpsRaw``), ``fastpack``.
``nav_computer.mavlink_out.MavlinkOut`` schedules the telemetry and ties them together."""
