"""The cancel gesture (both forearms raised above the head), on drawn poses and a real video."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from dipd.config import Config
from dipd.perception.gestures import cancel_gesture
from dipd.perception.pose import BlazePose
from dipd.runtime.perception import scripted_pose
from dipd.sources.scripted import cancel_pose, pointing_pose

VIDEO = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real" / \
    "dance_pose_1.mp4"


def test_lying_in_the_water_is_the_same_gesture() -> None:
    """A diver horizontal in the frame (the body turned 90°) raises the arms along the body."""
    up = np.array(cancel_pose(pointing_pose((437.0, 240.0))))
    c = up[:, :2].mean(axis=0)
    turned = up.copy()
    turned[:, 0] = c[0] + (up[:, 1] - c[1])  # rotate the whole body by 90°
    turned[:, 1] = c[1] - (up[:, 0] - c[0])
    assert cancel_gesture(scripted_pose(turned, 640, 480), 0.5)
    one_arm = up.copy()
    one_arm[15, :2] = up[11, :2] + (0.0, 80.0)  # the left wrist hangs: not the gesture
    assert not cancel_gesture(scripted_pose(one_arm, 640, 480), 0.5)
    hidden = up.copy()
    hidden[16, 2] = 0.1  # a wrist BlazePose cannot see: never guessed
    assert not cancel_gesture(scripted_pose(hidden, 640, 480), 0.5)
    assert not cancel_gesture(None, 0.5)


@pytest.mark.skipif(not VIDEO.is_file(), reason=f"{VIDEO} is not beside the repository")
def test_blazepose_sees_it_on_a_real_video_and_nothing_else(blazepose: BlazePose) -> None:
    """The dancer raises both arms straight overhead (frames 36–79) and otherwise holds them at
    the hips or out to the sides: dipd's own pose gives the gesture on the raised frames only."""
    cfg = Config()
    blazepose.reset()
    cap = cv2.VideoCapture(str(VIDEO))
    raised, seen = [], []
    i = 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        pose = blazepose.process(frame, i / 30.0)
        if pose is not None and (pose.xy[[15, 16], 1] < pose.xy[0, 1]).all():
            raised.append(i)  # both wrists above the nose
        if cancel_gesture(pose, cfg.pose.min_arm_visibility):
            seen.append(i)
        i += 1
    blazepose.reset()
    assert i == 120 and len(raised) >= 30
    assert set(seen) <= set(raised)  # never with an arm down or out to the side
    assert len(seen) >= 0.9 * len(raised)
