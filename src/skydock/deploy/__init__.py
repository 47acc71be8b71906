"""Deployment: the onboard companion node, the signed carrier-child link over MAVLink 2, the PX4-like SITL bridge.

Kept light: importing :mod:`skydock.deploy` loads nothing; each module imports what it needs.
"""
