"""Errors that name what was wrong: the source (topic or file), the field and its value."""


class DecodeError(ValueError):
    """Input that cannot be decoded. ``str()`` is the one clear message users see."""

    def __init__(self, source: str, field: str, value, expected: str):
        self.source, self.field, self.value, self.expected = source, field, value, expected
        super().__init__(f"{source}: {field} = {value}; expected {expected}")


class ConfigError(ValueError):
    """A parameter file or parameter value that cannot be used."""


class BadInput:
    """Counts bad input by "source field" and says each kind once in one clear line (then at every
    100th), through ``say`` (a logger's ``error``, or ``print`` to stderr). Thread-safe."""

    def __init__(self, say=None):
        import threading
        from collections import Counter

        self.say = say or (lambda text: print(text, file=__import__("sys").stderr))
        self.counts: Counter = Counter()
        self._lock = threading.Lock()

    def snapshot(self) -> dict:
        with self._lock:
            return dict(self.counts)

    def report(self, exc: Exception, source: str) -> None:
        field = exc.field if isinstance(exc, DecodeError) else type(exc).__name__
        key = f"{exc.source if isinstance(exc, DecodeError) else source} {field}"
        with self._lock:
            self.counts[key] += 1
            n = self.counts[key]
        if n == 1 or n % 100 == 0:
            text = str(exc) if isinstance(exc, DecodeError) else f"{source}: {type(exc).__name__}: {exc}"
            self.say(f"bad input dropped ({n} so far): {text}")
