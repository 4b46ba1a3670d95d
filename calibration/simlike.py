"""``nlk simulate PROFILE --like LOG``: drive a profile over a log's road and speed trace."""

from .closedloop import simulate_like

__all__ = ["simulate_like"]
