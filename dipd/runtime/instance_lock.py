"""One dipd per camera and per thruster link: a lock file under /run/lock for each device.

Two dipd processes on one vehicle (the service, and one started by hand at the pool side) would
share the serial port and the camera: interleaved setpoints from two controllers, each
believing it is alone.  ``dipd run`` therefore takes an exclusive ``flock`` on one file per
device it will open, before the models load, and refuses to start with one line naming the
device and the holder when another process has it.

Why this shape:

* ``flock`` locks die with their process (a SIGKILL, the OOM killer), so a stale file never
  blocks a restart, and lock files are never deleted (deleting them is what makes lock files
  racy).
* ``/run/lock`` is the FHS place for device locks: world-writable with the sticky bit, on tmpfs.
  The file is made readable by all, because ``flock`` works on a read-only descriptor: a dipd
  run by a person still sees the lock the service's dynamic user holds, and the other way
  round.  The unit grants ``ReadWritePaths=/run/lock`` (``ProtectSystem=strict`` hides it).
* A device is named by its real path, so ``/dev/serial/by-id/…`` and ``/dev/ttyACM0`` are one.
* Where no lock can be taken at all (no ``/run/lock``: a laptop), dipd warns and runs: the lock
  protects a vehicle, it must not stop a developer.  ``$DIPD_LOCK_DIR`` moves the folder.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import logging
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from dipd.config import Config
from dipd.errors import DipdError

log = logging.getLogger(__name__)

LOCK_DIR_ENV = "DIPD_LOCK_DIR"
DEFAULT_LOCK_DIR = Path("/run/lock")
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


class InstanceLocked(DipdError):
    """Another process holds a device this dipd would open."""


@dataclass(frozen=True)
class Device:
    """Something only one dipd may drive: what it is, its name, the key that configures it."""

    what: str  # "camera" or "thruster link"
    name: str
    key: str

    @property
    def lock_name(self) -> str:
        name = os.path.realpath(self.name) if self.name.startswith("/") else self.name
        return f"dipd-{_UNSAFE.sub('_', name).strip('_')}.lock"


def devices(cfg: Config, *, link_only: bool = False) -> list[Device]:
    """The devices ``cfg`` opens; simulated, scripted and file sources and the fake link: none.

    ``link_only``: the thruster link alone (``safe-stop`` opens no camera)."""
    out = []
    if cfg.camera.source == "v4l2" and not link_only:
        out.append(Device("camera", cfg.camera.device, "camera.device"))
    link = cfg.link
    if link.type == "serial":
        out.append(Device("thruster link", link.serial.port, "link.serial.port"))
    elif link.type == "mavlink":
        out.append(Device("thruster link", link.mavlink.port, "link.mavlink.port"))
    elif link.type == "can" and link.can.interface != "virtual":
        out.append(Device("thruster link", f"{link.can.interface}:{link.can.channel}",
                          "link.can.channel"))
    return out


def lock_dir() -> Path:
    return Path(os.environ.get(LOCK_DIR_ENV) or DEFAULT_LOCK_DIR)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's (the service's dynamic user)
        return True
    return True


def _recorded_pid(fd: int) -> int | None:
    """The pid the holder wrote, if it is a live process (the writer may have been refused)."""
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return None
    return int(text) if text.isdigit() and _pid_alive(int(text)) else None


class DeviceLock:
    """An exclusive ``flock`` on one device's lock file, held until :meth:`release`."""

    def __init__(self, device: Device, directory: Path | None = None) -> None:
        self.device = device
        self.path = (directory or lock_dir()) / device.lock_name
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def _open(self) -> tuple[int, bool]:
        """The lock file's descriptor, and whether it is writable (to record our pid)."""
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except PermissionError:  # another user's file (sticky /run/lock): read-only will do
            return os.open(self.path, os.O_RDONLY | os.O_CLOEXEC), False
        with contextlib.suppress(OSError):  # readable by everyone, whatever the umask
            os.fchmod(fd, 0o644)
        return fd, True

    def acquire(self) -> bool:
        """Take the lock; :class:`InstanceLocked` if another process has it.

        False (with a warning) when no lock file can be opened at all: unprotected, not refused.
        """
        try:
            fd, writable = self._open()
        except OSError as exc:
            log.warning("cannot lock %s %s (%s: %s); a second dipd on it would not be refused",
                        self.device.what, self.device.name, self.path, exc.strerror or exc)
            return False
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            pid = _recorded_pid(fd)
            os.close(fd)
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                log.warning("cannot lock %s %s (%s: %s); a second dipd on it would not be "
                            "refused", self.device.what, self.device.name, self.path,
                            exc.strerror or exc)
                return False
            who = f"another dipd (pid {pid})" if pid is not None else "another process"
            raise InstanceLocked(
                f"{self.device.what} {self.device.name} ({self.device.key}) is in use by {who}, "
                f"lock {self.path}: stop it first (the service: sudo systemctl stop dipd)"
            ) from None
        if writable:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return True

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the last descriptor drops the flock
            self._fd = None


@contextlib.contextmanager
def hold_devices(cfg: Config, directory: Path | None = None, *,
                 link_only: bool = False) -> Iterator[list[DeviceLock]]:
    """Hold a lock on every device ``cfg`` opens for the ``with`` block; all or none."""
    locks: list[DeviceLock] = []
    try:
        for device in devices(cfg, link_only=link_only):
            lock = DeviceLock(device, directory)
            if lock.acquire():
                locks.append(lock)
        yield locks
    finally:
        for lock in locks:
            lock.release()
