"""Shared fixtures: the bundled models loaded once per session, one recorded simulated mission
for every test that reads a whole run, and each test session's own lock folder.

Also the suite's markers (pyproject's ``[tool.pytest.ini_options]``): ``slow`` for tests that
cost seconds each (left out of ``make check``, kept in ``make test``), ``timing`` for tests
whose verdict is a duration or a rate (``make check`` and ``make test`` run them alone, after
the rest), ``cpu_bound`` for modules of CPU work that read no clock (run at the lowest CPU
priority beside the real-time tests), and an ``xdist_group`` for the tests that share one
expensive run, so that ``pytest -n 3 --dist loadgroup`` gives them one worker.  The lists
are here, not in the files, because the files belong to other work in flight; each entry says
why, and an entry that names no test stops the run (a rename must not quietly empty a stage).
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import logging
import os
import sys
import threading
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType, SimpleNamespace
from typing import Any

import cv2
import numpy as np
import pytest

from dipd.config import Config
from dipd.perception.pose import BlazePose

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
MODELS = ROOT / "models"
SIM = ROOT / "config" / "sim.yaml"

# --------------------------------------------------------------------------- markers

# Tests of several seconds each (measured with --durations on 2 cores): `make check` skips
# them, `make test` runs them.  A module name marks the whole module.
SLOW_MODULES = {
    "test_install.py": "make install builds a venv and pip-installs dipd (about a minute)",
    "test_tracking_truth.py": "renders and tracks a clip per scene (4-9 s each)",
}
SLOW_TESTS = {
    "test_daemon.py::test_simulated_mission_arrives_and_ends_neutral":
        "a whole simulated mission in real time (15 s)",
    "test_daemon.py::test_autopilot_link_without_arming_streams_only_while_in_control":
        "a mission against the autopilot emulator in real time (15 s)",
    "test_daemon.py::test_camera_stall_mid_approach_goes_neutral_and_reopens":
        "an approach, a camera stall and the reopen, in real time (8 s)",
    "test_daemon.py::test_a_frozen_camera_ends_the_approach_and_blocks_new_missions":
        "an approach and the frozen-camera timeout, in real time (8 s)",
    "test_daemon.py::test_systemd_pings_stop_when_the_capture_loop_really_hangs":
        "waits out the watchdog in real time (7 s)",
    "test_pose.py::test_unsmoothed_video_mode_is_farther_from_mediapipe":
        "the pose model on every frame of a real video, twice (7 s)",
    "test_pose.py::test_video_mode_matches_mediapipe_video_mode_on_a_real_video":
        "the pose model on every frame of a real video (6 s)",
    "test_eval.py::test_simulation_is_seeded_and_reproduces_the_papers_ordering":
        "two Monte Carlo runs over diver geometry (7 s)",
    "test_can_link.py::test_one_silent_esc_of_three_means_no_mission_and_no_thrust":
        "waits out the ESC health timeout in real time (6 s)",
    "test_plot.py::test_full_mission_writes_four_pngs": "matplotlib draws the four charts (10 s)",
    "test_plot.py::test_format_svg_and_pdf_from_the_cli": "the four charts as SVG, as PDF (6-11 s)",
    "test_plot.py::test_empty_mission_skips_pid_and_says_why":
        "draws three charts to files (4-12 s)",
    "test_plot.py::test_telemetry_class_output_and_a_truncated_last_line":
        "draws the charts to files (3-11 s)",
    "test_bench.py::test_bench_json_has_every_figure": "every pipeline stage, timed (5-9 s)",
    "test_bench.py::test_bench_table": "every pipeline stage, timed (5-8 s)",
    "test_box_trackers.py::test_follows_a_moving_object_and_keeps_its_size":
        "tracks a rendered clip with each tracker (4-7 s each)",
    "test_box_trackers.py::test_a_still_scene_never_grows_the_box":
        "tracks a long still clip with each tracker (10-19 s each)",
    "test_box_trackers.py::test_an_approach_grows_the_box_with_the_object":
        "tracks a rendered approach with each tracker (7 s each)",
    "test_sim.py::test_an_approach_on_the_truth_converges_and_stops":
        "a closed-loop approach in the simulator (11 s)",
    "test_tracker.py::test_follows_a_moving_disc": "tracks a long rendered clip (6 s)",
}

# Modules whose tests are CPU-bound and read no clock (no deadline, no rate, no real-time
# process in their verdict), marked ``cpu_bound``: `make check` and `make test` run them at the
# lowest CPU priority beside the rest, where they take the cycles the real-time tests (HIL,
# SITL, whole missions) leave idle without delaying them.  Measured with --durations on 2 cores.
CPU_BOUND_MODULES = {
    "test_install.py": "pip builds and installs dipd into a fresh venv (26-36 s)",
    "test_pose.py": "the pose model on every frame of the real video and its five clips (18 s)",
    "test_plot.py": "matplotlib draws the charts (15 s)",
    "test_box_trackers.py": "each tracker on rendered clips (13 s)",
    "test_tracking_truth.py": "renders and tracks a clip per scene (9 s)",
    "test_bench.py": "every pipeline stage, timed, its figures checked for presence only (6 s)",
    "test_eval.py": "Monte Carlo runs and the eval on the bundled set (4 s)",
    "test_persons.py": "the person search on the real photos (4 s)",
    "test_realscene.py": "the real-scene eval on a subset (2 s)",
    "test_gestures.py": "the pose model on a real video (2 s)",
    "test_geometry.py": "hypothesis on the triangle and ray geometry (3 s)",
    "test_tracker.py": "CAMShift on rendered clips (3 s)",
    "test_control.py": "hypothesis on the PID and the mixer (2 s)",
    "test_pointed.py": "the pointed selection on rendered scenes (1 s)",
    "test_blazepose_math.py": "hypothesis on the ROI and refinement maths",
}

# Started first by every run that collects them: the longest of all (60-100 s at nice 19).
LONGEST_FIRST = {"test_install.py": "make install: a venv and pip"}

# Tests whose verdict is a duration or a rate, marked ``timing``: `make check` and `make test`
# run them alone, after the rest, so that no other test of the run competes for the 2 cores.
TIMING_TESTS = {
    "test_webview.py::test_feeders_never_wait_for_the_encoder_or_a_stalled_client":
        "2000 frames offered within 20 s",
    "test_webview.py::test_encoding_is_capped_at_max_fps_whatever_the_clients":
        "50 offers within one 1/5 s encoding period",
    "test_webview.py::test_state_json_has_the_clocks_progress_and_ranges_the_page_shows":
        "a state clock read after 0.3 s and below 0.2 s",
    "test_webview.py::test_connections_are_capped_without_a_thread_each":
        "three connections served within 0.3 s",
    "test_webview.py::test_a_client_trickling_its_request_is_cut_off_at_the_deadline":
        "a 0.6 s request deadline against a byte every 0.1 s",
    "test_webview.py::test_the_page_in_headless_chromium_loads_streams_and_shows_the_state":
        "frame rates shown by the page; and the module's one Chromium",
    "test_webview.py::test_with_a_token_the_page_works_after_one_visit_with_it":
        "the module's one Chromium, with the test above",
    "test_foxglove.py::test_a_viewer_gets_records_and_newest_frames_at_frame_rate":
        "the median gap of a 5 fps stream",
    "test_live_access.py::test_the_front_caps_connections_and_cuts_a_slow_request":
        "a 0.5 s request deadline answered within 2 s",
    "test_mavlink_link.py::test_wait_command_is_bounded": "a 0.2 s wait within 1 s",
    "test_doctor.py::test_a_hanging_check_is_cut_off": "a 0.2 s bound within 1 s",
    "test_doctor.py::test_silent_board_fails_no_reply": "a 400 ms health timeout within 5 s",
    "test_sim.py::test_rendering_is_cheap": "the median time of a frame",
    "test_recording.py::test_a_stuck_disk_drops_records_instead_of_blocking":
        "records dropped within 5 s, not blocked",
    "test_doctor.py::test_sim_and_fake_link_pass_except_the_unit":
        "the simulated camera's measured rate must reach 80 % of 30 fps",
    # Also slow: whole real-time runs of the daemon, in `make test`'s second stage.
    "test_daemon.py::test_simulated_mission_arrives_and_ends_neutral":
        "the stream's rate within 15 % over a whole mission",
    "test_daemon.py::test_autopilot_link_without_arming_streams_only_while_in_control":
        "a whole mission held by the fake board's failsafe: a stream stalled by a shared core "
        "trips it (seen beside another xdist worker at load 12: outcome 'pilot')",
    "test_daemon.py::test_systemd_pings_stop_when_the_capture_loop_really_hangs":
        "no ping later than the frame timeout + 1 s after the hang",
}

# Fixtures whose one expensive run is shared by several modules: their tests are slow, and go
# to one xdist worker (a session fixture is per worker).
SHARED_RUN_FIXTURES = {
    "sim_mission": "one simulated mission in real time (20-40 s); its frame watchdog rightly "
                   "faults the run when the cores are contended, as beside other tests",
}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The lists above, on the tests of this folder (the hook sees hil_tests' items too).

    Runs before ``-m`` deselects (a conftest hook comes before the mark plugin's), so a marker
    added here selects.  The root conftest.py refuses an entry that names no test."""
    here = Path(__file__).resolve().parent
    for item in items:
        if Path(str(item.fspath)).resolve().parent != here:
            continue
        name = Path(str(item.fspath)).name
        test = item.nodeid.split("::", 1)[-1]
        base = test.split("[", 1)[0]
        if name in SLOW_MODULES or f"{name}::{base}" in SLOW_TESTS:
            item.add_marker(pytest.mark.slow)
        shared = [f for f in SHARED_RUN_FIXTURES if f in getattr(item, "fixturenames", ())]
        if shared:
            item.add_marker(pytest.mark.slow)
            item.add_marker(pytest.mark.xdist_group(shared[0]))
        if f"{name}::{base}" in TIMING_TESTS:
            item.add_marker(pytest.mark.timing)
        if name in CPU_BOUND_MODULES:
            item.add_marker(pytest.mark.cpu_bound)
    # The longest test first (stable: every other order kept), so that no worker starts it
    # last and the run waits on its tail alone.
    items.sort(key=lambda item: Path(str(item.fspath)).name not in LONGEST_FIRST)


# The lists the root conftest.py checks for entries that name no test.
MARKER_LISTS = {"SLOW_MODULES": SLOW_MODULES, "SLOW_TESTS": SLOW_TESTS,
                "TIMING_TESTS": TIMING_TESTS, "CPU_BOUND_MODULES": CPU_BOUND_MODULES,
                "LONGEST_FIRST": LONGEST_FIRST}


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """An empty selection (exit 5) says where the stages' selections come from."""
    if exitstatus == pytest.ExitCode.NO_TESTS_COLLECTED and session.config.option.markexpr:
        sys.stderr.write(f"no test matched -m {session.config.option.markexpr!r}: the markers "
                         "come from tests/conftest.py and hil_tests/conftest.py (README.md, "
                         "'The tests')\n")


# --------------------------------------------------------------------------- isolation

@pytest.fixture(autouse=True, scope="session")
def _own_lock_dir(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Device locks (dipd/runtime/instance_lock.py) in this session's own folder: two xdist
    workers, or two checkouts testing at once, never see each other's dipd as the holder."""
    if os.environ.get("DIPD_LOCK_DIR"):
        yield
        return
    os.environ["DIPD_LOCK_DIR"] = str(tmp_path_factory.mktemp("locks"))
    try:
        yield
    finally:
        os.environ.pop("DIPD_LOCK_DIR", None)


@contextlib.contextmanager
def kept_logging() -> Iterator[None]:
    """`dipd run` installs its own log handler (on the test's captured stderr): undo it."""
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    try:
        yield
    finally:
        root.handlers[:] = handlers
        root.setLevel(level)


@pytest.fixture(autouse=True)
def _restore_logging() -> Iterator[None]:
    with kept_logging():
        yield


# --------------------------------------------------------------------------- data and models

@pytest.fixture(scope="session")
def astronaut() -> np.ndarray:
    img = cv2.imread(str(DATA / "astronaut.png"))
    assert img is not None
    return img


@pytest.fixture(scope="session")
def mediapipe_reference() -> dict:
    return json.loads((DATA / "astronaut_mediapipe.json").read_text())


@pytest.fixture(scope="session")
def blazepose() -> BlazePose:
    return BlazePose(Config().pose)


_SESSIONS: dict[tuple[Path, Any, Path | None, str], Any] = {}


@contextlib.contextmanager
def shared_models() -> Iterator[None]:
    """Every BlazePose, doctor check or ``dipd run`` built inside reuses the onnxruntime
    sessions of the bundled models, loaded once per test session.

    Only files of the repository's ``models/`` are shared (a test's own copy, corrupt or
    renamed, loads for real); the key holds the runtime settings, so another provider or thread
    count is another session.  The sessions are the real ones; only their loading is shared.
    """
    from dipd.perception import models, pose

    real = models.OnnxModel

    def cached(path: Path, runtime: Any, notice: Path | None = None, **options: Any) -> Any:
        where = Path(path).resolve()
        if where.parent != MODELS:
            return real(path, runtime, notice, **options)
        # The options (the outputs kept, the uncut file) make another graph: another session.
        key = (where, runtime, Path(notice).resolve() if notice else None,
               repr(sorted(options.items())))
        if key not in _SESSIONS:
            _SESSIONS[key] = real(path, runtime, notice, **options)
        return _SESSIONS[key]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(models, "OnnxModel", cached)
        mp.setattr(pose, "OnnxModel", cached)
        yield


@pytest.fixture
def cached_models() -> Iterator[None]:
    """:func:`shared_models` for one test (``pytestmark = pytest.mark.usefixtures(...)``)."""
    with shared_models():
        yield


# --------------------------------------------------------------------------- tools/

def load_tool(name: str) -> ModuleType:
    """``tools/<name>.py`` as a module (tools/ is not a package)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # dataclasses looks the module up by name
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="session")
def foxglove_watch() -> ModuleType:
    """tools/foxglove_watch.py: a Foxglove WebSocket viewer without Foxglove."""
    return load_tool("foxglove_watch")


# --------------------------------------------------------------------------- one whole mission

def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _poll_debug_view(port: int, stop: threading.Event, seen: list[dict],
                     jpeg_heads: list[bytes]) -> None:
    """The operator's browser: /state.json every 0.2 s, and the head of the MJPEG stream."""
    url = f"http://127.0.0.1:{port}"
    while not stop.is_set():
        try:
            with urllib.request.urlopen(url + "/state.json", timeout=2) as r:
                seen.append(json.loads(r.read()))
            if not jpeg_heads:
                with urllib.request.urlopen(url + "/stream.mjpg", timeout=5) as r:
                    jpeg_heads.append(r.read(400))
        except OSError:
            pass  # not up yet, or already gone
        time.sleep(0.2)


def _watch_foxglove(watcher: ModuleType, port: int, stop: threading.Event,
                    seen: dict[str, Any]) -> None:
    """A Foxglove viewer subscribed to every channel from the start to the end of the run."""
    while not stop.is_set():
        try:
            seen["w"] = watcher.watch(f"ws://127.0.0.1:{port}", 180, keep=40,
                                      until=lambda _w: stop.is_set())
            return
        except OSError:
            time.sleep(0.1)  # not listening yet


@pytest.fixture(scope="session")
def sim_mission(tmp_path_factory: pytest.TempPathFactory,
                foxglove_watch: ModuleType) -> SimpleNamespace:
    """One ``dipd run --once`` of config/sim.yaml, recorded to MCAP, with both live views on
    and watched the whole way.  The Foxglove and operator-tools tests each read this one run
    (a whole mission is 20-40 s of real time): ``recording`` (the .mcap), ``out`` (what the
    run printed), ``debug_port``, ``states`` and ``jpeg_heads`` (what the debug page polled),
    ``live`` (what the Foxglove viewer received, or None), ``code`` (the exit code)."""
    from dipd.cli import main

    out = tmp_path_factory.mktemp("sim_mission")
    debug_port, fox_port = free_port(), free_port()
    stop = threading.Event()
    states: list[dict] = []
    jpeg_heads: list[bytes] = []
    fox: dict[str, Any] = {}
    watchers = [threading.Thread(target=_poll_debug_view, daemon=True,
                                 args=(debug_port, stop, states, jpeg_heads)),
                threading.Thread(target=_watch_foxglove, daemon=True,
                                 args=(foxglove_watch, fox_port, stop, fox))]
    for t in watchers:
        t.start()
    printed = io.StringIO()
    try:
        with shared_models(), kept_logging(), contextlib.redirect_stdout(printed):
            code = main(["run", "--config", str(SIM), "--once", "--duration", "120",
                         "--record", str(out / "rec"), "--telemetry", str(out / "telemetry"),
                         "--debug-view", str(debug_port), "--foxglove", str(fox_port)])
    finally:
        stop.set()
        for t in watchers:
            t.join(10)
    recordings = sorted((out / "rec").glob("dipd-*.mcap"))
    return SimpleNamespace(code=code, out=printed.getvalue(), debug_port=debug_port,
                           recording=recordings[0] if len(recordings) == 1 else None,
                           recordings=recordings, states=states, jpeg_heads=jpeg_heads,
                           live=fox.get("w"), tmp=out)
