"""MPC baseline: a receding-horizon QP on the relative dynamics, solved with OSQP.

A classical trajectory-optimisation baseline in the spirit of Shen 2024 (convex trajectory
planning) and Dong 2024 (interference-aware trajectory optimisation), with the interface of
every controller: observation (N, 12) in, normalised carrier-relative velocity command
(N, 3) in [-1, 1] out, before the loop's blend and safety gate (:mod:`skydock.autonomy.terminal`).
Every value is skydock's choice (the paper has no MPC); they live in ``autonomy.mpc``
(:mod:`skydock.controllers.mpc_config`) and are tuned by ``skydock tune-mpc``.

**Model** (world ENU, z up, per axis, exact zero-order hold over ``dt = timing.control_dt_s``):
the state is the relative offset ``e`` (deck centre minus the landing-gear point, the
observation's e_hat; the gap is ``-e_z``) and the relative velocity ``w`` (child minus carrier:
``v_C - v_hat_M`` laterally, ``v_C,z`` vertically, the carrier's vertical velocity not being
observed and assumed zero). The input ``u`` is the relative velocity command, which the child
follows with a first-order response of time constant ``tau_s`` (sim.terminal's model, the
middle of the randomised 0.16-0.32 s; tuned): ``w+ = a w + (1 - a) u``,
``e+ = e - tau (1 - a) w - (T - tau (1 - a)) u``, ``a = exp(-T / tau)``, over prediction steps of
``T = step_multiple * dt`` (each planned command held for ``T``; re-planned every ``dt``). The
carrier's velocity is assumed constant over the horizon (the loop feeds it forward). The plan
starts from the estimated lateral offset moved on by ``estimate_lag_s`` times the relative
velocity: without latency compensation the estimate lags the true offset by about the marker's
latency times the relative velocity (the PD's derivative term does the same, k_d / k_p = 0.51 s
for the shipped gains).

**QP** over ``H = horizon_steps`` steps, variables the states ``s_0..s_H``, the inputs
``u_-1..u_H-1`` and two slacks per step, cost
``sum_k q_xy |e_xy|^2 + q_z e_z^2 + q_v_xy |w_xy|^2 + q_v_z w_z^2`` (the last stage times
``terminal_factor``) ``+ r_u |u_k|^2 + r_du |u_k - u_k-1|^2`` ``+`` the slacks' penalties, and

* ``s_0`` = the observed state; ``u_-1`` = the command before (laterally the current relative
  velocity, which a first-order response tracks; vertically the previous action a_z,t-1);
* dynamics as equality rows;
* velocity limits (per axis): ``|u_x|, |u_y| <= min(vxy_max_m_s, action scale)``,
  ``u_z <= min(climb_max_m_s, scale_z)``, and below, the gate's: ``u_z >= -descent_speed_max``
  where the gate is predicted open, ``u_z >= -min(descent_max_m_s, scale_z)`` with the gate's
  closed hold law ``u_z >= -approach_gain (gap - hold)`` (soft) where it is predicted closed;
* the descent corridor (soft): ``|e_x|, |e_y| <= corridor_radius + corridor_slope * gap`` at
  every predicted step (a square cone on the deck), widened to pass through the current state
  where that lies outside it (descent must come with inward motion; the plan is not pushed to
  climb back into the cone);
* hard rules on the first command, the one applied: no descent (``u_z,0 >= 0``) while the
  estimated radius is outside the corridor, and where the gate is predicted closed its exact
  floor (:func:`~skydock.autonomy.safety_gate.vertical_floor`, capped at the climb limit).

The gate is predicted open from the observation alone, with the gate's own thresholds:
estimated radius below ``r_gate`` (``contact_radius`` below ``contact_height``), marker
staleness tau_V below ``tau_max``, relative speeds below the gate's (the carrier's tilt and the
dwell are not observed); predicted closed, the hold height is the gate's: gate height plus
margin above the gate height, else the current gap (at least the contact height). The gate
itself still supervises every command afterwards.

**Solver**: one OSQP problem, its matrices built once; per row only the bound vectors ``l``,
``u`` change (the state, the previous command, the gate's prediction, the corridor). Each row is
warm-started from the QP's optimum under its equality rows alone, a linear function of its
state (a matrix computed once), and every row starts from the same ADMM step ``rho`` (OSQP's
adaptation within a solve is reset after it): a row's action depends on its observation only,
not on the batch or on the rows solved before it, as the evaluation requires
(:mod:`skydock.evaluation.campaign` calls controllers on subsets of rows, so the previous step's
solution of an episode is not known to the controller). Rows are solved one after the other
(``benchmarks/bench_mpc.py`` compares this with one block-diagonal problem over the batch). A
row whose solve fails (not solved within ``max_iter``, infeasible, or a non-finite observation)
gets the **hold action** ``(0, 0, 0)``: no motion relative to the carrier (station keeping over
the moving deck; the gate's floor still applies), counted in :attr:`MPCController.failures`.

osqp and scipy are imported when the first problem is built, so importing
:mod:`skydock.controllers` stays light.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from skydock.autonomy.observation import A_Z_PREV, E_HAT, OBS_DIM, TAU_V, V_C, V_M_XY
from skydock.autonomy.safety_gate import vertical_floor
from skydock.config import AutonomyConfig
from skydock.errors import SkydockError

HOLD_ACTION = (0.0, 0.0, 0.0)  # normalised: no motion relative to the carrier
# A "loose" finite bound for rows that a prediction switches off: kept finite so OSQP keeps the row's
# constraint type (and its factorisation) fixed when the bounds change.
_LOOSE = 1e6
_N_STATE = 6  # e_x, e_y, e_z, w_x, w_y, w_z
_N_PARAM = 9  # the observed state s_0 (6) and the command before u_-1 (3)


def _import_osqp() -> Any:
    """The osqp module (1.x: the binding's solver object and its status names are used), or a SkydockError."""
    try:
        import osqp
    except ImportError as exc:
        raise SkydockError(f"the mpc controller needs the osqp package, which cannot be imported ({exc})") from None
    version = str(getattr(osqp, "__version__", "0"))
    if not version.split(".")[0].isdigit() or int(version.split(".")[0]) < 1:
        raise SkydockError(f"the mpc controller needs osqp >= 1.0 (found {version}); pip install 'osqp>=1.0,<2'")
    return osqp


class _Layout:
    """Indices of the QP's variables and constraint rows for horizon ``H``."""

    def __init__(self, H: int) -> None:
        self.H = H
        self.n_s = _N_STATE * (H + 1)
        self.n_u = 3 * (H + 1)
        self.n = self.n_s + self.n_u + 2 * H  # states, inputs u_-1..u_H-1, corridor slacks, gate slacks
        # rows: s_0 (6), u_-1 (3), dynamics (6H), input box (3H), corridor (4H), slacks >= 0 (2H), gate (H)
        self.r_init = 0
        self.r_prev = 6
        self.r_dyn = 9
        self.r_box = self.r_dyn + _N_STATE * H
        self.r_cor = self.r_box + 3 * H
        self.r_slack = self.r_cor + 4 * H
        self.r_gate = self.r_slack + 2 * H
        self.m = self.r_gate + H
        self.m_eq = self.r_box  # the equality rows come first

    def s(self, k: int) -> int:
        return _N_STATE * k

    def u(self, k: int) -> int:  # k = -1 .. H-1
        return self.n_s + 3 * (k + 1)

    def sigma(self, k: int) -> int:  # corridor slack, k = 1 .. H
        return self.n_s + self.n_u + (k - 1)

    def gamma(self, k: int) -> int:  # gate slack, k = 0 .. H-1
        return self.n_s + self.n_u + self.H + k


class _Problem:
    """The QP's matrices (built once), the fixed parts of its bounds and the warm-start map."""

    def __init__(self, cfg: AutonomyConfig, dt_s: float) -> None:
        import scipy.sparse as sp

        osqp = _import_osqp()
        c, a_cfg, g = cfg.mpc, cfg.action, cfg.gate
        H = c.horizon_steps
        L = self.layout = _Layout(H)
        self.cfg = cfg
        tau, step = c.tau_s, dt_s * c.step_multiple  # the prediction step, s
        alpha = math.exp(-step / tau)
        ce_w = tau * (1.0 - alpha)  # offset change per unit relative velocity over one step
        ce_u = step - ce_w  # ... per unit command
        cw_u = 1.0 - alpha

        # ---- cost: 1/2 z' P z + q' z
        P = np.zeros((L.n, L.n))
        q = np.zeros(L.n)
        wq = np.array([c.q_xy_1_m2, c.q_xy_1_m2, c.q_z_1_m2, c.q_v_xy_s2_m2, c.q_v_xy_s2_m2, c.q_v_z_s2_m2])
        for k in range(1, H + 1):
            f = c.terminal_factor if k == H else 1.0
            i = L.s(k)
            P[i : i + 6, i : i + 6] += np.diag(2.0 * f * wq)
        for k in range(H):
            i, j = L.u(k), L.u(k - 1)
            P[i : i + 3, i : i + 3] += np.eye(3) * 2.0 * (c.r_u_s2_m2 + c.r_du_s2_m2)
            P[j : j + 3, j : j + 3] += np.eye(3) * 2.0 * c.r_du_s2_m2
            P[i : i + 3, j : j + 3] -= np.eye(3) * 2.0 * c.r_du_s2_m2
            P[j : j + 3, i : i + 3] -= np.eye(3) * 2.0 * c.r_du_s2_m2
        slack0 = L.n_s + L.n_u
        P[slack0:, slack0:] += np.eye(2 * H) * 2.0 * 10.0 * c.corridor_weight
        q[slack0:] = c.corridor_weight

        # ---- constraints: l <= A z <= u
        A = np.zeros((L.m, L.n))
        A[0:6, 0:6] = np.eye(6)  # s_0 = observed state
        A[6:9, L.u(-1) : L.u(-1) + 3] = np.eye(3)  # u_-1 = the command before
        for k in range(H):
            r, i, j, iu = L.r_dyn + 6 * k, L.s(k), L.s(k + 1), L.u(k)
            for ax in range(3):
                # e+ - e + ce_w w + ce_u u = 0
                A[r + ax, j + ax] = 1.0
                A[r + ax, i + ax] = -1.0
                A[r + ax, i + 3 + ax] = ce_w
                A[r + ax, iu + ax] = ce_u
                # w+ - alpha w - cw_u u = 0
                A[r + 3 + ax, j + 3 + ax] = 1.0
                A[r + 3 + ax, i + 3 + ax] = -alpha
                A[r + 3 + ax, iu + ax] = -cw_u
            A[L.r_box + 3 * k : L.r_box + 3 * k + 3, iu : iu + 3] = np.eye(3)
        m_c = c.corridor_slope
        for k in range(1, H + 1):
            r, i, isg = L.r_cor + 4 * (k - 1), L.s(k), L.sigma(k)
            for t, (ax, sign) in enumerate(((0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0))):
                # sign * e_ax - slope * gap - sigma <= r0, gap = -e_z
                A[r + t, i + ax] = sign
                A[r + t, i + 2] = m_c
                A[r + t, isg] = -1.0
        A[L.r_slack : L.r_slack + 2 * H, slack0:] = np.eye(2 * H)
        for k in range(H):
            # u_z + approach_gain * gap + gamma >= approach_gain * hold (closed); loose when open
            r = L.r_gate + k
            A[r, L.u(k) + 2] = 1.0
            A[r, L.s(k) + 2] = -g.approach_gain_1_s
            A[r, L.gamma(k)] = 1.0

        self.l0 = np.zeros(L.m)
        self.u0 = np.zeros(L.m)
        vxy = min(c.vxy_max_m_s, a_cfg.scale_xy_m_s)
        self.uz_max = min(c.climb_max_m_s, a_cfg.scale_z_m_s)
        self.uz_min_closed = -min(c.descent_max_m_s, a_cfg.scale_z_m_s)
        self.uz_min_open = -min(g.descent_speed_max_m_s, a_cfg.scale_z_m_s)
        box_l = np.tile([-vxy, -vxy, self.uz_min_closed], H)
        box_u = np.tile([vxy, vxy, self.uz_max], H)
        self.l0[L.r_box : L.r_cor], self.u0[L.r_box : L.r_cor] = box_l, box_u
        self.l0[L.r_cor : L.r_slack], self.u0[L.r_cor : L.r_slack] = -_LOOSE, c.corridor_radius_m
        self.l0[L.r_slack : L.r_gate], self.u0[L.r_slack : L.r_gate] = 0.0, _LOOSE
        self.l0[L.r_gate :], self.u0[L.r_gate :] = -_LOOSE, _LOOSE

        # ---- warm start: the optimum under the equality rows alone (slacks 0), linear in (s_0, u_-1)
        su = L.n_s + L.n_u
        A_eq = A[: L.m_eq, :su]
        K = np.zeros((su + L.m_eq, su + L.m_eq))
        K[:su, :su] = P[:su, :su] + 1e-9 * np.eye(su)
        K[:su, su:] = A_eq.T
        K[su:, :su] = A_eq
        rhs = np.zeros((su + L.m_eq, _N_PARAM))
        rhs[su : su + _N_PARAM] = np.eye(_N_PARAM)  # b = (s_0, u_-1, 0 ...)
        sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
        self.warm_x = np.zeros((L.n, _N_PARAM))
        self.warm_x[:su] = sol[:su]
        self.warm_y = np.zeros((L.m, _N_PARAM))
        self.warm_y[: L.m_eq] = sol[su:]

        self.P = sp.csc_matrix(np.triu(P))  # upper triangle, as OSQP takes it
        self.q = q
        self.A = sp.csc_matrix(A)
        self.settings: dict[str, Any] = {
            "eps_abs": c.eps_abs,
            "eps_rel": c.eps_rel,
            "max_iter": c.max_iter,
            "rho": c.rho,
            "adaptive_rho": int(c.adaptive_rho),
            "adaptive_rho_interval": 25,
            "check_termination": 5,
            "polishing": 0,
            "warm_starting": 1,
            "verbose": 0,
        }
        self.solver = osqp.OSQP()
        self.solver.setup(self.P, q, self.A, self.l0.copy(), self.u0.copy(), **self.settings)
        self.adaptive, self.rho = bool(c.adaptive_rho), float(c.rho)
        self._ext = self.solver._solver  # the binding's solver object: skips the wrapper's per-call copies
        self.status_ok = {int(osqp.SolverStatus.OSQP_SOLVED), int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE)}

    def bounds(self, o: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-row bounds ``l``, ``u`` (N, m) and parameters (N, 9) for observations ``o`` (N, 12), float64."""
        L, cfg = self.layout, self.cfg
        c, g, a_cfg = cfg.mpc, cfg.gate, cfg.action
        n = o.shape[0]
        e_hat = o[:, E_HAT]
        w = np.empty((n, 3))
        w[:, :2] = o[:, V_C][:, :2] - o[:, V_M_XY]
        w[:, 2] = o[:, V_C][:, 2]
        theta = np.empty((n, _N_PARAM))
        e = e_hat.copy()  # the plan's initial offset: the estimate moved on over its lag (e' = -w)
        e[:, :2] -= c.estimate_lag_s * w[:, :2]
        theta[:, 0:3], theta[:, 3:6] = e, w
        theta[:, 6:8] = w[:, :2]  # laterally the command before ~ the relative velocity it produced
        theta[:, 8] = o[:, A_Z_PREV] * a_cfg.scale_z_m_s
        lo = np.tile(self.l0, (n, 1))
        hi = np.tile(self.u0, (n, 1))
        lo[:, 0:9] = hi[:, 0:9] = theta

        # the gate's prediction and the first command's corridor rule read the estimate, as the gate does
        r = np.hypot(e_hat[:, 0], e_hat[:, 1])
        gap = -e_hat[:, 2]
        v_xy = np.hypot(w[:, 0], w[:, 1])
        low = gap < g.contact_height_m
        r_max = np.where(low, min(g.r_gate_m, g.contact_radius_m), g.r_gate_m)
        vxy_max = np.where(low, min(g.vxy_max_m_s, g.contact_vxy_max_m_s), g.vxy_max_m_s)
        is_open = (r < r_max) & (o[:, TAU_V] < g.tau_max_s) & (v_xy < vxy_max) & (np.abs(w[:, 2]) < g.vz_max_m_s)
        hold = np.where(gap >= g.gate_height_m, g.gate_height_m + g.hold_margin_m, np.maximum(gap, g.contact_height_m))
        box_z = slice(L.r_box + 2, L.r_cor, 3)
        lo[is_open, box_z] = self.uz_min_open
        gate_l = np.where(is_open, -_LOOSE, g.approach_gain_1_s * hold)
        lo[:, L.r_gate :] = gate_l[:, None]
        # the first (applied) command: the gate's floor exactly where it is predicted closed (capped at the climb
        # limit, so the QP stays feasible), and no descent outside the corridor
        uz0 = L.r_box + 2
        floor = np.minimum(vertical_floor(gap, is_open, g, hold), self.uz_max)
        lo[:, uz0] = np.maximum(lo[:, uz0], floor)
        outside = r > c.corridor_radius_m + c.corridor_slope * np.maximum(gap, 0.0)
        lo[outside, uz0] = np.maximum(lo[outside, uz0], 0.0)
        # the plan's corridor is widened to pass through the current state where that lies outside it: descent
        # must then come with inward motion, and the plan is not pushed to climb back into the nominal cone
        r_inf = np.maximum(np.abs(e[:, 0]), np.abs(e[:, 1]))
        hi[:, L.r_cor : L.r_slack] = np.maximum(c.corridor_radius_m, r_inf - c.corridor_slope * gap)[:, None]
        return lo, hi, theta

    def solve_rows(self, o: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Commands (N, 3) m/s, success flags (N,) and iteration counts (N,) for observations ``o`` (N, 12)."""
        L = self.layout
        n = o.shape[0]
        u_cmd = np.zeros((n, 3))
        ok = np.zeros(n, dtype=bool)
        iters = np.zeros(n, dtype=np.int64)
        finite = np.isfinite(o).all(axis=1)
        if not finite.any():
            return u_cmd, ok, iters
        lo, hi, theta = self.bounds(np.where(finite[:, None], o, 0.0))
        x0 = theta @ self.warm_x.T
        y0 = theta @ self.warm_y.T
        ext, iu, ib = self._ext, L.u(0), L.r_box
        for i in np.flatnonzero(finite):
            ext.update_data_vec(q=None, l=lo[i], u=hi[i])
            ext.warm_start(x0[i], y0[i])
            ext.solve()
            info = ext.info
            iters[i] = info.iter
            if self.adaptive and info.rho_updates > 0:
                ext.update_rho(self.rho)  # the next row starts from the same step size
            if info.status_val in self.status_ok:
                u0 = ext.solution.x[iu : iu + 3]
                if np.isfinite(u0).all():
                    # onto the first command's box exactly (ADMM meets bounds to its tolerance only)
                    u_cmd[i] = np.clip(u0, lo[i, ib : ib + 3], hi[i, ib : ib + 3])
                    ok[i] = True
        return u_cmd, ok, iters


class MPCController:
    """Receding-horizon QP controller: observation (N, 12) -> action (N, 3) in [-1, 1] (float32).

    ``cfg``: the autonomy config (``cfg.mpc`` the MPC's parameters, ``cfg.gate`` and
    ``cfg.action`` the limits it plans with); ``dt_s``: the control period (timing.control_dt_s).
    :attr:`solves`, :attr:`failures` (rows given the hold action) and :attr:`iterations` count
    over the controller's life.
    """

    name = "mpc"

    def __init__(self, cfg: AutonomyConfig, dt_s: float = 0.05) -> None:
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be positive, got {dt_s}")
        self.cfg = cfg
        self.dt_s = float(dt_s)
        self.solves = 0
        self.failures = 0
        self.iterations = 0
        self._problem: _Problem | None = None
        self.params_source = "as given"  # make_controller says where autonomy.mpc came from

    @property
    def problem(self) -> _Problem:
        """The QP (built, and osqp imported, on first use)."""
        if self._problem is None:
            self._problem = _Problem(self.cfg, self.dt_s)
        return self._problem

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions (N, 3) float32 in [-1, 1]; a row whose QP fails gets :data:`HOLD_ACTION`."""
        o = np.asarray(obs, dtype=np.float64)
        if o.ndim != 2 or o.shape[1] != OBS_DIM:
            raise ValueError(f"observations must have shape (N, {OBS_DIM}), got {o.shape}")
        n = o.shape[0]
        if n == 0:
            return np.zeros((0, 3), dtype=np.float32)
        u_cmd, ok, iters = self.problem.solve_rows(o)
        a = self.cfg.action
        scale = np.maximum([a.scale_xy_m_s, a.scale_xy_m_s, a.scale_z_m_s], 1e-9)  # a zero scale: command 0
        out = u_cmd / scale
        out[~ok] = HOLD_ACTION
        self.solves += n
        self.failures += int(n - np.count_nonzero(ok))
        self.iterations += int(iters.sum())
        return np.clip(out, -1.0, 1.0).astype(np.float32)

    def __repr__(self) -> str:
        return f"MPCController(dt_s={self.dt_s!r}, mpc={self.cfg.mpc!r})"
