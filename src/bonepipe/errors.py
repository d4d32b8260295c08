"""The error a stage raises for a problem with one bone's data."""


class BoneError(ValueError):
    """A problem with one bone's input or intermediate data (the message names the bone)."""
