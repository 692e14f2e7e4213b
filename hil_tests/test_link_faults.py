"""Scenarios 3, 4 and 5: the cable pulled and replugged, a silent board, garbage on the line."""

from __future__ import annotations

import itertools
import os
import random

from dipd.control.setpoint import Setpoint
from dipd.links import protocol as p
from dipd.links.protocol import setpoint_outputs
from hil_tests.rig import (
    BOARD_TIMEOUT_MS,
    CAMERA_FPS,
    MARGIN_S,
    PERIOD_S,
    Board,
    Rig,
    approach_script,
    is_neutral,
    mission_script,
    needs_emulator,
    wait_until,
)

HEALTH_TIMEOUT_S = 1.0  # link.health_timeout_ms in the rig's serial config
BACKOFF_S = 0.5  # link.reconnect_backoff_s


def _board(rig: Rig, *args: str) -> Board:
    needs_emulator("the scenario injects a fault only the emulator can")
    board = rig.start_board("serial", *args)
    assert isinstance(board, Board)
    return board


def _hellos(board: Board) -> list[dict]:
    """Each connection's hello: a DISARM, then at once a HEARTBEAT (docs/protocol.md §6)."""
    evs = board.events()
    return [a for a, b in itertools.pairwise(evs)
            if a["event"] == "disarm" and b["event"] == "heartbeat" and b["seq"] == a["seq"] + 1
            and b["t"] - a["t"] < 0.01]


def _pull_and_replug(rig: Rig, mid_approach: bool) -> None:
    """Pull the cable (the emulator closes its pty and links a new one at the same path)."""
    board = _board(rig)
    # The diver points again every 3 s (a new mission needs a new gesture after the fault).
    rows = (approach_script(repoint_at=range(3, 60, 3)) if mid_approach
            else [{"t": 0.0}, {"t": 60.0}])  # no diver: IDLE
    dipd = rig.start_dipd(rig.config(board, rig.write_script(rows)))
    if mid_approach:
        t_approach = dipd.wait_state("APPROACH", 20.0)["t"]
        board.wait_event(lambda e: board.is_command(e) and not is_neutral(e, "serial"), 10.0,
                         "thrust at the board", after=t_approach)
    else:
        wait_until(lambda: len(board.commands()) >= 10, 20.0, "the setpoint stream")
    t_pull = board.replug()
    replug = board.wait_event(lambda e: e["event"] == "replug", 5.0, "the replug")
    lost = dipd.wait_record(lambda r: r["kind"] == "watchdog" and r["event"] == "link silent"
                            and not r["resolved"], 10.0, "dipd to see the link go")
    back = dipd.wait_record(lambda r: r["kind"] == "watchdog" and r["event"] == "link silent"
                            and r["resolved"] and r["t"] > lost["t"], 10.0, "the link back")
    hello = wait_until(lambda: next((h for h in _hellos(board) if h["t"] > replug["t"]), None),
                       10.0, "the reconnection's hello")
    if mid_approach:  # the mission starts over on the new cable: armed again, thrust again
        rearm = board.wait_event(lambda e: e["event"] == "arm", 20.0, "a new ARM",
                                 after=hello["t"])
        board.wait_event(lambda e: board.is_command(e) and not is_neutral(e, "serial"), 10.0,
                         "thrust after the reconnection", after=rearm["t"])
    wait_until(lambda: len([c for c in board.commands() if c["t"] > hello["t"]]) >= 25,
               10.0, "the stream to resume")
    assert dipd.stop() == 0, dipd.proc.err()[-3000:]
    events = board.stop()

    after = [e for e in events if e["t"] > replug["t"]
             and e["event"] in ("setpoint", "arm", "disarm", "heartbeat")]
    # Neutral on reconnection: the first thing on the new cable is the hello (DISARM), then
    # neutral setpoints until a mission arms again.
    assert after[0] == hello and hello["outputs"] == [0, 0, 0], after[:3]
    t_rearm = rearm["t"] if mid_approach else float("inf")
    before_arm = [e for e in after if e["t"] < t_rearm and e["event"] == "setpoint"]
    assert before_arm and all(e["requested"] == [0, 0, 0] for e in before_arm)
    if mid_approach:  # the board went neutral on its own timeout: nothing reached it meanwhile
        neutral = next(e for e in events if e["t"] > t_pull and e["event"] in ("timeout",
                                                                              "disarm"))
        assert neutral["t"] - t_pull <= BOARD_TIMEOUT_MS / 1000 + MARGIN_S
    # Commands resume at the configured rate once reconnected (plus up to one a frame while
    # an approach sends each new observation at once).
    sps = [e["t"] for e in after if e["event"] == "setpoint"]
    assert len(sps) >= 20
    rate = (len(sps) - 1) / (sps[-1] - sps[0])
    assert 0.85 / PERIOD_S < rate <= 1.15 / PERIOD_S + (CAMERA_FPS if mid_approach else 0), rate
    # The loss (seen at the first failed write), the reconnect and the recovery are logged.
    assert lost["t"] - t_pull < PERIOD_S + MARGIN_S
    assert hello["t"] - lost["t"] < BACKOFF_S + 2 * PERIOD_S + MARGIN_S
    assert back["t"] > hello["t"] - 0.05
    if mid_approach:
        tr = next(r for r in dipd.transitions() if r["t"] >= lost["t"] - 0.01)
        assert (tr["src"], tr["dst"], tr["reason"]) == ("APPROACH", "IDLE", "link silent")
    err = dipd.proc.err()
    assert "link serial silent" in err and "link serial reopened" in err, err[-3000:]
    assert "Traceback" not in err


def test_cable_pulled_and_replugged_while_idle(rig: Rig) -> None:
    _pull_and_replug(rig, mid_approach=False)


def test_cable_pulled_and_replugged_mid_approach(rig: Rig) -> None:
    """Regression (fails on a12980a): leaving APPROACH disarmed through the already-closed
    device, the dropped executor future's LinkError reached the loop's exception handler and
    the daemon stopped as a fault (exit 1)."""
    _pull_and_replug(rig, mid_approach=True)


def test_silent_board_detected_within_health_timeout(rig: Rig) -> None:
    board = _board(rig, "--silent")
    dipd = rig.start_dipd(rig.config(board, rig.write_script(approach_script())))
    lost = dipd.wait_record(lambda r: r["kind"] == "watchdog" and r["event"] == "link silent"
                            and not r["resolved"], 10.0, "the silent board to be noticed")
    # It keeps trying: a new hello after the reconnect backoff.
    wait_until(lambda: len(_hellos(board)) >= 3, 10.0, "two reconnect attempts")
    dipd.assert_alive()
    assert dipd.stop() == 0, dipd.proc.err()[-3000:]
    board.stop()
    hellos = _hellos(board)
    t_open = hellos[0]["t"]  # the board logged dipd's hello at open(): the clock starts there
    detect = lost["t"] - t_open
    assert HEALTH_TIMEOUT_S - 0.05 <= detect <= HEALTH_TIMEOUT_S + MARGIN_S, detect
    assert all(b["t"] - a["t"] >= BACKOFF_S for a, b in itertools.pairwise(hellos))
    err = dipd.proc.err()
    assert "link serial silent" in err and "reconnecting" in err
    assert "Traceback" not in err


def test_silent_board_never_healthy_and_never_driven(rig: Rig) -> None:
    """Regression (fails on a12980a): after each reconnect the silence was counted from open(),
    the link reported "answering again" though nothing was heard, and the next mission armed
    and streamed thrust to a board that never answered."""
    board = _board(rig, "--silent")
    dipd = rig.start_dipd(rig.config(board, rig.write_script(approach_script())))
    lost = dipd.wait_record(lambda r: r["kind"] == "watchdog" and r["event"] == "link silent"
                            and not r["resolved"], 10.0, "the silent board to be noticed")
    wait_until(lambda: len(_hellos(board)) >= 4, 10.0, "three reconnect attempts")
    assert dipd.stop() == 0
    board.stop()
    resolved = [r for r in dipd.records("watchdog") if r["event"] == "link silent"
                and r["resolved"]]
    assert not resolved, "the link was reported healthy though the board never answered"
    driven = [e for e in board.commands() if e["t"] > lost["t"] + PERIOD_S + MARGIN_S
              and not is_neutral(e, "serial")]
    assert not driven, f"{len(driven)} thrust commands applied while the link was silent"


# --------------------------------------------------------------------------------------------
# Garbage
# --------------------------------------------------------------------------------------------

INJECTED = 900  # a thrust value dipd never sends here: it must never reach the outputs


def _garbage(rng: random.Random, stale_seq: int, fresh_seq: int) -> list[tuple[str, bytes]]:
    """Host → board junk, each piece delimited so it cannot spoil dipd's own frames."""
    d = p.DELIMITER
    bogus = p.SetpointMsg(fresh_seq, INJECTED, INJECTED, INJECTED)
    frame = p.encode(bogus)
    flipped = bytearray(frame)
    flipped[5] ^= 0x10  # inside the body: the CRC no longer matches
    packet = p.encode_packet(bogus)
    bad_crc = p.frame_packet(packet[:-2] + bytes([packet[-2] ^ 0xFF, packet[-1]]))
    wrong_version = p.frame_packet(
        p.pack_packet(p.MsgType.SETPOINT, fresh_seq, packet[4:-2], version=2))
    noise = bytes(rng.randrange(1, 256) for _ in range(rng.randrange(5, 40)))
    return [
        ("framing", d + noise + d),  # random bytes
        ("framing", d + bytes(rng.randrange(1, 256) for _ in range(100)) + d),  # overflow
        ("framing", frame[: len(frame) // 2] + d),  # truncated
        ("crc", bytes(flipped)),  # corrupted
        ("crc", bad_crc),  # wrong CRC
        ("malformed", wrong_version),
        ("replay", p.encode(p.SetpointMsg(stale_seq, INJECTED, INJECTED, INJECTED))),
    ]


def test_garbage_on_the_line_is_counted_dropped_and_never_applied(rig: Rig) -> None:
    # Board → host: its answers come with random bytes, truncated, bit-flipped and stale copies.
    board = _board(rig, "--garbage-rate", "0.3", "--seed", "7")
    script = rig.write_script(mission_script(grow_from=2.5, grow_to=6.0))
    dipd = rig.start_dipd(rig.config(board, script), "--once")
    t_approach = dipd.wait_state("APPROACH", 20.0)["t"]
    try:
        first = board.wait_event(lambda e: e["event"] == "setpoint" and e["result"] == "ok",
                                 10.0, "an applied setpoint", after=t_approach)
    except AssertionError as e:  # (seen once beside a busy core: which state was dipd in?)
        raise AssertionError(f"{e}; dipd's transitions: {dipd.transitions()}") from None
    # Host → board: the test writes junk into the same serial line while dipd streams.
    rng = random.Random(11)
    sent: dict[str, int] = {}
    fd = os.open(board.path, os.O_WRONLY | os.O_NOCTTY)
    try:
        for _ in range(5):
            last = [e for e in board.events("setpoint") if e["result"] == "ok"][-1]
            stale = (last["seq"] - 3) % 65536
            for kind, junk in _garbage(rng, stale, (last["seq"] + 5000) % 65536):
                os.write(fd, junk)
                sent[kind] = sent.get(kind, 0) + 1
            wait_until(lambda s=last["seq"]: any(e["event"] == "setpoint" and e["seq"] > s + 1
                                                 for e in board.events()), 5.0, "dipd to go on")
    finally:
        os.close(fd)
    rc = dipd.proc.wait(45.0)
    assert rc == 0, dipd.proc.err()[-3000:]
    events = board.stop()

    # Never a crash: the mission arrived, the link never looked dead.
    assert dipd.transitions()[-1]["outcome"] == "arrived"
    assert not [r for r in dipd.records("watchdog") if r["event"] == "link silent"]
    assert "Traceback" not in dipd.proc.err()
    # Counted and dropped, by kind (the board's log has one "dropped" line per frame).
    dropped: dict[str, int] = {}
    for e in events:
        if e["event"] == "dropped" and e["t"] > first["t"]:
            dropped[e["reason"]] = dropped.get(e["reason"], 0) + 1
    # (a truncated frame may decode to a short packet or fail its CRC: the kinds can trade)
    assert sum(dropped.values()) >= sum(sent.values()), (sent, dropped)
    assert all(dropped.get(kind, 0) >= 1 for kind in sent), (sent, dropped)
    assert dropped["replay"] >= sent["replay"]
    exit_rec = events[-1]
    assert exit_rec["faults"] > 0, "the emulator injected nothing board → host"
    assert exit_rec["counters"]["replays"] >= sent["replay"]
    # Never a wrong command: nothing injected reached the outputs, and every applied setpoint is
    # one dipd streamed (telemetry, mapped to thruster ‰ as the link does).
    assert not [e for e in events if INJECTED in e.get("outputs", ())]
    streamed = {setpoint_outputs(Setpoint(r["surge"], r["yaw"], r["heave"]))
                for r in dipd.records("setpoint")}
    applied = [e for e in events if e["event"] == "setpoint" and e["result"] == "ok"]
    assert len(applied) > 20
    for e in applied:
        assert any(max(abs(a - b) for a, b in zip(e["requested"], s, strict=True)) <= 1
                   for s in streamed), f"applied {e['requested']} was never streamed"
