"""Typed errors shared by the brain and the Avatar.

Each error carries what a caller needs to build a good message or an HTTP 4xx body: the field
(with the index of the offending element when the input was an array), the value and the bound.
"""

from __future__ import annotations


class KinematicsError(ValueError):
    """A limb configuration or hand point that the limb cannot take."""

    def __init__(self, field: str, value: object, bound: object, reason: str) -> None:
        self.field = field
        self.value = value
        self.bound = bound
        self.reason = reason
        super().__init__(f"{field}: {reason}")


class UnreachableError(KinematicsError):
    """A hand point outside the annulus |ρ − l| ≤ ‖xh‖ ≤ ρ + l."""


class JointLimitError(KinematicsError):
    """A joint angle outside its limits from the settings."""


class SettingsError(ValueError):
    """A settings or scenario file that cannot be used; the message names file, key and reason."""
