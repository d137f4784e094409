"""nrd as a long-running service: ``nrd serve``'s settings (``settings``), control socket protocol (``protocol``)
and RC-switch start (``rc_start``); its installation as a systemd unit (``install``, ``install_cli``)."""
