"""The one error type for bad user input.

Every module raises :class:`InputError` when what it was given cannot be used
(a missing file, a NaN, an impossible option). The command line turns it into a
one-line message on stderr and exit status 2; Python callers can catch it as a
``ValueError``.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input, with a one-line message naming the input and the problem."""

    def __init__(self, message: str):
        # Keep the message on one line whatever the caller passed.
        super().__init__(" ".join(str(message).split()))
