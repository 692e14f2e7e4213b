"""The arming policy and the pilot's precedence (dipd.runtime.arming), as pure decisions.

Each case is a sequence of autopilot statuses, as the MAVLink link reports them from ArduSub's
own HEARTBEAT, COMMAND_ACK and the ground station's messages.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from dipd.config import LinkConfig, MavlinkLinkConfig
from dipd.links.base import LinkStatus
from dipd.runtime.arming import ARM, DISARM, Arming, StateFile, read_armed_by_dipd

MANUAL, STABILIZE, AUTO = 19, 0, 3


def cfg(**mav: object) -> LinkConfig:
    return LinkConfig(type="mavlink", mavlink=dataclasses.replace(MavlinkLinkConfig(), **mav))


def status(armed: bool | None = True, mode: int | None = MANUAL, *, command: dict | None = None,
           gcs_age: float | None = None, pilot_age: float | None = None) -> LinkStatus:
    return LinkStatus(connected=True, armed=bool(armed), last_rx_age_s=0.1,
                      detail={"command": command}, vehicle_armed=armed, mode=mode,
                      gcs_age_s=gcs_age, pilot_input_age_s=pilot_age)


def accepted(arm: bool) -> dict:
    return {"arm": arm, "state": "accepted", "tries": 1, "result": 0, "result_name": "ACCEPTED"}


def test_default_is_the_pilot_arms_and_dipd_waits_for_it(tmp_path: Path) -> None:
    a = Arming(cfg(), pilot_arms=True)
    assert not a.ready_for_mission().ok and "heartbeat" in a.ready_for_mission().reason
    a.observe(status(armed=False), 0.0)
    verdict = a.ready_for_mission()
    assert not verdict.ok and verdict.reason == "waiting for the pilot to arm the vehicle"
    assert not a.may_thrust().ok
    a.observe(status(armed=True), 1.0)
    assert a.ready_for_mission().ok and a.may_thrust().ok
    assert a.begin_approach(1.0) == []  # never an arm request
    assert a.observe(status(armed=True), 2.0) is None
    assert a.end_approach() == []  # and never a disarm of the pilot's vehicle
    assert a.at_stop() == [] and not a.armed_by_dipd


def test_a_pilot_armed_vehicle_is_never_disarmed_even_with_arming_enabled() -> None:
    a = Arming(cfg(arm=True), pilot_arms=True)
    a.observe(status(armed=True), 0.0)
    assert a.begin_approach(0.0) == []  # it is armed already: nothing to ask
    a.observe(status(armed=True, command=None), 0.5)
    assert a.end_approach() == [] and a.on_reconnect() == [] and a.at_stop() == []


def test_arming_enabled_arms_only_a_disarmed_vehicle_and_owns_it_only_once_confirmed() -> None:
    a = Arming(cfg(arm=True), pilot_arms=True)
    a.observe(status(armed=False), 0.0)
    assert a.ready_for_mission().ok  # it may arm it itself
    assert a.begin_approach(0.0) == [ARM]
    # The ACK alone is not enough: ArduSub's heartbeat must show the change.
    assert a.observe(status(armed=False, command=accepted(True)), 0.3) is None
    assert not a.armed_by_dipd and not a.may_thrust().ok
    assert a.observe(status(armed=True, command=accepted(True)), 0.6) is None
    assert a.armed_by_dipd and a.may_thrust().ok
    assert a.end_approach() == [DISARM]
    # A disarm that got lost (link fault): still dipd's, so it is sent again on reconnect.
    a.observe(status(armed=True, command=accepted(True)), 1.0)
    assert a.armed_by_dipd and a.on_reconnect() == [DISARM]
    a.observe(status(armed=False, command=accepted(False)), 1.5)
    assert not a.armed_by_dipd and a.on_reconnect() == [] and a.at_stop() == []


def test_an_arm_the_autopilot_refuses_ends_the_approach() -> None:
    a = Arming(cfg(arm=True), pilot_arms=True)
    a.observe(status(armed=False), 0.0)
    a.begin_approach(0.0)
    refused = {"arm": True, "state": "rejected", "result": 4, "result_name": "FAILED"}
    reason = a.observe(status(armed=False, command=refused), 0.4)
    assert reason is not None and "refused to arm (FAILED)" in reason
    assert not a.armed_by_dipd and a.end_approach() == []


def test_an_arm_that_never_shows_in_the_heartbeat_ends_the_approach() -> None:
    a = Arming(cfg(arm=True), pilot_arms=True)
    a.observe(status(armed=False), 0.0)
    a.begin_approach(0.0)
    assert a.observe(status(armed=False, command=accepted(True)), 2.9) is None
    reason = a.observe(status(armed=False, command=accepted(True)), 3.1)
    assert reason is not None and "did not arm" in reason


def test_the_pilot_disarming_mid_approach_ends_it() -> None:
    a = Arming(cfg(), pilot_arms=True)
    a.observe(status(armed=True), 0.0)
    a.begin_approach(0.0)
    assert a.observe(status(armed=True), 1.0) is None
    reason = a.observe(status(armed=False), 2.0)
    assert reason == "the vehicle was disarmed (by the pilot or a failsafe)"
    assert a.end_approach() == []  # nothing to disarm, never a re-arm


def test_a_vehicle_the_pilot_disarmed_is_never_armed_again_by_dipd() -> None:
    a = Arming(cfg(arm=True), pilot_arms=True)
    a.observe(status(armed=False), 0.0)
    a.begin_approach(0.0)
    a.observe(status(armed=True, command=accepted(True)), 0.5)  # dipd armed it
    assert a.armed_by_dipd
    reason = a.observe(status(armed=False, command=accepted(True)), 1.0)  # the pilot disarms
    assert reason is not None and "disarmed" in reason
    assert a.end_approach() == [] and not a.armed_by_dipd
    verdict = a.ready_for_mission()
    assert not verdict.ok and "will not arm it again" in verdict.reason
    assert a.begin_approach(2.0) == []  # even if a mission got this far: no arm
    a.end_approach()
    a.observe(status(armed=True), 12.0)  # the pilot arms it again: that is their call
    assert a.ready_for_mission().ok  # (and the takeover's holdoff has passed)


def test_dipd_s_own_disarm_is_not_mistaken_for_the_pilot_s() -> None:
    a = Arming(cfg(arm=True), pilot_arms=True)
    a.observe(status(armed=False), 0.0)
    a.begin_approach(0.0)
    a.observe(status(armed=True, command=accepted(True)), 0.5)
    assert a.end_approach() == [DISARM]
    a.observe(status(armed=False, command=accepted(False)), 1.0)
    assert a.ready_for_mission().ok and a.begin_approach(2.0) == [ARM]


def test_a_mode_change_mid_approach_ends_it_and_a_foreign_mode_blocks_missions() -> None:
    a = Arming(cfg(), pilot_arms=True)
    a.observe(status(mode=MANUAL), 0.0)
    a.begin_approach(0.0)
    reason = a.observe(status(mode=STABILIZE), 1.0)  # an allowed mode, still the pilot's act
    assert reason == "the pilot changed mode (MANUAL (19) → STABILIZE (0))"
    a.end_approach()
    a.observe(status(mode=AUTO), 2.0)
    verdict = a.ready_for_mission()
    assert not verdict.ok and "AUTO (3) is not one of" in verdict.reason
    assert not a.may_thrust().ok


def test_after_a_takeover_no_mission_until_the_pilot_leaves_the_controls_alone() -> None:
    a = Arming(cfg(pilot_holdoff_s=10.0), pilot_arms=True)
    a.observe(status(), 0.0)
    a.begin_approach(0.0)
    assert a.observe(status(pilot_age=0.0), 1.0) is not None  # the pilot takes the sticks
    a.end_approach()
    a.observe(status(pilot_age=0.0), 5.0)  # and keeps flying
    verdict = a.ready_for_mission()
    assert not verdict.ok and "left alone for 10 s (0 s so far)" in verdict.reason
    a.observe(status(pilot_age=9.9), 14.9)
    assert not a.ready_for_mission().ok
    a.observe(status(pilot_age=10.1), 15.1)
    assert a.ready_for_mission().ok


def test_pilot_input_after_the_approach_began_ends_it() -> None:
    a = Arming(cfg(), pilot_arms=True)
    a.observe(status(pilot_age=0.5), 10.0)  # the pilot flew before: that is fine
    a.begin_approach(10.0)
    assert a.observe(status(pilot_age=1.0), 10.5) is None  # still the old input (t = 9.5)
    reason = a.observe(status(pilot_age=0.05), 11.0)
    assert reason == "pilot input on the ground station's controls"


def test_a_ground_station_that_was_seen_and_went_quiet_ends_the_approach() -> None:
    a = Arming(cfg(gcs_timeout_s=2.5), pilot_arms=True)
    a.observe(status(gcs_age=0.2), 0.0)
    assert a.ready_for_mission().ok
    a.begin_approach(0.0)
    assert a.observe(status(gcs_age=2.4), 2.4) is None
    reason = a.observe(status(gcs_age=2.6), 2.6)
    assert reason == "ground station lost: no heartbeat for 2.6 s"
    a.end_approach()
    assert not a.ready_for_mission().ok and not a.may_thrust().ok


def test_require_gcs_waits_for_a_ground_station() -> None:
    a = Arming(cfg(require_gcs=True), pilot_arms=True)
    a.observe(status(gcs_age=None), 0.0)
    assert not a.ready_for_mission().ok and "require_gcs" in a.ready_for_mission().reason
    a.observe(status(gcs_age=0.5), 1.0)
    assert a.ready_for_mission().ok
    assert Arming(cfg(), pilot_arms=True).observe(status(gcs_age=None), 0.0) is None


def test_a_board_only_dipd_drives_is_armed_for_each_approach_and_always_left_disarmed() -> None:
    a = Arming(cfg(), pilot_arms=False)
    assert a.ready_for_mission().ok and a.may_thrust().ok  # link health is the daemon's check
    assert a.begin_approach(0.0) == [ARM]
    assert a.end_approach() == [DISARM]
    assert a.at_stop() == [DISARM]


@given(st.lists(st.tuples(st.sampled_from([True, False, None]),
                          st.sampled_from([MANUAL, STABILIZE, AUTO, None]),
                          st.booleans()), max_size=30),
       st.booleans())
def test_dipd_never_disarms_a_vehicle_it_did_not_see_itself_arm(events, arm_enabled) -> None:
    """Whatever the heartbeats say, a disarm is requested only after dipd's own arm was
    accepted and seen in a heartbeat."""
    a = Arming(cfg(arm=arm_enabled), pilot_arms=True)
    asked = confirmed = False
    t = 0.0
    for armed, mode, toggle in events:
        t += 0.5
        cmd = accepted(True) if asked else None
        a.observe(status(armed=armed, mode=mode, command=cmd), t)
        if asked and armed is True:
            confirmed = True
        if armed is False:
            confirmed = False
        if toggle:
            if a._approach:
                actions = a.end_approach()
            else:
                actions = a.begin_approach(t)
                asked = asked or ARM in actions
            if DISARM in actions:
                assert confirmed
        assert (DISARM in a.at_stop()) == a.armed_by_dipd
        if a.armed_by_dipd:
            assert arm_enabled and confirmed


def test_the_state_file_notes_only_confirmed_arming(tmp_path: Path) -> None:
    path = tmp_path / "run" / "link-state.json"
    c = dataclasses.replace(cfg(arm=True), state_file=str(path))
    a = Arming(c, pilot_arms=True, state_file=StateFile.from_config(c))
    assert not path.exists()  # nothing noted before anything happened
    a.observe(status(armed=False), 0.0)
    a.begin_approach(0.0)
    a.observe(status(armed=True, command=accepted(True)), 0.5)
    assert json.loads(path.read_text())["armed_by_dipd"] is True
    assert read_armed_by_dipd(c)
    a.observe(status(armed=False), 1.0)
    assert not read_armed_by_dipd(c)


def test_the_state_file_follows_systemd_runtime_directory(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RUNTIME_DIRECTORY", str(tmp_path))
    sf = StateFile.from_config(cfg())
    assert sf is not None and sf.path == tmp_path / "link-state.json"
    monkeypatch.delenv("RUNTIME_DIRECTORY")
    assert StateFile.from_config(cfg()) is None
    assert not read_armed_by_dipd(cfg())  # no note: safe-stop never disarms


def test_an_unwritable_state_file_is_logged_not_raised(tmp_path: Path, caplog) -> None:
    (tmp_path / "file").write_text("")
    sf = StateFile(tmp_path / "file" / "state.json")  # a folder that is a file
    sf.write(armed_by_dipd=True, link="mavlink")
    sf.write(armed_by_dipd=False, link="mavlink")
    assert caplog.text.count("cannot write the link state file") == 1


# ---------------------------------------------------------------- the pilot's word lasts (16)


def test_a_pilot_disarm_outlasts_a_restart_until_the_pilot_arms_again(tmp_path: Path) -> None:
    """Was: kept in one process only; after Restart=on-failure dipd armed the vehicle again."""
    c = dataclasses.replace(cfg(arm=True), state_file=str(tmp_path / "link-state.json"))
    first = Arming(c, pilot_arms=True, state_file=StateFile.from_config(c))
    first.observe(status(armed=True), 0.0)
    first.observe(status(armed=False), 1.0)  # the pilot disarms; then the daemon dies
    again = Arming(c, pilot_arms=True, state_file=StateFile.from_config(c))  # the restart
    again.observe(status(armed=False), 10.0)
    verdict = again.ready_for_mission()
    assert not verdict.ok and "disarmed by the pilot" in verdict.reason
    assert again.begin_approach(10.0) == []  # never an ARM
    again.end_approach()
    again.observe(status(armed=True), 20.0)  # the pilot arms: the word is lifted, on disk too
    third = Arming(c, pilot_arms=True, state_file=StateFile.from_config(c))
    third.observe(status(armed=False), 30.0)
    assert third.ready_for_mission().ok


@pytest.mark.parametrize("takeover", ["sticks", "mode"])
def test_a_takeover_of_a_vehicle_dipd_armed_never_leads_to_a_disarm(takeover: str) -> None:
    """Was: the approach's end disarmed the vehicle under the pilot's hands."""
    a = Arming(cfg(arm=True), pilot_arms=True)
    a.observe(status(armed=False), 0.0)
    assert a.begin_approach(0.0) == [ARM]
    a.observe(status(armed=True, command=accepted(True)), 0.5)
    assert a.armed_by_dipd
    seen = status(pilot_age=0.0) if takeover == "sticks" else status(mode=2)  # ALT_HOLD
    assert a.observe(seen, 2.0) is not None
    assert a.end_approach() == []
    assert not a.armed_by_dipd and a.on_reconnect() == [] and a.at_stop() == []


def test_a_lost_disarm_is_not_retried_on_a_vehicle_the_pilot_flies_since() -> None:
    a = Arming(cfg(arm=True), pilot_arms=True)
    a.observe(status(armed=False), 0.0)
    a.begin_approach(0.0)
    a.observe(status(armed=True, command=accepted(True)), 0.5)
    assert a.end_approach() == [DISARM]  # ... lost to a link fault: still armed
    a.observe(status(armed=True), 3.0)
    assert a.observe(status(armed=True, pilot_age=0.0), 4.0) is not None  # the pilot flies it
    assert a.on_reconnect() == [] and a.at_stop() == []


@pytest.mark.parametrize("what", ["sticks", "mode"])
def test_pilot_input_or_a_mode_change_outside_an_approach_holds_missions_off(what: str) -> None:
    """Was: with the pilot on the sticks and no earlier takeover a mission started, and a mode
    change outside APPROACH did not count."""
    a = Arming(cfg(pilot_holdoff_s=10.0), pilot_arms=True)
    a.observe(status(), 0.0)
    assert a.ready_for_mission().ok
    seen = status(pilot_age=0.0) if what == "sticks" else status(mode=STABILIZE)
    assert a.observe(seen, 1.0) is not None  # the daemon ends a TARGET stage on this
    assert not a.ready_for_mission().ok
    assert a.pilot_active() == (what == "sticks")  # hands on the sticks: no 1500 now
    a.observe(status(mode=seen.mode, pilot_age=None if what == "mode" else 9.0), 10.0)
    assert not a.ready_for_mission().ok and not a.pilot_active()
    a.observe(status(mode=seen.mode, pilot_age=None if what == "mode" else 10.5), 11.5)
    assert a.ready_for_mission().ok
