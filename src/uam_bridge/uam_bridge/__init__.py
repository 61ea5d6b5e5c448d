"""MAVLink bridge (pymavlink) to PX4 or ArduPilot: thrust vector to attitude + thrust setpoints."""
