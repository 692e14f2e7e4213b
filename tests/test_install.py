"""`make install` / `make uninstall` into a DESTDIR, and the unit as systemd reads it."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def make(target: str, destdir: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["make", "-C", str(ROOT), target, f"DESTDIR={destdir}", *extra],
        capture_output=True, text=True, timeout=600,
    )


def _under_home(path: str) -> bool:
    return any(path == d or path.startswith(d + "/") for d in ("/home", "/root"))


@pytest.mark.timeout(900)
def test_install_keeps_tuned_config_and_uninstall_removes_the_rest(tmp_path: Path) -> None:
    root = tmp_path / "root"
    r = make("install", root)
    assert r.returncode == 0, r.stderr
    unit = root / "etc/systemd/system/dipd.service"
    conf = root / "etc/dipd/dipd.yaml"
    python = root / "opt/dipd/venv/bin/python"
    shipped = (ROOT / "config/dipd.yaml").read_text()
    assert unit.is_file() and conf.read_text() == shipped
    assert (root / "opt/dipd/share/dipd.yaml.default").read_text() == shipped  # uninstall's key
    # The staged venv already names its final home in its scripts and the unit's paths.
    assert (root / "opt/dipd/venv/bin/dipd").read_text().startswith("#!/opt/dipd/venv/bin/py")
    assert "ExecStart=/opt/dipd/venv/bin/dipd run --config /etc/dipd/dipd.yaml" in \
        unit.read_text()
    assert subprocess.run([str(python), "-m", "dipd.cli", "check-config", str(conf)],
                          capture_output=True, timeout=120).returncode == 0
    # The service (DynamicUser=, ProtectHome=) must be able to run that interpreter: a copy,
    # not a link, of a Python that lives outside /home and /root.
    assert not python.is_symlink() and not python.resolve().is_relative_to(Path.home())
    home = (root / "opt/dipd/venv/pyvenv.cfg").read_text().split("home = ")[1].split()[0]
    assert not _under_home(home), home
    models = list((root / "opt/dipd/venv/share/dipd/models").iterdir())
    assert {p.name for p in models} >= {"NOTICE", "pose_detection.onnx", "pose_landmark_full.onnx"}

    conf.write_text(conf.read_text().replace("kp: 1.2", "kp: 1.5"))  # the user tunes a gain
    # Reinstalled: the half of `make install` that writes the unit and the config (the venv
    # half, pip, would cost another half minute and never touches the config).
    rules = make("install", root, "-pn").stdout  # make's own reading of the Makefile
    assert re.search(r"^install: .*\binstall-files\b", rules, re.M), "install-files not in install"
    unit.write_text("stale")
    r = make("install-files", root)
    assert r.returncode == 0 and "kept the existing" in r.stdout
    assert "kp: 1.5" in conf.read_text()
    assert "ExecStart=/opt/dipd/venv/bin/dipd run" in unit.read_text()  # the unit is renewed

    r = make("uninstall", root)
    assert r.returncode == 0, r.stderr
    assert not unit.exists() and not (root / "opt/dipd").exists()
    assert conf.exists() and "differs from the shipped default" in r.stdout

    # An untouched config leaves with the rest. Staged as install leaves it (checked above)
    # rather than by a third install, which would cost half a minute of pip.
    fresh = tmp_path / "fresh"
    (fresh / "opt/dipd/share").mkdir(parents=True)
    (fresh / "etc/dipd").mkdir(parents=True)
    shutil.copy(ROOT / "config/dipd.yaml", fresh / "opt/dipd/share/dipd.yaml.default")
    shutil.copy(ROOT / "config/dipd.yaml", fresh / "etc/dipd/dipd.yaml")
    r = make("uninstall", fresh)
    assert r.returncode == 0, r.stderr
    assert not (fresh / "etc/dipd").exists() and not (fresh / "opt/dipd").exists()


def test_install_refuses_an_interpreter_in_a_home_folder(tmp_path: Path) -> None:
    if not _under_home(sys.base_prefix):
        pytest.skip(f"this Python ({sys.base_prefix}) is not under /home or /root")
    r = make("install", tmp_path, f"INSTALL_PYTHON={sys.executable}")
    assert r.returncode != 0 and "cannot see: use a system Python" in r.stdout + r.stderr
    assert not (tmp_path / "opt").exists()


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not here")
def test_install_refuses_a_dangerous_prefix(tmp_path: Path) -> None:
    r = subprocess.run(["make", "-C", str(ROOT), "uninstall", f"DESTDIR={tmp_path}", "PREFIX=/"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and "refusing PREFIX='/'" in r.stdout + r.stderr


def test_install_honours_prefix_in_the_unit(tmp_path: Path) -> None:
    r = subprocess.run(
        ["make", "-C", str(ROOT), "-n", "install", f"DESTDIR={tmp_path}", "PREFIX=/srv/dipd"],
        capture_output=True, text=True, timeout=60,
    )
    assert r.returncode == 0 and 's#/opt/dipd#/srv/dipd#g' in r.stdout


def test_unit_passes_systemd_analyze_verify(tmp_path: Path) -> None:
    # verify insists that ExecStart's binary exists: point it at this checkout's dipd.
    dipd = Path(sys.executable).with_name("dipd")
    text = (ROOT / "systemd/dipd.service").read_text().replace("/opt/dipd/venv/bin/dipd",
                                                               str(dipd))
    unit = tmp_path / "dipd.service"
    unit.write_text(text)
    r = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and "dipd.service" not in r.stderr, r.stderr


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not here")
def test_unit_exposure_stays_low() -> None:
    r = subprocess.run(["systemd-analyze", "security", "--offline=yes",
                        str(ROOT / "systemd/dipd.service")], capture_output=True, text=True,
                       timeout=60)
    line = [ln for ln in r.stdout.splitlines() if "Overall exposure level" in ln]
    assert line, r.stdout + r.stderr
    exposure = float(line[0].split(":")[1].split()[0])
    assert exposure <= 2.5, line[0]  # 3.8 before the syscall filter, IP deny and ProtectProc


def test_unit_has_what_the_vehicle_needs() -> None:
    text = (ROOT / "systemd/dipd.service").read_text()
    for line in ("Type=notify", "WatchdogSec=", "Restart=on-failure", "DevicePolicy=closed",
                 "DeviceAllow=char-video4linux rw", "DeviceAllow=char-ttyUSB rw",
                 "DeviceAllow=char-ttyACM rw", "KillSignal=SIGTERM", "WatchdogSignal=SIGTERM",
                 "ExecStopPost=/opt/dipd/venv/bin/dipd safe-stop", "RuntimeDirectory=dipd",
                 "SystemCallFilter=@system-service", "IPAddressDeny=any", "ProtectProc=invisible",
                 "MemoryMax=", "TasksMax=", "TimeoutStartSec="):
        assert line in text, line
    assert "PrivateDevices=yes" not in text  # it would hide the camera and serial ports
