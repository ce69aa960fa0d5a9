"""The one error type that user-caused problems are raised as."""

__all__ = ["MvposeError"]


class MvposeError(ValueError):
    """Bad input from a user: a file, topic, field or parameter that is wrong.

    The message always names the offending input. The CLI prints it and exits
    non-zero; nodes log it and keep running.
    """
