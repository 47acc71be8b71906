"""Telemetry link: one vehicle broadcasts its navigation state to the other (batched).

Packets are sent every ``period_steps`` control steps; each is lost independently with
``loss_prob`` (or deterministically inside a scripted outage) and otherwise arrives
``latency_steps`` later. The receiver keeps the newest packet that has arrived; its age
is the time since that packet was *sent*. Latency and period are quantised to whole
control steps (50 ms by default): the paper's figures (10 Hz, ~0.1 s) are multiples.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from skydock.rng import RandomSource


class TelemetryLink:
    """Newest-packet receiver over a lossy, delayed broadcast for ``n`` independent links."""

    def __init__(
        self,
        n: int,
        dim: int,
        rate_hz: float,
        latency_s: float,
        loss_prob: float,
        dt_s: float,
        rng: RandomSource,
    ) -> None:
        self.n, self.dim, self.dt = n, dim, dt_s
        self.period_steps = max(1, round(1.0 / (rate_hz * dt_s)))
        self.latency_steps = max(0, round(latency_s / dt_s))
        self.loss_prob = float(loss_prob)
        self.rng = rng
        self.payload = np.zeros((n, dim))  # newest received
        self.sent_step = np.full(n, -(10**9), dtype=np.int64)  # send step of the newest received packet
        self._queue: deque[tuple[int, np.ndarray, np.ndarray]] = deque()
        self.step_count = 0

    def reset(self, idx: np.ndarray, payload: np.ndarray | None = None) -> None:
        """Rows ``idx`` start with ``payload`` received now (or with nothing received).

        Packets of these rows still in flight (sent before the reset) are dropped: they belong to the
        previous episode and would otherwise replace the reset state with an older one.
        """
        for _, _, ok in self._queue:
            ok[idx] = False
        if payload is None:
            self.sent_step[idx] = -(10**9)
        else:
            self.payload[idx] = payload
            self.sent_step[idx] = self.step_count

    def step(self, payload: np.ndarray, blocked: np.ndarray | None = None, u: np.ndarray | None = None) -> None:
        """Advance one control step; on a send step, broadcast ``payload`` (N, dim) (``blocked`` rows are lost).

        ``u`` (N,) uniforms for the packet losses may be given instead of drawn from ``rng``.
        """
        k = self.step_count
        if k % self.period_steps == 0:
            lost = (self.rng.random(self.n) if u is None else u) < self.loss_prob
            if blocked is not None:
                lost |= blocked
            self._queue.append((k, np.array(payload, dtype=float, copy=True), ~lost))
        while self._queue and self._queue[0][0] + self.latency_steps <= k:
            sent, data, ok = self._queue.popleft()
            self.payload[ok] = data[ok]
            self.sent_step[ok] = sent
        self.step_count = k + 1

    def age_s(self) -> np.ndarray:
        """(N,) age of the newest received packet (s since it was sent; huge if none)."""
        return (self.step_count - 1 - self.sent_step) * self.dt

    def up(self, timeout_s: float) -> np.ndarray:
        """(N,) bool: the newest packet is younger than ``timeout_s``."""
        return self.age_s() <= timeout_s + 1e-9


def steps_for(seconds: float, dt_s: float) -> int:
    """Whole control steps covering ``seconds`` (at least 0)."""
    return max(0, math.ceil(seconds / dt_s - 1e-9))
