"""Sensor models, batched and seeded, independent of any simulator.

Each model owns its own ``numpy.random.Generator`` (one per component) and draws the
same amount of randomness for every row on every call, so two controllers run on the
same seeds see exactly the same noise (common random numbers).
"""

from skydock.sensors.marker import MarkerDetector, MarkerReading, marker_in_view
from skydock.sensors.rangefinder import RangeSensor
from skydock.sensors.rtk import RelativeStateBias, RTKReceiver

__all__ = [
    "MarkerDetector",
    "MarkerReading",
    "RTKReceiver",
    "RangeSensor",
    "RelativeStateBias",
    "marker_in_view",
]
