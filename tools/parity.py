#!/usr/bin/env python3
"""Recompute the MediaPipe reference landmarks that dipd's tests compare against.

dipd reimplements BlazePose (detector, ROI, landmark model) without depending on
MediaPipe at run time. To know the reimplementation is right, its tests compare
it with what Google's own pipeline reports on the same pixels. This tool runs
MediaPipe's legacy ``mp.solutions.pose.Pose`` on one or more images and writes
those numbers as JSON (by default ``tests/data/astronaut_mediapipe.json``).

It needs ``mediapipe==0.10.14`` (numpy 1.x), which dipd itself must not depend
on, so it runs from its own virtualenv (``make parity``'s ``.venv-parity``); see ``--help``.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import importlib
import json
import platform
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_IMAGE = REPO_ROOT / "tests" / "data" / "astronaut.png"
DEFAULT_OUT = REPO_ROOT / "tests" / "data" / "astronaut_mediapipe.json"
SOLUTION_INTERVAL_US = 33333  # what mp.solutions steps its clock by per frame (30 fps)

# The configuration dipd mirrors: single image, full (complexity 1) model.
STATIC_SETTINGS: dict[str, Any] = {
    "static_image_mode": True,
    "model_complexity": 1,
    "smooth_landmarks": True,
    "enable_segmentation": False,
    "smooth_segmentation": True,
    "min_detection_confidence": 0.5,
    "min_tracking_confidence": 0.5,
}
# Tracking mode: the ROI of frame n comes from the landmarks of frame n-1 and
# the landmarks are smoothed over time, so its numbers differ from STATIC's.
VIDEO_SETTINGS: dict[str, Any] = {**STATIC_SETTINGS, "static_image_mode": False}

# Internal streams of the expanded pose_landmark_cpu graph (subgraph streams
# are prefixed with the lower-cased subgraph name). Only used by --debug-out.
_TTL = "poselandmarkbyroicpu__tensorstoposelandmarksandsegmentation__"
_INV = "poselandmarkbyroicpu__poselandmarksandsegmentationinverseprojection__"
DEBUG_STREAMS: dict[str, str] = {
    "posedetectioncpu__unfiltered_detections": (
        "detector output above min_detection_confidence, before NMS, in "
        "letterboxed 224x224 input coordinates (normalized)"
    ),
    "posedetectioncpu__filtered_detections": (
        "after weighted non-max suppression, still letterboxed coordinates"
    ),
    "pose_detections": "after letterbox removal: normalized image coordinates",
    "pose_detection": "the first (best) detection, used for the ROI",
    "posedetectiontoroi__raw_roi": (
        "rect from detection keypoints 0 (hip centre) and 1 (scale point), "
        "before RectTransformation"
    ),
    "pose_rect_from_detection": "ROI after scaling/squaring (normalized)",
    "pose_rect": "ROI actually fed to the landmark model this frame",
    _TTL + "pose_presence_score": "sigmoid of the landmark model's pose flag",
    _TTL + "raw_landmarks": (
        "39 landmarks in 256x256 landmark-model input space (normalized), before heatmap refinement"
    ),
    _TTL + "all_landmarks": "39 landmarks after heatmap refinement",
    "poselandmarkbyroicpu__roi_landmarks": "all_landmarks[0:33], in ROI space",
    "poselandmarkbyroicpu__roi_auxiliary_landmarks": (
        "all_landmarks[33:35] (hip centre, scale point); 35..38 are unused"
    ),
    _INV + "adjusted_landmarks": "roi_landmarks after letterbox removal",
    _INV + "adjusted_auxiliary_landmarks": "auxiliary after letterbox removal",
    "unfiltered_pose_landmarks": "projected to image (normalized), unsmoothed",
    "unfiltered_auxiliary_landmarks": "auxiliary projected to image",
    "auxiliary_landmarks": "auxiliary after (optional) smoothing",
    "poselandmarkstoroi__raw_roi": "rect from auxiliary landmarks 0 and 1",
    "pose_rect_from_landmarks": "ROI for the next frame in tracking mode",
    "unfiltered_world_landmarks": "world landmarks (metres), unsmoothed",
    "pose_landmarks": "final landmarks (what Pose.process returns)",
    "pose_world_landmarks": "final world landmarks",
}

HELP_EPILOG = f"""\
What it is for:
  Recomputes the reference landmarks in tests/data/ that dipd's tests compare
  its own BlazePose pipeline against. Run it again only when the reference
  image or the MediaPipe version changes; commit the JSON it writes.

Setting up its virtualenv (once, from the repository root; CPython 3.9-3.12,
which mediapipe 0.10.14 has wheels for; .gitignore keeps .venv-*/ out of git):
  python3 -m venv .venv-parity
  .venv-parity/bin/pip install -r tools/requirements-parity.txt

Running it (from the repository root):
  .venv-parity/bin/python tools/parity.py
  .venv-parity/bin/python tools/parity.py --image a.jpg b.jpg --out-dir /tmp/p
  .venv-parity/bin/python tools/parity.py --debug-out /tmp/astronaut_debug.json
  .venv-parity/bin/python tools/parity.py --video ../shared/data/real/dance_pose_1.mp4 \\
      --out tests/data/dance_pose_1_mediapipe_video.json
  .venv-parity/bin/python tools/parity.py --video ../shared/data/real/dance_pose_1.mp4 \\
      --clip portrait --out tests/data/dance_pose_1_portrait_mediapipe_video.json

Defaults: --image {DEFAULT_IMAGE.relative_to(REPO_ROOT)}  \
--out {DEFAULT_OUT.relative_to(REPO_ROOT)}
"""


def sha256_bytes(data: bytes) -> str:
    """Hex sha256, so a test can tell the reference belongs to its image."""
    return hashlib.sha256(data).hexdigest()


def load_rgb(path: Path) -> Any:
    """Decode an image to a contiguous HxWx3 uint8 RGB array (MediaPipe's input)."""
    import cv2
    import numpy as np

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise SystemExit(f"parity: cannot read image {path}")
    return np.ascontiguousarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))


def landmark_rows(
    landmarks: Any, width: int, height: int, with_presence: bool
) -> list[list[float]]:
    """NormalizedLandmarkList -> [x_px, y_px, z, visibility(, presence)] rows.

    x/y are scaled to pixels; z stays in MediaPipe's normalized units (roughly
    the scale of x). Values are the float32s MediaPipe produced, unrounded.
    """
    rows = []
    for lm in landmarks.landmark:
        row = [float(lm.x) * width, float(lm.y) * height, float(lm.z)]
        row.append(float(lm.visibility))
        if with_presence:
            row.append(float(lm.presence))
        rows.append(row)
    return rows


def world_rows(landmarks: Any) -> list[list[float]]:
    """LandmarkList (metres, origin between the hips) -> [x, y, z, visibility]."""
    return [
        [float(lm.x), float(lm.y), float(lm.z), float(lm.visibility)] for lm in landmarks.landmark
    ]


def has_presence(landmarks: Any) -> bool:
    """True if every landmark carries a presence value."""
    return all(lm.HasField("presence") for lm in landmarks.landmark)


def _step_clock(pose: Any, interval_us: int) -> None:
    """Make the next ``process`` call land ``interval_us`` after the last one.

    The solution API stamps frame n at n·33333 µs (it adds 33333 before each packet), a 30 fps
    camera; a clip at another rate moves its private clock on by the difference first.
    """
    if interval_us != SOLUTION_INTERVAL_US:
        pose._simulated_timestamp += interval_us - SOLUTION_INTERVAL_US


def run_pose(
    settings: dict[str, Any], frames: Sequence[Any], interval_us: int = 33333
) -> tuple[list[Any], list[Any]]:
    """Run mp.solutions.pose.Pose over frames; return per-frame results.

    Returns (public, raw): ``public`` is what ``Pose.process`` returns;
    ``raw`` is the same graph's output read through ``SolutionBase.process``,
    because ``Pose.process`` clears the per-landmark ``presence`` the graph
    computes and dipd wants it. Each kind gets its own graph instance so both
    see exactly the same frame sequence (this matters in tracking mode).
    """
    import mediapipe as mp
    from mediapipe.python.solution_base import SolutionBase

    pose_mod = mp.solutions.pose
    public: list[Any] = []
    raw: list[Any] = []
    with pose_mod.Pose(**settings) as pose:
        for rgb in frames:
            _step_clock(pose, interval_us)
            public.append(pose.process(rgb))
    with pose_mod.Pose(**settings) as pose:
        for rgb in frames:
            _step_clock(pose, interval_us)
            raw.append(SolutionBase.process(pose, {"image": rgb}))
    return public, raw


def same_landmarks(a: Any, b: Any) -> bool:
    """Whether two landmark lists agree exactly in x, y, z and visibility."""
    if a is None or b is None:
        return a is b
    return [(p.x, p.y, p.z, p.visibility) for p in a.landmark] == [
        (p.x, p.y, p.z, p.visibility) for p in b.landmark
    ]


def model_files() -> dict[str, str]:
    """sha256 of the .tflite models mediapipe used, to pin them for dipd."""
    import mediapipe as mp

    root = Path(mp.__file__).resolve().parent / "modules"
    files = {
        "pose_detection": root / "pose_detection" / "pose_detection.tflite",
        "pose_landmark_full": root / "pose_landmark" / "pose_landmark_full.tflite",
    }
    return {k: sha256_bytes(p.read_bytes()) for k, p in files.items() if p.exists()}


def reference(image: Path, video_frames: int) -> dict[str, Any]:
    """Build the reference document for one image."""
    import mediapipe as mp

    data = image.read_bytes()
    rgb = load_rgb(image)
    height, width = int(rgb.shape[0]), int(rgb.shape[1])
    names = [lm.name for lm in sorted(mp.solutions.pose.PoseLandmark)]

    public, raw = run_pose(STATIC_SETTINGS, [rgb])
    pub_lms = public[0].pose_landmarks
    raw_lms = raw[0].pose_landmarks
    if not same_landmarks(pub_lms, raw_lms):
        raise SystemExit(f"parity: {image}: Pose.process and SolutionBase.process disagree")
    presence = raw_lms is not None and has_presence(raw_lms)
    fields = ["x_px", "y_px", "z", "visibility"] + (["presence"] if presence else [])

    doc: dict[str, Any] = {
        "generator": "tools/parity.py",
        "mediapipe_version": mp.__version__,
        "solution": "mediapipe.solutions.pose.Pose (legacy graph pose_landmark_cpu)",
        "python": platform.python_version(),
        "machine": f"{platform.system()} {platform.machine()}",
        "models_sha256": model_files(),
        "settings": dict(STATIC_SETTINGS),
        "settings_note": (
            "arguments passed to Pose(); with static_image_mode=True the graph "
            "runs detection on every image and never smooths"
        ),
        "image": image.name,
        "image_sha256": sha256_bytes(data),
        "pixels_sha256": sha256_bytes(rgb.tobytes()),
        "width": width,
        "height": height,
        "detected": pub_lms is not None,
        "landmark_fields": fields,
        "presence_note": (
            "presence is computed by the graph (sigmoid of the model output) "
            "but Pose.process() clears it; it was read from the same graph via "
            "SolutionBase.process(), whose x/y/z/visibility were checked equal"
            if presence
            else "this MediaPipe build does not report per-landmark presence"
        ),
        "names": names,
        "landmarks": (
            landmark_rows(raw_lms if presence else pub_lms, width, height, presence)
            if pub_lms is not None
            else None
        ),
        "world_landmarks_fields": ["x_m", "y_m", "z_m", "visibility"],
        "world_landmarks": (
            world_rows(public[0].pose_world_landmarks)
            if public[0].pose_world_landmarks is not None
            else None
        ),
    }

    if video_frames > 0:
        vpub, vraw = run_pose(VIDEO_SETTINGS, [rgb] * video_frames)
        last_pub = vpub[-1].pose_landmarks
        last_raw = vraw[-1].pose_landmarks
        if not same_landmarks(last_pub, last_raw):
            raise SystemExit(f"parity: {image}: tracking-mode runs disagree")
        doc["video_mode"] = {
            "settings": dict(VIDEO_SETTINGS),
            "frames": video_frames,
            "frame_interval_us": 33333,
            "note": (
                "the same image fed video_frames times at 30 fps timestamps; "
                "landmarks of the last frame (tracked ROI, smoothed)"
            ),
        }
        doc["video_mode_landmarks"] = (
            landmark_rows(last_raw, width, height, presence) if last_raw is not None else None
        )
    return doc


def load_video_rgb(path: Path) -> list[Any]:
    """Every frame of a video as contiguous RGB arrays (MediaPipe's input), in order."""
    import cv2
    import numpy as np

    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise SystemExit(f"parity: cannot open video {path}")
    frames = []
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        frames.append(np.ascontiguousarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)))
    cap.release()
    if not frames:
        raise SystemExit(f"parity: video {path} has no frames")
    return frames


def video_reference(video: Path, clip_name: str | None = None) -> dict[str, Any]:
    """MediaPipe's video-mode (tracking) landmarks on every frame of a real video.

    The frames go in at the 30 fps timestamps the solution API gives them (33333 µs apart,
    from 0), so the One-Euro filters see the same time steps a 30 fps camera would.  With
    ``clip_name`` the frames are first made into that clip of ``tools/clips.py`` (padded,
    mirrored, at another rate, upscaled), at the clip's own frame interval.
    """
    import cv2
    import mediapipe as mp

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from clips import CLIPS, SOURCE_INTERVAL_US

    frames = load_video_rgb(video)
    interval_us = SOURCE_INTERVAL_US
    if clip_name is not None:
        clip = CLIPS[clip_name]
        frames, interval_us = clip.frames(frames), clip.interval_us
    height, width = int(frames[0].shape[0]), int(frames[0].shape[1])
    public, raw = run_pose(VIDEO_SETTINGS, frames, interval_us)
    pixels = hashlib.sha256()
    rows: list[list[list[float]] | None] = []
    presence = False
    for i, (pub, rw, rgb) in enumerate(zip(public, raw, frames, strict=True)):
        pixels.update(rgb.tobytes())
        if not same_landmarks(pub.pose_landmarks, rw.pose_landmarks):
            raise SystemExit(f"parity: {video}: frame {i}: the two tracking-mode runs disagree")
        lms = rw.pose_landmarks
        presence = presence or (lms is not None and has_presence(lms))
        rows.append(landmark_rows(lms, width, height, presence) if lms is not None else None)
    return {
        "generator": "tools/parity.py --video",
        "mediapipe_version": mp.__version__,
        "solution": "mediapipe.solutions.pose.Pose (legacy graph pose_landmark_cpu)",
        "python": platform.python_version(),
        "machine": f"{platform.system()} {platform.machine()}",
        "models_sha256": model_files(),
        "settings": dict(VIDEO_SETTINGS),
        "settings_note": (
            "video mode: the detector runs only to (re)acquire; landmarks, visibilities and "
            "the next frame's ROI are smoothed (pose_landmark_filtering)"
        ),
        "video": video.name,
        "clip": clip_name,
        "video_sha256": sha256_bytes(video.read_bytes()),
        "decoded_pixels_sha256": pixels.hexdigest(),
        "decoder": "OpenCV " + cv2.__version__,
        "width": width,
        "height": height,
        "frame_interval_us": interval_us,
        "names": [lm.name for lm in sorted(mp.solutions.pose.PoseLandmark)],
        "landmark_fields": ["x_px", "y_px", "z", "visibility"] + (["presence"] if presence else []),
        "frames": rows,
    }


def _proto_dict(msg: Any) -> Any:
    """Protobuf message -> JSON-able dict (field names as in the .proto)."""
    from google.protobuf.json_format import MessageToDict

    return MessageToDict(msg, preserving_proto_field_name=True)


def _debug_value(value: Any) -> Any:
    """Convert one observed stream value to JSON."""
    if value is None:
        return None
    if isinstance(value, (bool, int, float)):
        return value
    if isinstance(value, list):
        return [_proto_dict(v) for v in value]
    return _proto_dict(value)


def debug_dump(image: Path, video_frames: int) -> dict[str, Any]:
    """Record intermediate streams of the pose graph for one image.

    Builds the same graph ``Pose`` builds (same side inputs and calculator
    parameters) but observes internal streams too, and dumps every node's
    options, so a reimplementation can be compared stage by stage.
    """
    import mediapipe as mp
    from mediapipe.python.solution_base import SolutionBase

    pose_mod = mp.solutions.pose
    rgb = load_rgb(image)

    def make(settings: dict[str, Any]) -> Any:
        static = settings["static_image_mode"]
        return SolutionBase(
            binary_graph_path=pose_mod._BINARYPB_FILE_PATH,
            side_inputs={
                "model_complexity": settings["model_complexity"],
                "smooth_landmarks": settings["smooth_landmarks"] and not static,
                "enable_segmentation": settings["enable_segmentation"],
                "smooth_segmentation": settings["smooth_segmentation"] and not static,
                "use_prev_landmarks": not static,
            },
            calculator_params={
                "posedetectioncpu__TensorsToDetectionsCalculator.min_score_thresh": (
                    settings["min_detection_confidence"]
                ),
                "poselandmarkbyroicpu__tensorstoposelandmarksandsegmentation__"
                "ThresholdingCalculator.threshold": settings["min_tracking_confidence"],
            },
            outputs=list(DEBUG_STREAMS),
        )

    def frame(result: Any) -> dict[str, Any]:
        return {s: _debug_value(getattr(result, s)) for s in DEBUG_STREAMS}

    with make(STATIC_SETTINGS) as graph:
        static_out = graph.process({"image": rgb})

    _, public_check = run_pose(STATIC_SETTINGS, [rgb])
    matches = same_landmarks(static_out.pose_landmarks, public_check[0].pose_landmarks)

    video: list[dict[str, Any]] = []
    if video_frames > 0:
        with make(VIDEO_SETTINGS) as graph:
            for _ in range(video_frames):
                video.append(frame(graph.process({"image": rgb})))

    return {
        "image": image.name,
        "image_sha256": sha256_bytes(image.read_bytes()),
        "width": int(rgb.shape[1]),
        "height": int(rgb.shape[0]),
        "mediapipe_version": mp.__version__,
        "coordinates": (
            "protobuf fields as MediaPipe emits them: normalized [0,1] x/y "
            "unless a stream description says otherwise"
        ),
        "stream_descriptions": DEBUG_STREAMS,
        "static_matches_pose_solution": matches,
        "static": frame(static_out),
        "video_frames": video,
        "graph_nodes": _graph_nodes(),
    }


def _graph_nodes() -> list[dict[str, Any]]:
    """Every node of the expanded pose_landmark_cpu graph, with its options."""
    import mediapipe as mp
    from google.protobuf import text_format
    from mediapipe.framework import calculator_pb2
    from mediapipe.python._framework_bindings import (
        resource_util,
        validated_graph_config,
    )

    # Options live in proto extensions; text_format only prints those whose
    # *_pb2 module is imported, so register every calculator options proto.
    for pb2 in sorted((Path(mp.__file__).resolve().parent / "calculators").rglob("*_pb2.py")):
        rel = pb2.relative_to(Path(mp.__file__).resolve().parent.parent).with_suffix("")
        with contextlib.suppress(Exception):
            importlib.import_module(".".join(rel.parts))

    root = Path(mp.__file__).resolve().parent.parent
    resource_util.set_resource_dir(str(root))
    validated = validated_graph_config.ValidatedGraphConfig()
    validated.initialize(binary_graph_path=str(root / mp.solutions.pose._BINARYPB_FILE_PATH))
    config = calculator_pb2.CalculatorGraphConfig()
    config.ParseFromString(validated.binary_config)
    nodes = []
    for node in config.node:
        opts = text_format.MessageToString(node.options).strip()
        if not opts and node.options.ByteSize():
            opts = "unparsed: " + node.options.SerializeToString().hex()
        node_opts = [text_format.MessageToString(o).strip() for o in node.node_options]
        nodes.append(
            {
                "name": node.name,
                "calculator": node.calculator,
                "input_stream": list(node.input_stream),
                "output_stream": list(node.output_stream),
                "input_side_packet": list(node.input_side_packet),
                "output_side_packet": list(node.output_side_packet),
                "options": opts or None,
                "node_options": node_opts or None,
            }
        )
    return nodes


def dumps(doc: Any) -> str:
    """JSON with one landmark per line, so diffs of a regenerated file are readable."""
    text = json.dumps(doc, indent=2, allow_nan=False)
    scalar = r"(?:-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?|true|false|null)"
    flat = re.compile(rf"\[\s*({scalar}(?:,\s*{scalar})*)\s*\]")

    def join(m: re.Match[str]) -> str:
        return "[" + ", ".join(p.strip() for p in m.group(1).split(",")) + "]"

    return flat.sub(join, text) + "\n"


def write(path: Path, doc: Any) -> None:
    """Write doc as JSON to path, creating its folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(dumps(doc), encoding="utf-8")
    print(f"parity: wrote {path}", file=sys.stderr)


def _clip_names() -> list[str]:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from clips import CLIPS

    return list(CLIPS)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """Command line; see HELP_EPILOG for the why and the venv setup."""
    parser = argparse.ArgumentParser(
        prog="tools/parity.py",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
        epilog=HELP_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--image",
        type=Path,
        nargs="+",
        action="extend",
        metavar="PATH",
        help="image(s) to process; repeatable, or several after one --image "
        "(default: tests/data/astronaut.png)",
    )
    outs = parser.add_mutually_exclusive_group()
    outs.add_argument(
        "--out",
        type=Path,
        action="append",
        metavar="PATH",
        help="output JSON, one per --image in the same order",
    )
    outs.add_argument(
        "--out-dir",
        type=Path,
        metavar="DIR",
        help="write DIR/<image stem>.json for each image",
    )
    parser.add_argument(
        "--video-frames",
        type=int,
        default=10,
        metavar="N",
        help="also run tracking mode on the image repeated N times and record "
        "the last frame as video_mode_landmarks; 0 skips it (default: 10)",
    )
    parser.add_argument(
        "--video",
        type=Path,
        metavar="PATH",
        help="instead of images: run video (tracking) mode on every frame of this video and "
        "write the per-frame landmarks to --out (one)",
    )
    parser.add_argument(
        "--clip",
        choices=sorted(_clip_names()),
        help="with --video: make the frames into this clip of tools/clips.py first (padded to "
        "portrait or landscape, mirrored, half the frame rate, upscaled 2×)",
    )
    parser.add_argument(
        "--debug-out",
        type=Path,
        metavar="PATH",
        help="also dump intermediate graph streams and node options for the "
        "(single) image to PATH; for debugging only, do not commit",
    )
    args = parser.parse_args(argv)
    if args.clip and not args.video:
        parser.error("--clip needs --video")
    if args.video:
        if args.image or args.out_dir or not args.out or len(args.out) != 1 or args.debug_out:
            parser.error("--video takes exactly one --out (and no --image/--debug-out)")
        return args
    if not args.image:
        args.image = [DEFAULT_IMAGE]
    if args.out:
        if len(args.out) != len(args.image):
            parser.error("give one --out per --image")
    elif args.out_dir:
        args.out = [args.out_dir / f"{p.stem}.json" for p in args.image]
    elif args.image == [DEFAULT_IMAGE]:
        args.out = [DEFAULT_OUT]
    else:
        parser.error("with --image, give --out (one per image) or --out-dir")
    if args.debug_out and len(args.image) != 1:
        parser.error("--debug-out takes exactly one --image")
    if args.video_frames < 0:
        parser.error("--video-frames must be >= 0")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: one reference JSON per image (plus an optional debug dump)."""
    args = parse_args(argv)
    if args.video:
        write(args.out[0], video_reference(args.video, args.clip))
        return 0
    for image, out in zip(args.image, args.out, strict=True):
        write(out, reference(image, args.video_frames))
    if args.debug_out:
        write(args.debug_out, debug_dump(args.image[0], args.video_frames))
    return 0


if __name__ == "__main__":
    sys.exit(main())
