"""The error every reader raises for bad input: one message naming the file, where, and why."""


class ReaderError(ValueError):
    """A raw file cannot be read; the message names the file, the byte offset or line, and the reason."""
