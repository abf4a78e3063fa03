"""The one error type users see: a bad input reported as one line on stderr, exit code 2."""


class InputError(Exception):
    """Bad input (file, geometry, parameter). The CLI prints ``slc: <message>`` and exits 2."""
