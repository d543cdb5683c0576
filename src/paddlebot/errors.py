"""The package's input error, in a module of its own so that the CLI can catch it without loading
pydantic (``paddlebot --help`` stays fast)."""

from __future__ import annotations

__all__ = ["ConfigError"]


class ConfigError(ValueError):
    """Invalid configuration; the message names the field, the value and the allowed range."""
