"""What the autopilot tells us: the vehicle-state cache (``state``)."""
