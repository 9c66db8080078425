"""Where seed runs execute. A small interface so that a cluster backend (Ray) can be
added without touching the seed runner: an executor maps a picklable function over
a list of work items and returns the results in order."""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Protocol, TypeVar

T = TypeVar("T")
R = TypeVar("R")


class Executor(Protocol):
    def map(self, fn: Callable[[T], R], items: Sequence[T]) -> list[R]: ...


class SerialExecutor:
    """Runs items one after another in this process (debugging, tests)."""

    def map(self, fn: Callable[[T], R], items: Sequence[T]) -> list[R]:
        return [fn(x) for x in items]


class ProcessExecutor:
    """Runs items in up to ``workers`` fresh processes on this machine ("spawn": no
    state leaks between runs and torch's threads are not forked)."""

    def __init__(self, workers: int):
        self.workers = workers

    def map(self, fn: Callable[[T], R], items: Sequence[T]) -> list[R]:
        if len(items) <= 1 or self.workers <= 1:
            return SerialExecutor().map(fn, items)
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(min(self.workers, len(items)), mp_context=ctx) as pool:
            return list(pool.map(fn, items))


def get_executor(name: str, workers: int) -> Executor:
    """``"process"`` (default) or ``"serial"``."""
    if name == "process":
        return ProcessExecutor(workers)
    if name == "serial":
        return SerialExecutor()
    raise ValueError(f"executor: got {name!r}, allowed: 'process', 'serial'")
