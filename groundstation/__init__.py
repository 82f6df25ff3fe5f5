"""vamex-gcs: the ground station (MAVLink GCS for the flight software, like QGC/MAVProxy).

Modules, one job each: connection (link, heartbeat, discovery, tlog), command_client (COMMAND_LONG),
mission_client (mission protocol), param_client (parameter protocol, QGC parameter files),
monitor (live view), flight (fly a mission with progress and summary), plots (PNG from a tlog),
results (MAV_RESULT / MAV_MISSION_RESULT in words), modes (PX4 custom modes), cli (the vamex-gcs
command). The scripted PX4-like stand-in the unit tests use lives in tests/gcs_mock_vehicle.py.
"""
