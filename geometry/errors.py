"""Errors of the geometry model."""


class ScanError(ValueError):
    """The file is no usable scan of one hairpin (empty, corrupt, not a wire, wrong units...).

    The message is one line that tells the user why.
    """
