"""Controllers as the daemon sees them: what it streams each tick, per ``--controller``."""
