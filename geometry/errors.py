"""Errors of the geometry model."""


class ScanError(ValueError):
    """The file is no usable scan of one hairpin (empty, corrupt, not a wire, wrong units...).

    The message is one line that tells the user why.
    """


class NominalWireNeeded(ScanError):
    """A dimension of the wire the scan never shows whole (a scan from one side): the caller,
    who knows the wire bent, gives the nominal wire (each command says how)."""
