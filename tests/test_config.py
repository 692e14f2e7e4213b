"""Strict configuration loading: every problem reported with file, line and key."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from types import SimpleNamespace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from dipd.cli import main
from dipd.config import Config, ConfigError, field_docs, load_config, parse_config
from dipd.links.mavlink import is_pilot_input

ROOT = Path(__file__).resolve().parents[1]


def test_documented_default_file_equals_built_in_defaults() -> None:
    assert load_config(ROOT / "config" / "dipd.yaml") == Config()


def test_every_key_is_in_the_documented_file() -> None:
    text = (ROOT / "config" / "dipd.yaml").read_text()
    for key, _default, doc in field_docs():
        assert f"{key.rsplit('.', 1)[-1]}:" in text, key
        assert doc, f"{key} has no doc line"


def test_empty_file_gives_defaults() -> None:
    assert parse_config("") == Config()
    assert parse_config("pose:\n") == Config()


def test_values_are_applied() -> None:
    cfg = parse_config("dip:\n  shape: perpendicular\n  reference_size: [1280, 720]\n"
                       "pose:\n  runtime:\n    providers: [CUDAExecutionProvider]\n")
    assert cfg.dip.shape == "perpendicular"
    assert cfg.dip.reference_size == (1280, 720)
    assert cfg.pose.runtime.providers == ("CUDAExecutionProvider",)
    assert dataclasses.replace(cfg, dip=Config().dip, pose=Config().pose) == Config()


def test_all_errors_reported_at_once_with_line_and_key() -> None:
    text = (
        "pose:\n"
        "  min_detection_confidnce: 0.5\n"  # line 2: typo
        "  min_presence: 1.5\n"  # line 3: out of range
        "dip:\n"
        "  arm: rigth\n"  # line 5: bad choice
        "  half_width: wide\n"  # line 6: wrong type
        "  reference_size: [640]\n"  # line 7: wrong length
        "objects:\n"
        "  canny_low: 200\n"  # line 9: cross-check with canny_high
        "  smoothing: true\n"  # line 10: key of another section
    )
    with pytest.raises(ConfigError) as info:
        parse_config(text, "vehicle.yaml")
    got = {(i.line, i.key) for i in info.value.issues}
    assert got == {
        (2, "pose.min_detection_confidnce"),
        (3, "pose.min_presence"),
        (5, "dip.arm"),
        (6, "dip.half_width"),
        (7, "dip.reference_size"),
        (9, "objects.canny_low"),
        (10, "objects.smoothing"),
    }
    msg = str(info.value)
    assert "vehicle.yaml:2: pose.min_detection_confidnce: unknown key; did you mean " \
           "'min_detection_confidence'?" in msg
    assert "1.5 is out of range (allowed: >= 0.0 and <= 1.0)" in msg
    assert "did you mean 'right'?" in msg
    assert "expected a number, got 'wide'" in msg


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("dip: [1, 2]\n", "expected a mapping"),
        ("dip:\n  scale_factor: .nan\n", "finite"),
        ("dip:\n  half_width: 0\n", "> 0.0"),
        ("pose:\n  smoothing: 1\n", "true or false"),
        ("pose:\n  runtime:\n    intra_op_threads: 1.5\n", "integer"),
        ("pose:\n  runtime:\n    providers: [CUDA]\n", "ExecutionProvider"),
        ("pose:\n  runtime:\n    providers: []\n", "at least one"),
        ("pose:\n  runtime:\n    precision: fp16\n", "int8"),
        ("objects:\n  canny_blur: 4\n", "odd"),
        ("dip:\n  arm: right\n  arm: left\n", "given twice"),
        ("dip: {arm: [right\n", "not valid YAML"),
    ],
)
def test_bad_values(text: str, fragment: str) -> None:
    with pytest.raises(ConfigError, match=None) as info:
        parse_config(text, "f.yaml")
    assert fragment in str(info.value)
    assert str(info.value).startswith("f.yaml")


def test_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"nope\.yaml: no such file"):
        load_config(tmp_path / "nope.yaml")


def test_check_config_exit_codes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = tmp_path / "good.yaml"
    good.write_text("dip:\n  arm: left\n")
    assert main(["check-config", str(good)]) == 0
    bad = tmp_path / "bad.yaml"
    bad.write_text("dip:\n  arm: up\n  sf: 3\n")
    assert main(["check-config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:2: dip.arm" in err and f"{bad}:3: dip.sf" in err
    assert main(["check-config", "--list"]) == 0
    assert "dip.scale_factor: 10.0" in capsys.readouterr().out


# ---------------------------------------------------------------- limits that cannot lie


def _problem(text: str) -> str:
    with pytest.raises(ConfigError) as info:
        parse_config(text, "t.yaml")
    return str(info.value)


@pytest.mark.parametrize(("text", "needle"), [
    # "neutral" at 1100 µs would be full reverse, full yaw and full descent.
    ("link:\n  mavlink:\n    pwm_neutral: 1100\n", "pwm_neutral: 1100 is out of range"),
    ("control:\n  target_area_ratio: 1.0\n", "control.target_area_ratio: 1.0 is out of range"),
    ("mission:\n  max_approach_s: 100000\n", "mission.max_approach_s"),
    ("control:\n  yaw:\n    kp: 1000\n", "control.yaw.kp"),
    ("control:\n  surge:\n    slew_rate: 1.0e6\n", "control.surge.slew_rate"),
    ("link:\n  health_timeout_ms: 600000\n", "link.health_timeout_ms"),
    ("link:\n  type: mavlink\n  mavlink:\n    yaw_channel: 5\n",
     "RC channel 5 is also link.mavlink.yaw_channel"),
    ("link:\n  type: can\n  can:\n    esc_indices: [0, 0, 2]\n", "share one RawCommand slot"),
    ("link:\n  type: can\n  rate_hz: 5\n", "link.can.esc_timeout_ms"),
    ("link:\n  type: fake\n  serial:\n    board_timeout_ms: 300\n",
     "watchdog.frame_timeout_ms: 400 ms is not shorter"),
    ("camera:\n  source: sim\n", "would drive real thrusters from a drawn scene"),
    ("link:\n  type: serial\ncamera:\n  source: script\n  path: x.jsonl\n",
     "camera.allow_simulated_with_real_link: true"),
    ("link:\n  mavlink:\n    allowed_modes: []\n", "name at least one ArduSub mode"),
])
def test_dangerous_values_are_refused_before_anything_starts(text: str, needle: str) -> None:
    assert needle in _problem(text)


def test_exponent_numbers_are_numbers_not_strings() -> None:
    # YAML 1.1 reads 1.0e9 as a string; the message must be about the value, not the type.
    msg = _problem("mission:\n  max_approach_s: 1.0e9\n")
    assert "1000000000.0 is out of range" in msg and "string" not in msg
    assert parse_config("link:\n  health_timeout_ms: 2e3\n").link.health_timeout_ms == 2000
    assert parse_config("mission:\n  max_approach_s: 1.5e2\n").mission.max_approach_s == 150.0
    assert "expected a number" in _problem("mission:\n  max_approach_s: '1.0e2'\n")


def test_a_simulated_camera_with_a_real_link_needs_the_explicit_allowance() -> None:
    cfg = parse_config("camera:\n  source: sim\n  allow_simulated_with_real_link: true\n")
    assert cfg.camera.source == "sim" and cfg.link.type == "mavlink"
    assert parse_config("camera:\n  source: sim\nlink:\n  type: fake\n").link.type == "fake"


def test_the_pilot_arms_by_default() -> None:
    assert Config().link.mavlink.arm is False


# ---------------------------------------------------------------- configs that cannot run unsafe


@pytest.mark.parametrize("link", ["mavlink", "serial", "can"])
def test_a_recorded_video_with_a_real_link_needs_the_allowance(link: str) -> None:
    # A video loops forever: the thrusters would follow last week's dive, not the water ahead.
    text = f"link:\n  type: {link}\ncamera:\n  source: file\n  path: dive.mp4\n  loop: true\n"
    with pytest.raises(ConfigError) as info:
        parse_config(text, "v.yaml")
    (issue,) = [i for i in info.value.issues if i.key == "camera.source"]
    assert issue.line == 4 and "from a recorded video" in issue.message
    assert "allow_simulated_with_real_link: true" in issue.message
    allowed = text + "  allow_simulated_with_real_link: true\n"
    assert parse_config(allowed).camera.source == "file"
    fake = "link:\n  type: fake\ncamera:\n  source: file\n  path: dive.mp4\n"
    assert parse_config(fake).camera.source == "file"


def _full_sticks() -> list[SimpleNamespace]:
    """MANUAL_CONTROL at full deflection on one axis each, the others centred (z: 500)."""
    centre = {"x": 0, "y": 0, "z": 500, "r": 0, "buttons": 0}
    return [SimpleNamespace(**{**centre, axis: value})
            for axis, value in (("x", 1000), ("x", -1000), ("y", 1000), ("y", -1000),
                                ("r", 1000), ("r", -1000), ("z", 1000), ("z", 0))]


def _threshold(value: float) -> float:
    text = f"link:\n  mavlink:\n    pilot_input_threshold: {value!r}\n"
    return parse_config(text).link.mavlink.pilot_input_threshold


@given(st.floats(min_value=0.0, max_value=1.0, exclude_min=True))
def test_every_allowed_pilot_input_threshold_is_exceeded_by_a_full_stick(value: float) -> None:
    try:
        threshold = _threshold(value)
    except ConfigError as exc:
        assert value >= 0.5 and "< 0.5" in str(exc)
        return
    for msg in _full_sticks():
        assert is_pilot_input(msg, threshold), (threshold, msg)
    assert not is_pilot_input(SimpleNamespace(x=0, y=0, z=500, r=0, buttons=0), threshold)


@pytest.mark.parametrize("value", [0.0, 0.5, 1.0])
def test_pilot_input_thresholds_no_stick_can_pass_are_refused(value: float) -> None:
    msg = _problem(f"link:\n  mavlink:\n    pilot_input_threshold: {value}\n")
    assert "t.yaml:3: link.mavlink.pilot_input_threshold" in msg and "> 0.0 and < 0.5" in msg


def test_the_bounds_of_pilot_input_threshold_both_see_every_full_stick() -> None:
    for bound in (math.nextafter(0.0, 1.0), math.nextafter(0.5, 0.0)):
        threshold = _threshold(bound)
        assert all(is_pilot_input(m, threshold) for m in _full_sticks())


@pytest.mark.parametrize(("rate", "timeout", "ok"), [
    (3, 250, False),  # the issue's case: a 333 ms period against 250 ms faulted at once
    (5, 250, False),
    (10, 250, True),  # 100 ms + 150 ms: the bound itself
    (3, 484, True),
    (3, 483, False),
    (20, 199, False),
    (20, 200, True),
])
def test_the_stream_watchdog_leaves_room_for_one_late_period(rate: float, timeout: int,
                                                             ok: bool) -> None:
    text = (f"link:\n  type: serial\n  rate_hz: {rate}\n  serial:\n    board_timeout_ms: 2000\n"
            f"watchdog:\n  stream_timeout_ms: {timeout}\n")
    if ok:
        assert parse_config(text).watchdog.stream_timeout_ms == timeout
        return
    msg = _problem(text)
    assert "t.yaml:7: watchdog.stream_timeout_ms" in msg and "at least" in msg
    assert f"link.rate_hz {rate:g}" in msg


def test_check_config_refuses_a_stream_timeout_below_the_period(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "slow.yaml"
    bad.write_text("link:\n  type: serial\n  rate_hz: 3\n  serial:\n    board_timeout_ms: 2000\n")
    assert main(["check-config", str(bad)]) == 2
    err = capsys.readouterr().err
    # The key left at its default: the line is the rate's, which made it too short.
    assert f"{bad}:3: watchdog.stream_timeout_ms: 250 ms would call a live stream dead" in err
    assert "at least 484 ms" in err
