"""Errors that name where bad input came from."""

from __future__ import annotations


class ConfigError(ValueError):
    """A file (profile, world, calibration, config) is unusable; says which file, field and why."""

    def __init__(self, source: str, field: str, reason: str) -> None:
        self.source = str(source)
        self.field = field
        self.reason = reason
        super().__init__(f"{self.source}: {field}: {reason}")
