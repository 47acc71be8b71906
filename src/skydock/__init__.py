"""skydock: autonomous recovery of a micro UAV onto a flying carrier UAV."""

__version__ = "0.1.0"
