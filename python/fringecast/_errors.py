"""The exceptions of fringecast (raised by the native module with the library's messages)."""


class FringecastError(Exception):
    """Base class of every error fringecast raises."""


class InvalidInputError(FringecastError, ValueError):
    """Bad input: wrong dtype, shape or layout of an array, an invalid file's contents, a
    parameter out of range, or a calibration that does not fit the capture."""


class FileError(FringecastError, OSError):
    """A file or folder that cannot be read or written."""
