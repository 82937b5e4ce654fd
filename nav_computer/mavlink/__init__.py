"""The navigation computer's MAVLink rooms: ``endpoints`` (UDP endpoints, peers, where the
configuration comes from), ``gcs`` (what a ground-station library asks for on connecting: home,
autopilot version, message requests and intervals, the empty mission).  ``nav_computer.mavlink_out``
schedules the telemetry and dispatches what arrives."""
