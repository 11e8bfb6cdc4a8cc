"""Authentication and authorisation errors.

One root, mapped to HTTP by the app's single error handler::

    AuthError
    ├── InvalidToken   401: no token, a malformed header, an unknown or revoked token
    └── Forbidden      403: a valid principal without the role the action needs
"""

from __future__ import annotations


class AuthError(Exception):
    """Root of the auth errors; `status_code` is the HTTP status to answer with."""

    status_code: int = 401

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class InvalidToken(AuthError):
    """The request carries no usable credential."""

    status_code = 401


class Forbidden(AuthError):
    """The credential is valid but does not allow this action."""

    status_code = 403
