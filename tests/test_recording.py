"""MCAP recordings: what is written, how it reads back, and that a bad disk never stops control."""

from __future__ import annotations

import base64
import errno
import io
import json
import logging
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from dipd.analysis.plot import plot_main
from dipd.analysis.replay import run_replay
from dipd.config import Config
from dipd.errors import InputError
from dipd.perception.dip import DipPipeline
from dipd.recording.mcap_file import (
    ANNOTATIONS_TOPIC,
    CAMERA_TOPIC,
    KIND_FIELDS,
    PROFILE,
    McapRecorder,
    is_recording,
    read_recording_frames,
    read_recording_records,
    recording_info,
)
from dipd.recording.sinks import Fanout
from dipd.recording.telemetry import Telemetry
from dipd.sources.files import FileSource, Frame, input_kind

pytestmark = pytest.mark.usefixtures("cached_models")  # the bundled models, loaded once


def _frame(i: int, size: tuple[int, int] = (160, 120)) -> np.ndarray:
    """A frame whose content says which one it is (a bright bar at column 10·i)."""
    w, h = size
    img = np.full((h, w, 3), 40, np.uint8)
    cv2.rectangle(img, (10 * i % w, 0), (10 * i % w + 8, h - 1), (0, 200, 255), -1)
    return img


def _messages(path: Path) -> list[tuple[str, str, str, dict]]:
    """(topic, schema name, message encoding, decoded JSON) of every message in log order."""
    with path.open("rb") as f:
        return [(c.topic, s.name, c.message_encoding, json.loads(m.data))
                for s, c, m in make_reader(f).iter_messages()]


def _record_short_run(directory: Path, frames: int = 20, rate: float = 10.0,
                      fps: float = 20.0, image=_frame) -> McapRecorder:
    rec = McapRecorder(directory, frame_rate=rate, max_pending_frames=1000, chunk_size=4096)
    rec.write("start", 0.0, link="fake", camera="sim")
    for i in range(frames):
        t = i / fps
        rec.write("observation", t, frame=i, state="IDLE", gate_open=False)
        rec.frame(t, image(i), None)
    rec.write("transition", 0.5, src="IDLE", dst="POINTING", reason="gate open", frame=10)
    rec.write("setpoint", 0.6, surge=0.1, yaw=-0.2, heave=0.0)
    rec.write("watchdog", 0.7, event="no frames", resolved=False)
    rec.write("stop", 1.0, reason="done", exit_code=0)
    rec.close()
    return rec


def test_a_recording_has_typed_channels_foxglove_images_and_decimated_frames(tmp_path) -> None:
    rec = _record_short_run(tmp_path, frames=20, rate=10.0, fps=20.0)
    assert rec.path is not None and rec.path.parent == tmp_path and rec.path.suffix == ".mcap"
    assert rec.dropped == 0 and not rec.failed
    with rec.path.open("rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == PROFILE
        summary = reader.get_summary()
    assert summary is not None  # finished: Foxglove can seek
    schemas = {s.id: s for s in summary.schemas.values()}
    for ch in summary.channels.values():
        assert ch.message_encoding == "json"
        schema = schemas[ch.schema_id]
        assert schema.encoding == "jsonschema"
        body = json.loads(schema.data)
        assert body["type"] == "object" and "properties" in body
    topics = {ch.topic: schemas[ch.schema_id].name for ch in summary.channels.values()}
    assert topics[CAMERA_TOPIC] == "foxglove.CompressedImage"
    for kind in KIND_FIELDS:
        assert topics[f"/dipd/{kind}"] == f"dipd.{kind}"

    msgs = _messages(rec.path)
    images = [m for topic, _, _, m in msgs if topic == CAMERA_TOPIC]
    assert len(images) == 10  # 20 frames at 20 fps, kept at 10 per second
    assert rec.frames == 10
    first = images[0]
    assert first["format"] == "jpeg" and first["frame_id"] == "camera"
    assert set(first["timestamp"]) == {"sec", "nsec"}
    jpeg = np.frombuffer(base64.b64decode(first["data"]), np.uint8)
    img = cv2.imdecode(jpeg, cv2.IMREAD_COLOR)
    assert img.shape == (120, 160, 3)
    assert float(np.abs(img.astype(int) - _frame(0)).mean()) < 4.0  # the raw frame, as JPEG
    transition = next(m for topic, _, _, m in msgs if topic == "/dipd/transition")
    assert transition == {"t": 0.5, "src": "IDLE", "dst": "POINTING", "reason": "gate open",
                          "frame": 10}
    assert rec.messages == len(msgs)


def test_records_read_back_in_telemetry_shape(tmp_path) -> None:
    rec = _record_short_run(tmp_path)
    recs = list(read_recording_records(rec.path))
    kinds = [r["kind"] for r in recs]
    assert kinds.count("observation") == 20 and "camera" not in kinds
    assert {"start", "transition", "setpoint", "watchdog", "stop"} <= set(kinds)
    sp = next(r for r in recs if r["kind"] == "setpoint")
    assert sp == {"kind": "setpoint", "t": 0.6, "surge": 0.1, "yaw": -0.2, "heave": 0.0}


def test_recorded_frames_read_back_with_their_times(tmp_path) -> None:
    rec = _record_short_run(tmp_path, frames=20, rate=10.0, fps=20.0)
    assert is_recording(rec.path) and input_kind(rec.path) == "recording"
    assert recording_info(rec.path) == (10, 10.0)
    frames = list(read_recording_frames(rec.path))
    assert len(frames) == 10 and frames[0].t == 0.0
    gaps = np.diff([f.t for f in frames])
    assert np.all(gaps > 0)
    for i, f in enumerate(frames):
        assert f.image is not None
        assert float(np.abs(f.image.astype(int) - _frame(2 * i)).mean()) < 4.0
    src = FileSource(rec.path)
    assert src.sequential and len(src) == 10 and src.fps == 10.0
    got = list(src)
    assert all(isinstance(f, Frame) for f in got) and got[3].name.endswith("#3")


def test_a_recording_cut_short_still_reads(tmp_path) -> None:
    """The daemon killed mid-run leaves no summary: what was written must still replay."""
    rec = _record_short_run(tmp_path, frames=40, rate=20.0, fps=20.0)
    data = rec.path.read_bytes()
    cut = tmp_path / "cut" / "dipd-cut.mcap"
    cut.parent.mkdir()
    cut.write_bytes(data[: len(data) * 2 // 3])
    assert is_recording(cut)
    assert recording_info(cut)[0] == 0  # no index: counted while reading instead
    frames = list(read_recording_frames(cut))
    assert 5 < len(frames) < 40 and all(f.image is not None for f in frames)
    assert list(read_recording_records(cut))


def test_a_ros2_mcap_is_not_a_dipd_recording(tmp_path) -> None:
    path = tmp_path / "bag.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        w.finish()
    assert not is_recording(path)
    with pytest.raises(InputError, match="not a dipd recording"):
        list(read_recording_records(path))


def test_two_runs_in_one_second_get_two_files(tmp_path) -> None:
    a, b = McapRecorder(tmp_path), McapRecorder(tmp_path)
    a.close()
    b.close()
    assert a.path != b.path and a.path.exists() and b.path.exists()


def test_an_unwritable_directory_is_reported_once_and_never_raises(tmp_path, caplog) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with caplog.at_level(logging.ERROR, logger="dipd.recording.mcap_file"):
        rec = McapRecorder(blocker / "recordings")
        for i in range(5):
            rec.write("observation", i, frame=i)
            rec.frame(float(i), _frame(i), None)
        rec.close()
    assert rec.failed and "FAILED" in rec.describe()
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1 and "continuing without it" in errors[0].getMessage()
    assert str(blocker) in errors[0].getMessage()


class _FakeDisk(io.RawIOBase):
    """A file the recorder writes into; subclasses decide how the disk behaves."""

    def __init__(self) -> None:
        self.written = 0

    def writable(self) -> bool:
        return True

    def tell(self) -> int:
        return self.written


class _FullDisk(_FakeDisk):
    """A file that takes ``room`` bytes, then fails every write with ENOSPC."""

    def __init__(self, room: int) -> None:
        super().__init__()
        self.room = room

    def write(self, b) -> int:
        if self.written + len(b) > self.room:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.written += len(b)
        return len(b)


def test_a_full_disk_is_reported_once_and_control_goes_on(tmp_path, caplog) -> None:
    disk = _FullDisk(room=4000)
    with caplog.at_level(logging.ERROR, logger="dipd.recording.mcap_file"):
        rec = McapRecorder(tmp_path, frame_rate=100.0, opener=lambda _p: disk)
        tel = Fanout(Telemetry(None), [rec])
        for i in range(60):  # far more than fits
            tel.write("observation", i * 0.02, frame=i, state="IDLE")
            tel.frame(i * 0.02, _frame(i, (320, 240)), None)
            time.sleep(0.002)
        tel.close()
    assert rec.failed
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1 and "No space left on device" in errors[0].getMessage()
    assert disk.written <= disk.room


class _StuckDisk(_FakeDisk):
    """A file whose writes hang until released: an SD card that stopped answering."""

    def __init__(self) -> None:
        super().__init__()
        self.release = threading.Event()

    def write(self, b) -> int:
        self.release.wait(10)
        self.written += len(b)
        return len(b)


def test_a_stuck_disk_drops_records_instead_of_blocking(tmp_path) -> None:
    disk = _StuckDisk()
    started = threading.Event()

    def opener(_p):
        started.set()
        return disk

    done = threading.Event()
    holder: list[McapRecorder] = []

    def make() -> None:  # the header write blocks too: build it off the test thread
        # Chunks of one message: the writer's first record reaches the jammed disk, instead of
        # a loaded host letting it buffer a chunk's worth and the test count fewer drops.
        holder.append(McapRecorder(tmp_path, frame_rate=1000.0, max_queue=50, chunk_size=1,
                                   opener=opener))
        done.set()

    threading.Thread(target=make, daemon=True).start()
    assert started.wait(5)
    disk.release.set()  # let the header through, then jam the disk
    assert done.wait(5)
    rec = holder[0]
    disk.release.clear()
    t0 = time.perf_counter()
    for i in range(500):
        rec.write("observation", i * 0.001, frame=i)
        rec.frame(i * 0.001, _frame(i), None)
    elapsed = time.perf_counter() - t0
    assert rec.dropped > 400  # the queue filled and the rest were dropped, not waited for
    assert elapsed < 5.0  # nowhere near a blocked write per call (each would take 10 s)
    disk.release.set()
    rec.close()


@pytest.fixture(scope="module")
def pipeline(blazepose) -> DipPipeline:
    return DipPipeline(Config(), pose=blazepose)


def test_replay_runs_todays_perception_on_a_recording(tmp_path, pipeline, astronaut) -> None:
    rec = _record_short_run(tmp_path / "rec", frames=6, rate=100.0, fps=10.0,
                            image=lambda _i: astronaut)
    out = tmp_path / "out"
    s = run_replay(rec.path, out, Config(), progress=False, pipeline=pipeline)
    assert (s.frames, s.pose_found, s.bad_frames) == (6, 6, 0)
    lines = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
    assert [r["frame"] for r in lines] == list(range(6))
    assert [r["t"] for r in lines] == pytest.approx([0.1 * i for i in range(6)], abs=0.02)
    assert (out / "overlay.mp4").stat().st_size > 0


def test_pose_and_foxglove_annotations_go_with_the_frame(tmp_path, pipeline, astronaut) -> None:
    pipeline.reset()
    dip = pipeline.step(astronaut)
    assert dip.pose is not None and dip.aoi is not None
    result = SimpleNamespace(dip=dip, percept=SimpleNamespace(frame=5, track_box=(1, 2, 30, 40),
                                                              track_ok=True))
    rec = McapRecorder(tmp_path, frame_rate=2.0)
    rec.frame(3.0, astronaut, result)
    rec.close()
    with rec.path.open("rb") as f:
        msgs = {c.topic: (s.name, m.log_time, json.loads(m.data))
                for s, c, m in make_reader(f).iter_messages()}
    _, _, pose = msgs["/dipd/pose"]
    assert pose["frame"] == 5 and pose["t"] == 3.0 and len(pose["landmarks"]) == 33
    np.testing.assert_allclose(np.array(pose["landmarks"])[:, :2], dip.pose.xy, atol=0.06)
    name, log_time, ann = msgs[ANNOTATIONS_TOPIC]
    assert name == "foxglove.ImageAnnotations"
    assert log_time == msgs[CAMERA_TOPIC][1]  # Foxglove pairs them by time
    stamp = msgs[CAMERA_TOPIC][2]["timestamp"]
    loops = [a for a in ann["points"] if a["type"] == 2]  # LINE_LOOP
    assert all(a["timestamp"] == stamp for a in ann["points"])
    tri = next(a for a in loops if len(a["points"]) == 3)
    np.testing.assert_allclose([[q["x"], q["y"]] for q in tri["points"]], dip.aoi.vertices)
    track = next(a for a in loops if a["points"][0] == {"x": 1.0, "y": 2.0})
    assert track["points"][2] == {"x": 31.0, "y": 42.0}
    visible = int((dip.pose.visibility >= 0.5).sum())
    assert len(next(a for a in ann["points"] if a["type"] == 1)["points"]) == visible


def test_plot_reads_a_recording(tmp_path) -> None:
    rec = _record_short_run(tmp_path / "rec")
    out, err = io.StringIO(), io.StringIO()
    assert plot_main(rec.path, tmp_path / "plots", out=out, err=err) == 0, err.getvalue()
    assert (tmp_path / "plots" / "state_timeline.png").exists()
    assert (tmp_path / "plots" / "perception.png").exists()


# --- crafted recordings: one line naming the file and message, never a traceback or a bomb ----


def _camera_recording(path: Path, payloads: list[bytes]) -> Path:
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile=PROFILE)
        ch = w.register_channel(CAMERA_TOPIC, "json", 0)
        for i, data in enumerate(payloads):
            w.add_message(ch, log_time=i * 1000, data=data, publish_time=i * 1000)
        w.finish()
    return path


def _jpeg_b64(image: np.ndarray) -> str:
    return base64.b64encode(cv2.imencode(".jpg", image)[1].tobytes()).decode()


def _camera_msg(data: str, sec: object = 1) -> bytes:
    return json.dumps({"timestamp": {"sec": sec, "nsec": 0}, "data": data,
                       "format": "jpeg"}).encode()


@pytest.mark.parametrize(("payload", "says"), [
    (b"[1, 2]", "a JSON list, expected an object"),
    (b'"frame"', "a JSON str, expected an object"),
    (b"{not json", "not JSON"),
    (_camera_msg("!!not base64!!"), "'data' is not base64"),
    (_camera_msg("AAAA", sec="soon"), "timestamp {'sec': 'soon', 'nsec': 0} is not"),
])
def test_replay_of_a_crafted_camera_message_is_one_line(tmp_path, capsys, payload, says) -> None:
    good = _camera_msg(_jpeg_b64(_frame(0)))
    rec = _camera_recording(tmp_path / "crafted.mcap", [good, payload])
    assert main_replay(rec, tmp_path / "out") == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"dipd: {rec}: camera message 2 (log time 1000 ns): {says}")


def main_replay(path: Path, out: Path) -> int:
    from dipd.cli import main

    return main(["replay", str(path), "--out", str(out)])


def test_an_image_declaring_a_huge_frame_is_refused_before_decoding(tmp_path, capsys) -> None:
    from dipd.recording.bounded_read import image_size

    jpeg = bytearray(cv2.imencode(".jpg", _frame(0, (64, 48)))[1].tobytes())
    assert image_size(bytes(jpeg)) == (64, 48)
    sof = jpeg.index(b"\xff\xc0")
    jpeg[sof + 5:sof + 9] = (60000).to_bytes(2, "big") * 2  # height, width: 3.6 G pixels
    assert image_size(bytes(jpeg)) == (60000, 60000)
    png = cv2.imencode(".png", _frame(0, (64, 48)))[1].tobytes()
    assert image_size(png) == (64, 48)
    bomb = _camera_msg(base64.b64encode(bytes(jpeg)).decode())
    rec = _camera_recording(tmp_path / "bomb.mcap", [bomb])
    assert main_replay(rec, tmp_path / "out") == 1
    assert capsys.readouterr().err == (f"dipd: {rec}: camera message 1 (log time 0 ns): a "
                                       "60000x60000 image (3600 MP), over the 67 MP limit\n")


def _chunked(path: Path, payload: bytes, declared: int, compression: str = "zstd") -> Path:
    """A dipd recording whose one chunk holds ``payload`` and declares ``declared`` bytes."""
    import zstandard
    from mcap.data_stream import RecordBuilder
    from mcap.records import Channel, Chunk, DataEnd, Footer, Header
    from mcap.writer import MCAP0_MAGIC

    b = RecordBuilder()
    Header(profile=PROFILE, library="crafted").write(b)
    Channel(id=1, topic=CAMERA_TOPIC, message_encoding="json", schema_id=0,
            metadata={}).write(b)
    data = zstandard.compress(payload) if compression == "zstd" else payload
    Chunk(message_start_time=0, message_end_time=0, uncompressed_size=declared,
          uncompressed_crc=0, compression=compression, data=data).write(b)
    DataEnd(data_section_crc=0).write(b)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(b)
    path.write_bytes(MCAP0_MAGIC + b.end() + MCAP0_MAGIC)
    return path


def test_chunks_are_decompressed_within_limits(tmp_path) -> None:
    from mcap.data_stream import RecordBuilder
    from mcap.records import Message

    from dipd.recording.bounded_read import MAX_CHUNK_BYTES

    b = RecordBuilder()
    Message(channel_id=1, sequence=0, log_time=0, publish_time=0,
            data=_camera_msg(_jpeg_b64(_frame(3)))).write(b)
    one = b.end()
    ok = _chunked(tmp_path / "ok.mcap", one, len(one))
    (frame,) = read_recording_frames(ok)
    assert frame.image is not None and frame.image.shape == (120, 160, 3)

    huge = _chunked(tmp_path / "huge.mcap", one, 1 << 40)  # declares a terabyte
    with pytest.raises(InputError, match=r"huge.mcap: chunk 1 declares 1048576 MiB of data, "
                                         r"over the 256 MiB limit"):
        list(read_recording_frames(huge))
    hidden = _chunked(tmp_path / "hidden.mcap", bytes(8 << 20), len(one))  # 8 MiB of zeros
    with pytest.raises(InputError, match=rf"hidden.mcap: chunk 1 decompresses to more than the "
                                         rf"{len(one)} bytes it declares"):
        list(read_recording_frames(hidden))
    # Opening it (its frame count and rate, read before any frame) is bounded too.
    from dipd.recording.mcap_file import recording_info

    with pytest.raises(InputError, match=r"hidden.mcap: chunk 1 decompresses to more than"):
        recording_info(hidden)
    assert recording_info(ok)[1] > 0
    odd = _chunked(tmp_path / "odd.mcap", one, len(one), compression="brotli")
    with pytest.raises(InputError, match="uses compression 'brotli'"):
        list(read_recording_frames(odd))
    assert MAX_CHUNK_BYTES < 1 << 30
