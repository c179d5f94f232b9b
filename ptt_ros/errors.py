"""User-facing errors: the CLI prints them as one line and exits non-zero, without a traceback."""


class UserError(Exception):
    """A mistake in the user's input (a path, a file, a parameter), reported in one line."""
