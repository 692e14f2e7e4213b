"""The cancel gesture: both forearms raised above the head.

Chosen because BlazePose sees it well (both arms clear of the body, wrists beyond the head:
no self-occlusion, unlike crossed forearms in front of the chest, where the wrists overlap the
torso) and because no pointing gesture looks like it: a pointing arm is held out from the body,
this one holds both along the body's axis, beyond the head. "Up" is the body's own axis (hips
to shoulders) when the hips are visible, so a diver lying horizontal in the water makes the
same gesture; otherwise the image's up.
"""

from __future__ import annotations

import numpy as np

from dipd.geometry import (
    LEFT_ELBOW,
    LEFT_SHOULDER,
    LEFT_WRIST,
    RIGHT_ELBOW,
    RIGHT_SHOULDER,
    RIGHT_WRIST,
)
from dipd.perception.gate import LEFT_HIP, RIGHT_HIP
from dipd.perception.objects import NOSE
from dipd.perception.pose import Pose

_ARMS = ((LEFT_SHOULDER, LEFT_ELBOW, LEFT_WRIST), (RIGHT_SHOULDER, RIGHT_ELBOW, RIGHT_WRIST))


def body_up(xy: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """Unit vector from the hips to the shoulders (image up when the hips are not visible)."""
    if visible[[LEFT_SHOULDER, RIGHT_SHOULDER, LEFT_HIP, RIGHT_HIP]].all():
        v = (xy[LEFT_SHOULDER] + xy[RIGHT_SHOULDER] - xy[LEFT_HIP] - xy[RIGHT_HIP]) / 2.0
        n = float(np.hypot(*v))
        if n > 1e-6:
            return v / n
    return np.array([0.0, -1.0])


def cancel_gesture(pose: Pose | None, min_visibility: float) -> bool:
    """Whether ``pose`` shows both forearms raised above the head.

    Each arm: shoulder, elbow and wrist visible; the elbow beyond the shoulder and the wrist
    beyond the elbow along the body's up; and the wrist beyond the head (the nose, or the
    shoulders plus one shoulder width when the nose is not visible).
    """
    if pose is None:
        return False
    xy, vis = pose.xy, pose.visibility >= min_visibility
    up = body_up(xy, vis)
    shoulders = (xy[LEFT_SHOULDER] + xy[RIGHT_SHOULDER]) / 2.0
    width = float(np.hypot(*(xy[LEFT_SHOULDER] - xy[RIGHT_SHOULDER])))
    head = float(xy[NOSE] @ up) if vis[NOSE] else float(shoulders @ up) + width
    for s, e, w in _ARMS:
        if not vis[[s, e, w]].all():
            return False
        hs, he, hw = (float(xy[i] @ up) for i in (s, e, w))
        if not (he > hs and hw > he and hw > head):
            return False
    return True
