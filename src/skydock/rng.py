"""Seeding: one generator per named component, derived from one campaign seed.

Never use the global RNG. ``component_rng(seed, "marker")`` always gives the same stream
for the same seed and name, independent of every other component's stream, so adding a
component or drawing more from one never shifts another.
"""

from __future__ import annotations

import zlib
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

# Disjoint seed spaces for the three uses of randomness in a study.
SEED_SPACE_TRAIN = 0
SEED_SPACE_TUNE = 1
SEED_SPACE_EVAL = 2
SEED_SPACE_CHECKPOINT = 3  # checkpoint evaluation during training: independent of the held-out set
SEED_SPACE_MISSION = 4  # mission campaigns (`skydock mission`, `render`): independent of the held-out episodes


def _key(name: str) -> int:
    return zlib.crc32(name.encode("utf-8"))


def component_rng(seed: int, name: str, space: int = SEED_SPACE_TRAIN) -> np.random.Generator:
    """Generator for component ``name`` of campaign ``seed`` in seed space ``space``."""
    ss = np.random.SeedSequence(entropy=int(seed), spawn_key=(int(space), _key(name)))
    # SFC64: the fastest of numpy's bit generators here, statistically sound for simulation.
    return np.random.Generator(np.random.SFC64(ss))


def component_rngs(seed: int, names: tuple[str, ...], space: int = SEED_SPACE_TRAIN) -> dict[str, np.random.Generator]:
    """One generator per name."""
    return {n: component_rng(seed, n, space) for n in names}


class NoisePrefetcher:
    """Draws each control step's noise blocks one step ahead, on a worker thread.

    ``plan`` lists ``(generator, kind, shape)`` with kind ``"normal"`` or ``"uniform"``.
    :meth:`take` returns the blocks for this step and starts drawing the next ones;
    numpy's generators release the GIL while filling, so the draws overlap the
    simulator's arithmetic on the second core. Every generator in the plan must be
    used by nobody else: the sequence of draws is then exactly the sequential one, and
    results do not depend on the threading.
    """

    def __init__(
        self, plan: list[tuple[np.random.Generator, str, tuple[int, ...]]], dtype: Any, threaded: bool
    ) -> None:
        self.plan = plan
        self.dtype = dtype
        self._pool: ThreadPoolExecutor | None = ThreadPoolExecutor(1, "skydock-noise") if threaded else None
        self._next: Future[list[np.ndarray]] | None = self._pool.submit(self._draw) if self._pool else None

    def _draw(self) -> list[np.ndarray]:
        return [
            g.standard_normal(shape, dtype=self.dtype) if kind == "normal" else g.random(shape, dtype=self.dtype)
            for g, kind, shape in self.plan
        ]

    def take(self) -> list[np.ndarray]:
        if self._pool is None or self._next is None:
            return self._draw()
        blocks = self._next.result()
        self._next = self._pool.submit(self._draw)
        return blocks

    def close(self) -> None:
        if self._pool is not None:
            if self._next is not None:
                self._next.cancel()
            self._pool.shutdown(wait=True)
            self._pool = None
            self._next = None


# --------------------------------------------------------------------------- per-episode streams
#
# An episode (a held-out episode, a mission trial) is defined by (campaign seed, seed space,
# index) alone: every random number it uses comes from streams keyed by its index, so it is
# the same episode whatever batch it runs in, whichever row it occupies and however many
# episodes the campaign has. The streams are counter-based: value ``c`` of stream ``name`` of
# episode ``e`` is SplitMix64's output at position ``c`` of the sequence seeded with the
# episode's key, ``mix(key_e + (c + 1) * GAMMA)`` (Steele, Lea & Flood, "Fast splittable
# pseudorandom number generators", OOPSLA 2014; the generator numpy's SeedSequence
# documentation and xoshiro's authors recommend for seeding). Each key is itself the mix of
# the stream's campaign key (from SeedSequence) and the index. Being a pure function of
# (key, counter), the numbers of every row of a batch are computed in one vectorised numpy
# pass, with no Python loop over rows and no per-row generator state beyond a key and a
# counter.

_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S32 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(32)
_S8, _S11 = np.uint64(8), np.uint64(11)
_LO32 = np.uint64(0xFFFFFFFF)
_TWO_PI = 2.0 * np.pi


def splitmix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64's output function (Stafford's Mix13) of uint64 ``x``, in place; returns ``x``."""
    with np.errstate(over="ignore"):
        x ^= x >> _S30
        x *= _M1
        x ^= x >> _S27
        x *= _M2
        x ^= x >> _S31
    return x


def stream_key(seed: int, name: str, space: int = SEED_SPACE_TRAIN) -> np.uint64:
    """The campaign key of stream ``name`` (64 bits from ``SeedSequence(seed, spawn_key=(space, crc(name)))``)."""
    ss = np.random.SeedSequence(entropy=int(seed), spawn_key=(int(space), _key(name)))
    return np.uint64(ss.generate_state(1, dtype=np.uint64)[0])


def episode_keys(base: np.uint64 | np.ndarray, episodes: np.ndarray) -> np.ndarray:
    """Keys of episodes ``episodes`` (int array) of a stream with campaign key(s) ``base``."""
    e = np.asarray(episodes, dtype=np.int64)
    if e.size and int(e.min()) < 0:
        raise ValueError("episode indices must be >= 0")
    with np.errstate(over="ignore"):
        x = np.asarray(base, dtype=np.uint64) ^ splitmix64(e.astype(np.uint64) * _GAMMA + _GAMMA)
    return splitmix64(np.array(x, dtype=np.uint64))


def counter_words(keys: np.ndarray, counters: np.ndarray) -> np.ndarray:
    """64 random bits at position ``counters`` of the streams with ``keys`` (broadcast together)."""
    with np.errstate(over="ignore"):
        x = keys + (counters.astype(np.uint64) + np.uint64(1)) * _GAMMA
    return splitmix64(np.asarray(x, dtype=np.uint64))


def words_to_uniform32(x: np.ndarray) -> np.ndarray:
    """Two float32 uniforms in [0, 1) per word (24 bits each): shape (..., 2)."""
    hi = (x >> _S32).astype(np.uint32) >> np.uint32(8)
    lo = (x & _LO32).astype(np.uint32) >> np.uint32(8)
    scale = np.float32(2.0**-24)
    return np.stack([hi.astype(np.float32) * scale, lo.astype(np.float32) * scale], axis=-1)


def words_to_normal32(x: np.ndarray) -> np.ndarray:
    """Two float32 standard normals per word (Box-Muller on its two 24-bit halves): shape (..., 2)."""
    hi = (x >> _S32).astype(np.uint32) >> np.uint32(8)
    lo = (x & _LO32).astype(np.uint32) >> np.uint32(8)
    scale = np.float32(2.0**-24)
    u1 = (hi.astype(np.float32) + np.float32(0.5)) * scale  # (0, 1): log is finite
    r = np.sqrt(np.float32(-2.0) * np.log(u1))
    a = lo.astype(np.float32) * np.float32(scale * _TWO_PI)
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)


def words_to_uniform64(x: np.ndarray) -> np.ndarray:
    """One float64 uniform in [0, 1) per word (53 bits)."""
    out: np.ndarray = (x >> _S11).astype(np.float64) * (2.0**-53)
    return out


def words_to_normal64(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Two float64 standard normals per pair of words (Box-Muller): shape (..., 2)."""
    u1 = ((a >> _S11).astype(np.float64) + 0.5) * (2.0**-53)
    u2 = (b >> _S11).astype(np.float64) * (2.0**-53)
    r = np.sqrt(-2.0 * np.log(u1))
    return np.stack([r * np.cos(_TWO_PI * u2), r * np.sin(_TWO_PI * u2)], axis=-1)


class RowStream:
    """Stream ``name`` of the episode in each of ``n`` rows, drawn like a ``numpy.random.Generator``.

    For what an episode draws when it starts (initial conditions, per-episode sensor
    parameters): the draw methods take row-first shapes ``(k, ...)`` and draw for the ``k``
    rows :meth:`bind` selected, each from its own episode's stream (a per-row counter
    advances by what the row drew). Floats are float64 (53-bit uniforms, Box-Muller normals).
    """

    def __init__(self, n: int, seed: int, name: str, space: int) -> None:
        self.name = name
        self.base = stream_key(seed, name, space)
        self.key = np.zeros(n, dtype=np.uint64)
        self.pos = np.zeros(n, dtype=np.int64)
        self.rows = np.zeros(0, dtype=np.int64)

    def start(self, rows: np.ndarray, episodes: np.ndarray) -> None:
        self.key[rows] = episode_keys(self.base, episodes)
        self.pos[rows] = 0

    def bind(self, rows: np.ndarray) -> None:
        self.rows = np.asarray(rows, dtype=np.int64)

    def _words(self, size: int | tuple[int, ...] | None, per: int) -> tuple[np.ndarray, tuple[int, ...]]:
        """(k, per * m) words for ``size`` = (k, ...) with m values per row."""
        shape = (int(size),) if isinstance(size, (int, np.integer)) else tuple(int(s) for s in (size or ()))
        k = self.rows.shape[0]
        if not shape or shape[0] != k:
            raise ValueError(f"stream {self.name!r}: shape {shape} must start with the {k} bound rows")
        m = int(np.prod(shape[1:], dtype=np.int64))
        w = per * m
        ctr = self.pos[self.rows, None] + np.arange(w, dtype=np.int64)
        self.pos[self.rows] += w
        return counter_words(self.key[self.rows, None], ctr), shape

    def random(self, size: int | tuple[int, ...], dtype: Any = np.float64) -> np.ndarray:
        x, shape = self._words(size, 1)
        return words_to_uniform64(x).reshape(shape).astype(dtype, copy=False)

    def standard_normal(self, size: int | tuple[int, ...], dtype: Any = np.float64) -> np.ndarray:
        x, shape = self._words(size, 1)
        k, m = x.shape
        h = (m + 1) // 2
        b = np.zeros((k, h), dtype=np.uint64)
        b[:, : m - h] = x[:, h:]
        z = words_to_normal64(x[:, :h], b).reshape(k, 2 * h)[:, :m]
        return z.reshape(shape).astype(dtype, copy=False)

    def integers(self, low: int, high: int, size: int | tuple[int, ...]) -> np.ndarray:
        """Integers in [low, high)."""
        u = self.random(size)
        return np.minimum(low + np.floor(u * (high - low)).astype(np.int64), high - 1)


@dataclass(frozen=True)
class NoiseBlock:
    """One block of per-step noise: ``shape`` with the rows on axis ``row_axis``, from stream ``name``."""

    name: str
    kind: str  # "normal" or "uniform"
    shape: tuple[int, ...]
    row_axis: int


class EpisodeStreams:
    """The random streams of a batched world's episodes, keyed by (seed, seed space, episode index).

    ``reset_names``: streams drawn when an episode starts (:class:`RowStream`, ``streams[name]``);
    ``plan``: the per-step noise blocks, each from its own stream, drawn by :meth:`take` for
    every row at the row's own step of its episode (step ``s`` of an episode always gets the
    same numbers). :meth:`start` begins new episodes in some rows. The next step's blocks are
    computed on a worker thread while the current step runs when ``threaded``; rows started
    since are recomputed, so the numbers never depend on the threading.
    """

    def __init__(
        self,
        n: int,
        seed: int,
        space: int,
        reset_names: tuple[str, ...],
        plan: list[NoiseBlock],
        dtype: Any,
        threaded: bool = False,
    ) -> None:
        self.n, self.seed, self.space, self.dtype = n, int(seed), int(space), dtype
        self.episode = np.full(n, -1, dtype=np.int64)
        self.reset = {name: RowStream(n, seed, name, space) for name in reset_names}
        self.plan = list(plan)
        # one stream per (block name, kind): the normal streams' word columns first, then the uniform ones
        names = list(dict.fromkeys(f"{b.name}/{b.kind}" for b in self.plan if b.kind == "normal"))
        names += list(dict.fromkeys(f"{b.name}/{b.kind}" for b in self.plan if b.kind != "normal"))
        stream_of = [names.index(f"{b.name}/{b.kind}") for b in self.plan]
        self._bases = np.array([stream_key(seed, s, space) for s in names], dtype=np.uint64)
        per = [0] * len(names)  # values per row per step of each stream
        offset = []  # each block's first value in its stream
        for b, s in zip(self.plan, stream_of):
            offset.append(per[s])
            per[s] += int(np.prod(b.shape, dtype=np.int64)) // n
        words = [(p + 1) // 2 for p in per]  # two values per 64-bit word
        first_word = np.concatenate([[0], np.cumsum(words)]).astype(np.int64)
        self._n_normal = int(sum(w for w, nm in zip(words, names) if nm.endswith("/normal")))
        self._col_stream = np.repeat(np.arange(len(names), dtype=np.int64), words)
        self._col_local = np.concatenate([np.arange(w, dtype=np.int64) for w in words] or [np.zeros(0, np.int64)])
        self._col_width = np.asarray(words, dtype=np.int64)[self._col_stream]
        # where each value goes: every block in its final C layout, one after the other in one flat buffer
        J = int(first_word[-1])
        self._base = np.full(2 * J, -1, dtype=np.int64)
        self._stride = np.zeros(2 * J, dtype=np.int64)
        self._segments: list[tuple[int, int, tuple[int, ...]]] = []
        seg = 0
        for b, s, off in zip(self.plan, stream_of, offset):
            size = int(np.prod(b.shape, dtype=np.int64))
            m = size // n
            trailing = int(np.prod(b.shape[b.row_axis + 1 :], dtype=np.int64))
            r = np.arange(m, dtype=np.int64)
            v = 2 * first_word[s] + off + r  # value index: word 2j, 2j+1 of the stream's columns
            self._base[v] = seg + (r // trailing) * n * trailing + r % trailing
            self._stride[v] = trailing
            self._segments.append((seg, seg + size, b.shape))
            seg += size
        self._size = seg
        self.keys = np.zeros((n, len(names)), dtype=np.uint64)
        self.step = np.zeros(n, dtype=np.int64)  # next step of each row's episode
        self._dirty = np.zeros(n, dtype=bool)
        self._rows = np.arange(n, dtype=np.int64)
        self._pool: ThreadPoolExecutor | None = ThreadPoolExecutor(1, "skydock-noise") if threaded else None
        self._next: Future[np.ndarray] | None = None

    def __getitem__(self, name: str) -> RowStream:
        return self.reset[name]

    def start(self, rows: np.ndarray, episodes: np.ndarray) -> None:
        """New episodes ``episodes`` in rows ``rows`` (their streams from the start); binds the rows."""
        rows = np.asarray(rows, dtype=np.int64)
        episodes = np.asarray(episodes, dtype=np.int64)
        self.episode[rows] = episodes
        for s in self.reset.values():
            s.start(rows, episodes)
        if self.keys.shape[1]:
            self.keys[rows] = episode_keys(self._bases[None, :], episodes[:, None])
        self.step[rows] = 0
        self._dirty[rows] = True
        self.bind(rows)

    def bind(self, rows: np.ndarray) -> None:
        """Rows that the reset streams draw for next."""
        for s in self.reset.values():
            s.bind(rows)

    def _fill(self, rows: np.ndarray, keys: np.ndarray, step: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Write the plan's values of ``rows`` (their stream ``keys`` at episode ``step``) into ``out``."""
        from skydock._noise_kernel import fill_noise

        fill_noise(
            rows, keys, step, self._col_stream, self._col_local, self._col_width, self._n_normal,
            self._base, self._stride, out,
        )  # fmt: skip
        return out

    def _compute(self, keys: np.ndarray, step: np.ndarray) -> np.ndarray:
        return self._fill(self._rows, keys, step, np.empty(self._size, dtype=self.dtype))

    def take(self) -> list[np.ndarray]:
        """This step's noise blocks for every row (plan order, each C-contiguous); advances every row one step."""
        if self._next is not None:
            flat = self._next.result()
            self._next = None
            dirty = np.flatnonzero(self._dirty)
            if dirty.size:  # rows started since the prefetch: their episodes' own first steps
                self._fill(dirty, self.keys, self.step, flat)
        else:
            flat = self._compute(self.keys, self.step)
        self._dirty[:] = False
        self.step += 1
        if self._pool is not None:
            self._next = self._pool.submit(self._compute, self.keys.copy(), self.step.copy())
        return [flat[a:b].reshape(shape) for a, b, shape in self._segments]

    def close(self) -> None:
        if self._pool is not None:
            if self._next is not None:
                self._next.cancel()
            self._pool.shutdown(wait=True)
            self._pool = None
            self._next = None


# What a sensor model draws from: a numpy generator, or the per-episode streams of its rows.
RandomSource = np.random.Generator | RowStream
