"""The one exception type that the CLI turns into a one-line message and a non-zero exit."""


class ShapoError(Exception):
    """A user-facing error: bad input, a missing file, an impossible request.

    The message names the file or value and says what is wrong; the CLI prints it on one line.
    """
