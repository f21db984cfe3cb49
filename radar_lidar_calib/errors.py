"""Errors that name what was wrong: the source (topic or file), the field and its value."""


class DecodeError(ValueError):
    """Input that cannot be decoded. ``str()`` is the one clear message users see."""

    def __init__(self, source: str, field: str, value, expected: str):
        self.source, self.field, self.value, self.expected = source, field, value, expected
        super().__init__(f"{source}: {field} = {value}; expected {expected}")


class ConfigError(ValueError):
    """A parameter file or parameter value that cannot be used."""


#: s: bad input within this long ago puts a node's /diagnostics status at WARN (RECENT_BAD_INPUT)
RECENT_BAD_INPUT = 10.0


class BadInput:
    """Counts bad input by "source field" and says each kind once in one clear line (then at every
    100th), through ``say`` (a logger's ``error``, or ``print`` to stderr); remembers when each kind
    came last (``clock``: s, monotonic) for :meth:`recent`. Thread-safe."""

    def __init__(self, say=None, clock=None):
        from collections import Counter
        import threading
        import time

        self.say = say or (lambda text: print(text, file=__import__("sys").stderr))
        self.clock = clock or time.monotonic
        self.counts: Counter = Counter()
        self.last: dict[str, tuple[float, str]] = {}  # key -> (clock, message) of its latest
        self._lock = threading.Lock()

    def snapshot(self) -> dict:
        with self._lock:
            return dict(self.counts)

    def recent(self, window: float = RECENT_BAD_INPUT) -> list[str]:
        """One line per kind of bad input dropped within the last ``window`` s, newest first: its
        latest message (topic, field, value) and how many of that kind so far."""
        now = self.clock()
        with self._lock:
            items = sorted(((t, text, self.counts[key]) for key, (t, text) in self.last.items() if now - t <= window),
                           reverse=True)
        return [f"{text} ({n} so far)" for _, text, n in items]

    def report(self, exc: Exception, source: str) -> None:
        field = exc.field if isinstance(exc, DecodeError) else type(exc).__name__
        key = f"{exc.source if isinstance(exc, DecodeError) else source} {field}"
        text = str(exc) if isinstance(exc, DecodeError) else f"{source}: {type(exc).__name__}: {exc}"
        now = self.clock()
        with self._lock:
            self.counts[key] += 1
            n = self.counts[key]
            self.last[key] = (now, text)
        if n == 1 or n % 100 == 0:
            self.say(f"bad input dropped ({n} so far): {text}")
