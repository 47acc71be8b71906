"""TerminalAutonomy: the terminal loop's autonomy from measurements alone (what the companion node runs)."""

from __future__ import annotations

import numpy as np

from skydock.autonomy.observation import OBS_NAMES
from skydock.autonomy.terminal import TerminalAutonomy
from skydock.config import SkydockConfig

CFG = SkydockConfig()


def _observe(term: TerminalAutonomy, e: np.ndarray, marker: bool, step: int) -> tuple:
    n = term.n
    return term.observe(
        e,
        np.zeros((n, 3)),
        np.zeros((n, 3)),
        np.zeros((n, 2)),
        e[:, :2].copy(),
        np.full(n, marker),
        np.full(n, 0.05),
        -e[:, 2].copy(),
        np.ones(n, dtype=bool),
        np.full(n, step * CFG.timing.control_dt_s / CFG.episode.time_limit_s),
        np.zeros(n),
    )


def test_reset_observes_the_rtk_offset_and_starts_the_gate_closed() -> None:
    term = TerminalAutonomy(2, CFG)
    e = np.array([[0.3, -0.2, -1.5], [0.0, 0.1, -0.8]])
    term.reset(np.arange(2), e, np.zeros((2, 3)), np.array([[0.5, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    assert np.allclose(term.e_hat, e) and np.allclose(term.gap_hat, [1.5, 0.8])
    assert not term.gate.authorized.any()
    obs = dict(zip(OBS_NAMES, term.obs[0], strict=True))
    assert obs["e_hat_x_m"] == np.float32(0.3) and obs["s_V"] == 0.0 and obs["v_M_x_m_s"] == np.float32(0.5)


def test_no_marker_keeps_the_gate_closed_and_a_descent_is_held_above_the_gate() -> None:
    term = TerminalAutonomy(1, CFG)
    e = np.array([[0.0, 0.0, -0.5]])  # centred, 0.5 m above the deck
    term.reset(np.arange(1), e, np.zeros((1, 3)), np.zeros((1, 3)))
    for k in range(40):
        _, status, _ = _observe(term, e, marker=False, step=k + 1)
        assert not status.authorized[0]
    _, v_ref = term.command(np.array([[0.0, 0.0, -1.0]]))  # the policy asks for full descent
    assert v_ref[0, 2] > -CFG.autonomy.gate.descent_speed_max_m_s  # the closed gate limits it


def test_fresh_markers_over_the_centre_authorise_and_let_the_descent_through() -> None:
    term = TerminalAutonomy(1, CFG)
    e = np.array([[0.0, 0.0, -0.5]])
    term.reset(np.arange(1), e, np.zeros((1, 3)), np.zeros((1, 3)))
    authorised = False
    for k in range(40):
        _, status, obs = _observe(term, e, marker=True, step=k + 1)
        authorised = authorised or bool(status.authorized[0])
    assert authorised and term.gate.authorized[0]
    a, v_ref = term.command(np.array([[0.0, 0.0, -1.0]]))
    assert a[0, 2] == -1.0
    assert v_ref[0, 2] < 0.0  # descending
    assert obs[0, OBS_NAMES.index("s_V")] == 1.0  # the observation says a marker arrived this step
