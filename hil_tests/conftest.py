"""Fixtures of the hardware-in-the-loop suite: one :class:`~hil_tests.rig.Rig` per test, and
one ArduSub SITL per firmware and parameter set, shared by every module that asks for it.

Every test gets a timeout (pytest-timeout, signal method, so fixture teardown still runs and
kills the processes), and the rig's processes are killed by process group at teardown.  The
SITL tests of one firmware and parameter set go to one xdist worker (``xdist_group``) and run
one after another (collection order), so that each boots once per run, not once per module.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import pytest

from hil_tests.rig import PORT_ENV, Rig
from hil_tests.sitl import Sitl, unavailable

DEFAULT_TIMEOUT_S = 60

# Marked ``slow`` (left out of `make check`, run by `make test`): 5-10 s each on 2 cores, as
# they wait out real time. A module name marks the whole module.
SLOW = {
    "test_camera_faults.py": "camera loss mid-approach and the systemd watchdog (8-10 s each)",
    "test_mission.py": "a whole mission per link (6 s each)",
    "test_real_images.py": "the pose model on the real photos, in a dipd process (6 s)",
    "test_safety.py": "approaches ended by the pilot, signals, link faults (6-9 s each)",
    "test_stop.py": "SIGTERM and SIGKILL mid-approach (5-7 s each)",
    "test_link_faults.py::test_cable_pulled_and_replugged_mid_approach": "an approach (6 s)",
    "test_link_faults.py::test_silent_board_never_healthy_and_never_driven":
        "waits out the health timeout and the mission (6 s)",
    "test_link_faults.py::test_garbage_on_the_line_is_counted_dropped_and_never_applied":
        "a mission with garbage injected (8 s)",
}


def sitl_key(module: Any, fixturenames: tuple[str, ...] | list[str] = ()
             ) -> tuple[str, tuple[tuple[str, float], ...]]:
    """The SITL a test of ``module`` runs on: its firmware and extra parameters (the module's
    ``SITL_FIRMWARE`` and ``SITL_PARAMS``; the ``master`` fixture asks for plain master)."""
    if "master" in fixturenames and "sitl" not in fixturenames:
        return "master", ()
    params: Mapping[str, float] = getattr(module, "SITL_PARAMS", {})
    return getattr(module, "SITL_FIRMWARE", "4.5.7"), tuple(sorted(params.items()))


def _group_name(key: tuple[str, tuple[tuple[str, float], ...]]) -> str:
    firmware, params = key
    return "sitl-" + "-".join([firmware, *(f"{k}={v:g}" for k, v in params)])


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """A deadline on every HIL test (a hung process must fail the test, not the CI job); the
    ``sitl`` marker on those that boot ArduSub's firmware (test_sitl_*, the ``sitl`` fixture),
    ``slow`` on those listed in SLOW above, and the SITL tests put together by firmware and
    parameters (one xdist group each, and next to each other in the run's order)."""
    here = Path(__file__).resolve().parent
    sitl_items: dict[tuple[str, tuple[tuple[str, float], ...]], list[pytest.Item]] = {}
    real_board = bool(os.environ.get(PORT_ENV))
    for item in items:
        if here in Path(str(item.fspath)).resolve().parents:
            item.add_marker(pytest.mark.hil)
            if real_board and "rig" in getattr(item, "fixturenames", ()):
                # One device on DIPD_HIL_PORT: its tests on one xdist worker, one at a time.
                item.add_marker(pytest.mark.xdist_group("real-board"))
            if item.get_closest_marker("timeout") is None:
                item.add_marker(pytest.mark.timeout(DEFAULT_TIMEOUT_S, method="signal"))
            name = Path(str(item.fspath)).name
            fixtures = getattr(item, "fixturenames", ())
            if name.startswith("test_sitl_") or "sitl" in fixtures:
                item.add_marker(pytest.mark.sitl)
            if "sitl" in fixtures or ("master" in fixtures and name.startswith("test_sitl_")):
                key = sitl_key(getattr(item, "module", None), fixtures)
                item.add_marker(pytest.mark.xdist_group(_group_name(key)))
                sitl_items.setdefault(key, []).append(item)
            test = item.nodeid.split("::", 1)[-1].split("[", 1)[0]
            if name in SLOW or f"{name}::{test}" in SLOW:
                item.add_marker(pytest.mark.slow)
    _keep_sitl_runs_together(items, sitl_items)


# The list the root conftest.py checks for entries that name no test.
MARKER_LISTS = {"SLOW": SLOW}


def _keep_sitl_runs_together(items: list[pytest.Item], groups: dict[Any, list[pytest.Item]]
                             ) -> None:
    """Each SITL's tests one after another, where the first of them was (in place, so that
    every xdist worker collects the same order): a serial run boots each SITL once."""
    if len(groups) < 2:
        return
    group_of = {id(i): key for key, group in groups.items() for i in group}
    placed: set[Any] = set()
    ordered: list[pytest.Item] = []
    for item in items:
        key = group_of.get(id(item))
        if key is None:
            ordered.append(item)
        elif key not in placed:  # the group's first test: the whole group goes here
            placed.add(key)
            ordered.extend(groups[key])
    items[:] = ordered


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    r = Rig(tmp_path)
    try:
        yield r
    finally:
        r.cleanup()



# --------------------------------------------------------------------------------------------
# ArduSub SITL (hil_tests/sitl.py): one firmware process per firmware and parameter set
# --------------------------------------------------------------------------------------------


class SitlPool:
    """The SITL this worker runs now, reused while tests ask for the same firmware and
    parameters; asked for another, it stops the one running first (one at a time, so no idle
    firmware takes CPU from the tests).  A SITL found dead is booted again; the test that saw
    it die has already failed on it (:meth:`Sitl.reset`)."""

    def __init__(self) -> None:
        self.key: tuple[str, tuple[tuple[str, float], ...]] | None = None
        self.running: Sitl | None = None

    def get(self, firmware: str, params: Mapping[str, float]) -> Sitl:
        key = (firmware, tuple(sorted(params.items())))
        s = self.running
        if s is not None and key == self.key and s.proc is not None and s.proc.poll() is None:
            return s
        self.close()
        s = Sitl(firmware, dict(params))
        s.start()
        self.key, self.running = key, s
        return s

    def close(self) -> None:
        s, self.running, self.key = self.running, None, None
        if s is not None:
            s.stop()


@pytest.fixture(scope="session")
def sitl_pool() -> Iterator[SitlPool]:
    pool = SitlPool()
    try:
        yield pool
    finally:
        pool.close()


def shared_sitl(pool: SitlPool, firmware: str, params: Mapping[str, float]) -> Sitl:
    """The pool's SITL for ``firmware`` and ``params``, handed over as a module expects it:
    the topside heartbeating and no simulated radio (a test that changes either puts it back;
    this makes sure).  Skipped, with the reason, where the firmware cannot run."""
    reason = unavailable(firmware)
    if reason is not None:
        pytest.skip(f"ArduSub SITL {firmware} cannot run here: {reason}")
    s = pool.get(firmware, params)
    s.radio(None)
    if s.gcs is not None:
        s.gcs.heartbeat = True
    return s


@pytest.fixture(scope="module")
def sitl(request: pytest.FixtureRequest, sitl_pool: SitlPool) -> Sitl:
    """The module's ArduSub SITL: ``SITL_FIRMWARE`` ("4.5.7" or "master") and ``SITL_PARAMS``
    (extra defaults) from the test module, shared with the other modules that ask for the same
    (each test starts from :func:`vehicle`'s reset); skipped, with the reason, where it cannot
    run.  A test that needs a fresh boot (eeprom wiped) gives its module its own
    ``SITL_PARAMS`` and says why."""
    firmware, params = sitl_key(request.module)
    return shared_sitl(sitl_pool, firmware, dict(params))


@pytest.fixture
def vehicle(sitl: Sitl) -> Sitl:
    """The module's SITL, disarmed, in MANUAL, motors at 1500, at the start of each test."""
    sitl.reset()
    return sitl
