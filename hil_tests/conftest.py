"""Fixtures of the hardware-in-the-loop suite: one :class:`~hil_tests.rig.Rig` per test.

Every test gets a timeout (pytest-timeout, signal method, so fixture teardown still runs and
kills the processes), and the rig's processes are killed by process group at teardown.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from hil_tests.rig import Rig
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


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """A deadline on every HIL test (a hung process must fail the test, not the CI job); the
    ``sitl`` marker on those that boot ArduSub's firmware (test_sitl_*, the ``sitl`` fixture), and
    ``slow`` on those listed in SLOW above."""
    here = Path(__file__).resolve().parent
    for item in items:
        if here in Path(str(item.fspath)).resolve().parents:
            item.add_marker(pytest.mark.hil)
            if item.get_closest_marker("timeout") is None:
                item.add_marker(pytest.mark.timeout(DEFAULT_TIMEOUT_S, method="signal"))
            name = Path(str(item.fspath)).name
            if name.startswith("test_sitl_") or "sitl" in getattr(item, "fixturenames", ()):
                item.add_marker(pytest.mark.sitl)
            test = item.nodeid.split("::", 1)[-1].split("[", 1)[0]
            if name in SLOW or f"{name}::{test}" in SLOW:
                item.add_marker(pytest.mark.slow)


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    r = Rig(tmp_path)
    try:
        yield r
    finally:
        r.cleanup()



# --------------------------------------------------------------------------------------------
# ArduSub SITL (hil_tests/sitl.py): one firmware process per test module
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sitl(request: pytest.FixtureRequest) -> Iterator[Sitl]:
    """The module's ArduSub SITL: ``SITL_FIRMWARE`` ("4.5.7" or "master") and ``SITL_PARAMS``
    (extra defaults) from the test module; skipped, with the reason, where it cannot run."""
    firmware = getattr(request.module, "SITL_FIRMWARE", "4.5.7")
    reason = unavailable(firmware)
    if reason is not None:
        pytest.skip(f"ArduSub SITL {firmware} cannot run here: {reason}")
    s = Sitl(firmware, dict(getattr(request.module, "SITL_PARAMS", {})))
    s.start()
    try:
        yield s
    finally:
        s.stop()


@pytest.fixture
def vehicle(sitl: Sitl) -> Sitl:
    """The module's SITL, disarmed, in MANUAL, motors at 1500, at the start of each test."""
    sitl.reset()
    return sitl
