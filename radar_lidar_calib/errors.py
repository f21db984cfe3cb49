"""Errors that name what was wrong: the source (topic or file), the field and its value."""


class DecodeError(ValueError):
    """Input that cannot be decoded. ``str()`` is the one clear message users see."""

    def __init__(self, source: str, field: str, value, expected: str):
        self.source, self.field, self.value, self.expected = source, field, value, expected
        super().__init__(f"{source}: {field} = {value}; expected {expected}")


class ConfigError(ValueError):
    """A parameter file or parameter value that cannot be used."""
