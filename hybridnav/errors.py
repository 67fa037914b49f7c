"""The one exception family a user can cause.

Everything a user hands in (a scenario, a state file, a checkpoint, a command argument) that is
wrong raises :class:`HybridnavError` (or a subclass) with a message naming what is wrong and what
is allowed.  The CLI prints it on one line and exits with status 2; the web UI shows it as a
notification and keeps running.
"""


class HybridnavError(ValueError):
    """A user-facing error: bad input, refused command, unusable file."""


class ConfigError(HybridnavError):
    """A scenario field (or override) that is missing, unknown or out of range."""
