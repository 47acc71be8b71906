"""Per-episode counter-based streams (skydock.rng): distributions, independence, and identity by index."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skydock.rng import (
    EpisodeStreams,
    NoiseBlock,
    RowStream,
    counter_words,
    episode_keys,
    stream_key,
    words_to_normal32,
    words_to_normal64,
    words_to_uniform32,
    words_to_uniform64,
)

N = 200_000
Z = 5.0  # standard errors allowed


def _words(n: int = N, seed: int = 1) -> np.ndarray:
    keys = episode_keys(stream_key(seed, "test"), np.arange(n // 100))
    return counter_words(keys[:, None], np.arange(100)[None, :]).ravel()


def _check_uniform(u: np.ndarray) -> None:
    assert u.min() >= 0.0 and u.max() < 1.0
    se = math.sqrt(1 / 12 / u.size)
    assert abs(u.mean() - 0.5) < Z * se
    assert abs(u.var() - 1 / 12) < Z * math.sqrt(1 / 180 / u.size)
    counts = np.bincount(np.minimum((u * 20).astype(int), 19), minlength=20)
    chi2 = float(((counts - u.size / 20) ** 2 / (u.size / 20)).sum())
    assert chi2 < 19 + Z * math.sqrt(2 * 19)  # chi-square, 19 degrees of freedom


def _check_normal(z: np.ndarray) -> None:
    z = z.astype(np.float64)
    assert abs(z.mean()) < Z / math.sqrt(z.size)
    assert abs(z.var() - 1.0) < Z * math.sqrt(2 / z.size)
    assert abs((z**4).mean() - 3.0) < Z * math.sqrt(96 / z.size)  # kurtosis of a normal
    # bins of the standard normal CDF
    inner = [-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0]
    edges = np.array([-np.inf, *inner, np.inf])
    cdf = np.array([0.0, *(0.5 * (1 + math.erf(e / math.sqrt(2))) for e in inner), 1.0])
    expected = np.diff(cdf) * z.size
    counts = np.histogram(z, bins=edges)[0]
    chi2 = float(((counts - expected) ** 2 / expected).sum())
    assert chi2 < 7 + Z * math.sqrt(14)


def test_uniforms_and_normals_have_their_distributions() -> None:
    x = _words()
    _check_uniform(words_to_uniform32(x).ravel())
    _check_uniform(words_to_uniform64(x))
    _check_normal(words_to_normal32(x).ravel())
    _check_normal(words_to_normal64(x[: N // 2], x[N // 2 :]).ravel())


def test_neighbouring_values_episodes_and_streams_are_uncorrelated() -> None:
    keys = episode_keys(stream_key(3, "a"), np.arange(2000))
    u = words_to_uniform64(counter_words(keys[:, None], np.arange(64)[None, :]))
    se = 1.0 / math.sqrt(u.size)
    c = lambda a, b: float(np.corrcoef(a.ravel(), b.ravel())[0, 1])  # noqa: E731
    assert abs(c(u[:, 1:], u[:, :-1])) < Z * se  # consecutive counters
    assert abs(c(u[1:], u[:-1])) < Z * se  # consecutive episodes
    other = words_to_uniform64(counter_words(episode_keys(stream_key(3, "b"), np.arange(2000))[:, None], np.arange(64)))
    assert abs(c(u, other)) < Z * se  # two streams of the same episodes
    seed4 = words_to_uniform64(counter_words(episode_keys(stream_key(4, "a"), np.arange(2000))[:, None], np.arange(64)))
    assert abs(c(u, seed4)) < Z * se  # another campaign seed


def test_row_stream_draws_depend_on_the_episode_only() -> None:
    a = RowStream(5, 7, "initial", 2)
    a.start(np.arange(5), np.array([10, 11, 12, 13, 14]))
    a.bind(np.arange(5))
    ref = a.random((5, 3)), a.standard_normal((5, 2)), a.integers(2, 6, 5)
    b = RowStream(3, 7, "initial", 2)
    b.start(np.arange(3), np.array([14, 12, 10]))  # other rows, other order, fewer
    b.bind(np.array([2, 0]))  # draw for episodes 10 and 14 first
    u2 = b.random((2, 3))
    np.testing.assert_array_equal(u2, ref[0][[0, 4]])
    b.bind(np.array([1]))
    np.testing.assert_array_equal(b.random((1, 3)), ref[0][[2]])
    b.bind(np.array([2, 0, 1]))
    np.testing.assert_array_equal(b.standard_normal((3, 2)), ref[1][[0, 4, 2]])
    ints = b.integers(2, 6, 3)
    np.testing.assert_array_equal(ints, ref[2][[0, 4, 2]])
    assert ints.min() >= 2 and ints.max() <= 5
    with pytest.raises(ValueError, match="bound rows"):
        b.random((2, 3))
    with pytest.raises(ValueError, match=">= 0"):
        b.start(np.arange(1), np.array([-1]))


def _plan(n: int) -> list[NoiseBlock]:
    return [
        NoiseBlock("g", "normal", (2, n, 3), 1),
        NoiseBlock("r", "normal", (n,), 0),
        NoiseBlock("r", "uniform", (n,), 0),
        NoiseBlock("m", "uniform", (3, n), 1),
    ]


def _row(blocks: list[np.ndarray], plan: list[NoiseBlock], r: int) -> list[np.ndarray]:
    return [np.take(b, r, axis=p.row_axis) for b, p in zip(blocks, plan)]


@pytest.mark.parametrize("threaded", [False, True])
def test_step_noise_of_an_episode_is_the_same_in_any_batch_row_and_thread_mode(threaded: bool) -> None:
    big = EpisodeStreams(6, 5, 2, (), _plan(6), np.float32, threaded=threaded)
    big.start(np.arange(6), np.arange(6))
    small = EpisodeStreams(2, 5, 2, (), _plan(2), np.float32)
    small.start(np.arange(2), np.array([4, 1]))
    try:
        for step in range(5):
            if step == 3:  # episode 7 starts in row 0 of the big world and row 1 of the small one
                big.start(np.array([0]), np.array([7]))
                small.start(np.array([1]), np.array([7]))
            a, b = big.take(), small.take()
            assert [x.shape for x in a] == [(2, 6, 3), (6,), (6,), (3, 6)] and a[0].dtype == np.float32
            for x, y in zip(_row(a, big.plan, 4), _row(b, small.plan, 0)):
                np.testing.assert_array_equal(x, y)
            if step >= 3:
                for x, y in zip(_row(a, big.plan, 0), _row(b, small.plan, 1)):
                    np.testing.assert_array_equal(x, y)
            else:
                for x, y in zip(_row(a, big.plan, 1), _row(b, small.plan, 1)):
                    np.testing.assert_array_equal(x, y)
        # a fresh stream of episode 7 replays from its step 0: different from episode 7's step 2 above
        fresh = EpisodeStreams(1, 5, 2, (), _plan(1), np.float32)
        fresh.start(np.arange(1), np.array([7]))
        first = fresh.take()
        assert not np.array_equal(first[0], a[0][:, :1])
    finally:
        big.close()


def test_step_noise_kernel_values_have_their_distributions() -> None:
    """The per-step values (numba kernel, float32 arithmetic) of 2000 episodes x 50 steps."""
    n = 2000
    s = EpisodeStreams(
        n, 3, 2, (), [NoiseBlock("a", "normal", (n, 3), 0), NoiseBlock("b", "uniform", (2, n), 1)], np.float64
    )
    s.start(np.arange(n), np.arange(n))
    z, u = [], []
    for _ in range(50):
        a, b = s.take()
        z.append(a.ravel())
        u.append(b.ravel())
    _check_normal(np.concatenate(z))
    _check_uniform(np.concatenate(u))
