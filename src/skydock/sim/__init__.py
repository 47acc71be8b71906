"""Worlds that produce measurements and consume velocity references."""
