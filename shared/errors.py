"""Errors the command line turns into one-line messages and exit code 2."""

__all__ = ["CrowdtrackError", "InputError"]


class CrowdtrackError(Exception):
    """Base class of the errors crowdtrack reports to users without a traceback."""

    exit_code = 1


class InputError(CrowdtrackError):
    """Bad user input: a file, an argument or a message that cannot be used.

    The message names the file (and row) or argument, the problem, and where
    possible the way out.
    """

    exit_code = 2
