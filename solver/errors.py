"""The one exception type for bad input: it names the file (or field) and the reason."""


class InputError(ValueError):
    """Invalid user input. ``source`` names the file or field, ``reason`` says what is wrong."""

    def __init__(self, source: str, reason: str):
        self.source = source
        self.reason = reason
        super().__init__(f"{source}: {reason}")
