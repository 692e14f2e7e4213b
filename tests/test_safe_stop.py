"""``dipd safe-stop`` and the one stop path, in-process (the HIL rig runs them as processes)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from dipd.config import LinkConfig, MavlinkLinkConfig
from dipd.links.fake import FakeLink
from dipd.runtime.link_note import StateFile, link_config_of
from dipd.runtime.safe_stop import safe_stop, safe_stop_main
from dipd.runtime.stop_path import StopPlan, stop_link

pytestmark = pytest.mark.timeout(30)


def _note(runtime: Path, link: LinkConfig, **fields: object) -> StateFile:
    sf = StateFile(runtime / "link-state.json")
    sf.opened(link)
    sf.write(**fields)
    return StateFile(sf.path)  # as the next process reads it


def test_the_note_gives_back_the_link_section_it_was_given(tmp_path: Path) -> None:
    link = dataclasses.replace(LinkConfig(type="serial", rate_hz=25.0), mavlink=MavlinkLinkConfig(
        allowed_modes=(19,), port="tcp:127.0.0.1:5760"))
    sf = _note(tmp_path, link)
    assert link_config_of(sf.data) == link
    assert link_config_of({}) is None
    assert link_config_of({"link_config": {"serial": 3}}) is None  # unreadable: not a guess


def test_safe_stop_opens_the_link_that_ran_not_the_edited_config(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Was: the config file was read again; one edited to another link (here an autopilot on a
    port that does not exist) was opened instead of the board that ran, or a broken one
    stopped safe-stop before it opened anything."""
    monkeypatch.setenv("RUNTIME_DIRECTORY", str(tmp_path / "run"))
    _note(tmp_path / "run", LinkConfig(type="fake"), in_control=True)
    cfg = tmp_path / "dipd.yaml"
    cfg.write_text(f"link:\n  type: mavlink\n  mavlink: {{port: {tmp_path / 'nothing'}}}\n")
    assert safe_stop_main(str(cfg)) == 0
    assert "fake: neutral (confirmed), disarmed (confirmed)" in capsys.readouterr().out
    cfg.write_text("link: {type: warp-drive}\n")
    assert safe_stop_main(str(cfg)) == 0
    out = capsys.readouterr().out
    assert "configuration is not valid" in out and "disarmed (confirmed)" in out


def test_safe_stop_with_neither_a_note_nor_a_valid_config_says_so(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("RUNTIME_DIRECTORY", str(tmp_path / "run"))
    cfg = tmp_path / "dipd.yaml"
    cfg.write_text("link: {type: warp-drive}\n")
    assert safe_stop_main(str(cfg)) == 2
    assert "nothing to open" in capsys.readouterr().out


def test_after_an_idle_run_nothing_is_sent_to_an_autopilot(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Was: every ExecStopPost sent a 1500 override, then the release, even after an idle run,
    into the hands of a pilot flying the vehicle.  (The port does not exist: had safe-stop
    opened it, it would have failed.)"""
    link = LinkConfig(type="mavlink", mavlink=MavlinkLinkConfig(port=str(tmp_path / "none")))
    sf = _note(tmp_path, link, in_control=False, armed_by_dipd=False)
    assert safe_stop(link, sf) == 0
    assert "nothing to send" in capsys.readouterr().out
    sf = _note(tmp_path, link, in_control=True, armed_by_dipd=False)
    assert safe_stop(link, sf) == 1  # it had control: it tries, and says it could not


def test_a_stop_nobody_answers_is_not_reported_as_made() -> None:
    link = FakeLink()
    link.open()
    link.arm()
    link.silent = True  # the board hears but never answers
    report = stop_link(link, StopPlan(disarm=True), confirm_s=0.3)
    assert not report.ok and not report.far_end.heard
    assert "nothing heard" in report.text()
    assert not link.board.armed  # it was sent; only the word is missing
    assert sum(c.event == "disarm" for c in link.commands) >= 2  # sent again meanwhile


def test_a_safe_stop_that_confirms_clears_the_armed_note(tmp_path: Path) -> None:
    sf = _note(tmp_path, LinkConfig(type="fake"), in_control=True, armed_by_dipd=True)
    assert safe_stop(LinkConfig(type="fake"), sf) == 0
    data = json.loads(sf.path.read_text())
    assert data["in_control"] is False
