"""``telemetry`` and ``record``: what a run writes down (logs, JSONL, MCAP).

Two small sections of three and four keys about one concern, so one module.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from dipd.config.base import setting


@dataclass(frozen=True)
class TelemetryConfig:
    """Logs and the JSONL telemetry stream."""

    log_level: Literal["debug", "info", "warning", "error"] = setting(
        "info", "log level"
    )
    path: str = setting(
        "", "JSONL telemetry (state, observations, setpoints, timings): a FILE.jsonl holds this "
        "run (an earlier run in it is renamed FILE-YYYYmmdd-HHMMSS.jsonl by its start time, "
        "never erased); a folder gets one dipd-YYYYmmdd-HHMMSS.jsonl per run; '' = none. "
        "Transitions, watchdog events, start and stop are fsynced as written",
    )
    setpoint_every: int = setting(
        1, "write every n-th streamed setpoint to telemetry (1 = all)", min=1
    )


@dataclass(frozen=True)
class RecordConfig:
    """Mission recordings (MCAP, opens in Foxglove): telemetry plus decimated camera frames."""

    enabled: bool = setting(False, "record every run (dipd run --record DIR also turns it on)")
    dir: str = setting("/var/lib/dipd/recordings", "folder for the .mcap files")
    frame_rate: float = setting(2.0, "camera frames recorded per second (JPEG)", gt=0.0, max=60.0)
    jpeg_quality: int = setting(80, "JPEG quality of recorded frames", min=10, max=100)
