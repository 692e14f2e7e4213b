"""The mission state machine, transition by transition and timeout by timeout (fake clock)."""

from __future__ import annotations

import pytest

from dipd.config import MissionConfig
from dipd.runtime.mission import Mission, Percept, State, iou

CFG = MissionConfig(pointing_timeout_s=2.0, object_timeout_s=3.0, confirm_k=3, confirm_n=5,
                    confirm_iou=0.3, lost_timeout_s=1.0, max_approach_s=10.0)
BOX = (100, 100, 40, 40)
NEAR = (104, 102, 40, 40)
FAR = (400, 300, 40, 40)


def at(state: State, t: float = 0.0) -> Mission:
    """A mission driven into ``state`` at time ``t`` through the real transitions."""
    m = Mission(CFG, t)
    path = {
        State.IDLE: [],
        State.POINTING: [Percept(t, 0, gate_open=True)],
        State.POSE: [Percept(t, 0, gate_open=True, arm_visible=True)],
        State.TARGET: [Percept(t, 0, gate_open=True, arm_visible=True, target=BOX)],
        State.APPROACH: [Percept(t, 0, gate_open=True, arm_visible=True, target=BOX)]
        + [Percept(t, i, arm_visible=True, target=BOX) for i in (1, 2)],
    }[state]
    for p in path:
        m.on_percept(p)
    assert m.state is state
    return m


@pytest.mark.parametrize(
    ("start", "percept", "end", "reason"),
    [
        (State.IDLE, Percept(1, 1), State.IDLE, None),
        (State.IDLE, Percept(1, 1, gate_open=True), State.POINTING, "pointing gate open"),
        (State.POINTING, Percept(1, 1), State.POINTING, None),
        (State.POINTING, Percept(1, 1, arm_visible=True), State.POSE, "elbow and wrist visible"),
        (State.POSE, Percept(1, 1, arm_visible=True), State.POSE, None),
        (State.POSE, Percept(1, 1, arm_visible=True, target=BOX), State.TARGET, "candidate"),
        (State.TARGET, Percept(1, 1, target=NEAR), State.TARGET, None),
        (State.APPROACH, Percept(0.5, 9, track_ok=True, track_box=NEAR), State.APPROACH, None),
        (State.APPROACH, Percept(0.5, 9, track_ok=True, arrived=True), State.IDLE, "arrived"),
    ],
)
def test_frame_transitions(start, percept, end, reason) -> None:
    m = at(start)
    out = m.on_percept(percept)
    assert m.state is end
    if reason is None:
        assert out == []
    else:
        assert out[-1].dst is end and reason in out[-1].reason
        assert out[-1].frame == percept.frame and out[-1].t == percept.t


def test_everything_in_one_frame_goes_as_far_as_it_can() -> None:
    m = Mission(CFG)
    out = m.on_percept(Percept(0, 0, gate_open=True, arm_visible=True, target=BOX))
    assert [tr.dst for tr in out] == [State.POINTING, State.POSE, State.TARGET]


def test_target_confirmed_in_k_of_n_overlapping_frames() -> None:
    m = at(State.TARGET)
    assert m.on_percept(Percept(1, 1, target=None)) == []
    assert m.on_percept(Percept(2, 2, target=FAR)) == []  # does not overlap: a miss
    assert m.on_percept(Percept(3, 3, target=NEAR)) == []  # 2 of 4 (the candidate counts)
    (tr,) = m.on_percept(Percept(4, 4, target=NEAR))
    assert tr.dst is State.APPROACH and "3 of 5" in tr.reason
    assert m.target_box == NEAR


def test_target_not_confirmed_falls_back_to_pose() -> None:
    m = at(State.TARGET)
    for i, box in enumerate([None, FAR, None]):
        assert m.on_percept(Percept(1 + i, 1 + i, target=box)) == []
    (tr,) = m.on_percept(Percept(4, 4, target=FAR))
    assert tr.dst is State.POSE and "1 of 5" in tr.reason
    assert m.target_box is None


@pytest.mark.parametrize(
    ("start", "wait", "end", "outcome", "reason"),
    [
        (State.POINTING, 2.5, State.IDLE, "", "no visible elbow and wrist"),
        (State.POSE, 3.5, State.IDLE, "", "no object"),
        (State.TARGET, 3.5, State.IDLE, "", "no object"),
        (State.APPROACH, 1.5, State.IDLE, "lost", "track lost"),
    ],
)
def test_timeouts(start, wait, end, outcome, reason) -> None:
    m = at(start, t=10.0)
    assert m.tick(10.0 + wait * 0.5) is None  # not yet
    tr = m.tick(10.0 + wait)
    assert tr is not None and tr.dst is end and reason in tr.reason
    assert tr.outcome == outcome and tr.mission_ended == bool(outcome)


def test_progress_restarts_the_timeouts() -> None:
    m = at(State.POSE, t=0.0)
    for t in (2.0, 4.0, 6.0):  # the arm stays visible, no object yet
        assert m.on_percept(Percept(t, int(t), arm_visible=True)) == []
    assert m.state is State.POSE
    m = at(State.APPROACH, t=0.0)
    for t in (0.8, 1.6, 2.4):
        assert m.on_percept(Percept(t, int(t * 10), track_ok=True)) == []
    assert m.state is State.APPROACH


def test_approach_is_capped() -> None:
    m = at(State.APPROACH, t=0.0)
    for i in range(1, 23):
        m.on_percept(Percept(i * 0.5, i, track_ok=True))
    assert m.state is State.IDLE and m.missions_ended == 1


def test_a_timeout_is_applied_before_the_frame_that_reveals_it() -> None:
    m = at(State.APPROACH, t=0.0)
    out = m.on_percept(Percept(5.0, 50, track_ok=True))
    assert out[0].outcome == "lost" and m.state is State.IDLE


@pytest.mark.parametrize("state", list(State))
def test_operator_stop_wins_from_every_state(state) -> None:
    m = at(state)
    tr = m.stop("SIGTERM", 1.0)
    assert m.state is State.IDLE
    if state is State.IDLE:
        assert tr is None
    else:
        assert tr is not None and "SIGTERM" in tr.reason
        assert tr.outcome == ("stopped" if state is State.APPROACH else "")


@pytest.mark.parametrize("state", list(State))
def test_fault_reset_from_every_state(state) -> None:
    m = at(state)
    tr = m.reset("frame watchdog: no frame for 0.6 s", 1.0)
    assert m.state is State.IDLE
    assert (tr is None) == (state is State.IDLE)


def test_iou() -> None:
    assert iou(BOX, BOX) == 1.0
    assert iou(BOX, FAR) == 0.0
    assert iou((0, 0, 10, 10), (5, 0, 10, 10)) == pytest.approx(50 / 150)
    assert iou((0, 0, 0, 0), (0, 0, 0, 0)) == 0.0


def test_bad_confirmation_rule_is_refused() -> None:
    with pytest.raises(ValueError, match="confirm_k"):
        Mission(MissionConfig(confirm_k=6, confirm_n=5))


# ---------------------------------------------------------------- people, cancel, new gesture


def test_a_person_in_the_path_ends_the_approach_with_outcome_person() -> None:
    m = at(State.APPROACH)
    (tr,) = m.on_percept(Percept(0.5, 9, track_ok=True, track_box=NEAR, arrived=True,
                                 person="person over the image centre"))
    assert tr.dst is State.IDLE and tr.outcome == "person" and tr.mission_ended
    assert "person over the image centre" in tr.reason  # before "arrived": safety first


def test_the_cancel_gesture_ends_the_mission_from_any_state() -> None:
    for state in (State.POINTING, State.POSE, State.TARGET, State.APPROACH):
        m = at(state)
        assert m.on_percept(Percept(0.1, 5, cancel=True, track_ok=True)) == []  # 1 of 2
        (tr,) = m.on_percept(Percept(0.2, 6, cancel=True, track_ok=True))
        assert tr.dst is State.IDLE and tr.outcome == "cancelled" and tr.mission_ended


def test_the_cancel_gesture_needs_consecutive_frames_and_ignores_frames_not_looked_at() -> None:
    m = at(State.APPROACH)
    m.on_percept(Percept(0.1, 5, cancel=True, track_ok=True))
    m.on_percept(Percept(0.2, 6, cancel=False, track_ok=True))  # looked: not there
    assert m.on_percept(Percept(0.3, 7, cancel=True, track_ok=True)) == []
    assert m.on_percept(Percept(0.4, 8, track_ok=True)) == []  # not looked (cancel None)
    (tr,) = m.on_percept(Percept(0.5, 9, cancel=True, track_ok=True))
    assert tr.outcome == "cancelled"


def test_a_held_pose_does_not_start_mission_after_mission() -> None:
    m = at(State.APPROACH)
    (tr,) = m.on_percept(Percept(1, 9, track_ok=True, arrived=True))
    assert tr.outcome == "arrived"
    for i in range(20):  # the gate stays open: the diver still holds the gesture
        assert m.on_percept(Percept(2 + i, 10 + i, gate_open=True)) == []
    assert m.state is State.IDLE
    m.on_percept(Percept(30, 40, gate_closed=True))  # the gesture ended
    (tr,) = m.on_percept(Percept(31, 41, gate_open=True))
    assert tr.dst is State.POINTING


def test_a_daemon_forced_closed_gate_is_not_a_new_gesture() -> None:
    """The daemon shuts ``gate_open`` while it waits (arming, link); only the gate's own
    ``gate_closed`` says the gesture ended."""
    m = at(State.POSE)
    m.tick(100.0)  # no object: back to IDLE
    assert m.state is State.IDLE
    m.on_percept(Percept(101, 1, gate_open=False))
    assert m.on_percept(Percept(102, 2, gate_open=True)) == []


def test_pointing_elsewhere_during_target_restarts_the_selection() -> None:
    m = Mission(CFG)
    m.on_percept(Percept(0, 0, gate_open=True, arm_visible=True, target=BOX, pointing_angle=0.0))
    assert m.state is State.TARGET
    assert m.on_percept(Percept(1, 1, target=NEAR, pointing_angle=0.2)) == []  # 11°: the same
    (tr,) = m.on_percept(Percept(2, 2, target=NEAR, pointing_angle=-0.7))  # 40°
    assert tr.dst is State.POSE and "points elsewhere" in tr.reason
    # across the ±π seam: 6.2 rad and 0.05 rad are 8° apart
    m = Mission(CFG)
    m.on_percept(Percept(0, 0, gate_open=True, arm_visible=True, target=BOX, pointing_angle=6.2))
    assert m.on_percept(Percept(1, 1, target=NEAR, pointing_angle=0.05)) == []
