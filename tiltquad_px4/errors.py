"""The one exception type for user mistakes (bad files, bad options)."""

__all__ = ["UserError"]


class UserError(Exception):
    """A problem the user can fix; the CLI prints the message and exits with status 2.

    The message should name the file, line or field at fault.
    """
