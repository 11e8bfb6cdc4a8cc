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


class LogWarning(UserWarning):
    """A laser log was read with a guess or a loss: a cut last line skipped, a no-return value
    inferred from the readings."""
