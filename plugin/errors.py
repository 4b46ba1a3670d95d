"""Error types shared by all NLK parts.

Every error a user can cause (bad file, bad value, bad option) is an :class:`NLKError`
whose message is one line saying what is wrong, where, and how to fix it. The command
line prints that line and exits with status 2.
"""


class NLKError(Exception):
    """A user-facing error with a one-line message (what, where, how to fix)."""


class ProfileError(NLKError, ValueError):
    """A driver profile file or value is invalid."""


class RoadError(NLKError, ValueError):
    """A reference line (lane centre polyline) cannot be used."""


class SettingError(NLKError, ValueError):
    """An environment setting (e.g. ``NLK_THREADS``) is invalid."""
