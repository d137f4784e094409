"""nrd identify: fit the vehicle's model from its own telemetry."""
