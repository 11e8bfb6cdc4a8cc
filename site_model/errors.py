"""The errors of the site model, and the one-line user error of every command line of ours.

```
ValueError
 └── SiteFileError       the site file cannot be read or does not validate (names file and field)
Exception
 └── CommandError        a command-line failure to tell the user in one line (exit status 2)
```
"""

from __future__ import annotations

__all__ = ["CommandError", "SiteFileError"]


class SiteFileError(ValueError):
    """The site file cannot be read or does not validate; the message names file and field."""


class CommandError(Exception):
    """A failure to report to the user in one line, with exit status 2.

    It lives here, beside the site model that every part imports, so that the robot agent and
    the adapters can raise it without importing the broker.
    """
