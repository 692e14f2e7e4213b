"""Safe beside a diver and a pilot: arming is the human's, every exit path ends in neutral.

Against the ArduSub-like emulator (``--armed``: the pilot armed it; SIGUSR2: the pilot disarms)
and the serial board emulator, with the real ``dipd`` process.  The same policy is checked on
ArduSub's own SITL firmware in ``test_sitl_*``.
"""

from __future__ import annotations

import json
import signal
import subprocess
import time

import pytest

from hil_tests.rig import (
    BOARD_TIMEOUT_MS,
    MARGIN_S,
    PERIOD_S,
    Board,
    Rig,
    approach_script,
    dipd_command,
    is_neutral,
    is_release,
    kill_when_drained,
    mission_script,
    needs_emulator,
    pointing_pose,
    wait_until,
)
from hil_tests.rig import TARGET as _TARGET
from hil_tests.rig import _box as box


def _dipd_disarms(board: Board, after: float = 0.0) -> list[dict]:
    return [e for e in board.events("command_long")
            if e["t"] > after and e["params"][0] == 0 and e["sysid"] == 1]


def _dipd_arms(board: Board) -> list[dict]:
    return [e for e in board.events("command_long") if e["params"][0] == 1 and e["sysid"] == 1]


@pytest.mark.parametrize("arm", [False, True])
def test_a_pilot_armed_vehicle_is_never_disarmed_by_dipd(rig: Rig, arm: bool) -> None:
    needs_emulator("it reads the emulator's command log")
    board = rig.start_board("mavlink", "--armed")
    assert isinstance(board, Board)
    cfg = rig.config(board, rig.write_script(mission_script()),
                     link={"mavlink": {"arm": arm}})
    dipd = rig.start_dipd(cfg, "--once")
    assert dipd.proc.wait(45.0) == 0, dipd.proc.err()[-3000:]
    assert dipd.transitions()[-1]["outcome"] == "arrived"
    board.stop()
    assert not _dipd_arms(board), "dipd asked to arm a vehicle that was armed already"
    assert not _dipd_disarms(board), "dipd disarmed the pilot's vehicle"
    assert board.events("outputs")[-1]["armed"], "the vehicle was left disarmed"
    # The approach thrust reached the motors; afterwards the channels went back to the pilot.
    cmds = board.commands()
    assert any(not is_neutral(c, "mavlink") for c in cmds)
    assert is_release(cmds[-1]), cmds[-1]


def test_pilot_disarm_mid_approach_ends_it_and_dipd_never_rearms(rig: Rig) -> None:
    needs_emulator("the pilot's disarm is the emulator's SIGUSR2")
    board = rig.start_board("mavlink", "--armed")
    assert isinstance(board, Board)
    # Arming allowed: even so, a vehicle the pilot disarmed is not dipd's to arm again.
    cfg = rig.config(board, rig.write_script(approach_script()), link={"mavlink": {"arm": True}})
    dipd = rig.start_dipd(cfg)
    t_approach = dipd.wait_state("APPROACH", 20.0)["t"]
    board.wait_event(lambda e: board.is_command(e) and not is_neutral(e, "mavlink"), 10.0,
                     "thrust at the autopilot", after=t_approach)
    t_pilot = board.proc.signal(signal.SIGUSR2)
    end = dipd.wait_record(lambda r: r["kind"] == "transition" and r["src"] == "APPROACH",
                           5.0, "the approach to end")
    assert end["outcome"] == "pilot" and "disarmed" in end["reason"], end
    assert end["t"] - t_pilot < 1.5 + MARGIN_S  # the next heartbeat (1 Hz) at the latest
    time.sleep(4.0)  # the diver still points: dipd waits, it does not arm
    dipd.assert_alive()
    waits = [r for r in dipd.records("waiting") if r["t"] > t_pilot]
    assert waits and "will not arm it again" in waits[-1]["reason"], waits
    assert dipd.stop() == 0
    board.stop()
    assert not _dipd_arms(board), "dipd armed the vehicle the pilot had disarmed"
    assert not board.events("outputs")[-1]["armed"]
    after = [c for c in board.commands() if c["t"] > end["t"]]
    # At most the tick already in flight, then neutral and the channels back to the pilot in
    # the next tick (without a radio ArduSub keeps a released channel's last value).
    release = next(i for i, c in enumerate(after) if is_release(c))
    assert release <= 2 and after[release]["t"] - end["t"] < PERIOD_S + MARGIN_S, after[:3]
    assert release == 0 or is_neutral(after[release - 1], "mavlink"), after[:3]
    assert all(is_release(c) for c in after[release:]), "overrides after the release"


def test_a_disarm_lost_to_a_link_fault_is_sent_again_after_the_reconnect(rig: Rig) -> None:
    needs_emulator("it pulls the emulator's cable")
    board = rig.start_board("mavlink")
    assert isinstance(board, Board)
    state = rig.tmp / "link-state.json"
    cfg = rig.config(board, rig.write_script(approach_script()),
                     link={"mavlink": {"arm": True}, "state_file": str(state)})
    dipd = rig.start_dipd(cfg)
    t_approach = dipd.wait_state("APPROACH", 20.0)["t"]
    wait_until(lambda: board.events("armed"), 10.0, "dipd to arm the vehicle")
    wait_until(lambda: state.exists() and json.loads(state.read_text())["armed_by_dipd"], 5.0,
               "the state file to note that dipd armed")
    t_pull = board.replug()  # the cable goes mid-approach: the approach's disarm cannot go out
    end = dipd.wait_record(lambda r: r["kind"] == "transition" and r["src"] == "APPROACH"
                           and r["t"] > t_approach, 10.0, "the approach to end")
    assert end["outcome"] == "fault", end
    disarm = board.wait_event(lambda e: e["event"] == "command_long" and e["params"][0] == 0,
                              20.0, "the disarm, again, on the new cable", after=t_pull)
    assert disarm["result"] == "MAV_RESULT_ACCEPTED"
    wait_until(lambda: not json.loads(state.read_text())["armed_by_dipd"], 5.0,
               "the note to clear once the heartbeat shows it disarmed")
    assert dipd.stop() == 0
    board.stop()
    assert not board.events("outputs")[-1]["armed"]


@pytest.mark.parametrize("link", ["serial", "mavlink"])
def test_sighup_stops_like_sigterm(rig: Rig, link: str) -> None:
    """An SSH session that drops sends SIGHUP: neutral, release, disarm, exit 0 (was rc 129)."""
    needs_emulator("it reads the emulator's command log")
    board = rig.start_board(link)
    assert isinstance(board, Board)
    dipd = rig.start_dipd(rig.config(board, rig.write_script(approach_script())))
    t_approach = dipd.wait_state("APPROACH", 20.0)["t"]
    board.wait_event(lambda e: board.is_command(e) and not is_neutral(e, link), 10.0,
                     "thrust", after=t_approach)
    t_hup = dipd.proc.signal(signal.SIGHUP)
    assert dipd.proc.wait(10.0) == 0, dipd.proc.err()[-3000:]
    assert "SIGHUP" in dipd.records("stop")[-1]["reason"]
    board.stop()
    after = [c for c in board.commands() if c["t"] > t_hup]
    # As SIGTERM (test_stop.py): a thrust already on the wire may land just after the signal
    # (the emulator stamps on receipt; seen at load 7: 0 ms after it), the first neutral within
    # a period and the margin, and nothing but neutral or the release after it.
    first_safe = next((c for c in after if is_neutral(c, link) or is_release(c)), None)
    assert first_safe is not None and first_safe["t"] - t_hup < PERIOD_S + MARGIN_S, after[:3]
    assert all(is_neutral(c, link) or is_release(c) for c in after if c["t"] >= first_safe["t"])
    if link == "serial":
        assert [e for e in board.events("disarm") if e["t"] > t_hup]
    else:
        assert _dipd_disarms(board, after=t_hup)
        assert is_release(after[-1])
        assert not board.events("outputs")[-1]["armed"]


@pytest.mark.parametrize("link", ["serial", "mavlink"])
def test_a_killed_daemon_is_made_safe_by_safe_stop_as_the_unit_runs_it(rig: Rig,
                                                                        link: str) -> None:
    """The watchdog's or the OOM killer's SIGKILL: ExecStopPost=dipd safe-stop ends in neutral,
    hands the channels back and disarms what dipd armed."""
    needs_emulator("it reads the emulator's command log")
    board = rig.start_board(link)
    assert isinstance(board, Board)
    runtime = rig.tmp / "run"  # what RuntimeDirectory=dipd gives the service
    cfg = rig.config(board, rig.write_script(approach_script()))
    env = {"RUNTIME_DIRECTORY": str(runtime)}
    dipd = rig.start_dipd(cfg, env=env)
    t_approach = dipd.wait_state("APPROACH", 20.0)["t"]
    board.wait_event(lambda e: board.is_command(e) and not is_neutral(e, link), 10.0,
                     "thrust", after=t_approach)
    if link == "mavlink":
        wait_until(lambda: (runtime / "link-state.json").exists(), 5.0, "the state file")
    t_kill = kill_when_drained(dipd, board)  # all the board takes after it is safe-stop's
    assert dipd.proc.wait(5.0) == -signal.SIGKILL
    # What systemd does next: ExecStopPost= with the unit's environment.
    r = subprocess.run([*dipd_command(), "safe-stop", "--config", str(cfg)], cwd=rig.tmp,
                       env={**_env(), **env}, capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stdout + r.stderr
    t_done = time.monotonic()
    assert "neutral" in r.stdout and "disarmed" in r.stdout, r.stdout
    if link == "serial":
        # The new host session numbers on from the board's STATUS (docs/protocol.md §3), so
        # its DISARM is accepted: test_stop.py checks it is not the board's own timeout.
        board.wait_event(lambda e: e["event"] == "disarm" and not e["armed"],
                         5.0, "the board disarmed", after=t_kill)
    else:
        board.wait_event(lambda e: e["event"] == "disarmed", 5.0, "the disarm", after=t_kill)
    board.stop()
    after = [c for c in board.commands() if c["t"] > t_kill]
    assert after
    assert all(is_neutral(c, link) or is_release(c) for c in after)
    if link == "serial":
        ends = [e for e in board.events("disarm", "timeout") if e["t"] > t_kill]
        assert ends and ends[-1]["outputs"] == [0, 0, 0] and not ends[-1]["armed"]
        assert ends[-1]["t"] - t_kill < BOARD_TIMEOUT_MS / 1000 + MARGIN_S + 1.0
    else:
        assert is_release(after[-1])
        assert _dipd_disarms(board, after=t_kill)
        assert not board.events("outputs")[-1]["armed"]
        assert not json.loads((runtime / "link-state.json").read_text())["armed_by_dipd"]
    assert t_done - t_kill < 10.0  # within the unit's TimeoutStopSec


def test_a_frozen_camera_ends_the_approach(rig: Rig) -> None:
    """A driver repeating its last buffer: frames on time, the same picture; was: thrust on."""
    needs_emulator("it reads the emulator's command log")
    board = rig.start_board("serial")
    assert isinstance(board, Board)
    lm = pointing_pose(_TARGET)
    frozen_at = 3.0
    script = rig.write_script([
        {"t": 0.0, "landmarks": lm, "object": box(56.0)},
        {"t": frozen_at, "landmarks": lm, "object": box(56.0), "frozen": True},
        {"t": 60.0, "landmarks": lm, "object": box(56.0), "frozen": True},
    ])
    dipd = rig.start_dipd(rig.config(board, script, watchdog={"frozen_frame_ms": 1000}))
    t_approach = dipd.wait_state("APPROACH", 20.0)["t"]
    end = dipd.wait_record(lambda r: r["kind"] == "transition" and r["src"] == "APPROACH",
                           15.0, "the approach to end")
    assert "camera frozen" in end["reason"], end
    # Script time 3 s is about 3 s after the start; the watchdog trips 1 s later.
    assert end["t"] - t_approach < frozen_at + 1.0 + 2.0
    frozen = dipd.wait_record(lambda r: r["kind"] == "watchdog" and r["event"] == "frozen "
                              "frames", 1.0, "the watchdog record")
    assert frozen["resolved"] is False
    time.sleep(1.0)
    assert dipd.stop() == 0
    board.stop()
    after = [c for c in board.commands() if c["t"] > end["t"] + PERIOD_S + MARGIN_S]
    assert after and all(is_neutral(c, "serial") for c in after)
    later = [t for t in dipd.transitions() if t["t"] > end["t"]]
    assert not later, f"a frozen camera started a new mission: {later}"


def _env() -> dict[str, str]:
    import os

    return {k: v for k, v in os.environ.items()
            if k not in ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID")}
