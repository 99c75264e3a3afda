"""Errors raised for bad user input.

Every user-facing entry point raises :class:`InputError` with a one-line
message naming the file, key or parameter at fault and what was expected. The
command line turns it into ``dwspipe: error: <message>`` on stderr and exit
code 2, without a traceback.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad user input: a file, scene key or parameter that cannot be used.

    The message is a single line that names the culprit and what was expected.
    """

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))


class DwspipeWarning(UserWarning):
    """Warnings about degraded but usable input (e.g. no scene: pixels only)."""
