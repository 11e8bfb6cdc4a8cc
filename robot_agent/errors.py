"""The one exception root of `robot_agent`.

Every error raised on purpose by this package derives from `RobotAgentError`::

    RobotAgentError
    ├── ScanError          a scan is malformed (shape, length, types): not a lost pose, a bug
    ├── MapFormatError     a point-cloud map file cannot be read or does not validate
    ├── GeometryError      a floor geometry file cannot be read or does not validate
    ├── ElevatorGeometryError
    │                      an elevator's waypoints cannot define its door and car
    ├── LogFormatError     a CARMEN laser log cannot be parsed
    └── SensesError        a robot's senses were given an unknown floor or elevator, or a
                           pose, odometry, door fraction or people array that is malformed


    ├── PlanningError      no path: the start or goal is in an obstacle or off the grid, or
    │                      no free way joins them
    └── MissionError       a mission file cannot be read, does not validate or cannot be
                           planned on the site (the message names the step and the field)

    LogWarning (a UserWarning)  a laser log was read, but not all of it or not as it says

A scan that is well formed but useless (empty, all NaN, all at maximum range) is not an error:
`robot_agent.icp.localise` returns a lost result with its reason instead.
"""

from __future__ import annotations

__all__ = [
    "ElevatorGeometryError",
    "GeometryError",
    "LogFormatError",
    "LogWarning",
    "MapFormatError",
    "MissionError",
    "PlanningError",
    "RobotAgentError",
    "ScanError",
    "SensesError",
]


class RobotAgentError(Exception):
    """Root of the errors raised by `robot_agent`."""


class ScanError(RobotAgentError, ValueError):
    """A scan is malformed: wrong shape, mismatched lengths, non-numeric values."""


class MapFormatError(RobotAgentError, ValueError):
    """A point-cloud map file cannot be read or does not validate; the message names the file."""


class GeometryError(RobotAgentError, ValueError):
    """A floor geometry file cannot be read or does not validate; the message names the file."""


class ElevatorGeometryError(RobotAgentError, ValueError):
    """An elevator's waypoints and sizes cannot define a door and a car."""


class LogFormatError(RobotAgentError, ValueError):
    """A CARMEN log line cannot be parsed; the message names the line."""


class SensesError(RobotAgentError, ValueError):
    """A robot's senses (`robot_agent.senses`) were given an unknown floor or elevator, or a
    malformed pose, odometry, door fraction or people array; the message says which."""


class PlanningError(RobotAgentError, ValueError):
    """No path can be planned: the start or the goal is off the grid or in an (inflated)
    obstacle, or no free way joins them."""


class MissionError(RobotAgentError, ValueError):
    """A mission file cannot be read, does not validate, or cannot be planned on the site.

    The message names the file and ``steps.<index>.<field>``; `step` is that index (from 0,
    as in the file's list; None for a problem outside the steps) and `field` the field.
    """

    def __init__(self, message: str, *, step: int | None = None, field: str | None = None):
        super().__init__(message)
        self.step = step
        self.field = field


class LogWarning(UserWarning):
    """A laser log was read with a guess or a loss: a cut last line skipped, a no-return value
    inferred from the readings."""
