"""``camera``: where frames come from, and which sources are not the water ahead."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from dipd.config.base import setting

# Camera sources that are not the water in front of the vehicle, and what the thrusters would
# follow instead: beside a real link only with camera.allow_simulated_with_real_link.
NOT_LIVE_SOURCES = {"sim": "a drawn scene", "script": "a drawn scene",
                    "file": "a recorded video"}


@dataclass(frozen=True)
class CameraConfig:
    """Where frames come from."""

    source: Literal["v4l2", "file", "sim", "script"] = setting(
        "v4l2", "v4l2: a camera device; file: a video or image folder; sim: the simulated scene; "
        "script: frames rendered from a JSONL observation script (tests, docs/hil.md)",
    )
    device: str = setting("/dev/video0", "V4L2 device (source v4l2)")
    width: int = setting(640, "frame width requested from the device / rendered by sim", min=16)
    height: int = setting(480, "frame height", min=16)
    fps: float = setting(30.0, "frame rate requested (v4l2), replayed (file) or rendered (sim)",
                         gt=0.0, max=240.0)
    fourcc: str = setting(
        "MJPG", "V4L2 pixel format (four characters, e.g. MJPG, YUYV)"
    )
    path: str = setting(
        "", "video file or image folder (source file); JSONL script (source script)"
    )
    realtime: bool = setting(
        True, "file/script source: pace frames at fps (false: as fast as possible)"
    )
    loop: bool = setting(False, "file/script source: start again at the end")
    reopen_backoff_s: float = setting(0.5, "first wait before reopening a lost camera", gt=0.0)
    reopen_backoff_max_s: float = setting(5.0, "longest wait between reopen attempts", gt=0.0,
                                          max=60.0)
    sim_scene: Literal["buoy", "intruder"] = setting(
        "buoy", "sim: buoy (a diver points at a buoy); intruder: the same, and a second diver "
        "swims into the path during the approach (it must end: outcome person)",
    )
    allow_simulated_with_real_link: bool = setting(
        False,
        "let a sim, script or file camera drive a real link (serial, mavlink, can): bench and "
        "SITL tests only; the thrusters then follow a drawn scene or a recorded video, not "
        "what is in front of the vehicle",
    )
