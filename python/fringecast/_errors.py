"""The exceptions of fringecast (raised by the native module with the library's messages)."""


class FringecastError(Exception):
    """Base class of every error fringecast raises."""


class InvalidInputError(FringecastError, ValueError):
    """Bad input: wrong dtype, shape or layout of an array, an invalid file's contents, a
    parameter out of range, or a calibration that does not fit the capture."""


class FileError(FringecastError, OSError):
    """A file or folder that cannot be read or written."""


class StreamError(FringecastError, ConnectionError):
    """A live stream (fringecast.Live) that cannot be reached, is not a fringecast stream,
    refused the token, or ended (the server closed it or the stream went down)."""


class StreamTimeout(StreamError, TimeoutError):
    """No answer from a live stream within the timeout (the stream itself may go on)."""
