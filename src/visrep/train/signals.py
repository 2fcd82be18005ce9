"""SIGINT / SIGTERM as a stop request the training loops poll, so they can save before exiting."""

from __future__ import annotations

import signal


class StopRequest:
    """Context manager: the first signal sets ``requested``; a second one interrupts at once.

    Outside the main thread no handler can be installed and signals behave as usual.
    """

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict = {}

    def __enter__(self) -> StopRequest:
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._previous[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread
                pass
        return self

    @property
    def stop(self) -> bool:
        return self.requested

    def _handle(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
