"""Rigid-body transfer world: vehicle models, PX4-like flight control, reference integrator.

This package's ``__init__`` stays light (numpy only; no MuJoCo import): the vehicle
parameters (:mod:`.vehicles`), the mixer (:mod:`.mixer`), the cascaded controller
(:mod:`.flight_control`) and the numpy reference integrator (:mod:`.rigid_body`) are
pure numpy and importable without MuJoCo.
"""
