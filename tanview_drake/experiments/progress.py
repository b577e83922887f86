"""A small progress bar: drawn on a terminal, silent when output is not a terminal."""
import sys
import time


class Progress:
    def __init__(self, total: float, label: str = "", stream=None, width: int = 30):
        self.total, self.label, self.width = float(total), label, width
        self.stream = stream or sys.stderr
        self.enabled = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0 = time.perf_counter()
        self._last = -1.0

    def update(self, done: float, note: str = "") -> None:
        if not self.enabled:
            return
        frac = 0.0 if self.total <= 0 else min(1.0, done / self.total)
        now = time.perf_counter()
        if now - self._last < 0.1 and frac < 1.0:
            return
        self._last = now
        bar = "#" * int(frac * self.width)
        self.stream.write(f"\r{self.label} [{bar:<{self.width}}] {100 * frac:5.1f}% "
                          f"{now - self.t0:6.1f}s {note:<24}")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
