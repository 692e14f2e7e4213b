"""The hardware-in-the-loop rig: real processes, a pseudo-terminal for a cable, logs for eyes.

* The board end is an emulator process (``python -m dipd.links.emulators.board`` for the raw serial
  board, ``python -m dipd.links.emulators.autopilot`` for ArduSub) that creates a pty, links it at
  a path in the test's directory and logs every command it receives (JSONL, monotonic ``t``).
  With ``DIPD_HIL_PORT`` set, a real device takes its place (:class:`DeviceBoard`): there is no
  command log then, so tests check the board's own STATUS after the run instead, and the
  scenarios that need fault injection are skipped.
* dipd is started as systemd starts it: the installed console script (``<venv>/bin/dipd run
  --config FILE``) in a session of its own, with a telemetry file to read back.
* Every wait is a condition with a deadline (:func:`wait_until`); every process is registered
  and killed by process group at teardown, and dies with the test run (``PR_SET_PDEATHSIG``)
  even if pytest itself is killed.

All times are ``time.monotonic()``: the emulators, dipd's telemetry and the tests share it.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from dipd.sources.scripted import pointing_pose

ROOT = Path(__file__).resolve().parents[1]
PORT_ENV = "DIPD_HIL_PORT"  # a real device instead of the emulator
LINK_ENV = "DIPD_HIL_LINK"  # serial (default) or mavlink: what the real device speaks
PERIOD_S = 0.05  # link.rate_hz 20 in every rig config
CAMERA_FPS = 30.0  # camera.fps in every rig config
# The serial board's own timeout (sent with ARM). Above watchdog.frame_timeout_ms (500), as the
# config check demands: the shipped default 500 equals it and is refused for a serial link.
BOARD_TIMEOUT_MS = 800
_PR_SET_PDEATHSIG = 1


def device_port() -> str | None:
    return os.environ.get(PORT_ENV) or None


def device_link() -> str:
    return os.environ.get(LINK_ENV, "serial")


def needs_emulator(why: str) -> None:
    """Skip on a real device: the scenario injects faults or reads a log only an emulator has."""
    import pytest

    port = device_port()
    if port is not None:
        pytest.skip(f"{PORT_ENV}={port} is a real board: {why}")


def needs_link(link: str) -> None:
    """Skip a link type that the real device does not speak."""
    import pytest

    if device_port() is not None and device_link() != link:
        pytest.skip(f"the real device speaks {device_link()} ({LINK_ENV}), not {link}")


# --------------------------------------------------------------------------------------------
# Waiting and reading
# --------------------------------------------------------------------------------------------


def wait_until(pred: Callable[[], Any], timeout: float, what: str, interval: float = 0.02) -> Any:
    """Poll ``pred`` until it returns something truthy (returned); AssertionError after
    ``timeout`` seconds, naming ``what`` was awaited."""
    deadline = time.monotonic() + timeout
    while True:
        value = pred()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(interval)


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """Every complete JSON line of a file that another process may still be writing."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return []
    out = []
    for line in data.split(b"\n"):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue  # the writer's current, unfinished line
    return out


def _die_with_parent() -> None:
    """In the child: own session (so its group can be killed), and die if pytest dies."""
    os.setsid()
    with contextlib.suppress(Exception):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)


@dataclass
class Proc:
    """A child process of the rig, with its output in files."""

    name: str
    popen: subprocess.Popen[bytes]
    stdout: Path
    stderr: Path
    exited_at: float | None = None

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.poll() is None

    def poll(self) -> int | None:
        rc = self.popen.poll()
        if rc is not None and self.exited_at is None:
            self.exited_at = time.monotonic()
        return rc

    def wait(self, timeout: float) -> int:
        """The exit code; AssertionError if it is still running after ``timeout`` s.

        Polled (not ``Popen.wait``) so :attr:`exited_at` is within 5 ms of the real exit.
        """
        rc = wait_until(lambda: self.poll() is not None, timeout, f"{self.name} to exit",
                        interval=0.005)
        del rc
        return int(self.popen.returncode)

    def signal(self, sig: int) -> float:
        """Send ``sig``; returns when (monotonic) it was sent."""
        t = time.monotonic()
        os.kill(self.pid, sig)
        return t

    def err(self) -> str:
        return self.stderr.read_text(errors="replace") if self.stderr.exists() else ""

    def out(self) -> str:
        return self.stdout.read_text(errors="replace") if self.stdout.exists() else ""

    def kill_group(self) -> None:
        """TERM, then KILL, the whole process group; never leaves a child behind."""
        if self.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.pid, signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.popen.wait(3.0)
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.pid, signal.SIGKILL)  # stragglers in the group, if any
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.popen.wait(3.0)
        self.poll()


# --------------------------------------------------------------------------------------------
# The board end
# --------------------------------------------------------------------------------------------


class Board:
    """An emulator process on a pty: its path for dipd's config, and its command log."""

    kind = "emulator"

    def __init__(self, proc: Proc, link: Path, log: Path, link_type: str) -> None:
        self.proc = proc
        self.path = str(link)
        self.log = log
        self.link_type = link_type  # serial or mavlink

    def events(self, *names: str) -> list[dict[str, Any]]:
        evs = read_jsonl(self.log)
        return [e for e in evs if not names or e.get("event") in names]

    def wait_event(self, pred: Callable[[dict[str, Any]], bool], timeout: float, what: str,
                   after: float = 0.0) -> dict[str, Any]:
        """The first logged event after ``after`` (monotonic) that satisfies ``pred``; on a
        timeout the message also has the board's last events (what it saw instead)."""
        def find() -> dict[str, Any] | None:
            return next((e for e in self.events() if e["t"] > after and pred(e)), None)
        try:
            return wait_until(find, timeout, what)
        except AssertionError as e:
            tail = [ev for ev in self.events() if ev["t"] > after][-6:]
            raise AssertionError(f"{e}; the board's last events after t={after:.2f}: "
                                 f"{tail}") from None

    def replug(self) -> float:
        """Pull the cable and plug in a new one at the same path (SIGUSR1)."""
        return self.proc.signal(signal.SIGUSR1)

    def stop(self) -> list[dict[str, Any]]:
        """Stop the emulator (SIGTERM, exit 0) and return its complete log."""
        if self.proc.alive():
            self.proc.signal(signal.SIGTERM)
            assert self.proc.wait(5.0) == 0, self.proc.err()
        return self.events()

    # ---- what reached the thrusters ------------------------------------------------------

    def is_command(self, e: dict[str, Any]) -> bool:
        """A thrust command: a serial SETPOINT (applied or not), or an accepted override."""
        if self.link_type == "serial":
            return e.get("event") == "setpoint"
        return e.get("event") == "rc_override" and bool(e.get("accepted"))

    def commands(self) -> list[dict[str, Any]]:
        return [e for e in self.events() if self.is_command(e)]


class DeviceBoard:
    """A real board on ``DIPD_HIL_PORT``: no command log; its STATUS is read after a run."""

    kind = "device"

    def __init__(self, port: str, link_type: str) -> None:
        self.path = port
        self.link_type = link_type

    def status(self, timeout: float = 2.0) -> dict[str, Any]:
        """Ask the board how it is now (dipd must not hold the port)."""
        if self.link_type == "serial":
            return _serial_status(self.path, timeout)
        return _mavlink_status(self.path, timeout)


def _serial_status(port: str, timeout: float) -> dict[str, Any]:
    """HEARTBEAT → STATUS on a raw board (a HEARTBEAT changes nothing on it)."""
    import serial

    from dipd.links import protocol as p

    dec = p.FrameDecoder()
    with serial.serial_for_url(port, baudrate=115200, timeout=0.05, exclusive=True) as ser:
        ser.reset_input_buffer()
        ser.write(p.DELIMITER + p.encode(p.HeartbeatMsg(1)))
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for msg in dec.feed(ser.read(256)):
                if isinstance(msg, p.StatusMsg):
                    return {"armed": msg.armed, "timed_out": msg.timed_out,
                            "outputs": list(msg.outputs), "timeouts": msg.timeouts,
                            "rejected": msg.rejected, "last_seq": msg.last_seq}
    raise AssertionError(f"{port}: no STATUS from the board within {timeout} s")


def _mavlink_status(port: str, timeout: float) -> dict[str, Any]:
    """The autopilot's armed flag from its HEARTBEAT."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(port, baud=115200, source_system=254,
                                      source_component=190, autoreconnect=False)
    try:
        msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=timeout)
        if msg is None:
            raise AssertionError(f"{port}: no HEARTBEAT from the autopilot within {timeout} s")
        armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        return {"armed": armed}
    finally:
        conn.close()


# --------------------------------------------------------------------------------------------
# dipd
# --------------------------------------------------------------------------------------------


@dataclass
class Dipd:
    """One ``dipd run`` process and its telemetry."""

    proc: Proc
    telemetry: Path
    config: Path

    def records(self, *kinds: str) -> list[dict[str, Any]]:
        recs = read_jsonl(self.telemetry)
        return [r for r in recs if not kinds or r.get("kind") in kinds]

    def transitions(self) -> list[dict[str, Any]]:
        return self.records("transition")

    def wait_state(self, state: str, timeout: float) -> dict[str, Any]:
        """The first transition into ``state``; fails early if dipd dies meanwhile."""
        def find() -> dict[str, Any] | None:
            self.assert_alive()
            return next((r for r in self.transitions() if r["dst"] == state), None)
        return wait_until(find, timeout, f"dipd to enter {state}")

    def wait_record(self, pred: Callable[[dict[str, Any]], bool], timeout: float,
                    what: str) -> dict[str, Any]:
        def find() -> dict[str, Any] | None:
            self.assert_alive()
            return next((r for r in self.records() if pred(r)), None)
        return wait_until(find, timeout, what)

    def assert_alive(self) -> None:
        rc = self.proc.poll()
        if rc is not None:
            raise AssertionError(f"dipd exited early with {rc}:\n{self.proc.err()[-3000:]}")

    def stop(self, timeout: float = 10.0) -> int:
        """SIGTERM and the exit code."""
        if self.proc.alive():
            self.proc.signal(signal.SIGTERM)
        return self.proc.wait(timeout)


def dipd_command() -> list[str]:
    """How systemd starts dipd: the venv's console script (else the module, same code)."""
    script = Path(sys.executable).with_name("dipd")
    return [str(script)] if script.exists() else [sys.executable, "-m", "dipd.cli"]


# --------------------------------------------------------------------------------------------
# Scripts for the scripted camera
# --------------------------------------------------------------------------------------------

TARGET = (437.0, 240.0)  # right of the image centre (320): yaw must be > 0 toward it
START_SIZE = 56.0  # px: close to the 60 px SIFT box, so CAMShift's ring sees grey around it
ARRIVE_SIZE = 240.0  # px: 240² / 640·480 = 0.19 > control.target_area_ratio 0.15


def _box(size: float, centre: tuple[float, float] = TARGET) -> list[float]:
    return [centre[0] - size / 2, centre[1] - size / 2, size, size]


def mission_script(grow_from: float = 2.0, grow_to: float = 5.0, end: float = 13.0
                   ) -> list[dict[str, Any]]:
    """A diver points at a small object right of centre that then grows until arrival.

    It grows only from ``grow_from``, once the approach has begun on its first size: a track
    started on a box smaller than the object keeps that ratio as the object grows, and the
    scripted object stops growing at ``ARRIVE_SIZE`` whatever the thrust, so an approach
    begun mid-growth never reaches the arrival share (seen with the gate opening 1 s into a
    loaded run: a 210 px box on the 240 px object, 0.144 of the image against 0.15)."""
    lm = pointing_pose(TARGET)
    return [
        {"t": 0.0, "landmarks": lm, "object": _box(START_SIZE)},
        {"t": grow_from, "landmarks": lm, "object": _box(START_SIZE)},
        {"t": grow_to, "landmarks": lm, "object": _box(ARRIVE_SIZE)},
        {"t": end, "landmarks": lm, "object": _box(ARRIVE_SIZE)},
    ]


def approach_script(end: float = 60.0, outage_at: float | None = None,
                    outage_s: float | None = None,
                    repoint_at: Sequence[float] = ()) -> list[dict[str, Any]]:
    """A diver points at an object that stays small: the approach goes on (thrust on) until
    ``end``; optionally the camera dies at ``outage_at`` for ``outage_s`` (None: for ever).

    ``repoint_at``: script times at which the diver lowers the arm for ``REPOINT_GAP_S`` and
    points again. After a mission ends, only a new gesture starts the next one (the gate must
    close first), so a test that expects dipd to start over after a fault gives one."""
    lm = pointing_pose(TARGET)
    rows: list[dict[str, Any]] = [{"t": 0.0, "landmarks": lm, "object": _box(START_SIZE)}]
    if outage_at is not None:
        rows.append({"t": outage_at, "landmarks": lm, "object": _box(START_SIZE),
                     "outage_s": outage_s})
    for t in repoint_at:
        rows.append({"t": t, "landmarks": None, "object": _box(START_SIZE)})
        rows.append({"t": t + REPOINT_GAP_S, "landmarks": lm, "object": _box(START_SIZE)})
    rows.append({"t": end, "landmarks": lm, "object": _box(START_SIZE)})
    rows.sort(key=lambda r: r["t"])  # stable: the outage keyframe stays before a repoint at it
    return rows


REPOINT_GAP_S = 0.5  # the arm lowered long enough for the gate's debounce to close


# --------------------------------------------------------------------------------------------
# systemd's notify socket
# --------------------------------------------------------------------------------------------


class NotifySocket:
    """A Unix datagram socket standing in for systemd's ``$NOTIFY_SOCKET``; records arrivals."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.messages: list[tuple[float, str]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="hil-notify", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.sock], [], [], 0.05)
            if not ready:
                continue
            data = self.sock.recv(4096)
            t = time.monotonic()
            with self._lock:
                self.messages.extend((t, line) for line in data.decode().splitlines())

    def times(self, line: str) -> list[float]:
        with self._lock:
            return [t for t, m in self.messages if m == line]

    def lines(self) -> list[str]:
        with self._lock:
            return [m for _, m in self.messages]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
        self.sock.close()


# --------------------------------------------------------------------------------------------
# The rig
# --------------------------------------------------------------------------------------------


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


@dataclass
class Rig:
    """One test's processes and files; :meth:`cleanup` runs at teardown whatever happened."""

    tmp: Path
    procs: list[Proc] = field(default_factory=list)
    sockets: list[NotifySocket] = field(default_factory=list)

    # ---- processes ---------------------------------------------------------------------------

    def spawn(self, name: str, argv: list[str], env: dict[str, str] | None = None,
              stdout_pipe: bool = False) -> Proc:
        out, err = self.tmp / f"{name}.stdout", self.tmp / f"{name}.stderr"
        full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        for key in ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID", "INVOCATION_ID",
                    "JOURNAL_STREAM"):
            if env is None or key not in env:
                full_env.pop(key, None)  # only what the test hands over
        with out.open("wb") as fo, err.open("wb") as fe:
            popen = subprocess.Popen(
                argv, cwd=self.tmp, env=full_env, stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE if stdout_pipe else fo, stderr=fe,
                preexec_fn=_die_with_parent,
            )
        proc = Proc(name, popen, out, err)
        self.procs.append(proc)
        return proc

    def start_board(self, link_type: str = "serial", *args: str, name: str = "board"
                    ) -> Board | DeviceBoard:
        """The board end: an emulator on a fresh pty, or the real device of DIPD_HIL_PORT."""
        port = device_port()
        if port is not None:
            return DeviceBoard(port, device_link())
        link, log = self.tmp / f"{name}.tty", self.tmp / f"{name}.jsonl"
        module = ("dipd.links.emulators.board" if link_type == "serial"
                  else "dipd.links.emulators.autopilot")
        proc = self.spawn(name, [sys.executable, "-m", module, "--pty", str(link),
                                 "--log", str(log), *args], stdout_pipe=True)
        assert proc.popen.stdout is not None
        line = _read_line(proc.popen.stdout, 20.0)
        if not line.startswith("READY "):
            proc.kill_group()
            raise AssertionError(f"{module} did not start: {line!r}\n{proc.err()}")
        return Board(proc, link, log, link_type)

    def start_dipd(self, config: Path, *args: str, env: dict[str, str] | None = None,
                   name: str = "dipd") -> Dipd:
        telemetry = self.tmp / f"{name}-telemetry.jsonl"
        proc = self.spawn(name, [*dipd_command(), "run", "--config", str(config),
                                 "--telemetry", str(telemetry), *args], env=env)
        return Dipd(proc, telemetry, config)

    def notify_socket(self) -> NotifySocket:
        s = NotifySocket(self.tmp / "notify.sock")
        self.sockets.append(s)
        return s

    def cleanup(self) -> None:
        for proc in reversed(self.procs):  # dipd first, then the board it talks to
            proc.kill_group()
        for s in self.sockets:
            s.close()

    # ---- files -------------------------------------------------------------------------------

    def write_script(self, rows: Iterable[dict[str, Any]], name: str = "camera.jsonl") -> Path:
        path = self.tmp / name
        path.write_text("".join(json.dumps(r) + "\n" for r in rows))
        return path

    def config(self, board: Board | DeviceBoard, script: Path | None = None,
               name: str = "dipd.yaml", **sections: dict[str, Any]) -> Path:
        """A dipd config for ``board``'s link and the scripted camera; ``sections`` override."""
        link: dict[str, Any] = {"type": board.link_type, "rate_hz": 1.0 / PERIOD_S,
                                "reconnect_backoff_s": 0.5}
        if board.link_type == "serial":
            link["health_timeout_ms"] = 1000
            link["serial"] = {"port": board.path, "board_timeout_ms": BOARD_TIMEOUT_MS}
        else:
            link["health_timeout_ms"] = 2500
            # The emulator starts disarmed and no pilot is at its sticks: these scenarios let
            # dipd arm it (and so disarm what it armed). Pilot-armed ones pass arm: false.
            link["mavlink"] = {"port": board.path, "pilot_timeout_s": 3.0}
            if board.kind != "sitl":  # the SITL tests say what they want, default included
                link["mavlink"]["arm"] = True
        base: dict[str, Any] = {
            "camera": {"source": "script", "path": str(script or ""), "fps": CAMERA_FPS,
                       "reopen_backoff_s": 0.3, "reopen_backoff_max_s": 0.6,
                       "allow_simulated_with_real_link": True},
            "link": link,
            "telemetry": {"log_level": "info", "setpoint_every": 1},
        }
        path = self.tmp / name
        path.write_text(yaml.safe_dump(_merge(base, sections), sort_keys=False))
        return path


def _read_line(stream: Any, timeout: float) -> str:
    """One line from a child's stdout pipe, with a deadline (a hung child must not hang us)."""
    fd = stream.fileno()
    buf = b""
    deadline = time.monotonic() + timeout
    while b"\n" not in buf:
        left = deadline - time.monotonic()
        if left <= 0:
            break
        ready, _, _ = select.select([fd], [], [], left)
        if not ready:
            break
        chunk = os.read(fd, 4096)
        if not chunk:
            break
        buf += chunk
    return buf.decode(errors="replace").strip()


# --------------------------------------------------------------------------------------------
# Reading thrust back from the board's log
# --------------------------------------------------------------------------------------------

MARGIN_S = 0.25  # scheduling slack a loaded 2-core CI machine needs on every timing bound
PWM_NEUTRAL, PWM_RANGE = 1500, 400
RELEASED = (0, 65534)  # RC_CHANNELS_OVERRIDE: channels 1–8 and 9–18 handed back to the RC


def is_release(cmd: dict[str, Any]) -> bool:
    """An override that hands every driven channel back to the pilot."""
    ch = cmd.get("channels") or {}
    return bool(ch) and all(int(v) in RELEASED for v in ch.values())


def axes(cmd: dict[str, Any], link_type: str) -> tuple[float, float, float]:
    """(surge, yaw, heave) in [−1, 1] that a logged command puts on the thrusters.

    Serial: the board's applied outputs (‰; left = surge + yaw, right = surge − yaw).
    MAVLink: the override's PWM on ArduSub's channels 5 (forward), 4 (yaw), 3 (throttle, up).
    """
    if link_type == "serial":
        left, right, vertical = cmd["outputs"]
        return (left + right) / 2000.0, (left - right) / 2000.0, vertical / 1000.0
    ch = cmd["channels"]

    def norm(c: str, sign: int = 1) -> float:
        pwm = int(ch.get(c, PWM_NEUTRAL))
        if pwm in RELEASED:  # back to the pilot's RC (none here): the autopilot's neutral
            pwm = PWM_NEUTRAL
        return sign * (pwm - PWM_NEUTRAL) / PWM_RANGE

    return norm("5"), norm("4"), norm("3", -1)


def is_neutral(cmd: dict[str, Any], link_type: str) -> bool:
    return all(v == 0 for v in axes(cmd, link_type))


def kill_when_drained(dipd: Dipd, board: Board, quiet_s: float = 0.3,
                      timeout: float = 5.0) -> float:
    """SIGKILL ``dipd`` with none of its commands left in flight: frozen first (SIGSTOP), killed
    once the emulator has logged no command for ``quiet_s``. A command written just before a
    plain SIGKILL can reach a loaded machine's emulator after it (seen 0.3 s after, with three
    xdist workers on two cores), and a check that everything the board took after the kill is
    neutral must not count it. The kill is still mid-approach, with no neutral sent. Returns
    when the SIGKILL was sent."""
    dipd.proc.signal(signal.SIGSTOP)
    count, since = len(board.commands()), time.monotonic()
    deadline = since + timeout
    while time.monotonic() - since < quiet_s:
        if time.monotonic() > deadline:
            raise AssertionError(f"the board kept taking commands for {timeout} s after SIGSTOP")
        time.sleep(0.05)
        now = len(board.commands())
        if now != count:
            count, since = now, time.monotonic()
    return dipd.proc.signal(signal.SIGKILL)
