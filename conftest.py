"""Suite-wide rules for ``tests/`` and ``hil_tests/``: hypothesis without deadlines, and the
check of the marker lists.

Hypothesis fails an example that takes longer than its deadline (200 ms by default): a verdict
on a duration, which on a loaded machine (or at ``make test``'s nice 19, where the cpu_bound
tests run) fails tests whose code is right.  Durations are judged by the ``timing`` tests
alone; a hung test is caught by pytest-timeout.

The marker lists: each folder's conftest lists which of its tests are slow, timing or
cpu_bound, and why, and names those lists in ``MARKER_LISTS``.  An entry that names no
collected test is an error, not a silent miss: a renamed test would leave a stage of ``make
test`` with nothing to run, or move a slow test into ``make check``.  The hook runs before
``-m`` deselects (a conftest's hook comes before the mark plugin's): it sees every test.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import settings

settings.register_profile("dipd", deadline=None)
settings.load_profile("dipd")

ROOT = Path(__file__).resolve().parent


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Every entry (``file`` or ``file::test``) of every conftest's ``MARKER_LISTS`` names a
    file of its folder, and a test of it where the module was collected whole (one picked by
    node id, ``file::test``, is not checked; nor any under ``--lf`` or ``--sw``, which collect
    only a module's failed tests)."""
    if config.getoption("lf", False) or config.getoption("stepwise", False):
        return
    picked = {Path(a.split("::", 1)[0]).name for a in config.args if "::" in a}
    for plugin in config.pluginmanager.get_plugins():
        lists: dict[str, dict[str, str]] | None = getattr(plugin, "MARKER_LISTS", None)
        if not lists:
            continue
        here = Path(plugin.__file__).resolve().parent
        seen: set[str] = set()
        for item in items:
            path = Path(str(item.fspath)).resolve()
            if here in path.parents:
                test = item.nodeid.split("::", 1)[-1].split("[", 1)[0]
                seen.update((path.name, f"{path.name}::{test}"))
        modules = {e.split("::", 1)[0] for e in seen} - picked
        stale = [f"{name}: {entry}" for name, entries in lists.items() for entry in entries
                 if not (here / entry.split("::", 1)[0]).is_file()
                 or (entry.split("::", 1)[0] in modules and entry not in seen)]
        if stale:
            where = Path(plugin.__file__).resolve().relative_to(ROOT)
            raise pytest.UsageError(f"{where}: these entries name no test (renamed or removed? "
                                    f"fix the list): {'; '.join(stale)}")
