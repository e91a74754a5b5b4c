"""The exception family of Cobot IK Studio.

Every error a user can cause names the field, what was expected and what came.
"""


class CobotError(Exception):
    """Base class of every error raised on purpose by the project."""


class ScenarioError(CobotError, ValueError):
    """A scenario, parameter set or API body is not valid.

    Attributes:
        field: dotted name of the offending key, e.g. ``collision.d_s``.
    """

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(f"{field}: {message}" if field else message)


class ModelError(CobotError, ValueError):
    """A robot model cannot be built (unknown robot, joint or frame)."""


class UnknownIdError(CobotError, KeyError):
    """An obstacle or job id that does not exist."""

    def __str__(self) -> str:  # KeyError quotes its message; we want it plain
        return str(self.args[0])


class PlantError(CobotError, RuntimeError):
    """The simulated robot (the plant) cannot go on: its physics became unstable (docs/method.md §15)."""
