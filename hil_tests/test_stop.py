"""Scenarios 6 and 7: the daemon stopped mid-approach, politely (SIGTERM) and not (SIGKILL)."""

from __future__ import annotations

import signal
import subprocess
import time

import pytest

from hil_tests.rig import (
    BOARD_TIMEOUT_MS,
    MARGIN_S,
    PERIOD_S,
    Board,
    DeviceBoard,
    Dipd,
    Rig,
    approach_script,
    dipd_command,
    is_neutral,
    kill_when_drained,
    needs_emulator,
    needs_link,
)


def _approaching(rig: Rig, link_type: str, *board_args: str,
                 **sections: dict) -> tuple[Board | DeviceBoard, Dipd]:
    """dipd approaching a target that never grows, with thrust reaching the board."""
    link = link_type
    board = rig.start_board(link, *board_args)
    dipd = rig.start_dipd(rig.config(board, rig.write_script(approach_script()), **sections))
    t_approach = dipd.wait_state("APPROACH", 20.0)["t"]
    if isinstance(board, Board):
        board.wait_event(lambda e: board.is_command(e) and not is_neutral(e, link), 10.0,
                         "thrust at the board", after=t_approach)
    else:  # a real board: the telemetry says what was streamed
        dipd.wait_record(lambda r: r["kind"] == "setpoint" and r["surge"] > 0, 10.0, "thrust")
    return board, dipd


@pytest.mark.parametrize("link", ["serial", "mavlink"])
def test_sigterm_mid_approach_neutral_and_disarm_before_exit(rig: Rig, link: str) -> None:
    needs_link(link)
    board, dipd = _approaching(rig, link)
    t_term = dipd.proc.signal(signal.SIGTERM)
    assert dipd.proc.wait(10.0) == 0, dipd.proc.err()[-3000:]
    t_exit = dipd.proc.exited_at
    assert t_exit is not None
    stop = dipd.records("stop")[-1]
    assert stop["exit_code"] == 0 and "SIGTERM" in stop["reason"]
    last_tr = dipd.transitions()[-1]
    assert (last_tr["src"], last_tr["dst"], last_tr["outcome"]) == ("APPROACH", "IDLE", "stopped")

    if not isinstance(board, Board):
        status = board.status()
        assert not status["armed"] and not status.get("timed_out", False), status
        assert status.get("outputs", [0, 0, 0]) == [0, 0, 0], status
        return

    board.stop()
    cmds = board.commands()
    after = [c for c in cmds if c["t"] > t_term]
    first_neutral = next(c for c in after if is_neutral(c, link))
    assert first_neutral["t"] - t_term < PERIOD_S + MARGIN_S
    assert all(is_neutral(c, link) for c in after if c["t"] >= first_neutral["t"])
    assert first_neutral["t"] < t_exit
    if link == "serial":
        # The approach's end disarms at once; the final stop (neutral, disarm) comes after the
        # stream thread has stopped, so nothing follows it.
        disarm = [e for e in board.events("disarm") if e["t"] > t_term][-1]
        assert disarm["result"] == "ok" and disarm["outputs"] == [0, 0, 0]
        later = [e for e in board.events("setpoint", "arm") if e["t"] > disarm["t"]]
        assert not later, f"commands after the final disarm: {later}"
    else:
        disarm = [e for e in board.events("command_long")
                  if e["t"] > t_term and e["params"][0] == 0][-1]
        assert disarm["result"] == "MAV_RESULT_ACCEPTED"
        assert not board.events("outputs")[-1]["armed"]
        assert not [c for c in cmds if c["t"] > disarm["t"] and not is_neutral(c, link)]
    # Both reached the board before the process was gone (exit is polled within 5 ms).
    assert disarm["t"] < t_exit + 0.005, (disarm["t"] - t_exit)


@pytest.mark.parametrize("link", ["serial", "mavlink"])
def test_sigkill_mid_approach_board_timeout_neutralises(rig: Rig, link: str) -> None:
    needs_link(link)
    pilot_timeout_s = 1.0
    if link == "serial":
        board, dipd = _approaching(rig, link)
        timeout_s = BOARD_TIMEOUT_MS / 1000
    else:  # ArduSub's FS_PILOT_TIMEOUT, shortened (range 0.1–3 s) to keep the test short
        board, dipd = _approaching(rig, link, "--pilot-timeout", str(pilot_timeout_s),
                                   link={"mavlink": {"pilot_timeout_s": pilot_timeout_s}})
        timeout_s = pilot_timeout_s
    if isinstance(board, Board):  # frozen, then killed with nothing in flight to the emulator
        t_kill = kill_when_drained(dipd, board, quiet_s=min(0.3, timeout_s / 3))
    else:
        t_kill = dipd.proc.signal(signal.SIGKILL)
    assert dipd.proc.wait(5.0) == -signal.SIGKILL
    if not isinstance(board, Board):
        time.sleep(timeout_s + MARGIN_S)  # a real board has no log to wait on
        status = board.status()
        assert not status["armed"], status
        if "timed_out" in status:
            assert status["timed_out"] and status["outputs"] == [0, 0, 0], status
        return

    if link == "serial":
        fired = board.wait_event(lambda e: e["event"] == "timeout", timeout_s + 5.0,
                                 "the board's own timeout", after=t_kill)
    else:
        fired = board.wait_event(lambda e: e["event"] == "failsafe" and e["state"] == "occurred",
                                 timeout_s + 5.0, "ArduSub's pilot-input failsafe",
                                 after=t_kill)
    board.stop()
    cmds = board.commands()
    last = [c for c in cmds if c["t"] < fired["t"]][-1]
    assert not is_neutral(last, link), "dipd could not have sent neutral: it was killed"
    assert last["t"] <= t_kill  # drained: a starved emulator logs nothing after the kill
    # The failsafe fires one timeout after the last command, give or take the emulator's poll.
    assert timeout_s - 0.01 <= fired["t"] - last["t"] <= timeout_s + 0.1, fired["t"] - last["t"]
    if link == "serial":
        assert fired["outputs"] == [0, 0, 0] and not fired["armed"]
    else:
        assert fired["action"] == "neutral+disarm"
        outs = board.events("outputs")[-1]
        assert not outs["armed"] and all(v == 1500 for v in outs["channels"].values())


@pytest.mark.parametrize("config_after", ["unchanged", "invalid"])
def test_sigkill_on_the_serial_board_then_safe_stop_takes_the_session_over(
        rig: Rig, config_after: str) -> None:
    """Issue 16, defect 1 and 2: the unit's ExecStopPost= after a SIGKILL mid-approach.

    Was: the new process numbered its frames from 0, the board (still armed by the dead one)
    dropped them all as replays, safe-stop printed "disarmed" and exited 0, and thrust went on
    until the board's own timeout (3 s here).  And with the config file broken meanwhile,
    safe-stop stopped on the config error before it opened anything.  Now it takes the session
    over (numbering from the board's STATUS), on the link the daemon noted it opened.
    """
    needs_emulator("it reads the emulator's command log")
    board_timeout_ms = 3000
    board = rig.start_board("serial", "--timeout-ms", str(board_timeout_ms))
    assert isinstance(board, Board)
    runtime = rig.tmp / "run"  # what RuntimeDirectory=dipd gives the service
    env = {"RUNTIME_DIRECTORY": str(runtime)}
    cfg = rig.config(board, rig.write_script(approach_script()),
                     link={"serial": {"board_timeout_ms": board_timeout_ms}})
    dipd = rig.start_dipd(cfg, env=env)
    t_approach = dipd.wait_state("APPROACH", 20.0)["t"]
    board.wait_event(lambda e: board.is_command(e) and not is_neutral(e, "serial"), 10.0,
                     "thrust at the board", after=t_approach)
    t_kill = kill_when_drained(dipd, board, quiet_s=0.5)  # the board's timeout is 3 s
    assert dipd.proc.wait(5.0) == -signal.SIGKILL
    if config_after == "invalid":  # an edit mid-run: it no longer even parses as a dipd config
        cfg.write_text("link:\n  type: serial\n  serial: {port: 42, board_timeout_ms: -1}\n")
    r = subprocess.run([*dipd_command(), "safe-stop", "--config", str(cfg)], cwd=rig.tmp,
                       env={**_env(), **env}, capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stdout + r.stderr
    end = board.wait_event(lambda e: e["event"] in ("disarm", "timeout") and not e["armed"],
                           5.0, "the board disarmed", after=t_kill)
    board.stop()
    assert end["event"] == "disarm", f"the board's own timeout had to stop it: {r.stdout}"
    assert "neutral (confirmed)" in r.stdout and "disarmed (confirmed)" in r.stdout, r.stdout
    disarm = end
    first_contact = min(e["t"] for e in board.events() if e["t"] > t_kill and "seq" in e)
    assert disarm["t"] - first_contact < 0.5, disarm["t"] - first_contact
    assert disarm["outputs"] == [0, 0, 0] and not disarm["armed"]
    later = [c for c in board.commands() if c["t"] > t_kill and c.get("result") == "ok"]
    assert all(is_neutral(c, "serial") for c in later), later


def _env() -> dict[str, str]:
    import os

    return {k: v for k, v in os.environ.items()
            if k not in ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID")}
