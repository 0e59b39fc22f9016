"""Independent lockstep flights flown at once (docs/testing.md, "Wall time"): a module fixture flies the
flights of the module's selected tests together, a few at a time, and each test judges its own.

A lockstep flight is exact whatever the scheduling of its processes, and one keeps only about half a core
busy (its simulator and autopilot wait for each other over the wire), so two at once on a 2-core machine
take little more wall time than one. What a flight's ground station commands is timed on simulation time
as the station sees it (support.mission.fly_mission), as on any loaded machine. The fixture returns once
every flight has ended: nothing flies while the module's real-time tests run.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Generic, TypeVar

import pytest

T = TypeVar("T")

# Flights at a time: each stack keeps about half a core busy, and every flight's ground station parses its
# telemetry (several times real time in lockstep) in this process, under one interpreter lock.
WORKERS = 2


class FlownAtOnce(Generic[T]):
    """The outcomes of flights flown together: ``[name]`` is a flight's result, or raises its failure (so a
    failing flight fails its own test, not its neighbours'). The flights run in threads: what they share
    is made before (pytest's ``tmp_path_factory.mktemp`` is not thread-safe: make the directories first)."""

    def __init__(self, flights: Mapping[str, Callable[[], T]], workers: int = WORKERS) -> None:
        self._done: dict[str, Future[T]] = {}
        if not flights:
            return
        with ThreadPoolExecutor(min(workers, len(flights))) as pool:
            self._done = {name: pool.submit(fly) for name, fly in flights.items()}

    def __getitem__(self, name: str) -> T:
        if name not in self._done:
            raise KeyError(f"flight {name!r} was not flown: its test was not selected when the module started "
                           f"(flown: {sorted(self._done)})")
        return self._done[name].result()


def selected(request: pytest.FixtureRequest, flights: Mapping[str, str]) -> list[str]:
    """The flights (flight -> the name of the test that judges it, with its parameters: ``test_x[1.0]``)
    whose test is selected in this session and lives in the requesting module; the others are not flown."""
    module = request.node.path
    names = {item.name for item in request.session.items if item.path == module}
    return [f for f, test in flights.items() if test in names]
