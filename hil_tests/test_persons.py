"""A person is never approached, and the diver stays in command (issue 17), on the real process.

With the board emulator (or the device of DIPD_HIL_PORT) and the scripted camera: a person
swims into the path during the approach, the diver cancels with both forearms raised, and a
diver who holds the pose after a mission does not start another one.
"""

from __future__ import annotations

from dipd.sources.scripted import cancel_pose, pointing_pose
from hil_tests.rig import (
    MARGIN_S,
    PERIOD_S,
    TARGET,
    Board,
    DeviceBoard,
    Dipd,
    Rig,
    _box,
    is_neutral,
    mission_script,
)

START = 56.0
# A person near the middle of the frame: their face box (and torso) far above 4 % of it.
CLOSE_PERSON = [270.0, 120.0, 370.0, 220.0, 320.0, 420.0]
FAR_PERSON = [600.0, 40.0, 612.0, 52.0, 606.0, 80.0]  # small, at the edge: not in the path


def _ends_neutral_and_disarmed(board: Board | DeviceBoard, dipd: Dipd, t_end: float) -> None:
    """Thrust while approaching, neutral from the end of the approach on, then disarmed."""
    assert dipd.records("stop")[-1]["exit_code"] == 0
    if board.kind == "device":  # no command log: the board's own word on how it was left
        status = board.status()
        assert not status["armed"] and status.get("outputs", [0, 0, 0]) == [0, 0, 0], status
        return
    board.stop()
    cmds = board.commands()
    link = board.link_type
    assert any(not is_neutral(c, link) for c in cmds), "the approach never thrust"
    assert is_neutral(cmds[-1], link)
    late = [c for c in cmds if c["t"] > t_end + PERIOD_S + MARGIN_S and not is_neutral(c, link)]
    assert not late, "thrust after the approach ended"


def test_a_person_in_the_path_ends_the_approach(rig: Rig) -> None:
    board = rig.start_board("serial")
    lm = pointing_pose(TARGET)
    rows = [
        {"t": 0.0, "landmarks": lm, "object": _box(START)},
        {"t": 2.0, "landmarks": lm, "object": _box(START), "persons": [FAR_PERSON]},
        {"t": 3.0, "landmarks": lm, "object": _box(START), "persons": [CLOSE_PERSON]},
        {"t": 20.0, "landmarks": lm, "object": _box(START), "persons": [CLOSE_PERSON]},
    ]
    dipd = rig.start_dipd(rig.config(board, rig.write_script(rows)), "--once")
    assert dipd.proc.wait(40.0) == 0, dipd.proc.err()[-3000:]
    trs = dipd.transitions()
    assert [t["dst"] for t in trs][-2:] == ["APPROACH", "IDLE"], trs
    assert trs[-1]["outcome"] == "person" and "person" in trs[-1]["reason"]
    assert trs[-1]["t"] - trs[-2]["t"] > 2.0  # the far person at 2 s did not end it
    _ends_neutral_and_disarmed(board, dipd, trs[-1]["t"])


def test_the_cancel_gesture_ends_the_approach(rig: Rig) -> None:
    board = rig.start_board("serial")
    lm = pointing_pose(TARGET)
    up = cancel_pose(lm)
    rows = [{"t": 0.0, "landmarks": lm, "object": _box(START)},
            {"t": 3.0, "landmarks": up, "object": _box(START)},
            {"t": 20.0, "landmarks": up, "object": _box(START)}]
    dipd = rig.start_dipd(rig.config(board, rig.write_script(rows)), "--once")
    assert dipd.proc.wait(40.0) == 0, dipd.proc.err()[-3000:]
    trs = dipd.transitions()
    assert trs[-1]["src"] == "APPROACH" and trs[-1]["outcome"] == "cancelled", trs
    assert trs[-1]["t"] - trs[-2]["t"] > 2.0
    _ends_neutral_and_disarmed(board, dipd, trs[-1]["t"])


def test_a_held_pose_starts_one_mission_not_one_after_another(rig: Rig) -> None:
    board = rig.start_board("serial")
    script = rig.write_script(mission_script(end=14.0))  # arrives, then the pose is held
    dipd = rig.start_dipd(rig.config(board, script, mission={"missions": 0}),
                          "--duration", "10")
    assert dipd.proc.wait(40.0) == 0, dipd.proc.err()[-3000:]
    trs = dipd.transitions()
    assert [t["dst"] for t in trs].count("POINTING") == 1, trs
    assert [t["outcome"] for t in trs if t["outcome"]] == ["arrived"]
