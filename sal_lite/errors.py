"""Errors a user can fix (bad input), and the exception types the CLI reports in one line.

Library code raises these (never ``SystemExit``) with a message of the form
``"<file or option>: expected <what>, got <actual>"``; ``python -m sal_lite`` prints
``error: <message>`` and exits 2 for them (``--debug`` or ``SAL_DEBUG=1``: the traceback).
Any other exception (``RuntimeError``, ``AssertionError``, ``KeyError``, ...) is a bug or
an internal failure and keeps its traceback.
"""
from __future__ import annotations


class UserError(RuntimeError):
    """Bad input or a refused request (an existing checkpoint, changed hyper-parameters)
    that is not a ``ValueError`` / ``OSError`` already; the message says what to change.

    A ``RuntimeError`` subclass, so code that caught the older ``RuntimeError`` still does."""


class ScanIndexError(UserError, IndexError):
    """A scan index or id that the sequence does not have (an ``IndexError`` too, so code
    that indexes a sequence like a list keeps working)."""


class Interrupted(Exception):
    """A run stopped by SIGINT / SIGTERM between two items (nothing half-written); the
    message says what was written and how to go on. ``python -m sal_lite`` prints it as
    one line and exits 128 + ``signum`` (130 for SIGINT, 143 for SIGTERM)."""

    def __init__(self, signum: int, message: str):
        super().__init__(message)
        self.signum = signum


#: exception types reported as ``error: <message>`` without a traceback
#: (``json.JSONDecodeError`` is a ``ValueError``; ``FileExistsError`` is an existing output).
USER_ERRORS: tuple[type[BaseException], ...] = (
    UserError, ValueError, FileNotFoundError, FileExistsError, NotADirectoryError,
    IsADirectoryError, PermissionError)
