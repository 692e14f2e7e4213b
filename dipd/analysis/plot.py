"""``dipd plot``: charts of one mission from its recording, for tuning at the pool side.

Four charts, all against mission time (s since the first record), so a moment in one can be
found in the others: the state timeline with its transitions, the PID per axis (error,
command, P, I and D terms, with the gains, output limit and deadband the daemon ran with, and
where the command sat at its limit), what perception found per frame, and the loop timing by
stage.  matplotlib draws them (the ``dipd[tools]`` extra, through :mod:`dipd.eval.plot`), PNG
by default, SVG or PDF on request; the vehicle's install needs none of it.

Recordings are read by :func:`read_recording`, which picks a reader by the file's first bytes:
JSONL telemetry or an MCAP recording (``dipd run --record``); each reader returns the same
telemetry-shaped records (``{"t", "kind", …}``), so the plots do not know the format.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

from dipd.errors import DipdError, InputError, OutputError
from dipd.eval.plot import GREY, PALETTE, check_format, figure, save
from dipd.recording.jsonl import TelemetryLines, read_errors

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from matplotlib.text import Text

HELP = "plot one mission (recording or telemetry): states, PID, perception, timing"
DESCRIPTION = (
    "Read a dipd recording (MCAP, from `dipd run --record DIR`) or telemetry file (JSONL, from "
    "`dipd run --telemetry FILE` or telemetry.path) and write four charts to --out (default: "
    "out/plot/<recording name>), PNG unless --format svg or pdf: state_timeline (states as "
    "coloured bars against time, transitions numbered and listed with their reasons), pid "
    "(yaw, heave and surge: normalised error, PID command with its P, I and D terms, streamed "
    "setpoint; the gains, output limit and deadband of each axis, and where the command sat "
    "at its limit), perception (per frame: state, gate open, arm visible, target found, track "
    "ok) and loop_timing (perception time per frame by stage; frame and setpoint intervals). "
    "Needs matplotlib: pip install 'dipd[tools]'. Prints the paths written; a chart without "
    "data (e.g. no control records: the vehicle never approached) is skipped with the reason."
)

STATES = ("IDLE", "POINTING", "POSE", "TARGET", "APPROACH")
STATE_COLOURS = {"IDLE": "#AFAFAF", "POINTING": PALETTE[5], "POSE": PALETTE[4],
                 "TARGET": PALETTE[3], "APPROACH": PALETTE[2]}
BLUE, RED, BLACK = PALETTE[0], PALETTE[1], "#141414"
BAD_OUTCOMES = ("lost", "timeout", "fault", "stopped")
WIDTH = 1200
SIZES = {"state_timeline": (WIDTH, 600), "pid": (WIDTH, 1000), "perception": (WIDTH, 420),
         "loop_timing": (WIDTH, 700)}
MCAP_MAGIC = b"\x89MCAP"
_WHAT = "dipd plot"


# ---------------------------------------------------------------------------- reading

@dataclass
class Recording:
    """A recording's telemetry-shaped records (``{"t", "kind", …}``), whatever its format, and
    the number of a last JSONL line cut short (a daemon killed mid-write: ignored), or None."""

    records: list[dict[str, Any]]
    cut_line: int | None = None


def _jsonl_records(path: Path) -> Recording:
    """A dipd JSONL telemetry file, by :mod:`dipd.recording.jsonl`'s policy."""
    reader = TelemetryLines(path)
    records = [rec for _, rec in reader]
    if not records:
        cut = f"line {reader.cut_line} is cut short" if reader.cut_line else "empty file"
        raise InputError(f"{path}: no telemetry records ({cut})")
    return Recording(records, reader.cut_line)


def _mcap_records(path: Path) -> Recording:
    """A dipd recording (``dipd run --record``)."""
    from dipd.recording.mcap_file import read_recording_records

    return Recording(list(read_recording_records(path)))


def _pick_reader(path: Path) -> Callable[[Path], Recording]:
    """The reader for this file, by content rather than name (telemetry has no fixed suffix)."""
    with path.open("rb") as f:
        head = f.read(64)
    if head.startswith(MCAP_MAGIC):
        return _mcap_records
    if b"\0" in head:
        raise InputError(f"{path}: not dipd telemetry (a binary file)")
    return _jsonl_records


def read_recording(path: Path) -> Recording:
    """The telemetry of a recording, whatever its format; errors name the file."""
    with read_errors(path):
        return _pick_reader(path)(path)


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return None
    return float(v)


@dataclass
class Mission:
    """The records of one recording by kind, with times made relative to its first record."""

    name: str
    t0: float = 0.0
    t_end: float = 0.0
    observations: list[dict[str, Any]] = field(default_factory=list)
    controls: list[dict[str, Any]] = field(default_factory=list)
    setpoints: list[dict[str, Any]] = field(default_factory=list)
    transitions: list[dict[str, Any]] = field(default_factory=list)
    watchdogs: list[dict[str, Any]] = field(default_factory=list)
    start: dict[str, Any] | None = None  # the first start record: link, camera, control gains
    stop: dict[str, Any] | None = None
    cut_line: int | None = None  # a last JSONL line cut short, ignored

    @property
    def duration(self) -> float:
        return max(self.t_end - self.t0, 1e-3)


def load_mission(path: Path) -> Mission:
    """Read and sort a recording; ``rec["t"]`` becomes seconds since its first record."""
    m = Mission(path.name)
    rec = read_recording(path)
    recs, m.cut_line = rec.records, rec.cut_line
    if not any(r["kind"] in _KINDS for r in recs):
        raise InputError(f"{path}: not dipd telemetry (no start, observation, control, "
                         "setpoint, transition, watchdog or link records)")
    recs.sort(key=lambda r: r["t"])
    m.t0, m.t_end = recs[0]["t"], recs[-1]["t"]
    for r in recs:
        r["t"] = float(r["t"]) - m.t0
        bucket = _KINDS.get(r["kind"])
        if bucket == "stop":
            m.stop = r
        elif bucket == "start":
            m.start = m.start or r
        elif bucket:
            getattr(m, bucket).append(r)
    return m


_KINDS = {"observation": "observations", "control": "controls", "setpoint": "setpoints",
          "transition": "transitions", "watchdog": "watchdogs", "stop": "stop", "start": "start",
          "link": ""}



# ---------------------------------------------------------------------------- helpers

def _state_spans(m: Mission) -> list[tuple[str, float, float]]:
    """(state, start, end) from the transitions; before the first one, the first observed state."""
    state = STATES[0]
    if m.transitions:
        state = str(m.transitions[0].get("src", state))
    elif m.observations:
        state = str(m.observations[0].get("state", state))
    spans, start = [], 0.0
    for tr in m.transitions:
        spans.append((state, start, tr["t"]))
        state, start = str(tr.get("dst", "?")), tr["t"]
    spans.append((state, start, m.duration))
    return [s for s in spans if s[2] > s[1] or len(spans) == 1]


def _pct(values: Sequence[float], q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q)) if len(values) else 0.0


def _brief(reason: str, n: int = 70) -> str:
    return reason if len(reason) <= n else reason[: n - 1] + "…"


def _title(fig: Figure, title: str, subtitle: str) -> None:
    fig.suptitle(title, fontsize=12)
    if subtitle:
        fig.text(0.5, 0.955 if fig.get_layout_engine() is None else 0.99, subtitle,
                 ha="center", va="top", fontsize=9, color=GREY)


def _runs(starts: Sequence[float], ends: Sequence[float],
          hits: Sequence[bool]) -> list[tuple[float, float]]:
    """Merge consecutive true frames into (start, width) bars: fewer, cleaner rectangles."""
    out, a, last = [], None, 0.0
    for s, e, h in zip(starts, ends, hits, strict=True):
        if h and a is None:
            a = s
        if not h and a is not None:
            out.append((a, s - a))
            a = None
        last = e
    if a is not None:
        out.append((a, last - a))
    return out


def place_labels(fig: Figure, ax: Axes, marks: Sequence[tuple[float, str, str]],
                 max_rows: int = 4) -> tuple[list[Text], int]:
    """Labels above ``ax`` at data x, each in the lowest row where it overlaps no other.

    Measured with the real renderer, so they never overlap whatever the font; a label that
    fits in none of ``max_rows`` rows is left off (the event table still lists it).  Returns
    the labels drawn (gid ``event-label``) and how many were left off.
    """
    from matplotlib.transforms import blended_transform_factory

    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    trans = blended_transform_factory(ax.transData, ax.transAxes)
    x0, x1 = ax.get_xlim()
    placed: list[Any] = []
    drawn: list[Text] = []
    left_off = 0
    for x, label, colour in marks:
        if not x0 <= x <= x1:
            continue
        for row in range(max_rows):
            txt = ax.annotate(label, (x, 1.0), xycoords=trans, xytext=(0, 3 + 13 * row),
                              textcoords="offset points", ha="center", va="bottom", fontsize=8,
                              color=colour, annotation_clip=False, gid="event-label")
            box = txt.get_window_extent(renderer).expanded(1.15, 1.05)
            if not any(box.overlaps(p) for p in placed):
                placed.append(box)
                drawn.append(txt)
                break
            txt.remove()
        else:
            left_off += 1
    return drawn, left_off


# ---------------------------------------------------------------------------- the charts

def _events(m: Mission) -> list[tuple[float, str, str, str]]:
    """(time, where, colour, what and why) of every transition and watchdog event, in order."""
    events: list[tuple[float, str, str, str]] = []
    for tr in m.transitions:
        colour = RED if tr.get("outcome") in BAD_OUTCOMES else GREY
        detail = f"{tr.get('src', '?')} -> {tr.get('dst', '?')}: {tr.get('reason', '')}"
        if tr.get("outcome"):
            detail += f" [{tr['outcome']}]"
        events.append((tr["t"], f"frame {tr.get('frame', '?')}", colour, detail))
    for wd in m.watchdogs:
        what = "resolved" if wd.get("resolved") else "raised"
        events.append((wd["t"], "watchdog", RED, f"{wd.get('event', '?')} ({what})"))
    events.sort(key=lambda e: e[0])
    return events


def plot_state_timeline(m: Mission) -> Figure:
    """States as bars, one row each, with numbered transitions listed below with reasons."""
    outcome = next((str(tr["outcome"]) for tr in reversed(m.transitions) if tr.get("outcome")),
                   "none")
    sub = (f"{m.name}: {m.duration:.1f} s, {len(m.observations)} frames, "
           f"{len(m.transitions)} transitions, outcome: {outcome}")
    if m.stop is not None:
        sub += f", stop: {m.stop.get('reason', '?')}"
    fig = figure(*SIZES["state_timeline"], what=_WHAT, layout=None)
    _title(fig, "Mission state against time", sub)
    ax = fig.add_axes((0.14, 0.47, 0.83, 0.31))  # fixed: the labels above are measured
    rows = {s: len(STATES) - 1 - i for i, s in enumerate(STATES)}
    sliver = m.duration / 600  # a state of one frame still shows
    for s, a, e in _state_spans(m):
        if s in rows:
            ax.broken_barh([(a, max(e - a, sliver))], (rows[s] - 0.32, 0.64),
                           color=STATE_COLOURS[s])
    ax.set_yticks([rows[s] for s in STATES], _state_labels(m))
    ax.set_ylim(-0.6, len(STATES) - 0.4)
    ax.set_xlim(0.0, m.duration)
    ax.set_xlabel("mission time (s)")
    ax.grid(True, axis="x", color="#E1E1E1")
    events = _events(m)
    for t, _, colour, _ in events:
        ax.axvline(t, color=colour, linestyle="--", linewidth=0.8)
    _, left_off = place_labels(fig, ax, [(t, str(i + 1), c) for i, (t, _, c, _) in
                                         enumerate(events)])
    # The event table: number, time, what and why (reasons do not fit on the chart).
    table = fig.add_axes((0.03, 0.0, 0.94, 0.36))
    table.axis("off")
    max_rows = 11
    lines = [f"{'#':<4}{'time':>9}   {'where':<12}what and why"]
    lines += [f"{i + 1:<4}{t:>7.2f} s   {where:<12}{_brief(detail, 110)}"
              for i, (t, where, _, detail) in enumerate(events[:max_rows])]
    if len(events) > max_rows:
        lines.append(f"... and {len(events) - max_rows} more events")
    if not events:
        lines.append("no transitions recorded")
    if left_off:
        lines.append(f"({left_off} event numbers left off the chart for space)")
    table.text(0.0, 1.0, "\n".join(lines), family="monospace", fontsize=8.5, va="top",
               transform=table.transAxes)
    return fig


def _state_labels(m: Mission) -> list[str]:
    """Each state with its total time: a state of one frame is a sliver on the chart."""
    total = dict.fromkeys(STATES, 0.0)
    for state, a, b in _state_spans(m):
        if state in total:
            total[state] += b - a
    return [f"{s} {total[s]:.2f} s" for s in STATES]


_AXES = (("yaw", "yaw: error (cx - W/2)/W, + = target right; command + = turn right"),
         ("heave", "heave: error (cy - H/2)/H, + = target low; command + = down"),
         ("surge", "surge: error target area - box area (fraction of image); command + = fwd"))
_TERMS = (("P", PALETTE[2]), ("I", PALETTE[3]), ("D", PALETTE[4]))


def gains(m: Mission) -> dict[str, dict[str, float]]:
    """Each axis's PID settings as the daemon ran them (its start record); {} if not recorded."""
    ctl = (m.start or {}).get("control")
    if not isinstance(ctl, dict):
        return {}
    return {a: ctl[a] for a, _ in _AXES if isinstance(ctl.get(a), dict)}


def limits(axis: str, g: dict[str, float]) -> tuple[float, float]:
    """The command's clamp: ±output_limit, and 0..limit for surge (dipd never reverses)."""
    lim = float(g.get("output_limit", 0))
    return (0.0, lim) if axis == "surge" else (-lim, lim)


def gain_text(axis: str, g: dict[str, float] | None) -> str:
    """One line of an axis's settings, for its panel."""
    if not g:
        return "gains not recorded in this file (dipd records them in its start record)"
    lo, hi = limits(axis, g)
    clamp = f"0..{hi:g} (never reverses)" if lo == 0 else f"±{hi:g}"
    return (f"kp {g.get('kp', 0):g}  ki {g.get('ki', 0):g}  kd {g.get('kd', 0):g}   "
            f"output limit {clamp}   deadband ±{g.get('deadband', 0):g}   "
            f"slew {g.get('slew_rate', 0):g}/s   integral limit ±{g.get('integral_limit', 0):g}")


def saturated_spans(t: Sequence[float], cmd: Sequence[float],
                    limit: float) -> list[tuple[float, float]]:
    """(start, end) of the runs where the command sat at ±``limit`` (it held until the next)."""
    spans: list[tuple[float, float]] = []
    tol = 1e-6 * max(limit, 1.0)
    a: float | None = None
    for k, (tk, v) in enumerate(zip(t, cmd, strict=True)):
        at = math.isfinite(v) and abs(v) >= limit - tol
        if at and a is None:
            a = tk
        end = t[k + 1] if k + 1 < len(t) else tk
        if a is not None and (not at or k + 1 == len(t)):
            spans.append((a, end if at else tk))
            a = None
    return spans


def plot_pid(m: Mission) -> Figure | None:
    """Per axis: the error the PID saw, its command and terms, and the setpoint streamed."""
    if not m.controls:
        return None
    tc = [c["t"] for c in m.controls]
    pad = max(0.02 * (tc[-1] - tc[0]), 0.2)
    lo, hi = max(0.0, tc[0] - pad), min(m.duration, tc[-1] + pad) if tc[-1] < m.duration else tc[-1]
    if hi <= lo:
        hi = lo + 1.0
    lost = [c["t"] for c in m.controls if c.get("status") in ("lost", "invalid")]
    g_all = gains(m)
    fig = figure(*SIZES["pid"], what=_WHAT)
    fig.suptitle("Approach control per axis: error, command and its P, I, D terms",
                 fontsize=12)
    axes = fig.subplots(3, 1, sharex=True)
    approach = [(a, e) for s, a, e in _state_spans(m) if s == "APPROACH"]
    for i, (ax, (axis, label)) in enumerate(zip(axes, _AXES, strict=True)):
        g = g_all.get(axis)
        err = [_err(c, i) for c in m.controls]
        cmd = [_axis_of(c.get("setpoint"), axis) for c in m.controls]
        for a, e in approach:
            ax.axvspan(a, e, color=STATE_COLOURS["APPROACH"], alpha=0.08, linewidth=0,
                       label="APPROACH")
        ax.axhline(0.0, color=GREY, linewidth=0.6)
        if g:
            db, limit = float(g.get("deadband", 0)), float(g.get("output_limit", 0))
            if db > 0:
                ax.axhspan(-db, db, color="#9E9E9E", alpha=0.3, linewidth=0,
                           label="deadband: |error| below it counts as 0")
            if limit > 0:
                for y in sorted(set(limits(axis, g)) - {0.0}):
                    ax.axhline(y, color=RED, linestyle=":", linewidth=1.0,
                               label="output limit")
                for a, e in saturated_spans(tc, cmd, limit):
                    ax.axvspan(a, max(e, a + (hi - lo) / 600), color=RED, alpha=0.18,
                               linewidth=0, label="command at its limit (saturated)")
        st = [s["t"] for s in m.setpoints if lo <= s["t"] <= hi]
        sv = [_axis_of(s, axis) for s in m.setpoints if lo <= s["t"] <= hi]
        if st:
            ax.step(st, sv, where="post", color="#969696", linewidth=1.0,
                    label="setpoint streamed to the link")
        for k, (name, colour) in enumerate(_TERMS):
            term = [_term(c, axis, k) for c in m.controls]
            if any(math.isfinite(v) for v in term):
                ax.plot(tc, term, color=colour, linewidth=0.8, label=f"{name} term")
        ax.plot(tc, err, color=BLUE, linewidth=1.6, label="error (normalised)")
        ax.plot(tc, cmd, color=RED, linewidth=1.6, label="PID command")
        if lost:
            ax.plot(lost, [0.0] * len(lost), "|", color=RED, markersize=8,
                    label="track lost / invalid")
        finite = [e for e in err if math.isfinite(e)]
        rms = math.sqrt(sum(e * e for e in finite) / max(1, len(finite)))
        sat = sum(e - a for a, e in saturated_spans(tc, cmd, float(g["output_limit"]))) \
            if g and g.get("output_limit") else 0.0
        ax.set_title(f"{label}   (RMS error {rms:.3f}, at limit {sat:.1f} s)\n{gain_text(axis, g)}",
                     loc="left", fontsize=9)
        ax.set_ylabel(axis)
        ax.grid(True, color="#E1E1E1")
        ax.set_xlim(lo, hi)
    axes[-1].set_xlabel("mission time (s)")
    handles: dict[str, Any] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    fig.legend(list(handles.values()), list(handles), loc="outside lower center", ncol=5,
               fontsize=8.5, frameon=False)
    return fig


def _err(c: dict[str, Any], i: int) -> float:
    e = c.get("errors")
    v = _num(e[i]) if isinstance(e, list) and len(e) > i else None
    return math.nan if v is None else v


def _axis_of(sp: Any, axis: str) -> float:
    """One axis of a recorded setpoint (NaN where the record has none: a gap in the line)."""
    v = _num(sp.get(axis)) if isinstance(sp, dict) else None
    return math.nan if v is None else v


def _term(c: dict[str, Any], axis: str, k: int) -> float:
    """P (k=0), I (1) or D (2) of one axis, from a control record's ``terms``."""
    terms = c.get("terms")
    row = terms.get(axis) if isinstance(terms, dict) else None
    v = _num(row[k]) if isinstance(row, list) and len(row) > k else None
    return math.nan if v is None else v


_ROWS = (("gate open", "gate_open", STATE_COLOURS["POINTING"]),
         ("arm visible", "arm_visible", STATE_COLOURS["POSE"]),
         ("target found", "target", STATE_COLOURS["TARGET"]),
         ("track ok", "track_ok", STATE_COLOURS["APPROACH"]))


def plot_perception(m: Mission) -> Figure | None:
    """Per frame: the state it was processed in and what perception found, as event rows."""
    obs = m.observations
    if not obs:
        return None
    from matplotlib.patches import Patch

    frames = [o.get("frame") for o in obs if isinstance(o.get("frame"), int)]
    span = f"frames {min(frames)}-{max(frames)}" if frames else "no frame numbers"
    fig = figure(*SIZES["perception"], what=_WHAT)
    fig.suptitle(f"Perception per frame\n{m.name}: {len(obs)} frames processed ({span}); "
                 "a bar = frames where it held", fontsize=11)
    ax = fig.add_subplot()
    ts = [o["t"] for o in obs]
    dt = float(np.median(np.diff(ts))) if len(ts) > 1 else 0.03
    ends = [*ts[1:], ts[-1] + dt]
    nrow = len(_ROWS) + 1
    labels = ["state"]
    for s in STATES:
        bars = _runs(ts, ends, [o.get("state") == s for o in obs])
        ax.broken_barh(bars, (nrow - 1 - 0.35, 0.7), color=STATE_COLOURS[s])
    for k, (label, key, colour) in enumerate(_ROWS):
        hits = [bool(o.get(key)) for o in obs]
        ax.broken_barh(_runs(ts, ends, hits), (nrow - 2 - k - 0.35, 0.7), color=colour)
        labels.append(f"{label} {sum(hits)}/{len(hits)}")
    ax.set_yticks(list(range(nrow - 1, -1, -1)), labels)
    ax.set_ylim(-0.6, nrow - 0.4)
    ax.set_xlim(0.0, max(m.duration, ends[-1]))
    ax.set_xlabel("mission time (s)")
    ax.grid(True, axis="x", color="#E1E1E1")
    fig.legend([Patch(color=STATE_COLOURS[s]) for s in STATES], STATES,
               loc="outside lower center", ncol=len(STATES), fontsize=8.5, frameon=False)
    return fig


def stages(o: dict[str, Any]) -> dict[str, float]:
    """One frame's perception time by stage: DIP's own stages when recorded, else the whole
    frame named by what ran in its state (the gate in IDLE, the tracker in APPROACH)."""
    tm = o.get("timing_ms") if isinstance(o.get("timing_ms"), dict) else {}
    named = {k: float(v) for k, v in tm.items() if k not in ("perception", "total")
             and _num(v) is not None}
    if named:
        return named
    whole = _num(tm.get("perception"))
    if whole is None:
        return {}
    what = {"IDLE": "gate (IDLE)", "APPROACH": "tracker (APPROACH)"}.get(
        str(o.get("state")), "DIP, stages not recorded")
    return {what: whole}


def _clip_top(values: Sequence[float]) -> float:
    """A y limit that keeps the bulk readable: above it, values are counted, not drawn."""
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return 1.0
    top = max(finite)
    p99 = max(_pct(finite, 99), 1e-9)
    return 1.5 * p99 if top > 3 * p99 else top * 1.15


def plot_timing(m: Mission) -> Figure | None:
    """Perception time per frame by stage, and the frame and setpoint intervals (jitter)."""
    if len(m.observations) < 1 and len(m.setpoints) < 2:
        return None
    fig = figure(*SIZES["loop_timing"], what=_WHAT)
    fig.suptitle("Loop timing", fontsize=12)
    ax_p, ax_i = fig.subplots(2, 1, sharex=True)
    names: list[str] = []
    per = [stages(o) for o in m.observations]
    for s in per:
        names += [k for k in s if k not in names]
    ot = [o["t"] for o in m.observations]
    whole = [_num((o.get("timing_ms") or {}).get("perception")) for o in m.observations]
    data = [(k, ot, [s.get(k, math.nan) for s in per]) for k in names]
    # The whole frame beside DIP's stages, where they split it (elsewhere it is the stage).
    split = [bool(set(s) & {"pose", "aoi", "object"}) for s in per]
    whole_split = [v if v is not None and sp else math.nan
                   for v, sp in zip(whole, split, strict=True)]
    if any(math.isfinite(v) for v in whole_split):
        data.append(("whole frame", ot, whole_split))
    st = [s["t"] for s in m.setpoints]
    intervals = [("frame interval", ot[1:], [1e3 * d for d in np.diff(ot)]),
                 ("setpoint record interval", st[1:], [1e3 * d for d in np.diff(st)])]
    intervals = [iv for iv in intervals if iv[1]]
    headings = ("perception time per frame, by stage (timing_ms)",
                "time between consecutive frames and between setpoint records")
    for p, (ax, rows, heading) in enumerate(zip((ax_p, ax_i), (data, intervals), headings,
                                                strict=True)):
        top = _clip_top([v for _, _, ys in rows for v in ys])
        for i, (label, xs, ys) in enumerate(rows):
            fin = [v for v in ys if math.isfinite(v)]
            if not fin:
                continue
            above = sum(v > top for v in fin)
            stat = f"p50 {_pct(fin, 50):.1f}, p99 {_pct(fin, 99):.1f}, max {max(fin):.1f} ms"
            more = f", {above} above the axis" if above else ""
            colour = BLACK if label == "whole frame" else PALETTE[(i + p * 3) % len(PALETTE)]
            ax.plot(xs, [min(v, top) for v in ys], color=colour,
                    linewidth=0.6 if label == "whole frame" else 1.0,
                    marker="." if len(xs) < 200 else None, markersize=3,
                    label=f"{label}: {stat}{more}")
        ax.set_ylim(0.0, top * 1.45)  # headroom: the legend sits above the data
        ax.set_title(heading + ("" if rows else ": no data"), loc="left", fontsize=9)
        ax.set_ylabel("ms")
        ax.grid(True, color="#E1E1E1")
        if rows:
            ax.legend(loc="upper right", fontsize=8)
    ax_i.set_xlim(0.0, m.duration)
    ax_i.set_xlabel("mission time (s)")
    return fig


PLOTS: tuple[tuple[str, Callable[[Mission], Figure | None], str], ...] = (
    ("state_timeline", plot_state_timeline, ""),
    ("pid", plot_pid, "no control records (the vehicle never reached APPROACH)"),
    ("perception", plot_perception, "no observation records (no frame was processed)"),
    ("loop_timing", plot_timing, "no observation records and under two setpoint records"),
)


def write_plots(recording: Path, out_dir: Path,
                fmt: str = "png") -> tuple[list[Path], list[str]]:
    """Write every chart that has data; returns the paths written and why the others were not."""
    fmt = check_format(fmt)
    m = load_mission(recording)
    figure(1, 1, what=_WHAT)  # matplotlib missing: say so before making any folder
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out_dir}: cannot create ({exc.strerror or exc})") from None
    written, skipped = [], []
    for name, draw, why in PLOTS:
        fig = draw(m)
        if fig is None:
            skipped.append(f"{name}.{fmt}: {why}")
            continue
        written.append(save(fig, out_dir / name, fmt))
    if m.cut_line is not None:
        skipped.append(f"line {m.cut_line} of {recording}, the last, cut short: the daemon "
                       "stopped mid-write (ignored)")
    return written, skipped


def plot_main(recording: Path, out_dir: Path, *, fmt: str = "png", out: TextIO | None = None,
              err: TextIO | None = None) -> int:
    """``dipd plot``: print each chart written and each one skipped; a bad input is one line."""
    try:
        written, skipped = write_plots(Path(recording), Path(out_dir), fmt)
    except DipdError as exc:
        print(f"dipd: {exc}", file=sys.stderr if err is None else err)
        return 1
    out = sys.stdout if out is None else out
    for p in written:
        print(p, file=out)
    for s in skipped:
        print(f"skipped {s}", file=out)
    return 0
