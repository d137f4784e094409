"""nrd's core: pure, I/O-free building blocks that nrd and sitl_mock share.

``clock`` (the injected time source), ``frames`` (the one module that owns frames
and signs), ``config`` (YAML -> typed dataclasses, validated), ``thrust_models``
(newtons <-> PX4 throttle).  Nothing here imports from the rest of nrd.
"""
