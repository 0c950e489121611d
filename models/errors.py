"""Errors of the process metamodel."""


class MetamodelError(ValueError):
    """Bad input to the metamodel: a wire spec or target outside the validity range, a missing model."""
