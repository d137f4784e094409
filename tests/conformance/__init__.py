"""Conformance tests: sitl_mock (and nrd) against recordings of real PX4 SITL.

``reference`` turns tests/data/px4_reference into checkable facts; ``companion``
is a scripted MAVLink companion that drives any autopilot object.
"""
