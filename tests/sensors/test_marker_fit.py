"""Fitted marker model: logistic and noise fits recover known parameters, features, JSON round trip, bad files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from skydock.errors import SkydockError
from skydock.sensors.marker_fit import (
    FEATURES,
    FittedMarkerModel,
    constant_model,
    fit_logistic,
    fit_noise_line,
    geometry_features,
    load_fitted_model,
    shipped_fit_path,
)


def test_logistic_fit_recovers_known_coefficients() -> None:
    """Bernoulli draws from p = sigmoid(0.5 + 2 x1 - 1 x2): the fitted probabilities match the true ones."""
    g = np.random.default_rng(0)
    n = 40_000
    X = g.normal(size=(n, 2)) * np.array([1.0, 2.0]) + np.array([0.0, 1.0])
    eta = 0.5 + 2.0 * X[:, 0] - 1.0 * X[:, 1]
    y = (g.random(n) < 1.0 / (1.0 + np.exp(-eta))).astype(float)
    coef, mean, scale, info = fit_logistic(X, y, ridge=0.0)
    slopes = coef[1:] / scale  # back to raw units
    intercept = coef[0] - np.sum(coef[1:] * mean / scale)
    assert slopes == pytest.approx([2.0, -1.0], abs=0.06)
    assert intercept == pytest.approx(0.5, abs=0.06)
    assert info["iterations"] < 30


def test_logistic_fit_survives_a_separating_feature() -> None:
    """A feature that separates the classes (out of view: never detected) gives finite coefficients (ridge)."""
    g = np.random.default_rng(1)
    x = g.uniform(-1, 1, 2000)
    y = (x > 0).astype(float)
    coef, _, _, _ = fit_logistic(x[:, None], y)
    assert np.all(np.isfinite(coef))
    z = (np.array([-0.5, 0.5]) - x.mean()) / x.std()
    p = 1.0 / (1.0 + np.exp(-(coef[0] + coef[1] * z)))
    assert p[0] < 0.05 and p[1] > 0.95


def test_noise_line_recovers_a_plus_b_d() -> None:
    """Per-axis Gaussian errors with sigma = 4 mm + 6 mm/m d (plus 2 % gross outliers): a, b within a few %."""
    g = np.random.default_rng(2)
    n = 30_000
    d = g.uniform(0.5, 3.5, n)
    sigma = 0.004 + 0.006 * d
    err = g.normal(size=(n, 2)) * sigma[:, None] + np.array([0.003, -0.002])
    out = g.random(n) < 0.02
    err[out] += g.normal(size=(out.sum(), 2)) * 0.5  # flipped poses, far off
    a, b, rows = fit_noise_line(d, err)
    assert a == pytest.approx(0.004, abs=0.0006)
    assert b == pytest.approx(0.006, abs=0.0004)
    assert sum(r["count"] for r in rows) == n


def test_geometry_features_at_a_known_geometry() -> None:
    """On axis at 2 m: size 0.4 * 228 / 2 = 45.6 px; the half-diagonal 8.05 deg fits inside 27.8 deg (margin 0)."""
    kw = dict(focal_px=228.0, marker_size_m=0.4, exposure_s=0.004, fov_ref_deg=27.8, fov_diag_deg=41.7)
    X = geometry_features(np.array([2.0]), np.array([0.0]), np.array([1.0]), np.array([0.5]), 2.0, **kw)
    size_px = 0.4 * 228.0 / 2.0
    assert X[0, FEATURES.index("log2_size_px")] == pytest.approx(math.log2(size_px))
    assert X[0, FEATURES.index("log2_size_px_sq")] == pytest.approx(math.log2(size_px) ** 2)
    assert X[0, FEATURES.index("edge_margin_deg")] == 0.0
    # 228 * 0.004 * 1 / 2 = 0.456 px across, + 22.8 * 0.004 * 0.5 / 2 = 0.0228 px of scale change
    assert X[0, FEATURES.index("blur_px")] == pytest.approx(0.456 + 0.0228)
    assert X[0, FEATURES.index("log_illum")] == pytest.approx(math.log(2.0))
    # 25 deg off axis: 25 + 8.05 - 27.8 = 5.25 deg outside the inscribed cone
    X = geometry_features(np.array([2.0]), np.array([math.radians(25.0)]), 0.0, 0.0, 1.0, **kw)
    half_diag = math.degrees(math.atan(0.4 / math.sqrt(2.0) / 2.0))
    assert X[0, FEATURES.index("edge_margin_deg")] == pytest.approx(27.8 - 25.0 - half_diag)
    assert X[0, FEATURES.index("edge_margin_diag_deg")] == 0.0  # inside the image diagonal's cone
    X = geometry_features(np.array([2.0]), np.array([math.radians(40.0)]), 0.0, 0.0, 1.0, **kw)
    assert X[0, FEATURES.index("edge_margin_diag_deg")] == pytest.approx(41.7 - 40.0 - half_diag)


def test_relative_geometry_distance_angle_and_velocity_split() -> None:
    m = constant_model(0.5, 0.01)
    c = np.array([[0.0, 1.0, -1.0]])  # 45 deg off the down axis, sqrt(2) m away
    v = np.array([[0.0, 0.0, 1.0]])  # 1 m/s up: half along the line of sight (away), half across
    d, off, vp, va = m.relative_geometry(c, None, v)
    assert d[0] == pytest.approx(math.sqrt(2.0))
    assert off[0] == pytest.approx(math.pi / 4)
    assert vp[0] == pytest.approx(math.sqrt(0.5))
    assert va[0] == pytest.approx(math.sqrt(0.5))


def fitted_example() -> FittedMarkerModel:
    k = len(FEATURES)
    return FittedMarkerModel(
        family="apriltag",
        coef=np.linspace(-1.0, 1.0, k + 1),
        feature_mean=np.arange(k, dtype=float),
        feature_scale=np.full(k, 2.0),
        focal_px=227.7,
        marker_size_m=0.4,
        exposure_s=0.004,
        fov_ref_deg=27.8,
        fov_diag_deg=41.7,
        noise_a_m=0.002,
        noise_b_m_per_m=0.004,
        bias_xy_m=np.array([0.001, -0.002]),
        frames=123,
        fitted_ranges={"height_m": [0.3, 3.5]},
    )


def test_save_load_round_trip(tmp_path: Path) -> None:
    m = fitted_example()
    path = m.save(tmp_path / "fit.json")
    back = FittedMarkerModel.load(path)
    d, off = np.array([0.7, 1.5, 3.0]), np.array([0.0, 0.2, 0.4])
    np.testing.assert_array_equal(back.p_detect(d, off, 0.3, 0.1, 1.4), m.p_detect(d, off, 0.3, 0.1, 1.4))
    np.testing.assert_array_equal(back.noise_sigma_m(d), m.noise_sigma_m(d))
    np.testing.assert_array_equal(back.bias_xy_m, m.bias_xy_m)
    assert back.family == "apriltag" and back.frames == 123
    raw = json.loads(path.read_text())
    assert raw["version"] == 1 and raw["paper"]["dropout_prob"] == 0.15
    assert [f["name"] for f in raw["features"]] == list(FEATURES)


def test_noise_sigma_is_a_plus_b_d() -> None:
    m = fitted_example()
    np.testing.assert_allclose(m.noise_sigma_m(np.array([1.0, 3.0])), [0.006, 0.014])


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ("{not json", "cannot be read as JSON"),
        ("[1, 2]", "not a JSON object"),
        ('{"kind": "skydock.marker_fit", "version": 99}', "schema version"),
        ('{"kind": "something else"}', "kind"),
        ('{"kind": "skydock.marker_fit", "version": 1}', "missing field"),
    ],
)
def test_corrupt_file_gives_one_line_naming_it(tmp_path: Path, content: str, needle: str) -> None:
    path = tmp_path / "bad_fit.json"
    path.write_text(content)
    with pytest.raises(SkydockError) as info:
        FittedMarkerModel.load(path)
    msg = str(info.value)
    assert str(path) in msg and needle in msg and "\n" not in msg


def test_missing_file_gives_one_line_naming_it(tmp_path: Path) -> None:
    path = tmp_path / "nowhere.json"
    with pytest.raises(SkydockError, match=r"nowhere\.json"):
        load_fitted_model(str(path), "qr")


@pytest.mark.parametrize("family", ["qr", "apriltag", "aruco"])
def test_shipped_fits_load(family: str) -> None:
    path = shipped_fit_path(family)
    if not path.exists():
        pytest.skip(f"no shipped fit for {family} yet")
    m = load_fitted_model("", family)
    assert m.family == family and m.frames >= 10_000
    p = m.p_detect(np.array([1.5]), np.array([0.0]))
    assert 0.0 < p[0] <= 1.0
