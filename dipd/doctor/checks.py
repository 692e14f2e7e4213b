"""``dipd doctor``: is this vehicle fit to dive?  One line per check, an exit code to act on.

At the pool side nobody wants to read a traceback or wait on a hung device, so every check runs
in its own thread with a time limit, and whatever goes wrong inside one (an exception, a stuck
driver) becomes a ``FAIL`` line naming it.  The verdicts:

* ``PASS``: checked and fine;
* ``WARN``: dipd can start, but something is not as configured (a preferred execution provider
  is missing, the camera is slow, the unit is not enabled, the disk is filling up);
* ``FAIL``: do not start until fixed; the line says what to do.

Exit code: 0 when nothing failed (warnings allowed), 1 when a check failed, 2 when the
configuration itself is invalid (nothing else is checked: every other check depends on it).

Safety: the link check opens the link and only polls it.  It never arms and never sends a
setpoint; the only traffic is what the link's own ``poll`` sends to keep a connection alive
(the serial board's HEARTBEAT, ArduSub's companion HEARTBEAT, DroneCAN NodeStatus).  The
autopilot check (MAVLink only) reads ArduSub's failsafe parameters and compares them with the
config (:mod:`dipd.doctor.autopilot`).  Neither opens the link while dipd is running (it would
steal the daemon's bytes, or duplicate its CAN node id): :func:`dipd_running` asks
``systemctl is-active dipd`` where systemctl exists, and looks for another ``dipd run``
process in /proc; either one makes both checks a WARN that says so.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TextIO

from dipd.config import Config, ConfigError, load_config, resolve_config_path
from dipd.doctor.result import CheckResult, result_of

# Every check doctor knows, in the order it runs them; ``config`` always runs first.
CHECKS: tuple[str, ...] = ("config", "models", "providers", "camera", "link", "autopilot",
                           "unit", "disk")

DEFAULT_UNIT_PATH = Path("/etc/systemd/system/dipd.service")
DISK_WARN_BYTES = 1_000_000_000  # one mission of decimated JPEG frames is tens of MB
DISK_FAIL_BYTES = 100_000_000
CAMERA_WARN_RATIO = 0.8  # below this fraction of camera.fps the pipeline is starved
FIRST_FRAME_GRACE_S = 1.0  # cameras take a moment to stream after opening
SYSTEMCTL_TIMEOUT_S = 5.0
TRT_BUILD_TIMEOUT_S = 900.0  # the first TensorRT engine build on a Jetson takes minutes
LINK_POLL_S = 0.02
AUTOPILOT_TIMEOUT_S = 3.0  # for all parameters; ArduSub answers each within milliseconds
ACTIVE_STATES = ("active", "activating", "deactivating", "reloading", "refreshing")

DESCRIPTION = (
    "Check this vehicle before a dive: the configuration, the models and their sha256 against "
    "models/NOTICE, the onnxruntime execution providers (which one each model really runs on, "
    "and its warm-up time), the camera (opens and delivers frames "
    "at camera.fps), the thruster link (answers within link.health_timeout_ms; never armed, no "
    "setpoint sent; not opened while dipd runs), on MAVLink the autopilot's failsafe "
    "parameters (FS_PILOT_INPUT, FS_PILOT_TIMEOUT, RC_OVERRIDE_TIME, SYSID_MYGCS/MAV_GCS_SYSID) "
    "against the config, the systemd unit (installed and enabled) and free disk space for "
    "recordings. Prints one PASS/WARN/FAIL line per check; every check is time-limited. "
    "Exit 0: safe to start (warnings allowed); 1: a check failed; 2: the configuration is "
    "invalid."
)
HELP = ("check the vehicle before a dive (config, models, providers, camera, link, autopilot, "
        "unit, disk)")


def run_bounded(name: str, fn: Callable[[], CheckResult], timeout_s: float) -> CheckResult:
    """Run ``fn`` in a daemon thread; an exception or overrun becomes a FAIL, never a hang.

    A check that overruns is left running in the background (a driver call cannot be
    interrupted); doctor exits anyway, and the process exit releases the device.
    """
    box: list[CheckResult] = []
    errors: list[BaseException] = []

    def target() -> None:
        try:
            box.append(fn())
        except BaseException as exc:  # every failure must become a line, never a traceback
            errors.append(exc)

    t = threading.Thread(target=target, name=f"dipd-doctor-{name}", daemon=True)
    t.start()
    t.join(timeout_s)
    if t.is_alive():
        return CheckResult(name, "FAIL", f"did not finish within {timeout_s:.1f} s",
                           "the device or driver is hanging; replug it or reboot, then rerun")
    if errors:
        exc = errors[0]
        return CheckResult(name, "FAIL", f"check raised {type(exc).__name__}: {exc}",
                           "report this with the line above")
    return box[0]


# --------------------------------------------------------------------------------------------
# The checks
# --------------------------------------------------------------------------------------------


def check_models(cfg: Config) -> CheckResult:
    """Each pose model exists and has the sha256 NOTICE records: a bad copy fails here, dry."""
    from dipd.errors import ModelError
    from dipd.perception.models import resolve_models_dir, verify_model

    r = result_of("models")
    models_dir = resolve_models_dir(cfg.pose.models_dir)
    fix = ("copy the models and their NOTICE from the dipd release into pose.models_dir (or "
           "empty it for the bundled models); regenerate with `make models`")
    if not models_dir.is_dir():
        return r("FAIL", f"models directory {models_dir} not found", fix)
    notice = models_dir / "NOTICE"
    names = [cfg.pose.detector_model, cfg.pose.landmark_model]
    problems = []
    for name in names:
        try:
            verify_model(models_dir / name, notice)
        except ModelError as exc:
            problems.append(str(exc))
    if problems:
        return r("FAIL", "; ".join(problems), fix)
    found = f"{', '.join(names)} in {models_dir} match {notice.name}"
    if cfg.gate.type == "ssd":
        ssd = Path(cfg.gate.ssd.model).expanduser()
        if not ssd.is_file():
            return r("FAIL", f"{found}, but the SSD gate model {ssd} is not found",
                     "give an existing ONNX file in gate.ssd.model (or set gate.type: pose)")
        found += f"; SSD gate {ssd} present (no NOTICE hash for a user's model)"
    if not cfg.pose.runtime.verify_hashes:
        return r("WARN", f"{found}, but pose.runtime.verify_hashes is off",
                 "set pose.runtime.verify_hashes: true so a corrupt copy is refused at start")
    return r("PASS", found)


def load_models_timed(cfg: Config) -> list[tuple[str, list[str], float, float]]:
    """Each pose model as the daemon loads it: (file, providers it runs on, warm-up ms, then ms).

    The warm-up is the first inference, where TensorRT builds its engine (or reads it from
    ``trt_engine_cache_path``); the second is what a frame costs afterwards.
    """
    import numpy as np

    from dipd.perception.pose import open_models

    out = []
    for model in open_models(cfg.pose):
        warm = model.warm_up()
        t0 = time.perf_counter()
        model.run(np.zeros(model.input_shape, dtype=model.input_dtype))
        out.append((model.path.name, list(model.providers), warm,
                    (time.perf_counter() - t0) * 1e3))
    return out


def providers_timeout_s(cfg: Config) -> float:
    """Long enough for what the first load does: a TensorRT engine build takes minutes."""
    trt = "TensorrtExecutionProvider" in cfg.pose.runtime.providers
    return TRT_BUILD_TIMEOUT_S if trt else 60.0


def check_providers(cfg: Config) -> CheckResult:
    """Which provider each model really runs on, and its warm-up; CPU fallback is a WARN.

    onnxruntime may list a provider yet fail to start it (CUDA libraries missing): only a
    loaded session says what runs, so the models are loaded here exactly as the daemon does.
    """
    import onnxruntime as ort

    from dipd.errors import ModelError
    from dipd.perception.models import choose_providers

    r = result_of("providers")
    wanted = list(cfg.pose.runtime.providers)
    available = list(ort.get_available_providers())
    missing = [p for p in wanted if p not in available]
    have = ", ".join(available) or "none"
    if "CPUExecutionProvider" not in available:
        return r("FAIL", f"{', '.join(missing)} missing and no CPUExecutionProvider (have: "
                 f"{have})", "reinstall onnxruntime (onnxruntime-gpu on a Jetson) in dipd's venv")
    try:
        loaded = load_models_timed(cfg)
    except ModelError as exc:
        return r("FAIL", str(exc), "dipd doctor --check models says more; see docs/jetson.md "
                 "for the provider's libraries")
    best = choose_providers(wanted, available)[0]
    runs = "; ".join(f"{name} on {provs[0] if provs else '?'} (warm-up {warm:.0f} ms, then "
                     f"{then:.1f} ms)" for name, provs, warm, then in loaded)
    found = f"{runs}; onnxruntime {ort.__version__}"
    fallen = [name for name, provs, _w, _t in loaded if not provs or provs[0] != best]
    if missing or fallen:
        why = []
        if missing:
            why.append(f"{', '.join(missing)} not available here (have: {have})")
        if fallen:
            why.append(f"{best} did not start for {', '.join(fallen)}")
        return r("WARN", f"{'; '.join(why)}; {found}",
                 "install the onnxruntime build with that provider and its libraries (CUDA, "
                 "cuDNN, TensorRT: docs/jetson.md), or drop it from pose.runtime.providers")
    return r("PASS", found)


def _named(what: str, message: str) -> str:
    """``message`` prefixed with ``what``, unless it already names the device."""
    device = what.rsplit(" ", 1)[-1]
    return message if device in message else f"{what}: {message}"


def _camera_what(cfg: Config) -> str:
    c = cfg.camera
    if c.source == "v4l2":
        where = c.device
    elif c.source in ("file", "script"):
        where = c.path
    else:
        return "simulated scene"
    return f"{c.source} {where}"


def check_camera(cfg: Config, seconds: float) -> CheckResult:
    """Open the configured source, read for ``seconds``, compare the rate with camera.fps."""
    from dipd.sources.camera import CameraError, EndOfStream
    from dipd.sources.factory import make_camera

    r = result_of("camera")
    what = _camera_what(cfg)
    fix = ("check the cable and camera.device (ls /dev/video*; is another process using it?)"
           if cfg.camera.source == "v4l2" else "check camera.source and camera.path")
    try:
        cam = make_camera(cfg.camera)
        cam.open()
    except CameraError as exc:
        return r("FAIL", _named(what, str(exc)), fix)
    try:
        frames: list[tuple[float, tuple[int, ...]]] = []  # (capture time, image shape)
        start = time.monotonic()
        deadline = start + seconds + FIRST_FRAME_GRACE_S
        ended = False
        while True:
            now = time.monotonic()
            if now >= deadline:
                break
            try:
                frame = cam.read(min(0.25, deadline - now))
            except EndOfStream:
                ended = True
                break
            except CameraError as exc:
                return r("FAIL", _named(what, f"lost after {len(frames)} frame(s): {exc}"), fix)
            if frame is None:
                continue
            if not frames:  # measure for ``seconds`` from the first frame
                deadline = time.monotonic() + seconds
            frames.append((frame.t, frame.image.shape))
    finally:
        cam.close()
    if not frames:
        return r("FAIL", f"{what}: opened but no frame within "
                 f"{seconds + FIRST_FRAME_GRACE_S:.1f} s", fix)
    want = cfg.camera.fps
    span = frames[-1][0] - frames[0][0]
    if len(frames) < 2 or span <= 0:
        return r("WARN", f"{what}: only {len(frames)} frame(s) in {seconds:.1f} s, rate "
                 f"unmeasurable (want {want:g} fps)", "rerun with more --seconds; " + fix)
    fps = (len(frames) - 1) / span
    h, w = frames[-1][1][:2]
    found = f"{what}: {len(frames)} frames, {fps:.1f} fps (want {want:g}), {w}x{h}"
    if ended:
        found += ", end of the file reached"
    if fps < CAMERA_WARN_RATIO * want:
        return r("WARN", found + f": below {CAMERA_WARN_RATIO:.0%} of camera.fps",
                 "lower camera.fps or the resolution, try camera.fourcc MJPG, or use a USB 3 "
                 "port")
    if (w, h) != (cfg.camera.width, cfg.camera.height):
        return r("WARN", found + f", not the configured {cfg.camera.width}x{cfg.camera.height}",
                 "set camera.width/height to a size the camera offers (v4l2-ctl "
                 "--list-formats-ext)")
    return r("PASS", found)


def _link_what(cfg: Config) -> str:
    link = cfg.link
    if link.type == "serial":
        return f"serial link {link.serial.port}"
    if link.type == "mavlink":
        return f"mavlink link {link.mavlink.port}"
    if link.type == "can":
        return f"can link {link.can.interface}:{link.can.channel}"
    return "fake link"


def _link_fix(cfg: Config) -> str:
    kind = cfg.link.type
    if kind == "serial":
        return "check the board's power and cable, link.serial.port and link.serial.baud"
    if kind == "mavlink":
        return ("check the Pixhawk's power and cable, link.mavlink.port and baud, and that "
                "ArduSub is running")
    if kind == "can":
        return ("check the CAN wiring and termination, `ip link show` for the interface, "
                "link.can.bitrate and the ESCs' power")
    return "check link.type"


def check_link(cfg: Config) -> CheckResult:
    """Open the link and poll until the far end is heard; never arm, never send a setpoint."""
    from dipd.links.base import LinkError
    from dipd.links.factory import make_link

    r = result_of("link")
    what = _link_what(cfg)
    fix = _link_fix(cfg)
    timeout_s = cfg.link.health_timeout_ms / 1000.0
    link = make_link(cfg)
    try:
        start = time.monotonic()
        try:
            link.open()
        except LinkError as exc:
            return r("FAIL", _named(what, str(exc)), fix)
        deadline = time.monotonic() + timeout_s
        status = None
        while True:
            now = time.monotonic()
            try:
                status = link.poll(now)
            except LinkError as exc:
                return r("FAIL", _named(what, str(exc)), fix)
            error = status.detail.get("error")
            if not status.connected:
                return r("FAIL", f"{what}: lost while polling: {error or 'disconnected'}", fix)
            if status.last_rx_age_s is not None and status.detail.get("heard") is not False:
                ms = (now - start) * 1000.0
                return r("PASS", f"{what}: answered within {ms:.0f} ms (received "
                         f"{status.received}, dropped {status.dropped}); not armed, no setpoint "
                         "sent")
            if now >= deadline:
                break
            time.sleep(min(LINK_POLL_S, max(0.0, deadline - now)))
        return r("FAIL", f"{what}: no reply within {cfg.link.health_timeout_ms} ms "
                 f"(link.health_timeout_ms; dropped {status.dropped} bad message(s))", fix)
    finally:
        with contextlib.suppress(LinkError):  # the verdict stands; a dead device may not close
            link.close()


def dipd_running() -> str | None:
    """Why the link must not be opened now (dipd holds it), or None.

    ``systemctl is-active dipd`` where systemctl exists (the service), then /proc for another
    ``dipd run`` process of any user this one may see (a daemon started by hand, from SSH).
    """
    systemctl = shutil.which("systemctl")
    if systemctl is not None:
        try:
            proc = subprocess.run([systemctl, "is-active", "dipd"], capture_output=True,
                                  text=True, timeout=SYSTEMCTL_TIMEOUT_S, check=False)
            state = (proc.stdout.strip().splitlines() or [""])[0]
            if state in ACTIVE_STATES:
                return f"dipd.service is {state} (systemctl is-active dipd)"
        except subprocess.TimeoutExpired:
            return (f"systemctl is-active dipd did not answer within "
                    f"{SYSTEMCTL_TIMEOUT_S:.0f} s: dipd.service may be running")
    pids = dipd_run_pids()
    return f"a dipd run process (pid {pids[0]}) is running" if pids else None


def dipd_run_pids() -> list[int]:
    """Other ``dipd run`` processes (console script or ``-m dipd.cli``) this user can see."""
    me = os.getpid()
    proc = Path("/proc")
    if not proc.is_dir():
        return []
    pids = []
    for entry in proc.iterdir():
        if not entry.name.isdigit() or int(entry.name) == me:
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        args = [a.decode(errors="replace") for a in argv if a]
        for i, arg in enumerate(args):
            if arg == "dipd" or arg.endswith("/dipd") or arg == "dipd.cli":
                command = next((a for a in args[i + 1:] if not a.startswith("-")), None)
                if command == "run":  # the subcommand, not a file that happens to be named so
                    pids.append(int(entry.name))
                break
    return sorted(pids)


def _busy(name: str, why: str) -> CheckResult:
    return CheckResult(name, "WARN", f"not checked: {why}; opening the link would steal the "
                       "daemon's bytes", "stop dipd first (sudo systemctl stop dipd), then rerun")


def check_autopilot(cfg: Config) -> CheckResult:
    """ArduSub's FS_PILOT_*, RC_OVERRIDE_TIME and GCS id against the config (MAVLink only)."""
    from dipd.doctor.autopilot import judge, read_params

    r = result_of("autopilot")
    what = _link_what(cfg)
    try:
        params = read_params(cfg, AUTOPILOT_TIMEOUT_S)
    except Exception as exc:  # pymavlink raises what the OS or pyserial raised
        return r("FAIL", _named(what, f"cannot open: {exc}"), _link_fix(cfg))
    if not params:
        return r("FAIL", f"{what}: no PARAM_VALUE within {AUTOPILOT_TIMEOUT_S:g} s",
                 _link_fix(cfg))
    return judge(cfg, params)


def check_unit(unit_path: Path) -> CheckResult:
    """The unit file is installed and enabled, so dipd comes back after a reboot or a crash."""
    r = result_of("unit")
    if not unit_path.is_file():
        return r("WARN", f"{unit_path} not installed (dipd must be started by hand)",
                 "sudo make install, then sudo systemctl enable dipd")
    systemctl = shutil.which("systemctl")
    if systemctl is None:
        return r("WARN", f"{unit_path} installed; systemctl not found, enabled state unknown",
                 "run on the vehicle itself, with systemd")
    try:
        proc = subprocess.run(
            [systemctl, "is-enabled", "dipd"], capture_output=True, text=True,
            timeout=SYSTEMCTL_TIMEOUT_S, check=False,
        )
    except subprocess.TimeoutExpired:
        return r("WARN", f"{unit_path} installed; systemctl is-enabled dipd did not answer "
                 f"within {SYSTEMCTL_TIMEOUT_S:.0f} s", "check systemd (systemctl status)")
    state = (proc.stdout.strip() or proc.stderr.strip() or f"exit {proc.returncode}")
    state = state.splitlines()[0]
    if proc.returncode == 0 and state == "enabled":
        return r("PASS", f"{unit_path} installed and enabled")
    return r("WARN", f"{unit_path} installed; systemctl is-enabled dipd: {state}",
             "sudo systemctl daemon-reload && sudo systemctl enable dipd")


def _human(n: float) -> str:
    """Decimal units, as disk vendors and ``df -H`` count."""
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000:
            return f"{n:.0f} {unit}" if unit in ("B", "kB") else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} TB"


def check_disk(cfg: Config, recordings_dir: Path | None) -> CheckResult:
    """Free space where recordings and telemetry go: a full disk loses the dive's record."""
    r = result_of("disk")
    if recordings_dir is not None:
        target, what = Path(recordings_dir), "recordings"
    elif cfg.record.enabled:
        target, what = Path(cfg.record.dir).expanduser(), "recordings"
    elif cfg.telemetry.path:
        from dipd.recording.telemetry import is_folder_path

        tele = Path(cfg.telemetry.path).expanduser()  # a folder of per-run files, or one file
        target, what = (tele if is_folder_path(tele) else tele.parent), "telemetry"
    else:
        target, what = Path.cwd(), "working directory"
    probe = target.absolute()
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent  # not created yet: it will live on its nearest existing parent
    where = f"{what} {target}" + ("" if probe == target.absolute() else f" (on {probe})")
    try:
        free = shutil.disk_usage(probe).free
    except PermissionError:  # the unit's StateDirectory is private to its DynamicUser
        return r("WARN", f"{where} cannot be looked into by this user",
                 "run dipd doctor with sudo to check the service's folders")
    found = f"{_human(free)} free for {where}"
    fix = "free space or point the recordings elsewhere (another disk, an SD card)"
    if not os.access(probe, os.W_OK):
        if os.geteuid() != 0:  # the service runs as its own user: this one's rights prove nothing
            return r("WARN", found + "; not writable by this user",
                     "run dipd doctor with sudo to check it as the service would")
        return r("FAIL", found + "; not writable",
                 "fix its owner or permissions, or point the recordings elsewhere")
    if free < DISK_FAIL_BYTES:
        return r("FAIL", found + f", below {_human(DISK_FAIL_BYTES)}", fix)
    if free < DISK_WARN_BYTES:
        return r("WARN", found + f", below {_human(DISK_WARN_BYTES)}", fix)
    return r("PASS", found)


# --------------------------------------------------------------------------------------------
# The command
# --------------------------------------------------------------------------------------------


def _load(config_path: str | None) -> tuple[Config, str]:
    """The configuration doctor checks, and a line saying where it came from."""
    path = resolve_config_path(config_path)
    if path is None:
        return Config(), ("no file given, $DIPD_CONFIG unset, /etc/dipd/dipd.yaml absent: "
                          "the built-in defaults")
    return load_config(path), f"{path}: valid"


def run_checks(
    cfg: Config,
    names: Iterable[str],
    *,
    seconds: float,
    unit_path: Path,
    recordings_dir: Path | None,
    on_result: Callable[[CheckResult], None] | None = None,
    running: Callable[[], str | None] | None = None,
) -> list[CheckResult]:
    """The checks ``names`` (in :data:`CHECKS` order), each bounded; ``on_result`` streams them.

    ``running`` says why the link is busy (None: free; default :func:`dipd_running`); asked
    once, before the link is opened.
    The autopilot check runs only on a MAVLink link.
    """
    link_s = cfg.link.health_timeout_ms / 1000.0
    wanted = set(names)
    busy = (running or dipd_running)() if wanted & {"link", "autopilot"} else None
    plan: dict[str, tuple[Callable[[], CheckResult], float]] = {
        "models": (lambda: check_models(cfg), 60.0),
        "providers": (lambda: check_providers(cfg), providers_timeout_s(cfg)),
        "camera": (lambda: check_camera(cfg, seconds), 2 * seconds + FIRST_FRAME_GRACE_S + 10.0),
        "link": ((lambda: _busy("link", busy)) if busy else (lambda: check_link(cfg)),
                 link_s + 10.0),
        "autopilot": ((lambda: _busy("autopilot", busy)) if busy
                      else (lambda: check_autopilot(cfg)), AUTOPILOT_TIMEOUT_S + 10.0),
        "unit": (lambda: check_unit(unit_path), SYSTEMCTL_TIMEOUT_S + 5.0),
        "disk": (lambda: check_disk(cfg, recordings_dir), 10.0),
    }
    if cfg.link.type != "mavlink":
        del plan["autopilot"]
    results = []
    for name in CHECKS:
        if name in plan and name in wanted:
            fn, limit = plan[name]
            res = run_bounded(name, fn, limit)
            results.append(res)
            if on_result is not None:
                on_result(res)
    return results


def doctor_main(
    config_path: str | None,
    *,
    seconds: float = 3.0,
    checks: set[str] | None = None,
    unit_path: Path = DEFAULT_UNIT_PATH,
    recordings_dir: Path | None = None,
    out: TextIO = sys.stdout,
    running: Callable[[], str | None] | None = None,
) -> int:
    """Run the checks and print one line each; 0 safe to start, 1 a failure, 2 bad config.

    ``checks`` picks names from :data:`CHECKS` (None: all); the config is always checked, since
    every other check reads it.  ``seconds`` is how long the camera is measured.
    """
    unknown = set(checks or ()) - set(CHECKS)
    if unknown:
        raise ValueError(f"unknown doctor check(s) {sorted(unknown)}; known: {', '.join(CHECKS)}")
    if seconds <= 0:
        raise ValueError(f"seconds must be positive, got {seconds}")

    def emit(res: CheckResult) -> None:
        print(res.line(), file=out, flush=True)

    try:
        cfg, where = _load(config_path)
    except ConfigError as exc:
        issues = exc.issues
        emit(CheckResult("config", "FAIL", f"{len(issues)} problem(s), nothing else checked",
                         "correct the lines below (dipd check-config FILE)"))
        for issue in issues:
            print(f"      {issue}", file=out)
        print("dipd doctor: NOT safe to start: the configuration is invalid", file=out,
              flush=True)
        return 2
    emit(CheckResult("config", "PASS", where))
    results = run_checks(
        cfg, CHECKS if checks is None else checks, seconds=seconds, unit_path=unit_path,
        recordings_dir=recordings_dir, on_result=emit, running=running,
    )
    fails = sum(r.verdict == "FAIL" for r in results)
    warns = sum(r.verdict == "WARN" for r in results)
    if fails:
        print(f"dipd doctor: NOT safe to start: {fails} failed, {warns} warning(s)", file=out,
              flush=True)
        return 1
    tail = f" ({warns} warning(s))" if warns else ""
    print(f"dipd doctor: safe to start{tail}", file=out, flush=True)
    return 0


__all__ = [
    "CHECKS",
    "DESCRIPTION",
    "HELP",
    "CheckResult",
    "check_autopilot",
    "check_camera",
    "check_disk",
    "check_link",
    "check_models",
    "check_providers",
    "check_unit",
    "dipd_run_pids",
    "dipd_running",
    "doctor_main",
    "run_bounded",
    "run_checks",
]
