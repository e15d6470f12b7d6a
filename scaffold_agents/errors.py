"""Errors a user can cause and fix: the CLI prints them as one line, never a traceback."""


class UserError(Exception):
    """A problem with what the user gave us (arguments, a file, the environment)."""
