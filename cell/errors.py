"""The user-facing error of every layer above the devices: bad input from the user (a missing or
malformed file, an unknown name, an impossible request). The command line prints its message on
one line and exits with 2; the message names the file, field or value."""

from __future__ import annotations


class UserError(Exception):
    """Bad input from the user: a missing file, an unknown name, an impossible request."""
