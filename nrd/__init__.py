"""nrd: Newton-Raphson flow tracking control for PX4 quadrotors.

The controller library (``nrd.control``, ``nrd.trajectories``, ``nrd.core.frames``,
``nrd.core.thrust_models``) is pure: numbers in, numbers out, no I/O and no clocks.
"""

__version__ = "0.1.0"
