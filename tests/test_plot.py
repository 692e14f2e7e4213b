"""``dipd plot``: charts from hand-made telemetry, what they show, and one-line errors."""

from __future__ import annotations

import io
import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from dipd.analysis.plot import (
    SIZES,
    load_mission,
    plot_main,
    plot_pid,
    plot_state_timeline,
    plot_timing,
    saturated_spans,
)
from dipd.cli import main
from dipd.config import ControlConfig
from dipd.eval.plot import Series, line_chart, save
from dipd.recording.telemetry import Telemetry

CONTROL = {"rate_hz": 20.0, "target_area_ratio": 0.15, "arrive_frames": 5,
           "progress_timeout_s": 8.0, "progress_min_gain": 0.1, "progress_min_surge": 0.05,
           "yaw": {"kp": 1.2, "ki": 0.0, "kd": 0.1, "derivative_cutoff_hz": 5.0,
                   "integral_limit": 0.5, "output_limit": 0.4, "deadband": 0.02,
                   "slew_rate": 2.0},
           "heave": {"kp": 1.0, "ki": 0.0, "kd": 0.05, "derivative_cutoff_hz": 5.0,
                     "integral_limit": 0.5, "output_limit": 0.4, "deadband": 0.02,
                     "slew_rate": 2.0},
           "surge": {"kp": 2.0, "ki": 0.1, "kd": 0.0, "derivative_cutoff_hz": 5.0,
                     "integral_limit": 0.5, "output_limit": 0.3, "deadband": 0.0,
                     "slew_rate": 2.0}}


def _mission(path: Path, *, control: bool = True) -> Path:
    """A short mission in the shape the daemon writes: IDLE → … → APPROACH → IDLE."""
    recs: list[dict] = [{"t": 100.0, "kind": "start", "link": "fake", "camera": "sim",
                         "control": CONTROL}]
    states = ["IDLE"] * 5 + ["POINTING", "POSE", "TARGET"] + ["APPROACH"] * 40
    for i, st in enumerate(states):
        t = 100.0 + 0.033 * i
        recs.append({"t": t, "kind": "observation", "frame": i, "state": st,
                     "gate_open": st == "POINTING", "arm_visible": st in ("POSE", "TARGET"),
                     "target": [1, 2, 3, 4] if st == "TARGET" else None,
                     "track_ok": st == "APPROACH" and i % 9 != 0, "track_box": None,
                     "timing_ms": {"perception": 2.0 + (i % 5), "pose": 1.0, "aoi": 0.1,
                                   "object": 0.5}})
        if control and st == "APPROACH":
            e = 0.2 * np.exp(-(i - 8) / 10)
            recs.append({"t": t, "kind": "control", "frame": i, "errors": [e, -e / 2, 0.1],
                         "area_ratio": 0.01, "status": "tracking" if i % 9 else "lost",
                         "setpoint": {"surge": 0.3, "yaw": 0.5 * e, "heave": -e / 4},
                         "terms": {"yaw": [1.2 * e, 0.0, -0.01], "heave": [-e / 2, 0.0, 0.0],
                                   "surge": [0.2, 0.05 + 0.001 * i, 0.0]}})
    for k in range(32):
        recs.append({"t": 100.0 + 0.05 * k, "kind": "setpoint", "surge": 0.1, "yaw": 0.0,
                     "heave": 0.0})
    for src, dst, frame in (("IDLE", "POINTING", 5), ("POINTING", "POSE", 6),
                            ("POSE", "TARGET", 7), ("TARGET", "APPROACH", 8),
                            ("APPROACH", "IDLE", 47)):
        recs.append({"t": 100.0 + 0.033 * frame, "kind": "transition", "src": src, "dst": dst,
                     "reason": f"{src} done", "frame": frame, "outcome":
                     "arrived" if dst == "IDLE" else ""})
    recs.append({"t": 100.5, "kind": "watchdog", "event": "no frames", "resolved": False})
    recs.append({"t": 101.7, "kind": "stop", "reason": "done", "exit_code": 0})
    path.write_text("".join(json.dumps(r) + "\n" for r in recs), encoding="utf-8")
    return path


PNG, SVG, PDF = b"\x89PNG\r\n\x1a\n", b"<?xml", b"%PDF"


def _check_png(path: Path) -> None:
    img = cv2.imread(str(path))
    assert img is not None, path
    assert (img.shape[1], img.shape[0]) == SIZES[path.stem]
    assert float(img.std()) > 10.0  # not blank
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 20  # lines, bars and text in colour


def _texts(fig) -> str:
    """Every piece of text in a figure (titles, tick labels, legends, annotations)."""
    from matplotlib.text import Text

    return "\n".join(t.get_text() for t in fig.findobj(Text))


def test_full_mission_writes_four_pngs(tmp_path: Path) -> None:
    out = io.StringIO()
    rc = plot_main(_mission(tmp_path / "tel.jsonl"), tmp_path / "plots", out=out)
    assert rc == 0
    paths = [Path(line) for line in out.getvalue().splitlines()]
    assert [p.name for p in paths] == [f"{n}.png" for n in SIZES]
    for p in paths:
        _check_png(p)


@pytest.mark.parametrize(("fmt", "magic"), [("svg", SVG), ("pdf", PDF)])
def test_format_svg_and_pdf_from_the_cli(tmp_path: Path, fmt: str, magic: bytes,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    rec = _mission(tmp_path / "tel.jsonl")
    assert main(["plot", str(rec), "--out", str(tmp_path / "p"), "--format", fmt]) == 0
    written = capsys.readouterr().out.split()
    assert [Path(p).name for p in written] == [f"{n}.{fmt}" for n in SIZES]
    for p in written:
        assert Path(p).read_bytes().startswith(magic), p


def test_pid_panels_show_gains_limits_deadband_saturation_and_terms(tmp_path: Path) -> None:
    fig = plot_pid(load_mission(_mission(tmp_path / "tel.jsonl")))
    assert fig is not None
    text = _texts(fig)
    # Each panel names its gains, output limit and deadband, as the daemon ran them.
    assert "kp 1.2  ki 0  kd 0.1" in text and "kp 2  ki 0.1  kd 0" in text
    assert text.count("output limit ±0.4") == 2 and "output limit 0..0.3 (never reverses)" in text
    assert "deadband ±0.02" in text
    yaw, heave, surge = fig.axes[:3]
    labels = [set(ax.get_legend_handles_labels()[1]) for ax in (yaw, heave, surge)]
    for lab in labels:
        assert {"P term", "I term", "D term", "error (normalised)", "PID command",
                "output limit"} <= lab
    assert "deadband: |error| below it counts as 0" in labels[0]
    assert "deadband: |error| below it counts as 0" not in labels[2]  # surge: deadband 0
    # Surge sat at its 0.30 limit for the whole approach: marked and counted; yaw never did.
    assert "command at its limit (saturated)" in labels[2]
    assert "command at its limit (saturated)" not in labels[0]
    assert "at limit 1.3 s" in surge.get_title(loc="left")
    assert "at limit 0.0 s" in yaw.get_title(loc="left")
    # The terms are separate thin lines under the command.
    widths = {line.get_label(): line.get_linewidth() for line in surge.get_lines()}
    assert widths["P term"] < widths["PID command"]


def test_pid_without_recorded_gains_says_so(tmp_path: Path) -> None:
    path = _mission(tmp_path / "tel.jsonl")
    lines = path.read_text().splitlines()
    first = json.loads(lines[0])
    del first["control"]
    path.write_text("\n".join([json.dumps(first), *lines[1:]]) + "\n")
    fig = plot_pid(load_mission(path))
    assert fig is not None and "gains not recorded in this file" in _texts(fig)


def test_saturated_spans() -> None:
    t = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    assert saturated_spans(t, [0.1, 0.4, 0.4, 0.2, -0.4, -0.4], 0.4) == [(1.0, 3.0), (4.0, 5.0)]
    assert saturated_spans(t, [0.0] * 6, 0.4) == []


def test_transition_numbers_never_overlap(tmp_path: Path) -> None:
    """Transitions a frame apart (IDLE→POINTING→POSE→TARGET→APPROACH) and a burst of 30."""
    path = _mission(tmp_path / "tel.jsonl")
    with path.open("a") as f:
        for k in range(30):
            f.write(json.dumps({"t": 101.0 + 0.002 * k, "kind": "watchdog", "event": "x",
                                "resolved": k % 2 == 1}) + "\n")
    fig = plot_state_timeline(load_mission(path))
    renderer = fig.canvas.get_renderer()
    labels = [t for t in fig.axes[0].texts if t.get_gid() == "event-label"]
    assert len(labels) >= 5
    boxes = [t.get_window_extent(renderer) for t in labels]
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            assert not a.overlaps(b), (a, b)
    text = _texts(fig)
    assert "event numbers left off the chart for space" in text
    assert "IDLE -> POINTING: IDLE done" in text and "more events" in text


def test_loop_timing_is_drawn_by_stage(tmp_path: Path) -> None:
    fig = plot_timing(load_mission(_mission(tmp_path / "tel.jsonl")))
    assert fig is not None
    names = [line.get_label().split(":")[0] for line in fig.axes[0].get_lines()]
    assert names == ["pose", "aoi", "object", "whole frame"]


def test_loop_timing_names_the_stage_of_a_whole_frame_time(tmp_path: Path) -> None:
    path = tmp_path / "tel.jsonl"
    recs = [{"t": 0.1 * i, "kind": "observation", "frame": i,
             "state": "IDLE" if i < 5 else "APPROACH", "timing_ms": {"perception": 1.0 + i}}
            for i in range(10)]
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))
    fig = plot_timing(load_mission(path))
    assert fig is not None
    names = [line.get_label().split(":")[0] for line in fig.axes[0].get_lines()]
    assert names == ["gate (IDLE)", "tracker (APPROACH)"]


def test_empty_mission_skips_pid_and_says_why(tmp_path: Path) -> None:
    out = io.StringIO()
    rc = plot_main(_mission(tmp_path / "tel.jsonl", control=False), tmp_path / "p", out=out)
    assert rc == 0
    lines = out.getvalue().splitlines()
    assert any(line.startswith("skipped pid.png: no control records") for line in lines)
    assert not (tmp_path / "p" / "pid.png").exists()
    _check_png(tmp_path / "p" / "state_timeline.png")


def test_telemetry_class_output_and_a_truncated_last_line(tmp_path: Path) -> None:
    path = tmp_path / "tel.jsonl"
    tel = Telemetry(path)
    tel.write("start", 5.0, link="fake", camera="sim")
    for i in range(3):
        tel.write("setpoint", 5.0 + 0.05 * i, surge=0.0, yaw=0.0, heave=0.0)
    tel.close()
    with path.open("a", encoding="utf-8") as f:
        f.write('{"t": 5.2, "kind": "obs')  # the daemon was killed mid-line
    out = io.StringIO()
    assert plot_main(path, tmp_path / "p", out=out) == 0
    text = out.getvalue()
    assert "state_timeline.png" in text and "skipped pid.png" in text
    assert "line 5 of" in text and "the last, cut short" in text
    _check_png(tmp_path / "p" / "loop_timing.png")


def test_without_matplotlib_one_line_says_how_to_install(tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    for mod in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib → ImportError
    out, err = io.StringIO(), io.StringIO()
    assert plot_main(_mission(tmp_path / "tel.jsonl"), tmp_path / "p", out=out, err=err) == 1
    lines = err.getvalue().splitlines()
    assert len(lines) == 1 and "matplotlib" in lines[0] and "dipd[tools]" in lines[0], lines
    assert not (tmp_path / "p").exists() and out.getvalue() == ""


@pytest.mark.parametrize(("content", "expect"), [
    (None, "no such file"),
    (b"", "empty file"),
    (b"hello world\n", "not dipd telemetry"),
    (b'{"a": 1}\n', "not dipd telemetry"),
    (b'{"t": 1.0, "kind": "mystery"}\n', "not dipd telemetry"),
    (b"\x89PNG\r\n\x1a\n\0\0\0", "binary"),
    (b"\x89MCAP0\r\n", "not a readable MCAP file"),
    (b"\xff\xfe{}\n", "not UTF-8"),
])
def test_bad_inputs_are_one_line_naming_the_file(tmp_path: Path, content: bytes | None,
                                                 expect: str) -> None:
    path = tmp_path / "rec.jsonl"
    if content is not None:
        path.write_bytes(content)
    out, err = io.StringIO(), io.StringIO()
    assert plot_main(path, tmp_path / "p", out=out, err=err) == 1
    lines = err.getvalue().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and expect in lines[0], lines
    assert out.getvalue() == ""


def test_a_directory_is_refused(tmp_path: Path) -> None:
    err = io.StringIO()
    assert plot_main(tmp_path, tmp_path / "p", err=err) == 1
    assert "is a directory" in err.getvalue()


def test_line_chart_writes_png_of_its_size(tmp_path: Path) -> None:
    fig = line_chart([Series("a", [0.0, 1.0], [0.2, 0.8])], title="t", xlabel="x",
                     ylabel="y", xlim=(0.0, 1.0), yticks=(0.0, 0.5, 1.0))
    img = cv2.imread(str(save(fig, tmp_path / "chart")))
    assert img.shape == (600, 960, 3) and float(img.std()) > 10.0


def test_gains_recorded_are_the_configs_own_fields() -> None:
    """The test's start record has the shape the daemon writes (dataclasses.asdict)."""
    import dataclasses

    assert set(dataclasses.asdict(ControlConfig())) == set(CONTROL)
    assert set(dataclasses.asdict(ControlConfig())["yaw"]) == set(CONTROL["yaw"])
