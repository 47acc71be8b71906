"""Seeding: one generator per named component, derived from one campaign seed.

Never use the global RNG. ``component_rng(seed, "marker")`` always gives the same stream
for the same seed and name, independent of every other component's stream, so adding a
component or drawing more from one never shifts another.
"""

from __future__ import annotations

import zlib
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import numpy as np

# Disjoint seed spaces for the three uses of randomness in a study.
SEED_SPACE_TRAIN = 0
SEED_SPACE_TUNE = 1
SEED_SPACE_EVAL = 2
SEED_SPACE_CHECKPOINT = 3  # checkpoint evaluation during training: independent of the held-out set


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
