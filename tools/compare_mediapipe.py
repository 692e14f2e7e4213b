#!/usr/bin/env python3
"""dipd's pose against MediaPipe's own, on the same frames, in one process: speed and agreement.

The paper ran MediaPipe Pose and reports 4.714 fps for pose + AOI on an i7-6700. dipd runs the
same BlazePose networks (converted to ONNX) with its own pipeline. This tool feeds the same
frames, alternately, to

* MediaPipe 0.10.14's ``mp.solutions.pose.Pose`` in video mode (tracking, model complexity 1),
* dipd's :class:`~dipd.perception.pose.BlazePose` in video mode,
* dipd's whole DIP step (pose + area of interest + the configured object selection), with its
  own pose instance, timed as ``dipd bench`` times it: the person search that runs beside it
  while selecting (the whole frame and tiles of the triangle) in its own row,

so a noisy machine slows all three alike, and reports fps for each, dipd/MediaPipe (target
≥ 2×), the DIP step (target ≥ 50 fps; the paper's 4.714 fps beside it), the CPU and its vector
extensions (the ratio depends on them: MediaPipe's XNNPACK gains more from AVX-512 and VNNI
than onnxruntime does), and how far dipd's landmarks are from MediaPipe's: over all 33, over
those both call visible inside the frame, and, in an untimed pass, each of dipd's video-mode
steps fed MediaPipe's own streams (landmark model on its ROI, next ROI from its landmarks, the
filters), so that a drift of the two tracking loops is told apart from a step that differs.
``--precision int8`` runs dipd's int8 landmark model (``pose.runtime.precision``).

mediapipe needs numpy < 2, so this runs in its own virtualenv, never dipd's
(tools/requirements-compare.txt: mediapipe's pinned set plus the part of dipd's own
dependencies this tool imports: onnxruntime, pyyaml, tqdm, mcap)::

    python3 -m venv .venv-parity
    .venv-parity/bin/pip install -r tools/requirements-compare.txt
    .venv-parity/bin/python tools/compare_mediapipe.py
    .venv-parity/bin/python tools/compare_mediapipe.py \\
        --input ../shared/data/real/dance_pose_1.mp4 --rounds 1

dipd is imported from this repository (no install needed). The default frames are
``tests/data/astronaut.png`` fitted to 640×480 and moved a few pixels from frame to frame (a
hovering camera), so both trackers really track; ``--input`` takes images (each becomes such a
clip), folders or videos.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

REPO_ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO_ROOT))
os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
os.environ.setdefault("GLOG_minloglevel", "2")  # MediaPipe's C++ start-up chatter

import cv2  # noqa: E402
import numpy as np  # noqa: E402

PAPER_FPS = 4.714
TARGET_POSE_RATIO = 2.0
SIZE = (640, 480)


def jittered_frames(image: np.ndarray, n: int) -> list[np.ndarray]:
    """``n`` frames of one image, drifting by up to ±8 px and ±3 % scale, smoothly."""
    from dipd.analysis.bench import fit_to_size

    base = fit_to_size(image, *SIZE)
    out = []
    for i in range(n):
        t = 2 * math.pi * i / max(n, 1)
        s = 1.0 + 0.03 * math.sin(t)
        m = cv2.getRotationMatrix2D((SIZE[0] / 2, SIZE[1] / 2), 0.0, s)
        m[:, 2] += (8 * math.sin(2 * t), 6 * math.cos(t))
        out.append(cv2.warpAffine(base, m, SIZE, borderMode=cv2.BORDER_REPLICATE))
    return out


def load_frames(inputs: list[Path], n: int) -> list[np.ndarray]:
    from dipd.analysis.bench import load_frames as bench_frames

    if not inputs:
        return jittered_frames(cv2.imread(str(REPO_ROOT / "tests/data/astronaut.png")), n)
    from dipd.sources.files import input_kind, read_image

    frames: list[np.ndarray] = []
    for p in inputs:  # a still image becomes its own hovering-camera clip of n frames
        frames += jittered_frames(read_image(p), n) if input_kind(p) == "image" \
            else bench_frames(p, SIZE)
    return frames


def mp_landmarks(result: Any, width: int, height: int) -> np.ndarray | None:
    """MediaPipe's 33 landmarks as (33, 3): x px, y px, visibility; None without a pose."""
    if result.pose_landmarks is None:
        return None
    return np.array([[p.x * width, p.y * height, p.visibility]
                     for p in result.pose_landmarks.landmark], dtype=np.float64)


def _mp_graph_with_rois() -> Any:
    """MediaPipe's pose graph as ``Pose(static_image_mode=False, model_complexity=1)`` builds
    it, also giving the ROI it fed its landmark model (``pose_rect``) and the landmarks before
    its filters (``unfiltered_pose_landmarks``)."""
    import mediapipe as mp
    from mediapipe.python.solution_base import SolutionBase

    return SolutionBase(
        binary_graph_path=mp.solutions.pose._BINARYPB_FILE_PATH,
        side_inputs={"model_complexity": 1, "smooth_landmarks": True,
                     "enable_segmentation": False, "smooth_segmentation": False,
                     "use_prev_landmarks": True},
        calculator_params={
            "posedetectioncpu__TensorsToDetectionsCalculator.min_score_thresh": 0.5,
            "poselandmarkbyroicpu__tensorstoposelandmarksandsegmentation__"
            "ThresholdingCalculator.threshold": 0.5},
        outputs=["pose_rect", "pose_detection", "unfiltered_pose_landmarks", "pose_landmarks",
                 "unfiltered_auxiliary_landmarks", "auxiliary_landmarks"])


def same_roi_agreement(frames: list[np.ndarray], ours: Any) -> dict[str, list[float]]:
    """dipd's steps of video mode, each fed MediaPipe's own streams (one untimed pass).

    Per frame: ``model``, the worst of 33 landmarks between dipd's landmark model and decoding
    on MediaPipe's ROI and MediaPipe's unfiltered landmarks; ``roi``, how far dipd's ROI from
    MediaPipe's filtered auxiliary landmarks is from the ROI MediaPipe then uses (px: centre
    and side); ``filters``, dipd's One-Euro filters on MediaPipe's unfiltered landmarks
    against its filtered ones (px).  This separates what the tracked comparison mixes: whether
    each step reproduces MediaPipe's, and how far the two loops drift apart once their ROIs
    differ (a sub-pixel difference at the first frame moves the next ROI, and where most of
    the body is out of the frame the model's guess for the hidden limbs moves by pixels per
    tenth of a pixel of ROI).
    """
    from dipd.perception.blazepose import Roi, roi_from_keypoints

    ours.reset()  # its filters, run below as its video mode runs them (BlazePose._smooth)
    out: dict[str, list[float]] = {"model": [], "roi": [], "filters": []}
    h, w = frames[0].shape[:2]

    def px(landmarks: Any, z: bool = False) -> np.ndarray:
        return np.array([[p.x * w, p.y * h] + ([p.z * w] if z else [])
                         for p in landmarks.landmark])

    prev_aux = None
    with _mp_graph_with_rois() as graph:
        for k, f in enumerate(frames):
            res = graph.process({"image": cv2.cvtColor(f, cv2.COLOR_BGR2RGB)})
            if res.pose_rect is None or res.unfiltered_pose_landmarks is None:
                prev_aux = None
                ours.reset()
                continue
            r = res.pose_rect
            roi = Roi(r.x_center * w, r.y_center * h, r.width * w, r.rotation)
            mine = ours.landmarker(f, roi).landmarks[:33, :2]
            out["model"].append(float(np.hypot(*(mine - px(res.unfiltered_pose_landmarks)).T)
                                      .max()))
            if prev_aux is not None and res.pose_detection is None:
                from_aux = roi_from_keypoints(prev_aux[0], prev_aux[1])
                out["roi"].append(max(abs(from_aux.cx - roi.cx), abs(from_aux.cy - roi.cy),
                                      abs(from_aux.size - roi.size)))
            if res.pose_detection is not None:
                ours.reset()
            body = np.zeros((33, 5))
            body[:, :3] = px(res.unfiltered_pose_landmarks, z=True)
            body[:, 3] = [p.visibility for p in res.unfiltered_pose_landmarks.landmark]
            smoothed, _aux = ours._smooth(body, px(res.unfiltered_auxiliary_landmarks), k / 30.0)
            out["filters"].append(float(np.abs(smoothed[:, :2] - px(res.pose_landmarks)).max()))
            prev_aux = px(res.auxiliary_landmarks)
    return out


def run(frames: list[np.ndarray], rounds: int, warmup: int, precision: str = "fp32"
        ) -> dict[str, Any]:
    import warnings

    warnings.filterwarnings("ignore", message="SymbolDatabase.GetPrototype")
    from dataclasses import replace

    import mediapipe as mp

    from dipd.analysis.bench import TARGET_DIP_FPS, cpu_description
    from dipd.config import Config
    from dipd.perception.dip import DipPipeline
    from dipd.perception.persons import NoPersons
    from dipd.perception.pose import BlazePose

    cfg = Config()
    cfg = replace(cfg, pose=replace(cfg.pose, runtime=replace(cfg.pose.runtime,
                                                              precision=precision)))
    mp_pose = mp.solutions.pose.Pose(static_image_mode=False, model_complexity=1,
                                     smooth_landmarks=True, enable_segmentation=False,
                                     min_detection_confidence=0.5, min_tracking_confidence=0.5)
    ours = BlazePose(cfg.pose)
    pipe = DipPipeline(cfg, pose=BlazePose(cfg.pose))
    search, pipe.persons = pipe.persons, NoPersons()  # the daemon's search, timed apart
    assert search is not None
    rgb = [cv2.cvtColor(f, cv2.COLOR_BGR2RGB) for f in frames]
    times: dict[str, list[float]] = {"mediapipe": [], "dipd_pose": [], "dipd_dip_step": [],
                                     "dipd_person_search": []}
    dist_all: list[float] = []
    dist_arm: list[float] = []
    dist_vis: list[float] = []
    dist_seen: list[float] = []  # visible to both and inside the frame
    frames_both = frames_mp = frames_ours = 0
    clock = time.perf_counter
    k = 0
    total = warmup + rounds * len(frames)
    for step in range(total):
        i = step % len(frames)
        t = k / 30.0
        k += 1
        order = ("mp", "ours", "dip") if step % 2 == 0 else ("dip", "ours", "mp")
        res_mp = pose = aoi = None
        spent: dict[str, float] = {}
        for who in order:
            t0 = clock()
            if who == "mp":
                res_mp = mp_pose.process(rgb[i])
            elif who == "ours":
                pose = ours.process(frames[i], t)
            else:
                aoi = pipe.step(frames[i], t).aoi
            spent[who] = (clock() - t0) * 1e3
        if aoi is not None and cfg.objects.exclude_persons:  # where the daemon searches
            t0 = clock()
            search.find(frames[i], aoi)
            spent["search"] = (clock() - t0) * 1e3
        if step < warmup:
            continue
        times["mediapipe"].append(spent["mp"])
        times["dipd_pose"].append(spent["ours"])
        times["dipd_dip_step"].append(spent["dip"])
        if "search" in spent:
            times["dipd_person_search"].append(spent["search"])
        lm_mp = mp_landmarks(res_mp, SIZE[0], SIZE[1])
        frames_mp += lm_mp is not None
        frames_ours += pose is not None
        if lm_mp is not None and pose is not None:
            frames_both += 1
            d = np.hypot(*(pose.xy - lm_mp[:, :2]).T)
            dist_all.extend(d.tolist())
            dist_arm.extend(d[13:17].tolist())
            both = (lm_mp[:, 2] >= 0.5) & (pose.visibility >= 0.5)
            dist_vis.extend(d[both].tolist())
            inside = ((lm_mp[:, 0] >= 0) & (lm_mp[:, 0] < SIZE[0]) & (lm_mp[:, 1] >= 0)
                      & (lm_mp[:, 1] < SIZE[1]))
            dist_seen.extend(d[both & inside].tolist())
    mp_pose.close()
    same_roi = same_roi_agreement(frames, ours)

    def stats(ms: list[float]) -> dict[str, float]:
        a = np.asarray(ms)
        return {"median_ms": round(float(np.median(a)), 2),
                "p90_ms": round(float(np.percentile(a, 90)), 2),
                "fps": round(1000.0 / float(a.mean()), 1), "calls": len(ms)}

    s = {k: stats(v) for k, v in times.items() if v}  # no search row without a triangle
    ratio = s["dipd_pose"]["fps"] / s["mediapipe"]["fps"]
    dip_factor = s["dipd_dip_step"]["fps"] / PAPER_FPS

    def dist(d: list[float]) -> dict[str, float | None]:
        if not d:
            return {"median_px": None, "p95_px": None, "max_px": None}
        a = np.asarray(d)
        return {"median_px": round(float(np.median(a)), 2),
                "p95_px": round(float(np.percentile(a, 95)), 2),
                "max_px": round(float(a.max()), 2)}

    return {
        "frames": len(frames), "rounds": rounds, "size": list(SIZE),
        "machine": {"cpus": os.cpu_count(), "processor": platform.processor()
                    or platform.machine(), "python": platform.python_version(),
                    "cpu": cpu_description(),
                    "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None},
        "precision": precision,
        "method": cfg.objects.method,
        "versions": {"mediapipe": mp.__version__, "numpy": np.__version__,
                     "opencv": cv2.__version__},
        "dipd_threads": cfg.pose.runtime.intra_op_threads,
        "stages": s,
        "dipd_pose_over_mediapipe": round(ratio, 3),
        "dip_step_over_paper": round(dip_factor, 2),
        "pose_found": {"mediapipe": frames_mp, "dipd": frames_ours, "both": frames_both},
        "agreement_all_33": dist(dist_all),
        "agreement_elbows_wrists": dist(dist_arm),
        "agreement_visible": dist(dist_vis),
        "agreement_visible_in_frame": dist(dist_seen),
        "steps_on_mediapipes_streams": {k: dist(v) for k, v in same_roi.items()},
        "targets_met": {"dipd_pose_at_least_2x_mediapipe": ratio >= TARGET_POSE_RATIO,
                        "dip_step_at_least_50_fps": s["dipd_dip_step"]["fps"] >= TARGET_DIP_FPS},
    }


def format_report(r: dict[str, Any]) -> str:
    s = r["stages"]
    cpu = r["machine"]["cpu"]
    load = ", ".join(f"{x:.1f}" for x in r["machine"]["load_average"] or []) or "unknown"
    lines = [
        f"compare_mediapipe: {r['frames']} frames × {r['rounds']} rounds at "
        f"{r['size'][0]}×{r['size'][1]}, {r['machine']['cpus']} CPUs, mediapipe "
        f"{r['versions']['mediapipe']}, dipd {r['dipd_threads']} intra-op threads, "
        f"{r['precision']} landmark model",
        f"CPU: {cpu['model']} ({', '.join(cpu['vector']) or 'no vector extensions listed'}); "
        f"load average at the end {load}",
        "",
        f"{'':<40}{'median ms':>10}{'p90 ms':>9}{'fps':>8}",
    ]
    names = {"mediapipe": "MediaPipe Pose (video mode)", "dipd_pose": "dipd pose (video mode)",
             "dipd_dip_step": f"dipd DIP step (pose + AOI + {r['method']})",
             "dipd_person_search": "  beside it while selecting: persons"}
    for key, title in names.items():
        if key not in s:
            continue
        v = s[key]
        lines.append(f"{title:<40}{v['median_ms']:>10.2f}{v['p90_ms']:>9.2f}{v['fps']:>8.1f}")
    a, b, c = r["agreement_all_33"], r["agreement_elbows_wrists"], r["agreement_visible"]
    t = r["targets_met"]
    lines += [
        "",
        f"dipd pose / MediaPipe: {r['dipd_pose_over_mediapipe']:.2f}× (target ≥ "
        f"{TARGET_POSE_RATIO:g}: {'met' if t['dipd_pose_at_least_2x_mediapipe'] else 'NOT met'})",
        f"DIP step: {s['dipd_dip_step']['fps']:.1f} fps (target ≥ 50: "
        f"{'met' if t['dip_step_at_least_50_fps'] else 'NOT met'}), "
        f"{r['dip_step_over_paper']:.1f}× the paper's {PAPER_FPS} fps",
        f"pose found: MediaPipe {r['pose_found']['mediapipe']}, dipd {r['pose_found']['dipd']}, "
        f"both {r['pose_found']['both']}",
    ]
    if a["median_px"] is not None:
        lines += [
            f"landmark distance dipd ↔ MediaPipe, all 33: median {a['median_px']:.1f} px, "
            f"p95 {a['p95_px']:.1f}, max {a['max_px']:.1f}",
            f"  elbows and wrists: median {b['median_px']:.1f} px, p95 {b['p95_px']:.1f}, "
            f"max {b['max_px']:.1f}",
        ]
    if c["median_px"] is not None:
        lines.append(f"  visible to both (≥ 0.5): median {c['median_px']:.1f} px, p95 "
                     f"{c['p95_px']:.1f}, max {c['max_px']:.1f}")
    e = r["agreement_visible_in_frame"]
    if e["median_px"] is not None:
        lines.append(f"  visible to both and inside the frame: median {e['median_px']:.1f} px, "
                     f"p95 {e['p95_px']:.1f}, max {e['max_px']:.1f}")
    steps = r["steps_on_mediapipes_streams"]
    names = {"model": "landmark model + decoding on MediaPipe's ROI (worst of 33)",
             "roi": "next ROI from MediaPipe's filtered auxiliary landmarks",
             "filters": "One-Euro filters on MediaPipe's unfiltered landmarks"}
    if steps["model"]["median_px"] is not None:
        lines.append("dipd's steps fed MediaPipe's own streams, per frame, against its output:")
        for key, title in names.items():
            v = steps[key]
            if v["median_px"] is not None:
                lines.append(f"  {title}: median {v['median_px']:.2f} px, p95 {v['p95_px']:.2f},"
                             f" max {v['max_px']:.2f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=__doc__.split("\n\n", 1)[1])
    p.add_argument("--input", type=Path, action="append", default=[],
                   help="image (made into a jittered clip), folder or video (repeatable; "
                   "default: the astronaut)")
    p.add_argument("--frames", type=int, default=60,
                   help="jittered frames per image (default 60)")
    p.add_argument("--rounds", type=int, default=5, help="passes over the frames (default 5)")
    p.add_argument("--warmup", type=int, default=10, help="untimed calls first (default 10)")
    p.add_argument("--precision", choices=("fp32", "int8"), default="fp32",
                   help="dipd's landmark model (pose.runtime.precision; default fp32)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    try:
        import mediapipe  # noqa: F401
    except ImportError:
        print("compare_mediapipe: mediapipe is not installed in this Python; run it from the "
              "parity virtualenv (see --help)", file=sys.stderr)
        return 1
    try:
        frames = load_frames(args.input, args.frames)
    except ModuleNotFoundError as e:
        print(f"compare_mediapipe: dipd needs the module {e.name!r}, missing here: "
              "pip install -r tools/requirements-compare.txt (see --help)", file=sys.stderr)
        return 1
    report = run(frames, args.rounds, args.warmup, args.precision)
    print(json.dumps(report, indent=2) if args.json else format_report(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
