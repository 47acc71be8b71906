"""Marker detector: latency, dropout, noise, bias walk and camera cone match MarkerConfig."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from skydock.config import MarkerConfig
from skydock.sensors import MarkerDetector, marker_in_view

Z = 5.0  # tolerance in standard errors
DT = 0.05


def std_tol(sigma: float, n: int) -> float:
    """Z standard errors of a sample std of n normal draws."""
    return Z * sigma / math.sqrt(2.0 * n)


def prop_tol(p: float, n: int) -> float:
    """Z binomial standard errors of a proportion estimated from n trials."""
    return Z * math.sqrt(p * (1.0 - p) / n)


def ideal(**changes: float | int) -> MarkerConfig:
    """A marker config without noise, dropout, per-episode spread or bias walk, with ``changes`` applied.

    Its camera runs at exactly the control rate (20 fps), so each control interval holds one frame.
    """
    base: dict[str, float | int] = dict(
        dropout_prob=0.0,
        dropout_prob_spread=0.0,
        noise_sigma_m=0.0,
        noise_sigma_spread=0.0,
        bias_walk_sigma_m_s=0.0,
        bias_walk_sigma_m_sqrt_s=0.0,
        frame_rate_min_hz=1.0 / DT,
        frame_rate_max_hz=1.0 / DT,
        camera_height_m=0.0,
    )
    base.update(changes)
    return dataclasses.replace(MarkerConfig(), **base)  # type: ignore[arg-type]


def detector(n: int, cfg: MarkerConfig, seed: int) -> MarkerDetector:
    """A detector with all rows reset."""
    det = MarkerDetector(n, cfg, DT, np.random.default_rng(seed))
    det.reset(np.arange(n))
    return det


def below(n: int, height: float = 2.0) -> np.ndarray:
    """Marker straight below the camera at ``height`` for n rows (well inside the cone)."""
    e = np.zeros((n, 3))
    e[:, 2] = -height
    return e


def unit(v: np.ndarray) -> np.ndarray:
    """Rows of v normalised to unit length."""
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def at_angle(axis: np.ndarray, theta: np.ndarray, phi: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Vectors of length ``dist`` at angle ``theta`` (rad) from unit ``axis`` (N, 3), azimuth ``phi``."""
    helper = np.where(np.abs(axis[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    u = unit(np.cross(axis, helper))
    w = np.cross(axis, u)
    d = np.cos(theta)[:, None] * axis + np.sin(theta)[:, None] * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * w)
    return dist[:, None] * d


# ----------------------------------------------------------------------------- latency


@pytest.mark.parametrize(("lo", "hi"), [(1, 8), (3, 5), (0, 2)])
def test_latency_drawn_uniformly_over_the_configured_range(lo: int, hi: int) -> None:
    """Every latency in [min, max] occurs, none outside, each with probability 1/(max-min+1) (binomial tol)."""
    n = 40_000
    det = detector(n, ideal(latency_min_steps=lo, latency_max_steps=hi), seed=1)
    lat = det.latency_steps
    assert lat.min() == lo
    assert lat.max() == hi
    counts = np.bincount(lat, minlength=hi + 1)[lo:]
    p = 1.0 / (hi - lo + 1)
    assert np.all(np.abs(counts / n - p) < prop_tol(p, n)), counts


def test_default_latency_is_1_to_8_steps() -> None:
    """Paper: 1-8 control steps of latency (50-400 ms)."""
    cfg = MarkerConfig()
    assert (cfg.latency_min_steps, cfg.latency_max_steps) == (1, 8)


def test_delivered_frame_is_the_one_captured_latency_steps_earlier() -> None:
    """On a linear trajectory, the frame delivered at step k is the one captured latency steps earlier.

    Frames come at the camera's own rate with a random phase: the delivered frame's truth is the
    trajectory interpolated at its capture time t_k - age, and its age lies in [L dt, (L + 1) dt).
    """
    n, steps = 64, 30
    det = detector(n, ideal(frame_rate_min_hz=20.0, frame_rate_max_hz=30.0), seed=2)
    rows = np.arange(n)
    vx, vy = 0.2 + 0.005 * rows, -0.4 + 0.002 * rows  # m/s (inside the cone for the whole run)

    def truth(t: float) -> np.ndarray:
        e = np.zeros((n, 3))
        e[:, 0] = vx * t + 0.001 * rows
        e[:, 1] = vy * t + 0.0005 * rows
        e[:, 2] = -2.0
        return e

    det.reset(rows, truth(0.0))
    lat = det.latency_steps.copy()
    assert set(np.unique(lat)) == set(range(1, 9))

    seen = np.zeros(n, dtype=bool)
    for k in range(1, steps + 1):
        out = det.step(truth(k * DT))
        due = k - 1 >= lat  # the interval ending at (k - lat) dt holds at least one frame at >= 20 fps
        np.testing.assert_array_equal(out.valid, due)
        age = out.age_s[due]
        assert np.all(age >= lat[due] * DT - 1e-9) and np.all(age < (lat[due] + 1) * DT + 1e-9)
        t_cap = k * DT - out.age_s
        np.testing.assert_allclose(out.e_xy_m[due, 0], (vx * t_cap + 0.001 * rows)[due], atol=1e-12)
        np.testing.assert_allclose(out.e_xy_m[due, 1], (vy * t_cap + 0.0005 * rows)[due], atol=1e-12)
        np.testing.assert_array_equal(out.e_xy_m[~due], 0.0)
        seen |= out.valid
    assert seen.all()


def test_frame_clock_is_decoupled_from_the_control_step() -> None:
    """At f fps with a random phase, capture times are phase + j / f: ages show the frame grid, not the 20 Hz one."""
    n, steps = 400, 200
    cfg = ideal(frame_rate_min_hz=30.0, frame_rate_max_hz=30.0, latency_min_steps=2, latency_max_steps=2)
    det = detector(n, cfg, seed=21)
    phase = det.frame_phase_s.copy()
    assert np.all((phase >= 0.0) & (phase < 1.0 / 30.0))
    caps = []
    for k in range(1, steps + 1):
        out = det.step(below(n))
        caps.append(np.where(out.valid, k * DT - out.age_s, np.nan))
    t = np.array(caps)
    j = (t - phase[None, :]) * 30.0
    ok = np.isfinite(j)
    np.testing.assert_allclose(j[ok], np.round(j[ok]), atol=1e-6)  # on the 30 fps grid of each row
    # one delivery per control step (the newest frame of the interval): 1.5 frames per interval at 30 fps
    assert ok[4:].all()
    gaps = np.diff(np.round(j[4:, 0]))
    assert set(np.unique(gaps)) <= {1.0, 2.0} and abs(gaps.mean() - 1.5) < 0.05


def test_per_episode_frame_rate_dropout_and_noise_spread() -> None:
    """Frame rate, dropout and noise std are drawn per episode, uniform over their configured ranges."""
    n = 40_000
    cfg = dataclasses.replace(MarkerConfig(), dropout_prob=0.2, dropout_prob_spread=0.1, noise_sigma_spread=0.5)
    det = detector(n, cfg, seed=22)
    for values, lo, hi in (
        (det.frame_rate_hz, cfg.frame_rate_min_hz, cfg.frame_rate_max_hz),
        (det.dropout_prob, 0.1, 0.3),
        (det.noise_sigma_m, 0.5 * cfg.noise_sigma_m, 1.5 * cfg.noise_sigma_m),
    ):
        assert values.min() >= lo - 1e-9 and values.max() <= hi + 1e-9
        # uniform: mean at the centre, std (hi - lo) / sqrt(12), within 5 standard errors
        sd = (hi - lo) / math.sqrt(12.0)
        assert abs(values.mean() - 0.5 * (lo + hi)) < Z * sd / math.sqrt(n)
        assert abs(values.std() - sd) < Z * sd / math.sqrt(n)
    # the spread is clipped to [0, 1]
    det2 = detector(1000, dataclasses.replace(cfg, dropout_prob=0.02, dropout_prob_spread=0.1), seed=23)
    assert det2.dropout_prob.min() == 0.0


def test_never_delivered_before_latency_steps_after_reset() -> None:
    """After a mid-run reset of some rows, they deliver nothing for `latency` steps, then only post-reset frames.

    With the camera at the control rate and phase in [0, dt), interval k after a reset holds exactly one
    frame, so the delivered truth is the trajectory at that frame's capture time (linear in between).
    """
    n = 200
    det = detector(n, ideal(), seed=3)
    k = 0

    def frame(k: int) -> np.ndarray:
        e = below(n)
        e[:, 0] = 0.01 * k
        return e

    for _ in range(25):
        det.step(frame(k))
        k += 1
    idx = np.arange(0, n, 2)
    det.reset(idx, frame(k - 1)[idx])
    lat = det.latency_steps.copy()
    k_reset = k
    for j in range(12):
        out = det.step(frame(k))
        assert not np.any(out.valid[idx][j < lat[idx]]), j
        ok = j >= lat[idx]
        assert np.all(out.valid[idx][ok])
        # truth moves by 0.01 m per step; the capture lies in the interval (k - lat - 1, k - lat] steps
        x = out.e_xy_m[idx][ok, 0]
        assert np.all(x <= 0.01 * (k - lat[idx][ok]) + 1e-12) and np.all(x > 0.01 * (k - lat[idx][ok] - 1) - 1e-12)
        assert np.all(k - lat[idx][ok] - 1 >= k_reset - 1)
        # rows that were not reset keep delivering throughout
        assert np.all(out.valid[1::2])
        k += 1


def test_zero_latency_delivers_the_current_interval() -> None:
    """latency_min = latency_max = 0: the newest frame captured in this interval is delivered this step."""
    det = detector(3, ideal(latency_min_steps=0, latency_max_steps=0), seed=0)
    e = below(3)
    e[:, 0] = [0.1, 0.2, 0.3]
    det.reset(np.arange(3), e)  # constant truth: the interpolation at the capture time gives e
    out = det.step(e)
    assert np.all(out.valid)
    assert np.all(out.age_s >= 0.0) and np.all(out.age_s < DT)
    np.testing.assert_allclose(out.e_xy_m[:, 0], [0.1, 0.2, 0.3])


# ----------------------------------------------------------------------------- dropout and noise


@pytest.mark.parametrize("p", [0.15, 0.4])
def test_dropout_rate_matches_config(p: float) -> None:
    """Among in-view frames due for delivery, a fraction dropout_prob is missing (binomial tolerance).

    One frame per interval (camera at the control rate), so a dropped frame is a step without delivery.
    """
    n, steps = 5_000, 20
    cfg = ideal(dropout_prob=p)
    det = detector(n, cfg, seed=4)
    delivered = due = 0
    for k in range(steps):
        out = det.step(below(n))
        mask = k >= det.latency_steps
        due += int(mask.sum())
        delivered += int(out.valid[mask].sum())
        assert not np.any(out.valid[~mask])
    assert abs((due - delivered) / due - p) < prop_tol(p, due)


def test_default_dropout_is_0_15() -> None:
    """Paper: per-frame dropout probability 0.15."""
    assert MarkerConfig().dropout_prob == 0.15


@pytest.mark.parametrize("sigma", [0.015, 0.05])
def test_marker_noise_std_matches_config(sigma: float) -> None:
    """The delivered x-y error (bias walk off) has zero mean and std noise_sigma per axis, with default dropout."""
    n, steps = 4_000, 14
    cfg = dataclasses.replace(
        MarkerConfig(), noise_sigma_m=sigma, noise_sigma_spread=0.0, bias_walk_sigma_m_s=0.0, camera_height_m=0.0
    )
    det = detector(n, cfg, seed=5)
    truth0 = below(n)
    truth0[:, :2] = 0.3
    det.reset(np.arange(n), truth0)
    errs = []
    for _ in range(steps):
        truth = below(n)
        truth[:, :2] = 0.3  # constant, so the captured frame's truth is known
        out = det.step(truth)
        errs.append(out.e_xy_m[out.valid] - 0.3)
    err = np.concatenate(errs)
    m = err.shape[0]
    assert m > 20_000
    for axis in (0, 1):
        assert abs(err[:, axis].std() - sigma) < std_tol(sigma, m)
        assert abs(err[:, axis].mean()) < Z * sigma / math.sqrt(m)
    assert abs(np.corrcoef(err.T)[0, 1]) < Z / math.sqrt(m)


def test_invalid_frames_report_zero() -> None:
    """Where nothing is delivered, e_xy is 0 (not stale or noisy values)."""
    n = 2_000
    det = detector(n, MarkerConfig(), seed=6)
    e = below(n)
    e[:, :2] = 0.4
    for _ in range(12):
        out = det.step(e)
        np.testing.assert_array_equal(out.e_xy_m[~out.valid], 0.0)


# ----------------------------------------------------------------------------- bias random walk


@pytest.mark.parametrize("walk", [0.005, 0.02])
def test_marker_bias_random_walk_drift_rate(walk: float) -> None:
    """The marker bias is 0 at reset and walks N(0, (walk dt)^2) per control step (the paper's m/s unit).

    A frame of control interval m (captured in ((m - 1) dt, m dt]) carries the bias after m - 1 increments.
    """
    n, steps = 6_000, 100
    cfg = ideal(bias_walk_sigma_m_s=walk)
    det = detector(n, cfg, seed=7)
    np.testing.assert_array_equal(det.bias_m, 0.0)
    lat = det.latency_steps
    z_all = []
    for k in range(1, steps + 1):
        out = det.step(below(n))
        if k in (41, steps):
            increments = k - lat - 1
            z = out.e_xy_m / (walk * DT * np.sqrt(increments))[:, None]
            z_all.append(z.ravel())
    for z in z_all:
        assert abs(z.std() - 1.0) < std_tol(1.0, z.size)
        assert abs(z.mean()) < Z / math.sqrt(z.size)
    # the detector's own bias state after `steps` steps: std walk * dt * sqrt(steps)
    expected = walk * DT * math.sqrt(steps)
    assert abs(det.bias_m.std() - expected) < std_tol(expected, 2 * n)


def test_marker_bias_optional_diffusion() -> None:
    """bias_walk_sigma_m_sqrt_s adds N(0, sigma^2 dt) per step: std sigma sqrt(T) after T seconds."""
    n, steps, sigma = 6_000, 100, 0.005
    det = detector(n, ideal(bias_walk_sigma_m_sqrt_s=sigma), seed=17)
    for _ in range(steps):
        det.step(below(n))
    expected = sigma * math.sqrt(steps * DT)
    assert abs(det.bias_m.std() - expected) < std_tol(expected, 2 * n)


def test_default_bias_walk_is_the_papers_half_centimetre_per_second() -> None:
    """Paper: sigma_walk = 0.5 cm/s, read in its own unit; the diffusion reading is off by default."""
    cfg = MarkerConfig()
    assert cfg.bias_walk_sigma_m_s == 0.005
    assert cfg.bias_walk_sigma_m_sqrt_s == 0.0


def test_reset_zeroes_the_marker_bias() -> None:
    """reset() sets the bias of the reset rows back to zero and leaves the others."""
    n = 10
    det = detector(n, ideal(bias_walk_sigma_m_s=1.0), seed=8)
    for _ in range(10):
        det.step(below(n))
    before = det.bias_m.copy()
    det.reset(np.array([0, 3]))
    np.testing.assert_array_equal(det.bias_m[[0, 3]], 0.0)
    np.testing.assert_array_equal(det.bias_m[[1, 2, 4]], before[[1, 2, 4]])


# ----------------------------------------------------------------------------- camera cone


def test_cone_default_axis_angle_boundary() -> None:
    """Straight-down camera: in view iff the off-axis angle is below fov_half_angle (margin 1e-6 rad)."""
    cfg = dataclasses.replace(MarkerConfig(), camera_height_m=0.0)
    rng = np.random.default_rng(9)
    n = 20_000
    half = math.radians(cfg.fov_half_angle_deg)
    theta = rng.uniform(0.0, math.pi, n)
    theta[:2000] = half + rng.choice([-1, 1], 2000) * rng.uniform(1e-6, 1e-3, 2000)
    phi = rng.uniform(0, 2 * math.pi, n)
    dist = rng.uniform(0.05, cfg.max_range_m, n)
    axis = np.tile([0.0, 0.0, -1.0], (n, 1))
    e = at_angle(axis, theta, phi, dist)
    np.testing.assert_array_equal(marker_in_view(e, cfg), theta < half)
    np.testing.assert_array_equal(marker_in_view(e, cfg, axis), theta < half)


@pytest.mark.parametrize("half_deg", [10.0, 35.0, 60.0])
def test_cone_tilted_camera_axis(half_deg: float) -> None:
    """With an arbitrary (tilted) unit camera axis, in view iff the angle to that axis is below the half-angle."""
    cfg = dataclasses.replace(MarkerConfig(), fov_half_angle_deg=half_deg, camera_height_m=0.0)
    rng = np.random.default_rng(10)
    n = 20_000
    axis = unit(rng.normal(size=(n, 3)))
    half = math.radians(half_deg)
    theta = np.where(rng.random(n) < 0.5, rng.uniform(0, math.pi, n), half + rng.uniform(-1e-3, 1e-3, n))
    theta = np.where(np.abs(theta - half) < 1e-6, half + 2e-6, theta)
    e = at_angle(axis, theta, rng.uniform(0, 2 * math.pi, n), rng.uniform(0.1, 5.0, n))
    np.testing.assert_array_equal(marker_in_view(e, cfg, axis), theta < half)


def test_cone_tilted_axis_differs_from_straight_down() -> None:
    """A marker straight below is lost when the camera tilts by more than the half-angle, kept when by less."""
    cfg = dataclasses.replace(MarkerConfig(), camera_height_m=0.0)  # 35 deg half-angle
    e = np.array([[0.0, 0.0, -2.0], [0.0, 0.0, -2.0]])
    tilt = np.radians([34.0, 36.0])
    axis = np.stack([np.sin(tilt), np.zeros(2), -np.cos(tilt)], axis=1)
    np.testing.assert_array_equal(marker_in_view(e, cfg, axis), [True, False])
    # a marker 36 deg off straight-down is seen by a camera tilted towards it by 36 deg
    e2 = np.array([[2.0 * math.tan(math.radians(36.0)), 0.0, -2.0]])
    assert not marker_in_view(e2, cfg)[0]
    assert marker_in_view(e2, cfg, axis[1:])[0]


def test_marker_behind_camera_never_in_view() -> None:
    """A marker above the camera (opposite the optical axis) is never seen."""
    cfg = dataclasses.replace(MarkerConfig(), fov_half_angle_deg=89.0, camera_height_m=0.0)
    e = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 2.0], [1.0, 0.0, 0.0]])
    assert not marker_in_view(e, cfg).any()


def test_cone_range_limits() -> None:
    """On the axis, the marker is decoded iff min_range <= distance <= max_range."""
    cfg = dataclasses.replace(MarkerConfig(), min_range_m=0.4, max_range_m=6.0, camera_height_m=0.0)
    d = np.array([0.4 * (1 - 1e-9), 0.4 * (1 + 1e-9), 3.0, 6.0 * (1 - 1e-9), 6.0 * (1 + 1e-9), 50.0])
    e = np.zeros((d.size, 3))
    e[:, 2] = -d
    np.testing.assert_array_equal(marker_in_view(e, cfg), [False, True, True, True, False, False])
    # off-axis, the full distance (not the height) counts
    e2 = np.array([[3.0, 0.0, -5.0], [3.0, 0.0, -5.3]])  # 5.83 m and 6.08 m, both about 31 deg off-axis
    np.testing.assert_array_equal(marker_in_view(e2, cfg), [True, False])


def test_detector_loses_marker_exactly_when_it_leaves_the_cone() -> None:
    """A child drifting sideways: frames stay valid until the truth leaves the cone, then stop `latency` steps later.

    The frames of each interval are tested at their own capture times (interpolated truth), so the last
    delivered frame is the last one captured inside the cone.
    """
    n, steps, h = 8, 60, 1.5
    cfg = ideal(frame_rate_min_hz=30.0, frame_rate_max_hz=30.0)
    det = detector(n, cfg, seed=11)
    lat = det.latency_steps.copy()
    half = math.radians(cfg.fov_half_angle_deg)
    speed = 0.8  # m/s
    t_exit = h * math.tan(half) / speed
    last = np.full(n, -1.0)
    for k in range(1, steps + 1):
        e = np.zeros((n, 3))
        e[:, 0] = speed * k * DT
        e[:, 2] = -h
        out = det.step(e)
        t_cap = k * DT - out.age_s
        assert np.all(t_cap[out.valid] < t_exit)
        last = np.where(out.valid, t_cap, last)
    # the last frame delivered is the last one captured before the exit (one frame period before it at most)
    assert np.all(last > t_exit - 1.0 / 30.0 - 1e-9)
    assert np.all(steps * DT - lat * DT > t_exit + DT)


def test_detector_uses_the_given_camera_axis() -> None:
    """Passing a tilted cam_axis_W to step() changes visibility exactly as marker_in_view says."""
    n = 4
    det = detector(n, ideal(latency_min_steps=0, latency_max_steps=0), seed=12)
    e = below(n)
    det.reset(np.arange(n), e)
    tilt = np.radians([0.0, 20.0, 34.9, 35.1])
    axis = np.stack([np.sin(tilt), np.zeros(n), -np.cos(tilt)], axis=1)
    out = det.step(e, axis)
    np.testing.assert_array_equal(out.valid, [True, True, True, False])


def test_same_seed_same_readings() -> None:
    """Two detectors on equal seeds deliver identical readings."""
    outs = []
    for _ in range(2):
        det = detector(50, MarkerConfig(), seed=13)
        outs.append([det.step(below(50)).e_xy_m for _ in range(15)])
    assert any(np.any(o != 0.0) for o in outs[0])
    for a, b in zip(*outs):
        np.testing.assert_array_equal(a, b)


def test_camera_height_moves_the_cone_apex_up_the_body_axis() -> None:
    """The cone starts camera_height_m above the landing-gear point: a marker just off-axis at a small gap stays in view."""
    cfg = dataclasses.replace(MarkerConfig(), camera_height_m=0.12)
    # 0.06 m below the feet, 0.05 m aside: 40 deg from the feet, 15 deg from the camera
    e = np.array([[0.05, 0.0, -0.06]])
    assert marker_in_view(e, cfg)[0]
    assert not marker_in_view(e, dataclasses.replace(cfg, camera_height_m=0.0))[0]
    # the apex follows a tilted body: camera axis tilted 20 deg about y, apex at -h * axis from the feet
    tilt = math.radians(20.0)
    axis = np.array([[math.sin(tilt), 0.0, -math.cos(tilt)]])
    apex = -0.12 * axis[0]
    target = apex + 2.0 * axis[0]  # on the optical axis, 2 m from the camera
    assert marker_in_view(target[None, :], cfg, axis)[0]


# ----------------------------------------------------------------------------- fitted model


def _fitted_cfg(**changes: float | int | str) -> MarkerConfig:
    return dataclasses.replace(MarkerConfig(), model="fitted", **changes)  # type: ignore[arg-type]


def _run(det: MarkerDetector, truth: np.ndarray, steps: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Step a reset detector ``steps`` times at a fixed truth with caller-drawn w, u; (valid, e_xy) per step."""
    g = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        w = g.standard_normal((det.slots + 1, det.n, 2))
        u = g.random((det.slots, det.n))
        r = det.step(truth, None, w, u)
        out.append((r.valid.copy(), r.e_xy_m.copy()))
    return out


def test_fitted_constant_model_reproduces_the_paper_statistics() -> None:
    """A fit with constant p_detect = 0.85 and sigma = 1.5 cm is the paper's model (0.15 dropout, 1.5 cm noise).

    Same seeds, same draws: the same frames are delivered with the same values (up to rounding); and the
    statistics are the paper's constants (binomial / std tolerances, spreads and bias walk off).
    """
    from skydock.sensors.marker_fit import constant_model

    n, steps = 4_000, 16
    truth = below(n)
    truth[:, :2] = 0.3
    paper = MarkerDetector(n, MarkerConfig(), DT, np.random.default_rng(8))
    fitted = MarkerDetector(n, _fitted_cfg(), DT, np.random.default_rng(8), fitted=constant_model(0.85, 0.015))
    for det in (paper, fitted):
        det.reset(np.arange(n), truth)
    a, b = _run(paper, truth, steps, 9), _run(fitted, truth, steps, 9)
    same = sum(int(np.sum(va == vb)) for (va, _), (vb, _) in zip(a, b, strict=True))
    assert same >= 0.9999 * n * steps
    for (va, ea), (vb, eb) in zip(a, b, strict=True):
        both = va & vb
        np.testing.assert_allclose(ea[both], eb[both], atol=1e-12)

    quiet = dict(dropout_prob_spread=0.0, noise_sigma_spread=0.0, bias_walk_sigma_m_s=0.0, camera_height_m=0.0)
    cfg = _fitted_cfg(frame_rate_min_hz=1.0 / DT, frame_rate_max_hz=1.0 / DT, **quiet)
    det = MarkerDetector(n, cfg, DT, np.random.default_rng(10), fitted=constant_model(0.85, 0.015))
    det.reset(np.arange(n), truth)
    due = delivered = 0
    errs = []
    for k, (valid, e_xy) in enumerate(_run(det, truth, steps, 11)):
        mask = k >= det.latency_steps
        due += int(mask.sum())
        delivered += int(valid[mask].sum())
        errs.append(e_xy[valid] - 0.3)
    assert abs((due - delivered) / due - 0.15) < prop_tol(0.15, due)
    err = np.concatenate(errs)
    for axis in (0, 1):
        assert abs(err[:, axis].std() - 0.015) < std_tol(0.015, err.shape[0])


def _size_dependent_model() -> object:
    """A fit whose p_detect rises with the marker's apparent size only: logit = -14 + 2.8 log2(size_px)."""
    from skydock.sensors.marker_fit import FEATURES, constant_model

    m = constant_model(0.5, 0.01)
    coef = np.zeros(len(FEATURES) + 1)
    coef[0], coef[1 + FEATURES.index("log2_size_px")] = -14.0, 2.8
    return dataclasses.replace(m, coef=coef)


def test_fitted_dropout_depends_on_height_in_a_rollout() -> None:
    """A child descending from 3.5 m to 0.5 m above the marker: the delivered fraction follows p_detect(height).

    Expected values computed by hand: size_px = 0.4 * 227.7 / d, p = 1 / (1 + exp(14 - 2.8 log2 size_px))
    (about 0.33 at 3.4 m, 0.985 at 1.0 m); camera at the control rate, no latency, no spread.
    """
    n, steps = 3_000, 60
    quiet = dict(dropout_prob_spread=0.0, noise_sigma_spread=0.0, bias_walk_sigma_m_s=0.0, camera_height_m=0.0)
    cfg = _fitted_cfg(
        frame_rate_min_hz=1.0 / DT, frame_rate_max_hz=1.0 / DT, latency_min_steps=0, latency_max_steps=0, **quiet
    )
    det = MarkerDetector(n, cfg, DT, np.random.default_rng(12), fitted=_size_dependent_model())  # type: ignore[arg-type]
    heights = np.linspace(3.5, 0.5, steps + 1)
    det.reset(np.arange(n), below(n, heights[0]))
    frac = np.zeros(steps)
    for k in range(steps):
        frac[k] = det.step(below(n, heights[k + 1])).valid.mean()
    for k in (1, steps // 2, steps - 6):
        d = heights[k + 1]
        p = 1.0 / (1.0 + math.exp(14.0 - 2.8 * math.log2(0.4 * 227.7 / d)))
        assert abs(frac[k] - p) < prop_tol(p, n), (d, frac[k], p)
    assert frac[:10].mean() < 0.5 and frac[-10:].mean() > 0.95


def test_fitted_noise_grows_with_distance_and_adds_the_bias() -> None:
    """sigma(d) = 2 mm + 5 mm/m d and a constant bias (4 mm, -3 mm): measured at 1 m and 3 m."""
    from skydock.sensors.marker_fit import constant_model

    n, steps = 4_000, 12
    quiet = dict(dropout_prob_spread=0.0, noise_sigma_spread=0.0, bias_walk_sigma_m_s=0.0, camera_height_m=0.0)
    cfg = _fitted_cfg(frame_rate_min_hz=1.0 / DT, frame_rate_max_hz=1.0 / DT, **quiet)
    fit = dataclasses.replace(constant_model(0.99, 0.002, bias_xy_m=(0.004, -0.003)), noise_b_m_per_m=0.005)
    for h in (1.0, 3.0):
        det = MarkerDetector(n, cfg, DT, np.random.default_rng(13), fitted=fit)
        det.reset(np.arange(n), below(n, h))
        err = np.concatenate([e[v] for v, e in _run(det, below(n, h), steps, 14)])
        sigma = 0.002 + 0.005 * h
        m = err.shape[0]
        for axis, bias in ((0, 0.004), (1, -0.003)):
            assert abs(err[:, axis].std() - sigma) < std_tol(sigma, m)
            assert abs(err[:, axis].mean() - bias) < Z * sigma / math.sqrt(m)


def test_fitted_model_missing_file_is_one_line_naming_it(tmp_path: object) -> None:
    from skydock.errors import SkydockError

    path = f"{tmp_path}/no_such_fit.json"
    with pytest.raises(SkydockError, match=r"no_such_fit\.json") as info:
        MarkerDetector(4, _fitted_cfg(fitted_file=path), DT, np.random.default_rng(0))
    assert "\n" not in str(info.value)


def test_fitted_model_corrupt_file_is_one_line_naming_it(tmp_path: object) -> None:
    from pathlib import Path

    from skydock.errors import SkydockError

    path = Path(f"{tmp_path}/broken_fit.json")
    path.write_text('{"kind": "skydock.marker_fit", "version": 1, "family": "qr"')
    with pytest.raises(SkydockError, match=r"broken_fit\.json") as info:
        MarkerDetector(4, _fitted_cfg(fitted_file=str(path)), DT, np.random.default_rng(0))
    assert "\n" not in str(info.value)


def test_fitted_constant_model_in_the_terminal_simulator_matches_the_paper_model(tmp_path: object) -> None:
    """The terminal simulator with model = fitted and a constant fit (p = 0.85, 1.5 cm) gives the paper's rollout.

    Same per-episode streams and the same draws; the fitted branch computes its threshold and noise
    from the fit, so identical observations show that the draw pattern is unchanged.
    """
    from skydock.config import SkydockConfig, with_overrides
    from skydock.sensors.marker_fit import constant_model
    from skydock.sim.terminal import TerminalRecoverySim

    path = constant_model(0.85, 0.015).save(f"{tmp_path}/const_fit.json")
    paper = SkydockConfig()
    fitted = with_overrides(paper, {"sensors.marker.model": "fitted", "sensors.marker.fitted_file": str(path)})
    runs = []
    for cfg in (paper, fitted):
        sim = TerminalRecoverySim(32, cfg, seed=5)
        g = np.random.default_rng(6)
        obs = [sim.reset()]
        for _ in range(120):
            obs.append(sim.step(g.uniform(-1, 1, (sim.n, 3))).obs)
        runs.append(np.stack(obs))
    np.testing.assert_array_equal(runs[0], runs[1])
