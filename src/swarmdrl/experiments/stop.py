"""Stopping on Ctrl-C, with one press: running trials finish their current iteration,
save a checkpoint and raise :class:`Interrupted`; trials not yet started do not start.

In this process Ctrl-C sets a flag (see :func:`sigint_stops`) that the training loop reads
after each iteration; the process executor's workers ignore SIGINT and read the flag its
driver sets for all of them (:func:`share`)."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

_flag: Any = threading.Event()  # a multiprocessing Event in the process executor's workers


class Interrupted(Exception):
    """A run or a group of trials stopped on request; what ran has a checkpoint."""


def requested() -> bool:
    return _flag.is_set()


def request() -> None:
    _flag.set()


def share(flag: Any) -> None:
    """In a worker process: stop when the driver sets ``flag``; Ctrl-C here is the
    driver's to handle (a terminal sends it to every process of the group)."""
    global _flag
    _flag = flag
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextmanager
def sigint_stops() -> Iterator[None]:
    """Within: Ctrl-C requests a stop instead of raising KeyboardInterrupt somewhere in
    the middle of an update. Only in the main thread (signals go there) and not where
    SIGINT is ignored (a worker of the process executor); the request is forgotten
    afterwards, so a later run in this process starts normally."""
    main = threading.current_thread() is threading.main_thread()
    if not main or signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        yield
        return
    previous = signal.signal(signal.SIGINT, lambda *_: request())
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        _flag.clear()
