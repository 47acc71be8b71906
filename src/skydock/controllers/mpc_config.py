"""Config section ``autonomy.mpc``: the receding-horizon QP baseline (:mod:`skydock.controllers.mpc`).

The paper has no MPC: every value here is skydock's choice, said so in its doc. The weights,
the corridor and the assumed time constant are searched by ``skydock tune-mpc`` on tuning seeds
(:mod:`skydock.learning.tune_mpc`); the tuned values ship in ``data/policies/mpc_default.toml``.
Kept in its own module (like :mod:`skydock.vision_config`) so the controller can import it
without the root config.
"""

from __future__ import annotations

from dataclasses import dataclass

from skydock.config_base import param

__all__ = ["MPCConfig"]

_CHOICE = "skydock's choice (the paper has no MPC)"


@dataclass(frozen=True)
class MPCConfig:
    """Receding-horizon QP on the relative dynamics, solved with OSQP (``autonomy.mpc.*``)."""

    horizon_steps: int = param(
        10,
        unit="steps",
        lo=2,
        hi=200,
        doc=f"Prediction horizon in prediction steps (step_multiple control periods each: 10 x 0.1 s = 1 s, about "
        f"four times the slowest velocity response); {_CHOICE}.",
    )
    step_multiple: int = param(
        2,
        unit="periods",
        lo=1,
        hi=20,
        doc=f"Control periods (timing.control_dt_s) per prediction step: each planned command is held this long "
        f"(move blocking: half the QP of a 20-step horizon at 20 Hz for the same 1 s); the plan is still made "
        f"every control period; {_CHOICE}.",
    )
    tau_s: float = param(
        0.24,
        unit="s",
        lo=0.01,
        hi=5.0,
        doc=f"Time constant of the first-order velocity response the model assumes (the middle of the "
        f"randomised 0.16-0.32 s of initial.time_constant_*; sim.terminal's response); {_CHOICE}.",
    )
    estimate_lag_s: float = param(
        0.4,
        unit="s",
        lo=0.0,
        hi=2.0,
        doc=f"The plan starts from the estimated lateral offset moved on by the relative velocity over this time: "
        f"without latency compensation the estimate lags the true offset by about the marker's latency (up to "
        f"0.4 s) times the relative velocity (the PD's and the teacher's k_d / k_p play the same part); {_CHOICE}.",
    )
    q_xy_1_m2: float = param(
        20.0,
        unit="1/m^2",
        lo=0.0,
        hi=1e4,
        doc=f"Stage weight on the squared lateral offset e_hat_xy; {_CHOICE}.",
    )
    q_z_1_m2: float = param(
        2.0,
        unit="1/m^2",
        lo=0.0,
        hi=1e4,
        doc=f"Stage weight on the squared landing-gear gap (the vertical offset; target 0, the deck); {_CHOICE}.",
    )
    q_v_xy_s2_m2: float = param(
        2.0,
        unit="s^2/m^2",
        lo=0.0,
        hi=1e4,
        doc=f"Stage weight on the squared lateral relative velocity (child minus carrier); {_CHOICE}.",
    )
    q_v_z_s2_m2: float = param(
        4.0,
        unit="s^2/m^2",
        lo=0.0,
        hi=1e4,
        doc=f"Stage weight on the squared vertical relative velocity (a slow touchdown); {_CHOICE}.",
    )
    r_u_s2_m2: float = param(
        0.5,
        unit="s^2/m^2",
        lo=0.0,
        hi=1e4,
        doc=f"Weight on the squared relative-velocity command (every axis); {_CHOICE}.",
    )
    r_du_s2_m2: float = param(
        2.0,
        unit="s^2/m^2",
        lo=0.0,
        hi=1e4,
        doc=f"Weight on the squared change of the command between steps (the first one against the current "
        f"relative velocity laterally and the previous vertical action vertically); {_CHOICE}.",
    )
    terminal_factor: float = param(
        5.0,
        unit="1",
        lo=1.0,
        hi=1e3,
        doc=f"The last stage's state weights are this many times the others (a cheap terminal cost); {_CHOICE}.",
    )
    corridor_radius_m: float = param(
        0.12,
        unit="m",
        lo=0.01,
        hi=5.0,
        doc=f"Half-width of the descent corridor at the deck (gap 0): inside the 0.14 m contact radius of the "
        f"gate; {_CHOICE}.",
    )
    corridor_slope: float = param(
        0.5,
        unit="m/m",
        lo=0.0,
        hi=10.0,
        doc=f"The corridor widens by this per metre of gap (a cone on the deck, as the teacher's funnel); {_CHOICE}.",
    )
    corridor_weight: float = param(
        200.0,
        unit="1/m",
        lo=0.0,
        hi=1e6,
        doc=f"Linear penalty on the corridor's slack (m) in the plan; the square of the slack is weighted by "
        f"10x this (1/m^2). The applied first command never descends outside the corridor (a hard bound); "
        f"{_CHOICE}.",
    )
    vxy_max_m_s: float = param(
        1.2,
        unit="m/s",
        lo=0.01,
        hi=20.0,
        doc=f"Per-axis limit of the lateral relative-velocity command (also limited by autonomy.action.scale_xy_m_s; "
        f"the teacher's 1.2 m/s); {_CHOICE}.",
    )
    climb_max_m_s: float = param(
        0.5,
        unit="m/s",
        lo=0.0,
        hi=20.0,
        doc=f"Largest upward relative-velocity command (also limited by autonomy.action.scale_z_m_s); {_CHOICE}.",
    )
    descent_max_m_s: float = param(
        1.0,
        unit="m/s",
        lo=0.01,
        hi=20.0,
        doc=f"Largest downward relative-velocity command while the gate is predicted closed, where the gate's hold "
        f"law limits it further (open: the gate's descent_speed_max_m_s); also limited by the action scale; "
        f"{_CHOICE}.",
    )
    eps_abs: float = param(1e-3, unit="1", lo=1e-9, hi=1.0, doc=f"OSQP's absolute tolerance; {_CHOICE}.")
    eps_rel: float = param(1e-3, unit="1", lo=0.0, hi=1.0, doc=f"OSQP's relative tolerance; {_CHOICE}.")
    max_iter: int = param(
        400,
        unit="iterations",
        lo=1,
        hi=100_000,
        doc=f"OSQP's iteration limit; a row that reaches it (or fails otherwise) gets the hold action; {_CHOICE}.",
    )
    adaptive_rho: bool = param(
        True,
        unit="-",
        doc=f"Let OSQP adapt its step size (every 25 iterations) within a solve; each row still starts from rho; "
        f"{_CHOICE}.",
    )
    rho: float = param(
        0.3,
        unit="1",
        lo=1e-6,
        hi=1e6,
        doc=f"OSQP's initial ADMM step size; every row starts from it, so a row's solution does not depend on the "
        f"rows solved before it; {_CHOICE}.",
    )
