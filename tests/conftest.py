"""Suite-wide configuration (docs/testing.md).

The harness is the ``support`` package (tests/support), importable from every test because pytest puts
``tests/`` on ``sys.path`` (``pythonpath`` in pyproject.toml). The markers are registered there too, with
``--strict-markers``; test modules set them with ``pytestmark``. The one rule applied here by directory:
every test under ``tests/hostile/`` flies real processes (its shared hover), so it is marked ``process``
and ``slow``.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from support import DirectRuns

# The consoles the tests start (and their children) keep no readline history in the user's home.
os.environ.setdefault("WINDHOVER_GCS_HISTORY", os.devnull)

_BY_DIRECTORY = {"hostile": ("process", "slow")}
_TESTS = Path(__file__).resolve().parent


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        try:
            top = item.path.resolve().relative_to(_TESTS).parts[0]
        except ValueError:
            continue
        for name in _BY_DIRECTORY.get(top, ()):
            item.add_marker(name)


@pytest.fixture(scope="session")
def direct_runs(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DirectRuns]:
    """The flown experiments in direct mode, each (experiment, arguments) flown once per session
    (``windhover experiment run``; support.cli.DirectRuns)."""
    runs = DirectRuns(tmp_path_factory.mktemp("direct-runs"))
    yield runs
    runs.close()
