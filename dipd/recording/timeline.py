"""Reading a daemon's telemetry back: the mission timeline and its figures.

``dipd replay telemetry.jsonl`` prints what happened on a run (every transition with its time and
reason, watchdog events, how much thrust was commanded) and writes ``timeline.txt``; the HIL tests
read the same records with :func:`dipd.recording.jsonl.read_telemetry`. dipd writes one file per
run; a file from an older dipd that appended every run is split on its ``start`` records, each run's
times counted from its own start.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from dipd.errors import OutputError
from dipd.recording.jsonl import TelemetryLines, problem


@dataclass
class TelemetrySummary:
    path: Path
    records: int = 0
    timeline: list[str] = field(default_factory=list)
    observations: Counter[str] = field(default_factory=Counter)  # per state
    setpoints: int = 0
    thrusting: int = 0  # setpoints that were not neutral
    watchdog: list[str] = field(default_factory=list)
    link_dropped: int = 0  # bad messages from the board, as last reported
    outcomes: list[str] = field(default_factory=list)
    duration_s: float = 0.0
    runs: int = 0  # ``start`` records: more than one in files appended to by older versions
    cut_line: int | None = None  # a last line cut short (a killed daemon): ignored
    out_dir: Path | None = None

    def lines(self) -> list[str]:
        per_state = ", ".join(f"{k} {v}" for k, v in self.observations.items()) or "none"
        runs = f"{self.runs} runs, " if self.runs > 1 else ""
        return [
            f"telemetry   {self.path} ({runs}{self.records} records, {self.duration_s:.1f} s)",
            *[f"  {line}" for line in self.timeline],
            f"missions    {len(self.outcomes)}: {', '.join(self.outcomes) or 'none ended'}",
            f"frames      {sum(self.observations.values())} observed ({per_state})",
            f"setpoints   {self.setpoints} recorded, {self.thrusting} non-neutral",
            f"watchdogs   {'; '.join(self.watchdog) or 'none'}",
            f"link        {self.link_dropped} bad message(s) from the board dropped",
            *([f"cut short   line {self.cut_line}, the last (the daemon stopped mid-write): "
               "ignored"] if self.cut_line else []),
            f"output      {self.out_dir}",
        ]


def is_telemetry(path: Path) -> bool:
    """A JSONL file whose first record is dipd telemetry, by the test its reader applies to
    every record (:func:`dipd.recording.jsonl.problem`; blank lines skipped as it skips them)."""
    if path.suffix.lower() != ".jsonl" or not path.is_file():
        return False
    try:
        with path.open(encoding="utf-8") as f:
            first = next((line for line in f if line.strip()), "null")
        return problem(json.loads(first)) is None
    except (OSError, UnicodeDecodeError, ValueError):
        return False


def summarise(path: Path, out_dir: Path) -> TelemetrySummary:
    s = TelemetrySummary(path, out_dir=out_dir)
    t0: float | None = None
    t_last = 0.0
    reader = TelemetryLines(path)
    for n, rec in reader:
        t = float(rec["t"])
        kind = rec.get("kind")
        if kind == "start":
            s.runs += 1
            if t0 is not None:  # an appended file: this run's times count from its start
                s.duration_s += t_last - t0
                t0 = None
                s.timeline.append(f"run {s.runs} (from line {n}), times from its start:")
        t0 = t if t0 is None else t0
        t_last = t
        if kind == "transition":
            s.timeline.append(
                f"{t - t0:8.3f} s  {rec.get('src')} → {rec.get('dst')}: {rec.get('reason')}"
            )
            if rec.get("outcome"):
                s.outcomes.append(str(rec["outcome"]))
        elif kind == "observation":
            s.observations[str(rec.get("state"))] += 1
        elif kind == "setpoint":
            s.setpoints += 1
            if any(rec.get(k, 0.0) for k in ("surge", "yaw", "heave")):
                s.thrusting += 1
        elif kind == "watchdog":
            state = "resolved" if rec.get("resolved") else "occurred"
            s.watchdog.append(f"{t - t0:.2f} s {rec.get('event')} {state}")
        elif kind == "link":
            s.link_dropped = int(rec.get("dropped") or 0)
        elif kind == "stop":
            s.timeline.append(f"{t - t0:8.3f} s  stop: {rec.get('reason')} "
                              f"(exit {rec.get('exit_code')})")
    s.duration_s += t_last - (t0 or 0.0)
    s.records, s.cut_line = reader.records, reader.cut_line
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "timeline.txt").write_text("\n".join(s.lines()) + "\n", encoding="utf-8")
    except OSError as exc:
        raise OutputError(f"{out_dir}: cannot write the timeline ({exc.strerror})") from None
    return s
