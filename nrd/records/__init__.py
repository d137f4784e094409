"""Flight records: the flight log (``flightlog``), replay into rerun (``replay``) and
headless reports (``report``)."""
