"""Scenarios 2 and 10: the camera dies mid-approach; a camera gone for good is a logged wait.

The scripted camera's ``outage_s`` stalls the frame pipeline on cue: the device hangs (no frame
within any read timeout) and cannot be reopened for the outage's length.  A file source that
ends would not do: its end of stream stops the daemon, by design.
"""

from __future__ import annotations

import signal
import statistics
import time

from hil_tests.rig import (
    MARGIN_S,
    PERIOD_S,
    Rig,
    approach_script,
    is_neutral,
    needs_emulator,
    wait_until,
)

FRAME_TIMEOUT_S = 0.5  # watchdog.frame_timeout_ms (default)
OUTAGE_AT = 3.0  # script seconds: well after APPROACH (reached in < 1 s of script)


def _last_frame_before(dipd_records: list[dict], t_event: float) -> dict:
    """The last observation (frame capture time ``t``) before an event."""
    obs = [r for r in dipd_records if r["kind"] == "observation" and r["t"] < t_event]
    assert obs, "no frame was processed before the stall"
    return obs[-1]


def test_camera_lost_mid_approach_goes_neutral_and_reopens(rig: Rig) -> None:
    needs_emulator("it times neutral on the emulator's command log")
    board = rig.start_board("serial")
    # After the fault the diver lowers the arm and points again: a new mission needs a new gesture.
    script = rig.write_script(approach_script(outage_at=OUTAGE_AT, outage_s=1.5,
                                              repoint_at=(OUTAGE_AT + 0.3,)))
    dipd = rig.start_dipd(rig.config(board, script))
    t_approach = dipd.wait_state("APPROACH", 20.0)["t"]
    stall = dipd.wait_record(lambda r: r["kind"] == "watchdog" and r["event"] == "no frames"
                             and not r["resolved"], 20.0, "the frame watchdog to trip")
    resumed = dipd.wait_record(lambda r: r["kind"] == "watchdog" and r["event"] == "no frames"
                               and r["resolved"], 15.0, "frames to come back")
    # Frames flow again after the reopen and, at the diver's new gesture, the mission starts over.
    dipd.wait_record(lambda r: r["kind"] == "transition" and r["dst"] == "APPROACH"
                     and r["t"] > resumed["t"], 20.0, "a new approach after the reopen")
    assert dipd.stop() == 0, dipd.proc.err()[-3000:]
    board.stop()

    recs = dipd.records()
    last = _last_frame_before(recs, stall["t"])
    assert last["state"] == "APPROACH", "the outage must begin mid-approach"
    t_stall = last["t"]  # capture time of the last frame before the source stopped
    cmds = board.commands()
    thrust_before = [c for c in cmds
                     if t_approach < c["t"] < t_stall and not is_neutral(c, "serial")]
    assert thrust_before, "no thrust during the approach before the outage"
    # Neutral at the board within the frame timeout plus one setpoint period (and margin).
    first_neutral = next(c for c in cmds if c["t"] > t_stall and is_neutral(c, "serial"))
    assert first_neutral["t"] - t_stall <= FRAME_TIMEOUT_S + PERIOD_S + MARGIN_S, \
        f"neutral {first_neutral['t'] - t_stall:.3f} s after the last frame"
    # ... and nothing but neutral until frames are back.
    blind = [c for c in cmds if first_neutral["t"] <= c["t"] <= resumed["t"]]
    assert blind and all(is_neutral(c, "serial") for c in blind)
    # The state went back to IDLE because of the frame watchdog.
    trs = [r for r in recs if r["kind"] == "transition"]
    fault = next(r for r in trs if r["t"] >= t_stall)
    assert (fault["src"], fault["dst"], fault["outcome"]) == ("APPROACH", "IDLE", "fault")
    assert "frame watchdog" in fault["reason"]
    # The disarm follows the approach's end; the board is not left armed while blind.
    disarm = next(e for e in board.events("disarm") if e["t"] > t_stall)
    assert disarm["t"] - t_stall <= FRAME_TIMEOUT_S + PERIOD_S + MARGIN_S
    # The camera was closed and reopened (the capture thread logs it).
    err = dipd.proc.err()
    assert "camera lost" in err and "reopened after" in err, err[-3000:]
    assert "Traceback" not in err


def test_systemd_watchdog_pings_while_alive_and_a_lost_camera_is_a_logged_wait(
        rig: Rig) -> None:
    """A camera gone for good is a wait that the journal and systemd's status show, not a hang:
    was a watchdog kill every ~20 s for ever (the start limit never reached)."""
    watchdog_s = 1.0
    sock = rig.notify_socket()
    board = rig.start_board("serial")
    script = rig.write_script(approach_script(outage_at=4.0, outage_s=None))  # never back
    env = {"NOTIFY_SOCKET": str(sock.path), "WATCHDOG_USEC": str(int(watchdog_s * 1e6))}
    dipd = rig.start_dipd(rig.config(board, script), env=env)
    stall = dipd.wait_record(lambda r: r["kind"] == "watchdog" and r["event"] == "no frames"
                             and not r["resolved"], 30.0, "the frame pipeline to stall")
    t_stall = _last_frame_before(dipd.records(), stall["t"])["t"]
    watch_until = t_stall + 3 * watchdog_s  # watch three watchdog periods of the outage
    wait_until(lambda: time.monotonic() > watch_until, 10.0, "the outage")
    dipd.assert_alive()
    t_term = dipd.proc.signal(signal.SIGTERM)
    assert dipd.proc.wait(10.0) == 0, dipd.proc.err()[-3000:]

    lines = sock.lines()
    assert lines[0] == "READY=1" and lines[1].startswith("STATUS="), lines[:3]
    ready = sock.times("READY=1")[0]
    pings = [t for t in sock.times("WATCHDOG=1") if t < t_term]
    assert pings and pings[0] >= ready, "no WATCHDOG=1 after READY=1"
    # About every half period, before and during the outage, never a gap that would trip it.
    gaps = [b - a for a, b in zip([ready, *pings], pings, strict=False)]
    assert len([t for t in pings if t <= t_stall]) >= 4
    assert abs(statistics.median(gaps[1:]) - watchdog_s / 2) < 0.1, gaps
    assert max(gaps) < watchdog_s, f"a {max(gaps):.2f} s gap would have tripped systemd"
    assert [t for t in pings if t > t_stall + 2 * watchdog_s], "pings stopped in the outage"
    # The wait is said: in systemd's status line and in the journal.
    assert any(ln.startswith("STATUS=") and "waiting for the camera" in ln for ln in lines)
    assert "camera lost" in dipd.proc.err() or "camera still unavailable" in dipd.proc.err()
    assert "STOPPING=1" in lines
