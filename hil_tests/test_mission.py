"""Scenario 1: a whole mission, pointing → pose → target → approach → arrived, on both links."""

from __future__ import annotations

import itertools
import statistics

import pytest

from hil_tests.rig import (
    CAMERA_FPS,
    MARGIN_S,
    PERIOD_S,
    Rig,
    axes,
    is_neutral,
    mission_script,
    needs_link,
)

STATES = ["POINTING", "POSE", "TARGET", "APPROACH", "IDLE"]
TARGET_AREA_RATIO = 0.15  # control.target_area_ratio of config/dipd.yaml, which the rig keeps


@pytest.mark.parametrize("link", ["serial", "mavlink"])
def test_full_mission(rig: Rig, link: str) -> None:
    needs_link(link)
    board = rig.start_board(link)
    dipd = rig.start_dipd(rig.config(board, rig.write_script(mission_script())), "--once")
    rc = dipd.proc.wait(45.0)
    assert rc == 0, dipd.proc.err()[-3000:]

    # States in order, each with its reason; the mission ends arrived.
    trs = dipd.transitions()
    assert [trs[0]["src"]] + [t["dst"] for t in trs] == ["IDLE", *STATES], trs
    assert all(t["reason"] for t in trs)
    assert trs[-1]["outcome"] == "arrived"
    t_approach, t_arrived = trs[3]["t"], trs[4]["t"]
    stop = dipd.records("stop")[-1]
    assert stop["exit_code"] == 0

    if board.kind == "device":  # no command log: the board's own word on how it was left
        status = board.status()
        assert not status["armed"], status
        assert status.get("outputs", [0, 0, 0]) == [0, 0, 0], status
        assert not status.get("timed_out", False), "dipd must disarm it, not the board's timeout"
        sps = dipd.records("setpoint")
        assert (len(sps) - 1) / (sps[-1]["t"] - sps[0]["t"]) == pytest.approx(20.0, rel=0.1)
        return

    board.stop()
    cmds = board.commands()
    assert cmds, "the board received no setpoints"

    # The configured rate, whatever the state, and no gap near the failsafe. While
    # approaching, each new observation also goes out at once (one early send a frame at
    # most): up to the rate plus the camera's frame rate then; before it, the schedule alone.
    ts = [c["t"] for c in cmds]
    gaps = [b - a for a, b in itertools.pairwise(ts)]
    assert max(gaps) < PERIOD_S + MARGIN_S, f"a {max(gaps):.3f} s hole in the stream"
    scheduled = [b - a for a, b in itertools.pairwise(ts)  # no observation drives these
                 if b < t_approach or a > t_arrived + PERIOD_S]
    if link == "serial":  # (an autopilot hears dipd only while it has control)
        assert len(scheduled) >= 3
        assert statistics.median(scheduled) == pytest.approx(PERIOD_S, rel=0.1)
    rate = (len(ts) - 1) / (ts[-1] - ts[0])
    assert 0.9 / PERIOD_S < rate <= 1 / PERIOD_S + CAMERA_FPS, rate

    # While approaching a target right of centre: forward and turning right.
    moving = [c for c in cmds if t_approach < c["t"] <= t_arrived and not is_neutral(c, link)]
    assert len(moving) >= 10, f"only {len(moving)} thrust commands during the approach"
    thrust = [axes(c, link) for c in moving]
    assert all(yaw > 0 for _, yaw, _ in thrust), "yaw must turn toward the target (right)"
    # Never backward on the wire; forward in every control step while the box is below its
    # share of the image. Once it reaches it, the commands of the arrive_frames it takes to
    # declare the arrival are streamed too, and may already be 0: "too far" is dipd's own area
    # ratio, not the command's position in the stream.
    assert all(surge >= 0 for surge, _, _ in thrust), ("surge must never be backward", thrust)
    tracking = [r for r in dipd.records("control") if r["status"] == "tracking"]
    far = [r for r in tracking if r["area_ratio"] < TARGET_AREA_RATIO]
    assert len(far) >= 5, f"only {len(far)} control steps while too far"
    assert all(r["setpoint"]["surge"] > 0 for r in far), "surge must be forward while too far"
    # Surge falls as the target fills the image, then is zero from the arrival on.
    peak = max(s for s, _, _ in thrust)
    assert thrust[-1][0] < 0.5 * peak, (thrust[-1], peak)
    first_neutral = next(c for c in cmds if c["t"] > t_arrived and is_neutral(c, link))
    assert first_neutral["t"] - t_arrived < PERIOD_S + MARGIN_S
    after = [c for c in cmds if c["t"] >= first_neutral["t"]]
    assert all(is_neutral(c, link) for c in after), "thrust after arrival"

    # Neutral, then disarmed, at the end.
    assert is_neutral(cmds[-1], link)
    if link == "serial":
        last = [e for e in board.events() if e["event"] in ("setpoint", "arm", "disarm")]
        assert last[-1]["event"] == "disarm" and last[-1]["result"] == "ok"
        assert last[-1]["outputs"] == [0, 0, 0] and not last[-1]["armed"]
        arms = board.events("arm")
        assert arms and all(t_approach - MARGIN_S <= a["t"] <= t_arrived for a in arms)
    else:
        disarms = [e for e in board.events("command_long") if e["params"][0] == 0]
        assert disarms and disarms[0]["t"] >= t_arrived, "disarmed on arrival"
        assert not [c for c in cmds if c["t"] > disarms[0]["t"] and not is_neutral(c, link)]
        outs = board.events("outputs")
        assert not outs[-1]["armed"]
        assert all(v == 1500 for v in outs[-1]["channels"].values())
        # Overrides come from the GCS id; the companion heartbeat does not impersonate it.
        assert all(c["sysid"] == 255 for c in cmds)
        beats = board.events("heartbeat")
        assert beats and all(b["sysid"] != 255 for b in beats)
