"""`dipd bench` reports every figure the README quotes (values are machine-dependent)."""

from __future__ import annotations

import json
from pathlib import Path

from dipd.cli import main

SAMPLE = Path(__file__).resolve().parent / "data" / "astronaut.png"
KEYS = {"landmark_only_fps", "pose_video_fps", "pose_detect_every_frame_fps", "dip_step_fps",
        "dip_step_full_aoi_fps", "pose_video_over_landmark_only", "targets_met", "stages",
        "dip_step_sift_fps", "dip_step_over_sift", "dip_step_over_landmark_only"}
STAGES = {"landmark_only", "landmark_preprocess", "landmark_decode", "detector_only",
          "detector_preprocess", "detector_decode", "pose_video", "pose_detect_every_frame",
          "dip_step", "dip_step_sift", "dip_step_full_aoi", "dip_pose", "dip_aoi", "dip_object"}


def test_bench_json_has_every_figure(capsys) -> None:
    assert main(["bench", str(SAMPLE), "--json", "--iterations", "3"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report) >= KEYS
    assert set(report["stages"]) == STAGES
    for s in report["stages"].values():
        assert s["samples"] > 0 and 0 < s["median_ms"] <= s["p99_ms"]
    assert report["size"] == [640, 480]


def test_bench_table(capsys) -> None:
    assert main(["bench", str(SAMPLE), "--iterations", "3", "--method", "canny"]) == 0
    out = capsys.readouterr().out
    assert "pose video / landmark-only ceiling" in out and "canny" in out


def test_bench_needs_a_person(tmp_path, capsys) -> None:
    import cv2
    import numpy as np

    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.zeros((48, 64, 3), np.uint8))
    assert main(["bench", str(blank), "--iterations", "10"]) == 1
    assert "no person detected" in capsys.readouterr().err
