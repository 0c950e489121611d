"""Errors of the bending-machine plant."""


class PlantError(RuntimeError):
    """The FMU refused an input or failed; the message is the FMU's own log line."""
