"""The one error type of the geometry core."""


class GeometryError(ValueError):
    """Input that cannot give a meaningful geometric result; the message says why."""
