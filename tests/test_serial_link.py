"""The serial link against the board on a real pseudo-terminal, in-thread and as a process.

A pty stands for the USB cable: the link opens the slave with pyserial exactly as it would open
/dev/ttyACM0; the board end reads the master.  Nothing sleeps a fixed time: every wait is for
a condition, with a deadline.
"""

from __future__ import annotations

import contextlib
import json
import os
import pty
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from dipd.config import LinkConfig, SerialLinkConfig
from dipd.control.setpoint import NEUTRAL, Setpoint
from dipd.links import protocol as p
from dipd.links.base import LinkError, LinkStatus
from dipd.links.emulators.board import ThrusterBoard
from dipd.links.serial import SerialLink
from dipd.runtime.stop_path import StopPlan, stop_link

pytestmark = pytest.mark.timeout(60)


def wait_for(cond: Callable[[], object], timeout: float = 5.0, what: str = "condition") -> object:
    deadline = time.monotonic() + timeout
    while True:
        value = cond()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.002)


class PtyBoard:
    """A ThrusterBoard serving the master side of a pty from a thread."""

    def __init__(self, timeout_ms: int = 500) -> None:
        self.master, self.slave = pty.openpty()
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.board = ThrusterBoard(timeout_ms=timeout_ms)
        self.lock = threading.Lock()
        self.silent = False
        self.garbage: bytes = b""  # written before every answer while set
        self.reading = True  # False: leave the line unread (the host's writes back up)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            if not self.reading:
                time.sleep(0.002)
                continue
            try:
                ready, _, _ = select.select([self.master], [], [], 0.005)
                data = os.read(self.master, 4096) if ready else b""
            except (BlockingIOError, InterruptedError):
                data = b""
            except OSError:
                return  # master closed: the cable is gone
            with self.lock:
                now = time.monotonic()
                out = self.board.feed(data, now) if data else self.board.tick(now)
            if out and not self.silent:
                with contextlib.suppress(OSError):
                    os.write(self.master, self.garbage + out)

    def events(self, kind: str | None = None) -> list:
        with self.lock:
            return [e for e in self.board.log if kind is None or e.event == kind]

    def pull_cable(self) -> None:
        self._stop.set()
        self._thread.join(2)
        os.close(self.master)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)


@pytest.fixture
def board() -> Iterator[PtyBoard]:
    b = PtyBoard()
    yield b
    b.close()


def _cfg(port: str, timeout_ms: int = 500, health_ms: int = 1000, rate: float = 20.0) -> LinkConfig:
    return LinkConfig(rate_hz=rate, health_timeout_ms=health_ms,
                      serial=SerialLinkConfig(port=port, board_timeout_ms=timeout_ms))


@pytest.fixture
def link(board: PtyBoard) -> Iterator[SerialLink]:
    lk = SerialLink(_cfg(board.path))
    lk.open()
    yield lk
    with contextlib.suppress(LinkError):
        lk.close()


def _poll_until(link: SerialLink, cond: Callable[[LinkStatus], bool], timeout: float = 5.0,
                what: str = "link status") -> LinkStatus:
    return wait_for(lambda: (lambda s: s if cond(s) else None)(link.poll(time.monotonic())),
                    timeout, what)  # type: ignore[return-value]


# --------------------------------------------------------------------------------------------
# Against the in-thread board
# --------------------------------------------------------------------------------------------


def test_open_failure_names_the_port(tmp_path: Path) -> None:
    missing = str(tmp_path / "ttyNOPE")
    with pytest.raises(LinkError, match="ttyNOPE"):
        SerialLink(_cfg(missing)).open()


def test_hello_then_armed_setpoints_reach_the_board(board: PtyBoard, link: SerialLink) -> None:
    st = _poll_until(link, lambda s: s.received > 0, what="first STATUS")
    assert st.connected and not st.armed and st.detail["healthy"]
    link.arm()
    _poll_until(link, lambda s: s.armed, what="ARM acknowledged")
    link.send(Setpoint(surge=0.5, yaw=-0.1))
    wait_for(lambda: board.events("setpoint"), what="setpoint at the board")
    ev = board.events("setpoint")[-1]
    assert ev.result == "ok" and ev.outputs == (400, 600, 0)
    st = _poll_until(link, lambda s: s.detail["ack_ok"] >= 2, what="setpoint ACK")
    assert st.sent == 1 and st.dropped == 0 and st.detail["rtt_ms"] is not None
    assert board.events("arm")[0].timeout_ms == 500


def test_arm_carries_the_configured_board_timeout(board: PtyBoard) -> None:
    link = SerialLink(_cfg(board.path, timeout_ms=750))
    link.open()
    link.arm()
    wait_for(lambda: board.events("arm"), what="ARM at the board")
    assert board.events("arm")[0].timeout_ms == 750
    assert board.board.timeout_ms == 750
    link.close()


def test_board_timeout_to_neutral_over_the_line(board: PtyBoard) -> None:
    link = SerialLink(_cfg(board.path, timeout_ms=100))
    link.open()
    link.arm()
    link.send(Setpoint(surge=0.3))
    wait_for(lambda: board.events("timeout"), what="the board's timeout")
    (applied,) = [e for e in board.events("setpoint") if e.result == "ok"]
    (timeout,) = board.events("timeout")
    assert timeout.t - applied.t >= 0.1
    assert timeout.outputs == (0, 0, 0) and not board.board.armed
    st = _poll_until(link, lambda s: s.detail["board"] and s.detail["board"]["timeouts"] == 1)
    assert not st.armed
    link.close()


def test_stop_sends_neutral_then_disarm(board: PtyBoard, link: SerialLink) -> None:
    link.arm()
    for _ in range(3):
        link.send(Setpoint(surge=0.2))
    assert stop_link(link, StopPlan(disarm=True)).ok
    assert not link.is_open
    wait_for(lambda: board.events("disarm")[1:], what="the final DISARM")
    cmds = [e for e in board.events() if e.event in ("setpoint", "disarm", "arm")]
    assert [c.event for c in cmds[-2:]] == ["setpoint", "disarm"]
    # The stop's neutral is the first command after the thrust, applied while armed; a stop
    # that saw no confirmation in time sends its steps again (that neutral then finds the board
    # disarmed already: "not_armed"), and nothing after the thrust asks for any.
    last_thrust = max(i for i, c in enumerate(cmds) if c.event == "setpoint"
                      and c.requested != (0, 0, 0))
    stop = cmds[last_thrust + 1:]
    assert stop[0].event == "setpoint" and stop[0].requested == (0, 0, 0)
    assert stop[0].result == "ok"
    assert all(c.requested == (0, 0, 0) for c in stop if c.event == "setpoint")
    assert board.board.outputs == (0, 0, 0) and not board.board.armed
    with pytest.raises(LinkError, match=board.path):
        link.send(NEUTRAL)


def test_silent_board_is_detected(board: PtyBoard) -> None:
    link = SerialLink(_cfg(board.path, health_ms=100))
    link.open()
    _poll_until(link, lambda s: s.detail["healthy"], what="healthy")
    board.silent = True
    st = _poll_until(link, lambda s: not s.detail["healthy"], what="silence detected")
    assert st.last_rx_age_s is not None and st.last_rx_age_s > 0.1
    board.silent = False
    _poll_until(link, lambda s: s.detail["healthy"], what="healthy again")
    link.close()


def test_garbage_from_the_board_is_counted_and_dropped(board: PtyBoard, link: SerialLink) -> None:
    stale = p.encode(p.AckMsg(0, 0, 0))  # seq 0 again and again: a replay after the first
    bad_crc = bytearray(p.encode(p.StatusMsg(9, 1, 999, 999, 999, 0, 0, 0, 0, 0, 0, 0, 0, 0)))
    bad_crc[5] ^= 0x10
    board.garbage = b"\xde\xad\xbe\xef" + stale + bytes(bad_crc) + p.encode(p.ArmMsg(0, 100))
    link.arm()
    for _ in range(5):
        link.send(Setpoint(yaw=0.1))
    # the garbage goes out with each of the board's writes (its 10 Hz STATUS among them)
    st = _poll_until(link, lambda s: s.detail["ack_ok"] >= 6 and s.detail["crc_errors"] >= 3,
                     what="all ACKs despite garbage")
    assert st.armed and st.detail["healthy"]
    assert st.detail["replays"] >= 3
    assert st.detail["unexpected"] >= 3  # an ARM is not the board's to send
    assert st.dropped >= st.detail["crc_errors"] + st.detail["replays"]
    assert st.detail["board"]["outputs"] in ([0, 0, 0], [100, -100, 0])


def test_pulled_cable_shows_in_poll_and_send_names_the_port(
    board: PtyBoard, link: SerialLink
) -> None:
    _poll_until(link, lambda s: s.received > 0)
    board.pull_cable()
    st = _poll_until(link, lambda s: not s.connected, what="the hang-up noticed by poll")
    assert board.path in str(st.detail["error"])  # poll reports, it does not raise
    assert st.last_rx_age_s is None
    with pytest.raises(LinkError, match=f"{board.path}: not open"):
        link.send(NEUTRAL)


def test_write_failure_names_the_port(board: PtyBoard, link: SerialLink) -> None:
    board.pull_cable()

    def send_fails() -> bool:
        try:
            link.send(NEUTRAL)
        except LinkError as exc:
            assert board.path in str(exc)
            return True
        return False

    wait_for(send_fails, what="LinkError from send after the cable is pulled")


def test_write_timeout_when_the_line_backs_up(board: PtyBoard) -> None:
    board.reading = False
    link = SerialLink(_cfg(board.path, rate=200.0))  # write timeout 20 ms
    link.open()
    t0 = time.monotonic()
    with pytest.raises(LinkError, match=rf"{board.path}.*timed out"):
        for _ in range(200_000):
            link.send(NEUTRAL)
    assert time.monotonic() - t0 < 30
    assert not link.is_open


def test_a_stall_after_a_complete_write_is_not_a_write_timeout(
        board: PtyBoard, monkeypatch: pytest.MonkeyPatch) -> None:
    """dipd descheduled for 60 ms right after its bytes left (a loaded companion computer),
    against a write timeout of 20 ms: every byte was written, so the link stays up (pyserial's
    own write reported a timeout here, and the daemon took the link for a wedged one)."""
    link = SerialLink(_cfg(board.path, rate=200.0))  # write timeout 20 ms
    link.open()
    real_write = os.write

    def write_then_stall(fd: int, data: bytes | memoryview) -> int:
        n = real_write(fd, data)
        time.sleep(0.06)
        return n

    link.arm()
    _poll_until(link, lambda s: s.armed, what="ARM acknowledged")
    monkeypatch.setattr(os, "write", write_then_stall)
    link.send(Setpoint(surge=0.25))
    monkeypatch.undo()
    assert link.is_open
    wait_for(lambda: board.events("setpoint"), what="setpoint at the board")
    assert board.events("setpoint")[-1].result == "ok"
    link.close()


def test_close_and_reopen_counts_a_reconnect(board: PtyBoard, link: SerialLink) -> None:
    link.arm()
    _poll_until(link, lambda s: s.armed)
    link.close()
    link.close()  # idempotent
    link.open()
    # a new connection starts disarmed: open() sends DISARM
    wait_for(lambda: not board.board.armed, what="the board disarmed by the hello")
    st = _poll_until(link, lambda s: s.detail["ack_ok"] >= 1 and not s.armed,
                     what="the hello's DISARM acknowledged")
    assert st.reconnects == 1


def test_loop_url_hears_only_its_own_frames() -> None:
    link = SerialLink(_cfg("loop://"))
    link.open()
    link.arm()
    link.send(Setpoint(surge=0.1))
    st = link.poll(time.monotonic())
    assert st.received == 0 and st.detail["unexpected"] == 4  # DISARM, HEARTBEAT, ARM, SETPOINT
    report = stop_link(link, StopPlan(disarm=True), confirm_s=0.1)
    assert not report.ok and not report.far_end.heard  # its own echo is no confirmation


# --------------------------------------------------------------------------------------------
# Against the emulator process (what the hardware-in-the-loop rig runs)
# --------------------------------------------------------------------------------------------


class Emulator:
    def __init__(self, tmp: Path, *args: str) -> None:
        self.link_path = str(tmp / "board-tty")
        self.log_path = tmp / "board.jsonl"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "dipd.links.emulators.board", "--pty", self.link_path,
             "--log", str(self.log_path), *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        assert self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], 20)
        line = self.proc.stdout.readline() if ready else ""
        assert line.startswith("READY "), (line, self.proc.poll())

    def records(self) -> list[dict]:
        if not self.log_path.exists():
            return []
        lines = self.log_path.read_text().splitlines()
        return [json.loads(s) for s in lines if s.endswith("}")]

    def events(self, kind: str) -> list[dict]:
        return [r for r in self.records() if r["event"] == kind]

    def terminate(self) -> int:
        self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(10)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)


@pytest.fixture
def emulator_factory(tmp_path: Path) -> Iterator[Callable[..., Emulator]]:
    made: list[Emulator] = []

    def make(*args: str) -> Emulator:
        e = Emulator(tmp_path, *args)
        made.append(e)
        return e

    yield make
    for e in made:
        e.kill()


def _stream_until(link: SerialLink, sp: Setpoint, cond: Callable[[], object],
                  timeout: float = 5.0) -> LinkStatus:
    deadline = time.monotonic() + timeout
    while True:
        link.send(sp)
        st = link.poll(time.monotonic())
        if cond():
            return st
        assert time.monotonic() < deadline, "condition not reached while streaming"
        time.sleep(0.02)


def test_emulator_logs_commands_and_exits_cleanly(
    emulator_factory: Callable[..., Emulator],
) -> None:
    emu = emulator_factory()
    link = SerialLink(_cfg(emu.link_path))
    link.open()
    link.arm()
    sp = Setpoint(surge=0.2, heave=0.1)
    _stream_until(link, sp, lambda: len([r for r in emu.events("setpoint")
                                         if r["result"] == "ok"]) >= 5)
    st = link.poll(time.monotonic())
    assert st.armed and st.detail["healthy"]
    assert stop_link(link, StopPlan(disarm=True)).ok
    wait_for(lambda: emu.events("disarm")[1:], what="DISARM in the log")
    assert emu.terminate() == 0
    recs = emu.records()
    assert recs[0]["event"] == "start" and recs[-1]["event"] == "exit"
    ok = [r for r in recs if r["event"] == "setpoint" and r["result"] == "ok"]
    assert ok[0]["outputs"] == [200, 200, 100] and ok[-1]["outputs"] == [0, 0, 0]
    assert all(isinstance(r["t"], float) and isinstance(r["wall"], float) for r in recs)
    assert [r["t"] for r in recs] == sorted(r["t"] for r in recs)
    assert not os.path.lexists(emu.link_path)  # the link path is removed on exit


def test_emulator_silent(emulator_factory: Callable[..., Emulator]) -> None:
    emu = emulator_factory("--silent")
    link = SerialLink(_cfg(emu.link_path, health_ms=100))
    link.open()
    t_open = time.monotonic()
    st = _stream_until(link, NEUTRAL, lambda: time.monotonic() - t_open > 0.2)
    assert st.received == 0 and not st.detail["healthy"] and not st.detail["heard"]
    assert emu.events("setpoint")  # it hears, it just never answers
    link.close()


def test_emulator_garbage_never_corrupts_a_command(
    emulator_factory: Callable[..., Emulator],
) -> None:
    emu = emulator_factory("--garbage-rate", "0.5", "--seed", "7")
    link = SerialLink(_cfg(emu.link_path))
    link.open()
    link.arm()
    sps = [Setpoint(surge=0.1 * (i % 5), yaw=0.05 * (i % 3)) for i in range(40)]
    sent = {p.setpoint_outputs(s) for s in sps} | {(0, 0, 0)}
    for s in sps:
        link.send(s)
        link.poll(time.monotonic())
        time.sleep(0.01)
    st = _stream_until(link, sps[-1], lambda: True)
    assert st.dropped > 0 and st.detail["healthy"] and st.armed
    for r in emu.events("setpoint"):
        assert tuple(r["outputs"]) in sent
    assert stop_link(link, StopPlan(disarm=True)).ok
    assert emu.terminate() == 0


def test_emulator_replug_and_reconnect(emulator_factory: Callable[..., Emulator]) -> None:
    emu = emulator_factory()
    link = SerialLink(_cfg(emu.link_path))
    link.open()
    _poll_until(link, lambda s: s.received > 0)
    emu.proc.send_signal(signal.SIGUSR1)

    def fails() -> bool:
        try:
            link.send(NEUTRAL)
            link.poll(time.monotonic())
        except LinkError:
            return True
        return False

    wait_for(fails, what="the pulled cable")
    wait_for(lambda: emu.events("replug"), what="the new pty")
    link.close()
    link.open()
    link.arm()
    st = _stream_until(link, Setpoint(surge=0.1), lambda: any(
        r["result"] == "ok" for r in emu.events("setpoint")))
    assert st.reconnects == 1
    assert stop_link(link, StopPlan(disarm=True)).ok
    assert emu.terminate() == 0


def test_emulator_board_timeout_when_the_host_dies(
    emulator_factory: Callable[..., Emulator],
) -> None:
    emu = emulator_factory()
    link = SerialLink(_cfg(emu.link_path, timeout_ms=150))
    link.open()
    link.arm()
    _stream_until(link, Setpoint(surge=0.3), lambda: any(
        r["result"] == "ok" for r in emu.events("setpoint")))
    # the host stops streaming (as if killed) without neutral or disarm
    wait_for(lambda: emu.events("timeout"), what="the board's own timeout")
    last_ok = [r for r in emu.events("setpoint") if r["result"] == "ok"][-1]
    (timeout,) = emu.events("timeout")
    assert 0.15 <= timeout["t"] - last_ok["t"] < 0.5
    assert timeout["outputs"] == [0, 0, 0] and timeout["armed"] is False
    link.close()
    assert emu.terminate() == 0
