#!/usr/bin/env python3
"""Where pose video's time goes beyond the landmark network, step by step, call by call.

``dipd bench`` times each variant in blocks; this tool alternates, frame by frame, in one
process: the network on one tensor again and again, the network on an input just written by
the ROI warp (the bench's ceiling), and pose video's own steps (input warp, network, decoding
with heatmap refinement, the filters, the next ROI), each timed with ``perf_counter_ns``. So on
a loaded machine the load weighs on every row alike, and the ratio of the last row to the
second is pose video against its ceiling::

    .venv/bin/python tools/profile_pose.py                 # the bundled sample, 300 frames
    .venv/bin/python tools/profile_pose.py --input ../shared/data/real/dance_pose_1.mp4
    .venv/bin/python tools/profile_pose.py --cold          # what makes the steps cold

``--cold`` times the ROI warp and the decoding right after each of: the network, an 11 ms
sleep, 11 ms of a pure-Python loop, and nothing (the other step just ran), interleaved.  Where
the three 11 ms rows agree, it is the time since the step last ran that makes it cold (a host
whose caches other tenants share), not what the network evicts.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO_ROOT))

from dipd.analysis.bench import load_frames  # noqa: E402
from dipd.config import Config  # noqa: E402
from dipd.perception.blazepose import roi_from_keypoints  # noqa: E402
from dipd.perception.pose import NUM_BODY_LANDMARKS, BlazePose  # noqa: E402

ROWS = ("network, the same tensor again", "network, on a freshly warped input (the ceiling)",
        "input: ROI warp into the tensor", "network", "decoding + heatmap refinement",
        "filters", "next ROI", "pose video, all of it")


def tracking_pose(frames: list[np.ndarray]) -> BlazePose:
    """dipd's pose in video mode, tracking the person of the first frame."""
    pose = BlazePose(Config().pose)
    if pose.process(frames[0], 0.0) is None or pose._roi is None:
        raise SystemExit("profile_pose: no person in the first frame")
    return pose


def profile(frames: list[np.ndarray], n: int) -> dict[str, list[float]]:
    """Per-call milliseconds of each row, ``n`` frames, alternating call by call."""
    pose = tracking_pose(frames)
    lm = pose.landmarker
    start_roi = pose._roi
    same = lm.preprocess(frames[0], start_roi).copy()
    clock = time.perf_counter_ns
    ms: dict[str, list[float]] = {r: [] for r in ROWS}
    for i in range(n):
        frame = frames[i % len(frames)]
        t0 = clock()
        lm.model.run(same)
        ms[ROWS[0]].append((clock() - t0) / 1e6)
        fresh = lm.preprocess(frame, start_roi)  # untimed, as in dipd bench's ceiling
        t0 = clock()
        lm.model.run(fresh)
        ms[ROWS[1]].append((clock() - t0) / 1e6)
        roi = pose._roi  # pose video's own steps (BlazePose._landmarks), each timed
        t = [clock()]
        tensor = lm.preprocess(frame, roi)
        t.append(clock())
        outputs = lm.model.run(tensor)
        t.append(clock())
        out = lm.decode(outputs, roi)
        t.append(clock())
        body = out.landmarks[:NUM_BODY_LANDMARKS].copy()
        aux = out.landmarks[NUM_BODY_LANDMARKS : NUM_BODY_LANDMARKS + 2, :2]
        body, aux = pose._smooth(body, aux, (i + 1) / 30.0)
        t.append(clock())
        pose._roi = roi_from_keypoints(aux[0], aux[1])
        t.append(clock())
        for row, a, b in zip(ROWS[2:7], t[:-1], t[1:], strict=True):
            ms[row].append((b - a) / 1e6)
        ms[ROWS[7]].append((t[-1] - t[0]) / 1e6)
    return ms


COLD_GAP_S = 0.011  # about one landmark inference


def cold_steps(frames: list[np.ndarray], n: int) -> dict[tuple[str, str], list[float]]:
    """Per-call milliseconds of the warp and the decoding after each kind of gap."""
    pose = tracking_pose(frames)
    lm, roi = pose.landmarker, pose._roi
    tensor = lm.preprocess(frames[0], roi).copy()
    outputs = lm.model.run(tensor)

    def spin() -> None:
        end = time.perf_counter() + COLD_GAP_S
        while time.perf_counter() < end:
            pass

    gaps = {"the network": lambda: lm.model.run(tensor),
            f"a {COLD_GAP_S * 1e3:.0f} ms sleep": lambda: time.sleep(COLD_GAP_S),
            f"{COLD_GAP_S * 1e3:.0f} ms of Python": spin, "nothing": lambda: None}
    steps = {"ROI warp into the tensor": lambda i: lm.preprocess(frames[i % len(frames)], roi),
             "decoding + heatmap refinement": lambda i: lm.decode(outputs, roi)}
    ms: dict[tuple[str, str], list[float]] = {}
    clock = time.perf_counter_ns
    for i in range(n):
        for gap, before in gaps.items():
            for step, run in steps.items():
                before()
                t0 = clock()
                run(i)
                ms.setdefault((step, gap), []).append((clock() - t0) / 1e6)
    return ms


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=__doc__.split("\n\n", 1)[1])
    p.add_argument("--input", type=Path, default=REPO_ROOT / "tests" / "data" / "astronaut.png")
    p.add_argument("--frames", type=int, default=300, help="calls of each row (default 300)")
    p.add_argument("--cold", action="store_true",
                   help="time the warp and the decoding after the network, a sleep, a loop")
    args = p.parse_args(argv)
    frames = load_frames(args.input, (640, 480))
    if args.cold:
        for (step, gap), v in cold_steps(frames, max(1, args.frames // 2)).items():
            print(f"{step:<32} after {gap:<16}{np.median(v):>8.3f} ms (median)")
        return 0
    ms = profile(frames, args.frames)
    print(f"{'':<52}{'median ms':>10}{'mean ms':>9}")
    for row, v in ms.items():
        print(f"{row:<52}{np.median(v):>10.3f}{np.mean(v):>9.3f}")
    ceiling, video = ms[ROWS[1]], ms[ROWS[7]]
    print(f"pose video / ceiling: {np.mean(ceiling) / np.mean(video):.3f} (means), "
          f"{np.median(ceiling) / np.median(video):.3f} (medians); against the same tensor "
          f"again {np.mean(ms[ROWS[0]]) / np.mean(video):.3f} (means)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
