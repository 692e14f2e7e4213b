"""The scripted camera: parsing, interpolation, pacing, outages, and real perception on it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dipd.config import CameraConfig, Config, TrackerConfig, parse_config
from dipd.perception.gate import PoseGate
from dipd.perception.tracker import CamShiftTracker
from dipd.runtime.perception import scripted_pose
from dipd.sources.camera import CameraError, EndOfStream
from dipd.sources.factory import make_camera
from dipd.sources.scripted import (
    OBJECT_BGR,
    Script,
    ScriptedCamera,
    cancel_pose,
    load_script,
    parse_keyframe,
    pointing_pose,
    render,
)

TARGET = (437.0, 240.0)


class FakeClock:
    """Time that moves only when the camera sleeps."""

    def __init__(self) -> None:
        self.now = 100.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, dt: float) -> None:
        self.slept.append(dt)
        self.now += dt


def box(size: float, centre: tuple[float, float] = TARGET) -> list[float]:
    return [centre[0] - size / 2, centre[1] - size / 2, size, size]


def write(tmp_path: Path, rows: list[dict | str]) -> Path:
    path = tmp_path / "script.jsonl"
    path.write_text("".join((r if isinstance(r, str) else json.dumps(r)) + "\n" for r in rows))
    return path


def camera(path: Path, clock: FakeClock, **kw: object) -> ScriptedCamera:
    cfg = CameraConfig(source="script", path=str(path), fps=10.0, **kw)  # type: ignore[arg-type]
    return ScriptedCamera(cfg, clock=clock, sleep=clock.sleep)


# ---- parsing --------------------------------------------------------------------------------


def test_parse_keyframe_accepts_the_documented_fields() -> None:
    kf = parse_keyframe({"t": 1.5, "landmarks": pointing_pose(TARGET), "object": box(50)})
    assert kf.t == 1.5 and kf.landmarks is not None and kf.landmarks.shape == (33, 3)
    assert kf.box == tuple(box(50)) and kf.outage_s is None and not kf.outage_forever
    assert parse_keyframe({"t": 0, "outage_s": None}).outage_forever
    assert parse_keyframe({"t": 0, "outage_s": 2}).outage_s == 2.0


@pytest.mark.parametrize(("record", "message"), [
    ({"landmarks": None}, "missing 't'"),
    ({"t": -1}, ">= 0"),
    ({"t": 0, "object": [1, 2, 3]}, "list of 4"),
    ({"t": 0, "object": [0, 0, 0, 5]}, "positive"),
    ({"t": 0, "landmarks": [[0, 0, 1]] * 32}, "33"),
    ({"t": 0, "objct": None}, "unknown key"),
    ({"t": 0, "outage_s": 0}, "positive"),
    ({"t": True}, "finite numbers"),
    ([1, 2], "JSON object"),
])
def test_parse_keyframe_rejects_bad_records(record: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_keyframe(record)


def test_load_script_names_file_and_line(tmp_path: Path) -> None:
    path = write(tmp_path, ["# a comment", {"t": 0.0}, "", "{not json"])
    with pytest.raises(CameraError, match=rf"{path}:4: bad camera script line"):
        load_script(path)
    path = write(tmp_path, [{"t": 1.0}, {"t": 0.5}])
    with pytest.raises(CameraError, match=r":2: t 0\.5 goes back in time"):
        load_script(path)
    with pytest.raises(CameraError, match="no keyframes"):
        load_script(write(tmp_path, ["# nothing"]))
    with pytest.raises(CameraError, match="cannot read"):
        load_script(tmp_path / "absent.jsonl")


def test_config_takes_script_source_and_requires_a_path() -> None:
    cfg = parse_config("camera:\n  source: script\n  path: s.jsonl\nlink:\n  type: fake\n")
    assert cfg.camera.source == "script"
    with pytest.raises(Exception, match=r"camera\.path"):
        parse_config("camera:\n  source: script\nlink:\n  type: fake\n")


def test_make_camera_builds_it_and_fails_early_on_a_bad_script(tmp_path: Path) -> None:
    path = write(tmp_path, [{"t": 0.0}])
    cam = make_camera(CameraConfig(source="script", path=str(path)))
    assert isinstance(cam, ScriptedCamera) and cam.name == f"script:{path}"
    with pytest.raises(CameraError):  # at build time: before any device is opened
        make_camera(CameraConfig(source="script", path=str(tmp_path / "absent")))


# ---- what each frame shows ------------------------------------------------------------------


def test_boxes_interpolate_and_landmarks_hold() -> None:
    lm = pointing_pose(TARGET)
    script = Script([parse_keyframe(r) for r in (
        {"t": 0.0, "landmarks": lm, "object": [0, 0, 10, 10]},
        {"t": 1.0, "object": [10, 20, 30, 40]},
        {"t": 2.0, "object": None},
    )])
    lms, b = script.at(0.5)
    assert lms is not None and b == pytest.approx((5, 10, 20, 25))
    assert script.at(1.5) == (None, (10, 20, 30, 40))  # next keyframe has no object: held
    assert script.at(5.0) == (None, None)


def test_render_draws_the_object_only_inside_its_box() -> None:
    img = render(640, 480, (100, 100, 80, 60))
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    orange = np.all(img == OBJECT_BGR, axis=2)
    ys, xs = np.nonzero(orange)
    assert xs.min() >= 100 and xs.max() <= 180 and ys.min() >= 100 and ys.max() <= 160
    assert orange.sum() > 0.6 * 80 * 60 * np.pi / 4
    assert np.all(render(64, 48, None) == render(64, 48, None))  # deterministic, plain


def test_pointing_pose_passes_the_pose_gate_and_aims_at_the_target() -> None:
    lm = np.array(pointing_pose(TARGET))
    pose = scripted_pose(lm, 640, 480)
    cfg = Config()
    gate = PoseGate(cfg.gate, cfg.pose.min_arm_visibility)
    frame = np.zeros((480, 640, 3), np.uint8)
    first, second = gate.observe(frame, pose, 0.0), gate.observe(frame, pose, 0.1)
    assert not first.pointing and "not steady yet" in first.reason
    assert second.pointing, second.reason
    elbow, wrist = lm[14, :2], lm[16, :2]
    ray = (wrist - elbow) / np.linalg.norm(wrist - elbow)
    to_target = (np.array(TARGET) - wrist) / np.linalg.norm(np.array(TARGET) - wrist)
    assert float(ray @ to_target) == pytest.approx(1.0, abs=1e-3)
    with pytest.raises(ValueError, match="reach"):
        pointing_pose((160.0, 200.0))


def test_camshift_tracks_the_drawn_object_as_it_grows() -> None:
    tracker = CamShiftTracker(TrackerConfig())
    start = tracker.start(render(640, 480, tuple(box(56))), (407, 210, 60, 60))
    assert start.ok, start.reason
    for size in np.linspace(60, 240, 20):
        res = tracker.update(render(640, 480, tuple(box(size))))
        assert res.ok, res.reason
    x, y, w, h = res.box
    assert abs(x + w / 2 - TARGET[0]) < 6 and abs(y + h / 2 - TARGET[1]) < 6
    assert w * h / (640 * 480) == pytest.approx(240 * 240 / (640 * 480), rel=0.15)


# ---- the camera -----------------------------------------------------------------------------


def test_frames_follow_script_time_and_pace_at_fps(tmp_path: Path) -> None:
    lm = pointing_pose(TARGET)
    path = write(tmp_path, [{"t": 0.0, "landmarks": lm, "object": box(40)},
                            {"t": 0.3, "object": box(80)}])
    clock = FakeClock()
    cam = camera(path, clock)
    cam.open()
    frames = [cam.read(1.0) for _ in range(4)]  # script times 0, 0.1, 0.2, 0.3
    assert all(f is not None for f in frames)
    assert [f.index for f in frames] == [0, 1, 2, 3]  # type: ignore[union-attr]
    assert frames[0].landmarks is not None and frames[3].landmarks is None  # type: ignore[union-attr]
    assert frames[1].source == "script@0.100"  # type: ignore[union-attr]
    assert [f.t for f in frames] == pytest.approx([100.0, 100.1, 100.2, 100.3])  # type: ignore[union-attr]
    with pytest.raises(EndOfStream):
        cam.read(1.0)


def test_loop_starts_again(tmp_path: Path) -> None:
    clock = FakeClock()
    cam = camera(write(tmp_path, [{"t": 0.0}, {"t": 0.1}]), clock, loop=True, realtime=False)
    cam.open()
    sources = [cam.read(1.0).source for _ in range(5)]  # type: ignore[union-attr]
    assert sources == ["script@0.000", "script@0.100"] * 2 + ["script@0.000"]
    assert clock.slept == []  # not realtime: as fast as asked


def test_outage_hangs_reads_refuses_opens_then_resumes(tmp_path: Path) -> None:
    path = write(tmp_path, [{"t": 0.0, "object": box(40)},
                            {"t": 0.2, "object": box(40), "outage_s": 1.0},
                            {"t": 1.0, "object": box(40)}])
    clock = FakeClock()
    cam = camera(path, clock, realtime=False)
    cam.open()
    assert cam.read(0.2) is not None and cam.read(0.2) is not None  # t 0.0, 0.1
    assert cam.read(0.2) is None  # t 0.2: the device hangs for the read timeout
    assert clock.now == pytest.approx(100.2)
    cam.close()
    with pytest.raises(CameraError, match="scripted camera outage"):
        cam.open()
    clock.now += 1.0
    cam.open()  # the outage is over: the script resumes at its keyframe
    frame = cam.read(0.2)
    assert frame is not None and frame.source == "script@0.200"


def test_outage_for_ever(tmp_path: Path) -> None:
    clock = FakeClock()
    cam = camera(write(tmp_path, [{"t": 0.0}, {"t": 0.1, "outage_s": None}, {"t": 9.0}]),
                 clock, realtime=False)
    cam.open()
    assert cam.read(0.1) is not None
    assert all(cam.read(0.5) is None for _ in range(10))
    clock.now += 1e6
    assert cam.read(0.5) is None
    cam.close()
    with pytest.raises(CameraError, match="for ever"):
        cam.open()


def test_read_before_open_is_a_camera_error(tmp_path: Path) -> None:
    cam = camera(write(tmp_path, [{"t": 0.0}]), FakeClock())
    with pytest.raises(CameraError, match="not open"):
        cam.read(0.1)


def test_frames_carry_grain_and_a_frozen_keyframe_repeats_the_last_one(tmp_path: Path) -> None:
    rows = [{"t": 0.0, "object": [100, 100, 50, 50]}, {"t": 0.2, "object": [100, 100, 50, 50]},
            {"t": 0.3, "object": [100, 100, 50, 50], "frozen": True},
            {"t": 1.0, "object": [100, 100, 50, 50], "frozen": True}]
    cam = ScriptedCamera(CameraConfig(source="script", path=str(write(tmp_path, rows)),
                                      realtime=False))
    cam.open()
    frames = [cam.read(1.0) for _ in range(15)]
    images = [f.image for f in frames if f is not None]
    assert not np.array_equal(images[0], images[1])  # a live sensor: grain differs
    assert np.array_equal(images[-1], images[-2])  # frozen: the same buffer again
    with pytest.raises(CameraError, match="frozen must be true or false"):
        load_script(write(tmp_path, [{"t": 0.0, "frozen": "yes"}]))


def test_persons_are_parsed_held_and_attached_to_frames(tmp_path: Path) -> None:
    person = [300.0, 100.0, 340.0, 140.0, 320.0, 300.0]
    path = write(tmp_path, [{"t": 0.0, "object": box(40)},
                            {"t": 0.2, "object": box(40), "persons": [person]},
                            {"t": 0.4, "object": box(40)}])
    clock = FakeClock()
    cam = camera(path, clock)
    cam.open()
    rows = [cam.read(1.0).persons for _ in range(5)]  # script times 0, 0.1, … 0.4
    assert [len(r) for r in rows] == [0, 0, 1, 1, 0]
    assert rows[2][0].tolist() == person
    with pytest.raises(ValueError, match="a person"):
        parse_keyframe({"t": 0, "persons": [[1, 2, 3]]})
    with pytest.raises(ValueError, match="x1 > x0"):
        parse_keyframe({"t": 0, "persons": [[10, 0, 5, 5, 0, 0]]})


def test_cancel_pose_is_the_cancel_gesture_and_not_a_point() -> None:
    from dipd.perception.gestures import cancel_gesture

    cfg = Config()
    up = scripted_pose(np.array(cancel_pose(pointing_pose(TARGET))), 640, 480)
    assert cancel_gesture(up, cfg.pose.min_arm_visibility)
    assert not cancel_gesture(scripted_pose(np.array(pointing_pose(TARGET)), 640, 480),
                              cfg.pose.min_arm_visibility)
    gate = PoseGate(cfg.gate, cfg.pose.min_arm_visibility)
    frame = np.zeros((480, 640, 3), np.uint8)
    assert not any(gate.observe(frame, up, t).pointing for t in (0.0, 0.1, 0.2))
