"""Deployment: the onboard companion node, the signed carrier-child link over MAVLink 2, the PX4-like SITL bridge.

Kept light: importing :mod:`skydock.deploy` loads nothing; each module imports what it needs. It does
select MAVLink 2 for pymavlink (``MAVLINK20``, read when pymavlink loads its dialect): the link's
ODOMETRY messages and message signing exist only in MAVLink 2; :mod:`skydock.deploy.px4` then loads
the ``common`` dialect, the one PX4 speaks.
"""

import os

os.environ.setdefault("MAVLINK20", "1")
