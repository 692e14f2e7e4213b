"""BlazePose on onnxruntime against MediaPipe 0.10.14's own answers (tools/parity.py)."""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import json
import logging
import math
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from dipd.config import Config, RuntimeConfig
from dipd.errors import ModelError
from dipd.perception.blazepose import (
    DETECTOR_OUTPUTS,
    LANDMARK_OUTPUTS,
    SEGMENTATION_OUTPUT,
    LandmarkModel,
    Roi,
    letterbox_roi,
)
from dipd.perception.models import choose_providers, cut_to_outputs, default_models_dir
from dipd.perception.pose import LANDMARK_NAMES, BlazePose

TOLERANCE_PX = 15.0  # MediaPipe's own legacy pose test threshold
ARM_TOLERANCE_PX = 8.0
ARM = [13, 14, 15, 16]  # elbows and wrists
DATA = Path(__file__).resolve().parent / "data"
REAL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real"
DANCE = REAL / "dance_pose_1.mp4"
DANCE_REFERENCE = DATA / "dance_pose_1_mediapipe_video.json"
# The dance goal (15 px all, 8 px arm at 576 px) as fractions of any frame's longer side.
CLIP_TOLERANCE = 0.026
CLIP_ARM_TOLERANCE = 0.014


def _clips_tool():
    path = Path(__file__).resolve().parents[1] / "tools" / "clips.py"
    spec = importlib.util.spec_from_file_location("clips", path)
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    sys.modules["clips"] = mod  # dataclasses looks the module up by name
    spec.loader.exec_module(mod)
    return mod


clips = _clips_tool()


def read_video(path: Path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    cap.release()
    return frames


def static(bp: BlazePose, img: np.ndarray):
    bp.static = True
    bp.reset()
    try:
        return bp.process(img)
    finally:
        bp.static = False
        bp.reset()


def test_landmarks_match_mediapipe(blazepose, astronaut, mediapipe_reference) -> None:
    ref = np.array(mediapipe_reference["landmarks"])
    assert [n.lower() for n in mediapipe_reference["names"]] == list(LANDMARK_NAMES)
    pose = static(blazepose, astronaut)
    assert pose is not None and pose.detection is not None
    err = np.linalg.norm(pose.xy - ref[:, :2], axis=1)
    assert err.max() < TOLERANCE_PX, dict(zip(LANDMARK_NAMES, err.round(1), strict=True))
    assert err[ARM].max() < ARM_TOLERANCE_PX, err[ARM]
    np.testing.assert_allclose(pose.visibility, ref[:, 3], atol=0.05)
    np.testing.assert_allclose(pose.landmarks[:, 4], ref[:, 4], atol=0.05)
    assert pose.detection.score == pytest.approx(0.807, abs=0.01)
    assert pose.presence == pytest.approx(0.979, abs=0.01)


def test_padded_frame_keeps_the_face_in_place(blazepose, astronaut, mediapipe_reference) -> None:
    """A non-square frame goes through the detector's letterbox and its removal.

    Only the face is compared: the astronaut's body runs off the bottom of the photo, so the
    detector's guess of the (invisible) hips, and with it the body landmarks, depend on the
    letterbox context, as they do in MediaPipe.
    """
    padded = cv2.copyMakeBorder(astronaut, 0, 0, 150, 58, cv2.BORDER_REPLICATE)  # 720×512
    pose = static(blazepose, padded)
    assert pose is not None
    ref = np.array(mediapipe_reference["landmarks"])[:, :2] + [150, 0]
    err = np.linalg.norm(pose.xy - ref, axis=1)
    assert err[:11].max() < ARM_TOLERANCE_PX, err.round(1)


def test_cut_landmark_model_equals_the_full_model(blazepose, astronaut) -> None:
    """The session runs only what dipd reads, and what it reads is the full graph's answer."""
    lm = blazepose.landmarker
    full = lm.model.uncut()
    assert full is not lm.model and full.nodes is None
    before, after = lm.model.nodes
    assert after < before * 0.95, lm.model.nodes
    assert len(lm.model.outputs) == len(LANDMARK_OUTPUTS) < len(full.outputs)
    with pytest.raises(ModelError, match="expected one output with shape \\(1, 256, 256, 1\\)"):
        lm.model.output_index(*SEGMENTATION_OUTPUT)
    roi = blazepose.detect(astronaut)[0].roi()
    tensor = lm.preprocess(astronaut, roi)
    cut_out, full_out = lm.model.run(tensor), full.run(tensor)
    for spec in LANDMARK_OUTPUTS:  # landmarks, pose flag, heatmap
        a, b = cut_out[lm.model.output_index(*spec)], full_out[full.output_index(*spec)]
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-4, err_msg=spec[0])
    np.testing.assert_allclose(lm(astronaut, roi).landmarks,
                               LandmarkModel(full)(astronaut, roi).landmarks, atol=1e-4)
    assert lm.segmentation(astronaut, roi).shape == (256, 256)


def test_detector_reads_all_its_outputs(blazepose) -> None:
    """Both detector heads are read (boxes and scores), so nothing is cut there."""
    det = blazepose.detector.model
    assert len(det.outputs) == len(DETECTOR_OUTPUTS) and det.nodes[0] == det.nodes[1]
    assert det.uncut() is det


def test_rotated_roi_gives_rotated_landmarks(blazepose, astronaut) -> None:
    """Crop and projection agree for any rotation: turn image and ROI by 90°, get the same pose."""
    roi = blazepose.detect(astronaut)[0].roi()
    rotated = cv2.rotate(astronaut, cv2.ROTATE_90_CLOCKWISE)  # (x, y) → (511 − y, x)
    turned = Roi(511 - roi.cy, roi.cx, roi.size, roi.rotation + math.pi / 2)
    a = blazepose.landmarker(astronaut, roi).landmarks[:, :2]
    b = blazepose.landmarker(rotated, turned).landmarks[:, :2]
    expected = np.stack([511 - a[:, 1], a[:, 0]], axis=1)
    np.testing.assert_allclose(b, expected, atol=0.5)


def test_detector_decoding_undoes_the_letterbox(blazepose) -> None:
    """A detection on anchor k lands at that anchor's pixel in a 640×480 frame."""
    det = blazepose.detector
    k = 1000
    raw = np.zeros((1, 2254, 12), np.float32)
    raw[0, k, 2:4] = 22.4  # a 0.1 × 0.1 box
    raw[0, k, 6:8] = [0.0, -22.4]  # keypoint 1 a tenth of the square above keypoint 0
    scores = np.full((1, 2254, 1), -20.0, np.float32)
    scores[0, k, 0] = 10.0
    out = det.decode(raw, scores, letterbox_roi(640, 480))
    assert len(out) == 1
    ax, ay = det.anchors[k]
    expected = np.array([ax * 640, ay * 640 - 80])  # 80 px of black above a 640×480 frame
    np.testing.assert_allclose(out[0].keypoints[0], expected, atol=1e-6)
    np.testing.assert_allclose(out[0].keypoints[1], expected + [0, -64], atol=1e-6)
    np.testing.assert_allclose(out[0].box, [*(expected - 32), *(expected + 32)], atol=1e-6)
    roi = out[0].roi()
    assert roi.size == pytest.approx(2 * 64 * 1.25) and roi.rotation == pytest.approx(0.0)


def test_video_mode_tracks_without_the_detector(blazepose, astronaut, mediapipe_reference) -> None:
    blazepose.reset()
    runs = blazepose.detector_runs
    poses = [blazepose.process(astronaut, i / 30) for i in range(10)]
    assert all(p is not None for p in poses)
    assert blazepose.detector_runs == runs + 1  # only the first frame
    assert poses[0].detection is not None and all(p.detection is None for p in poses[1:])
    # MediaPipe's own video mode on the same 10 frames; face and shoulders are confident.
    ref = np.array(mediapipe_reference["video_mode_landmarks"])[:, :2]
    err = np.linalg.norm(poses[-1].xy - ref, axis=1)
    assert err[:13].max() < TOLERANCE_PX, err.round(1)
    blazepose.reset()


@pytest.fixture(scope="module")
def dance() -> tuple[list[np.ndarray], dict]:
    if not DANCE.is_file():
        pytest.skip(f"{DANCE} is absent (the real video lives in ../shared/data/real/)")
    frames = read_video(DANCE)
    ref = json.loads(DANCE_REFERENCE.read_text())
    assert len(frames) == len(ref["frames"]) == 120, (len(frames), len(ref["frames"]))
    assert frames[0].shape[:2] == (ref["height"], ref["width"])
    assert rgb_sha256(frames) == ref["decoded_pixels_sha256"], (
        f"OpenCV {cv2.__version__} decodes {DANCE.name} to other pixels than the reference's "
        f"{ref['decoder']}: the comparison would not be like for like"
    )
    return frames, ref


def run_video(bp: BlazePose, frames: list[np.ndarray], interval_s: float = 1 / 30.0) -> list:
    bp.reset()
    try:
        return [bp.process(f, i * interval_s) for i, f in enumerate(frames)]
    finally:
        bp.reset()


def rgb_sha256(frames: list[np.ndarray]) -> str:
    pixels = hashlib.sha256()
    for f in frames:
        pixels.update(cv2.cvtColor(f, cv2.COLOR_BGR2RGB).tobytes())
    return pixels.hexdigest()


@pytest.mark.parametrize("name", list(clips.CLIPS))
def test_video_mode_matches_mediapipe_on_every_clip(blazepose, dance, name: str) -> None:
    """Portrait, landscape, mirrored, half-rate and 2× clips of the dance video, every frame,
    against MediaPipe 0.10.14's video mode on the same pixels at the same timestamps."""
    source, _ = dance
    clip = clips.CLIPS[name]
    frames = clip.frames(source)
    ref = json.loads((DATA / clips.reference_name(DANCE.stem, name)).read_text())
    assert ref["clip"] == name and len(frames) == len(ref["frames"])
    assert frames[0].shape[:2] == (ref["height"], ref["width"])
    assert rgb_sha256(frames) == ref["decoded_pixels_sha256"], "not the reference's pixels"
    side = max(ref["width"], ref["height"])
    poses = run_video(blazepose, frames, ref["frame_interval_us"] * 1e-6)
    worst = np.zeros((len(frames), 2))
    for i, (pose, expected) in enumerate(zip(poses, ref["frames"], strict=True)):
        assert (pose is None) == (expected is None), i
        if pose is None:
            continue
        err = np.linalg.norm(pose.xy - np.array(expected)[:, :2], axis=1) / side
        worst[i] = err.max(), err[ARM].max()
    bad = np.nonzero((worst[:, 0] >= CLIP_TOLERANCE) | (worst[:, 1] >= CLIP_ARM_TOLERANCE))[0]
    assert bad.size == 0, {int(i): (worst[i] * side).round(1).tolist() for i in bad[:10]}
    assert worst.max() > 0.0  # really compared


def test_video_mode_matches_mediapipe_video_mode_on_a_real_video(blazepose, dance) -> None:
    """Every frame of a real dance video, against MediaPipe 0.10.14's own video mode."""
    frames, ref = dance
    runs = blazepose.detector_runs
    poses = run_video(blazepose, frames)
    assert blazepose.detector_runs == runs + 1  # it tracked the whole clip
    worst_all = worst_arm = 0.0
    for i, (pose, expected) in enumerate(zip(poses, ref["frames"], strict=True)):
        assert expected is not None and pose is not None, i
        exp = np.array(expected)
        err = np.linalg.norm(pose.xy - exp[:, :2], axis=1)
        assert err.max() < TOLERANCE_PX, (i, dict(zip(LANDMARK_NAMES, err.round(1), strict=True)))
        assert err[ARM].max() < ARM_TOLERANCE_PX, (i, err[ARM].round(1))
        np.testing.assert_allclose(pose.visibility, exp[:, 3], atol=0.1, err_msg=f"frame {i}")
        worst_all, worst_arm = max(worst_all, err.max()), max(worst_arm, err[ARM].max())
    assert worst_all > 0.0 and worst_arm > 0.0  # really compared


def test_unsmoothed_video_mode_is_farther_from_mediapipe(blazepose, dance) -> None:
    """The smoothing is what brings video mode to MediaPipe's: without it the arm is off."""
    frames, ref = dance
    raw = BlazePose(dataclasses.replace(Config().pose, smoothing=False), warm_up=False)
    poses = run_video(raw, frames)
    arm = max(
        float(np.linalg.norm(p.xy[ARM] - np.array(e)[ARM, :2], axis=1).max())
        for p, e in zip(poses, ref["frames"], strict=True)
    )
    assert arm > ARM_TOLERANCE_PX


def test_video_mode_filters_restart_with_each_detection(blazepose, dance) -> None:
    """After a reset the first frame is the landmark model's own answer, as in static mode."""
    frames, _ = dance
    blazepose.reset()
    for i, f in enumerate(frames[:10]):  # filters now hold this clip's history
        blazepose.process(f, i / 30.0)
    blazepose.reset()  # what losing the diver does
    first = blazepose.process(frames[50], 1.0)
    expected = static(blazepose, frames[50])
    assert first is not None and expected is not None
    np.testing.assert_allclose(first.landmarks, expected.landmarks, atol=1e-9)


def test_no_person_gives_none_and_redetects(blazepose) -> None:
    blank = np.full((480, 640, 3), 40, np.uint8)
    blazepose.reset()
    runs = blazepose.detector_runs
    assert blazepose.process(blank) is None
    assert blazepose.process(blank) is None
    assert blazepose.detector_runs == runs + 2


def _copy_models(tmp_path: Path) -> Path:
    dst = tmp_path / "models"
    shutil.copytree(default_models_dir(), dst)
    return dst


def test_corrupt_model_is_refused_by_name(tmp_path: Path) -> None:
    models = _copy_models(tmp_path)
    path = models / "pose_landmark_full.onnx"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    cfg = dataclasses.replace(Config().pose, models_dir=str(models))
    with pytest.raises(ModelError, match=r"pose_landmark_full\.onnx: sha256 .* does not match"):
        BlazePose(cfg, warm_up=False)


def test_missing_model_is_refused_by_name(tmp_path: Path) -> None:
    models = _copy_models(tmp_path)
    (models / "pose_detection.onnx").unlink()
    cfg = dataclasses.replace(Config().pose, models_dir=str(models))
    with pytest.raises(ModelError, match=r"pose_detection\.onnx: model file not found"):
        BlazePose(cfg, warm_up=False)


def test_garbage_model_without_hash_check_fails_to_load_by_name(tmp_path: Path) -> None:
    models = _copy_models(tmp_path)
    (models / "pose_detection.onnx").write_bytes(b"not a model")
    cfg = dataclasses.replace(
        Config().pose, models_dir=str(models), runtime=RuntimeConfig(verify_hashes=False)
    )
    with pytest.raises(ModelError, match=r"pose_detection\.onnx: onnx(runtime)? cannot load it"):
        BlazePose(cfg, warm_up=False)


def test_unavailable_providers_fall_back_to_cpu(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING):
        got = choose_providers(
            ["TensorrtExecutionProvider", "CUDAExecutionProvider"], ["CPUExecutionProvider"]
        )
    assert got == ["CPUExecutionProvider"]
    assert "TensorrtExecutionProvider is not available" in caplog.text
    assert choose_providers(["CUDAExecutionProvider", "CPUExecutionProvider"],
                            ["CUDAExecutionProvider", "CPUExecutionProvider"]) == [
        "CUDAExecutionProvider", "CPUExecutionProvider"]


def test_int8_precision_needs_its_model_file(tmp_path: Path) -> None:
    models = _copy_models(tmp_path)
    (models / "pose_landmark_full.int8.onnx").unlink(missing_ok=True)
    runtime = dataclasses.replace(RuntimeConfig(), precision="int8")
    cfg = dataclasses.replace(Config().pose, models_dir=str(models), runtime=runtime)
    with pytest.raises(ModelError, match=r"pose_landmark_full\.int8\.onnx: model file not found "
                       r"\(pose\.runtime\.precision: int8; build it with make models-int8\)"):
        BlazePose(cfg, warm_up=False)


def test_model_file_names_the_precision() -> None:
    from dipd.perception.models import model_file

    assert model_file("pose_landmark_full.onnx", "fp32") == "pose_landmark_full.onnx"
    assert model_file("pose_landmark_full.onnx", "int8") == "pose_landmark_full.int8.onnx"
    assert model_file("mine", "int8") == "mine.int8.onnx"


def test_int8_model_takes_its_segmentation_from_the_fp32_file(tmp_path: Path, astronaut) -> None:
    """An int8 file is built already cut; the eval's person mask still has a model to ask."""
    models = _copy_models(tmp_path)
    data, _before, _after = cut_to_outputs(models / "pose_landmark_full.onnx", LANDMARK_OUTPUTS)
    (models / "pose_landmark_full.int8.onnx").write_bytes(data)  # stands in for make models-int8
    runtime = RuntimeConfig(precision="int8", verify_hashes=False)
    bp = BlazePose(dataclasses.replace(Config().pose, models_dir=str(models), runtime=runtime),
                   warm_up=False)
    roi = bp.detect(astronaut)[0].roi()
    assert bp.landmarker.model.uncut().path.name == "pose_landmark_full.onnx"
    assert bp.landmarker.segmentation(astronaut, roi).shape == (256, 256)
