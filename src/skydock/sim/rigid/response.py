"""Closed-loop responses of the cascaded controller, calibrated once from the model.

Two maps the rigid-body world needs to realise the paper's per-episode randomisation with
the PX4-like cascade instead of a first-order velocity model:

* :func:`child_velocity_response`: the child's velocity step-response time constant (63 %
  rise time of a small step from hover, the measure of ``docs/flight_control.md``) against
  a time scale ``k`` of its velocity loop (P = k P_nominal, I = k² I_nominal), horizontal
  and vertical; :meth:`VelocityResponseTable.scales_for` inverts it, so each episode's
  sampled ``tau_s`` becomes a pair of gain scales.
* :func:`carrier_tilt_response`: the carrier's frequency response from a roll/pitch
  attitude-setpoint offset to its achieved roll/pitch (the attitude loop wobbling inside
  the full cascade, position hold included); the world divides the sampled oscillation by
  it, so the achieved tilt oscillates with the sampled amplitude and phase.

Both are measured with the batched reference integrator (:class:`RigidBodySim`, which
matches the MuJoCo free bodies to round-off) and the same controller code as the world,
and cached per (config, physics step).

Choices where the paper is silent: the velocity loop is time-scaled as a whole (P and I
together, same damping) rather than P alone, the motor and inner loops are left as they
are (the slowest ``tau`` needs P = 0.66 P_nominal, the fastest 1.5 P_nominal: both well
damped, see the tests), and the tilt oscillation is an attitude-setpoint offset (the
carrier's own attitude loop wobbling), not a disturbance torque.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from skydock.sim.rigid.config import FlightControlConfig, RigidConfig
from skydock.sim.rigid.flight_control import CascadedController
from skydock.sim.rigid.rigid_body import RigidBodySim, quat_to_rpy
from skydock.sim.rigid.vehicles import VehicleParams, carrier_params, child_params

__all__ = [
    "STEP_M_S",
    "TiltResponseTable",
    "VelocityResponseTable",
    "carrier_tilt_response",
    "child_velocity_response",
    "measure_tilt_response",
    "measure_velocity_response",
    "rise_time_63",
]

STEP_M_S = 0.2  # small velocity step: no acceleration or tilt limit is reached
SCALES = tuple(float(k) for k in np.geomspace(0.5, 2.0, 25))  # velocity-loop time scales of the table


def rise_time_63(t_s: np.ndarray, y: np.ndarray, final: float) -> float:
    """First time ``y`` crosses 63.2 % of ``final`` (linear interpolation between samples), s; NaN if never."""
    target = (1.0 - math.exp(-1.0)) * final
    above = np.flatnonzero(y >= target)
    if above.size == 0:
        return math.nan
    k = int(above[0])
    if k == 0:
        return float(t_s[0])
    y0, y1 = y[k - 1], y[k]
    return float(t_s[k - 1] + (target - y0) / (y1 - y0) * (t_s[k] - t_s[k - 1]))


def measure_velocity_response(
    params: VehicleParams,
    cfg: FlightControlConfig,
    k_xy: np.ndarray,
    k_z: np.ndarray,
    dt_s: float,
    duration_s: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """63 % rise times (s) of a ``STEP_M_S`` step in x and up from exact hover, per row of gain scales (K,) each.

    Sampled at every physics step ``dt_s``, with the response 0 at t = 0.
    """
    k_xy, k_z = np.asarray(k_xy, dtype=np.float64), np.asarray(k_z, dtype=np.float64)
    m = k_xy.shape[0]
    n = 2 * m
    sim = RigidBodySim(params, n)
    ctl = CascadedController(params, cfg, n)
    ctl.scale_velocity_loop(slice(None), np.concatenate([k_xy, k_xy]), np.concatenate([k_z, k_z]))
    v_ref = np.zeros((n, 3))
    v_ref[:m, 0] = STEP_M_S
    v_ref[m:, 2] = STEP_M_S
    steps = round(duration_s / dt_s)
    y = np.zeros((steps + 1, n))
    for j in range(steps):
        w = ctl.update(sim.p_W, sim.v_W, sim.q_WB, sim.omega_B, v_ref, 0.0, dt_s)
        sim.step(w, dt_s)
        y[j + 1, :m] = sim.v_W[:m, 0]
        y[j + 1, m:] = sim.v_W[m:, 2]
    t = dt_s * np.arange(steps + 1)
    tau = np.array([rise_time_63(t, y[:, i], STEP_M_S) for i in range(n)])
    return tau[:m], tau[m:]


@dataclass(frozen=True)
class VelocityResponseTable:
    """Measured velocity step-response time constants against the velocity-loop time scale ``k``."""

    scale: np.ndarray  # (K,) ascending
    tau_xy_s: np.ndarray  # (K,) horizontal 63 % rise time, descending
    tau_z_s: np.ndarray  # (K,) vertical (up) 63 % rise time, descending

    @property
    def tau_range_s(self) -> tuple[float, float]:
        """Time constants every axis can realise, s (the table's common span)."""
        lo = max(float(self.tau_xy_s[-1]), float(self.tau_z_s[-1]))
        hi = min(float(self.tau_xy_s[0]), float(self.tau_z_s[0]))
        return lo, hi

    def scales_for(self, tau_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gain scales ``(k_xy, k_z)`` (each like ``tau_s``) whose responses have the time constant ``tau_s``.

        Interpolates ``1/k`` linearly in ``tau`` (exact for ``tau = a/k + b``, nearly so here).
        Raises ``ValueError`` outside :attr:`tau_range_s`.
        """
        tau = np.asarray(tau_s, dtype=np.float64)
        lo, hi = self.tau_range_s
        if tau.size and (tau.min() < lo - 1e-12 or tau.max() > hi + 1e-12):
            raise ValueError(f"velocity-response time constant outside the realisable {lo:.3f}-{hi:.3f} s")
        inv = 1.0 / self.scale[::-1]
        k_xy = 1.0 / np.interp(tau, self.tau_xy_s[::-1], inv)
        k_z = 1.0 / np.interp(tau, self.tau_z_s[::-1], inv)
        return k_xy, k_z


@functools.lru_cache(maxsize=8)
def child_velocity_response(rigid: RigidConfig, dt_s: float) -> VelocityResponseTable:
    """The child's :class:`VelocityResponseTable` (measured once per config and physics step, ~0.1 s)."""
    k = np.array(SCALES)
    tau_xy, tau_z = measure_velocity_response(child_params(rigid), rigid.control_child, k, k, dt_s)
    for name, tau in (("horizontal", tau_xy), ("vertical", tau_z)):
        if not (np.all(np.isfinite(tau)) and np.all(np.diff(tau) < 0.0)):
            raise ValueError(f"child {name} velocity response is not monotonic in the gain scale: {tau}")
    for a in (k, tau_xy, tau_z):
        a.flags.writeable = False
    return VelocityResponseTable(k, tau_xy, tau_z)


# --------------------------------------------------------------------------- carrier tilt oscillation


def measure_tilt_response(
    params: VehicleParams,
    cfg: FlightControlConfig,
    freq_hz: np.ndarray,
    amp_rad: float,
    dt_s: float,
    settle_s: float = 0.75,
    fit_s: float = 1.0,
) -> np.ndarray:
    """Complex gain (K, 2) from a roll / pitch attitude-setpoint offset ``amp sin(2 pi f t)`` to the achieved tilt.

    The carrier holds its position (the world's mode); the achieved roll / pitch (ZYX) is fitted
    with ``a sin + b cos + c + d t`` over ``fit_s`` after ``settle_s`` (the attitude loop's
    transient has decayed by then); the gain is ``(a + i b) / amp``.
    """
    f = np.asarray(freq_hz, dtype=np.float64)
    m = f.shape[0]
    n = 2 * m
    sim = RigidBodySim(params, n)
    ctl = CascadedController(params, cfg, n)
    w_rad = 2.0 * math.pi * np.concatenate([f, f])
    axis = np.repeat([0, 1], m)
    zeros = np.zeros((n, 3))
    steps = round((settle_s + fit_s) / dt_s)
    first = round(settle_s / dt_s)
    t_fit = dt_s * np.arange(first + 1, steps + 1)
    tilt = np.empty((steps - first, n))
    off = np.zeros((n, 2))
    rows = np.arange(n)
    for j in range(steps):
        off[rows, axis] = amp_rad * np.sin(w_rad * (j * dt_s))
        w = ctl.update(sim.p_W, sim.v_W, sim.q_WB, sim.omega_B, zeros, 0.0, dt_s, p_ref_W=zeros, att_offset=off)
        sim.step(w, dt_s)
        if j + 1 > first:
            tilt[j - first] = quat_to_rpy(sim.q_WB)[rows, axis]
    gain = np.empty(n, dtype=np.complex128)
    for i in range(n):
        X = np.stack([np.sin(w_rad[i] * t_fit), np.cos(w_rad[i] * t_fit), np.ones_like(t_fit), t_fit], axis=1)
        a, b, _, _ = np.linalg.lstsq(X, tilt[:, i], rcond=None)[0]
        gain[i] = complex(a, b) / amp_rad
    return np.stack([gain[:m], gain[m:]], axis=1)


@dataclass(frozen=True)
class TiltResponseTable:
    """Frequency response of the carrier's achieved roll/pitch to an attitude-setpoint offset."""

    freq_hz: np.ndarray  # (K,) ascending
    gain: np.ndarray  # (K, 2) complex: achieved / commanded, roll and pitch

    def command_for(
        self, freq_hz: np.ndarray, amp_rad: np.ndarray, phase_rad: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Offset amplitude and phase (k, 2) that give an achieved tilt ``amp sin(2 pi f t + phase)`` (k,), (k, 2), (k, 2).

        Magnitude and phase of the gain are interpolated linearly in frequency; raises
        ``ValueError`` outside the table.
        """
        f = np.asarray(freq_hz, dtype=np.float64)
        if f.size and (f.min() < self.freq_hz[0] or f.max() > self.freq_hz[-1]):
            raise ValueError(f"tilt oscillation frequency outside {self.freq_hz[0]}-{self.freq_hz[-1]} Hz")
        mag = np.stack([np.interp(f, self.freq_hz, np.abs(self.gain[:, j])) for j in range(2)], axis=-1)
        ph = np.stack([np.interp(f, self.freq_hz, np.unwrap(np.angle(self.gain[:, j]))) for j in range(2)], axis=-1)
        return np.asarray(amp_rad) / mag, np.asarray(phase_rad) - ph


# Offset amplitude of the calibration: small (linear range), of the order of the paper's oscillation.
_TILT_CAL_AMP_RAD = math.radians(1.0)


TILT_FREQ_STEP_HZ = 0.05  # frequency spacing of the carrier's table (rows are nearly free: one batched run)


@functools.lru_cache(maxsize=8)
def carrier_tilt_response(rigid: RigidConfig, dt_s: float, f_min_hz: float, f_max_hz: float) -> TiltResponseTable:
    """The carrier's :class:`TiltResponseTable` over [f_min, f_max] +- one step (measured once per arguments)."""
    lo = max(f_min_hz - TILT_FREQ_STEP_HZ, 0.5 * f_min_hz)
    hi = f_max_hz + TILT_FREQ_STEP_HZ
    f = np.linspace(lo, hi, max(3, math.ceil((hi - lo) / TILT_FREQ_STEP_HZ) + 1))
    gain = measure_tilt_response(carrier_params(rigid), rigid.control_carrier, f, _TILT_CAL_AMP_RAD, dt_s)
    f.flags.writeable = False
    gain.flags.writeable = False
    return TiltResponseTable(f, gain)
