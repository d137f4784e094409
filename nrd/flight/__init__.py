"""Flight logic, pure and clock-driven: the mission state machine (``mission``), the
independent safety guard (``guard``) and preflight checks (``preflight``)."""
