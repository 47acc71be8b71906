"""Episode outcomes, recorded per episode and never silently dropped."""

from __future__ import annotations

from enum import IntEnum


class Outcome(IntEnum):
    RUNNING = 0  # episode not finished
    SUCCESS = 1  # captured inside the envelope
    GATE_TIMEOUT = 2  # time limit reached without docking (truncation)
    LEFT_DECK = 3  # left the recovery region, or below deck level outside the deck
    CRASH = 4  # touchdown outside the capture envelope (hard or offset contact)
    NUMERICAL_FAULT = 5  # non-finite state

    @property
    def label(self) -> str:
        return self.name.lower()


TERMINAL_FAILURES = (Outcome.LEFT_DECK, Outcome.CRASH, Outcome.NUMERICAL_FAULT)
