"""Exceptions that the command line turns into one-line messages and exit statuses.

Exit statuses follow the contract: 2 bad usage or bad input, 1 a failure while running.
"""


class VidfluidError(Exception):
    """Base of every error vidfluid reports to a user (never shown as a traceback)."""

    exit_code = 1


class InputError(VidfluidError):
    """Bad input: a file that is not what it should be, a config value out of range (exit 2)."""

    exit_code = 2


class StageFileError(InputError):
    """A stage file that is missing, truncated, foreign, incomplete or of the wrong stage."""


class ConfigError(InputError):
    """A config key that is unknown, of the wrong type or out of range."""


class OutputExistsError(InputError):
    """An output already exists and may not be overwritten."""


class RunFailure(VidfluidError):
    """A failure while running, e.g. a simulation that became unstable (exit 1)."""

    exit_code = 1
