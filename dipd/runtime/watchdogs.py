"""The event loop's watchdogs, as pure decisions (like :class:`~dipd.runtime.link_supervisor.
LinkSupervisor`).

Every turn of the daemon's watchdog task (50 Hz) hands :meth:`Watchdogs.check` what the parts
show now (:class:`Reading`: the capture thread's beat, last frame and frozen picture, the last
processed frame, the stream's last tick) and does what the :class:`WatchdogVerdict` says (log,
telemetry, end the mission, a fault, systemd's ping); nothing here does I/O or reads a clock.
The rules:

* no frame for ``watchdog.frame_timeout_ms`` trips the frame watchdog once, until frames come
  again (the capture thread reopens the camera meanwhile);
* a picture that has not changed for ``watchdog.frozen_frame_ms`` (0: off) trips once, until it
  changes;
* a setpoint stream whose thread is gone, or which has not ticked for
  ``watchdog.stream_timeout_ms``, is a fault (the far end's failsafe would be all that is left);
* systemd's watchdog is pinged every half of its interval while each loop turns: the capture
  loop, perception (unless the camera is gone: a logged wait, not a hang to be killed and
  restarted for ever) and the stream (within four periods, at least 0.25 s).
"""

from __future__ import annotations

from dataclasses import dataclass

from dipd.config import WatchdogConfig


@dataclass(frozen=True)
class Reading:
    """What the parts show now (monotonic seconds)."""

    frame_wall: float  # the last frame's arrival (the capture thread)
    capture_beat: float  # the capture loop's last turn, also while it waits to reopen
    frozen_s: float  # how long the picture has not changed (0 while it changes)
    processed: float  # the last result the event loop received
    stream_alive: bool
    stream_tick: float  # the stream's last tick
    running: bool = True  # the threads run (a stopping daemon checks no stream)


@dataclass(frozen=True)
class WatchdogVerdict:
    """What one turn means; each trip and recovery is reported once, when it happens."""

    frames_lost: float | None = None  # the frame watchdog trips now: the frame's age
    frames_back: bool = False  # ... and frames came again
    frozen: float | None = None  # the frozen picture trips now: for how long
    frozen_over: bool = False  # ... and the picture changes again
    stream_fault: str = ""  # the stream is dead or late: why (a fault)
    ping: bool = False  # ping systemd's watchdog now


class Watchdogs:
    """See the module docstring."""

    def __init__(self, cfg: WatchdogConfig, rate_hz: float, ping_every_s: float | None) -> None:
        self.frame_timeout_s = cfg.frame_timeout_ms / 1e3
        self.frozen_limit_ms = cfg.frozen_frame_ms
        self.stream_limit_ms = cfg.stream_timeout_ms
        self.stream_stale_s = max(4 / rate_hz, 0.25)  # a ping needs the stream within this
        self.ping_every_s = ping_every_s  # None: systemd watches nothing
        self.frames_tripped = False
        self.frozen_tripped = False
        self._last_ping = 0.0

    def check(self, r: Reading, now: float) -> WatchdogVerdict:
        frames_lost, frames_back = self._frames(now - r.frame_wall)
        frozen, frozen_over = self._frozen(r.frozen_s)
        fault = self._stream(r, now)
        return WatchdogVerdict(frames_lost, frames_back, frozen, frozen_over, fault,
                               ping=not fault and self._ping(r, now))

    def _frames(self, age: float) -> tuple[float | None, bool]:
        if age > self.frame_timeout_s and not self.frames_tripped:
            self.frames_tripped = True
            return age, False
        if age <= self.frame_timeout_s and self.frames_tripped:
            self.frames_tripped = False
            return None, True
        return None, False

    def _frozen(self, frozen_s: float) -> tuple[float | None, bool]:
        if not self.frozen_limit_ms:
            return None, False
        if frozen_s * 1e3 > self.frozen_limit_ms and not self.frozen_tripped:
            self.frozen_tripped = True
            return frozen_s, False
        if frozen_s == 0.0 and self.frozen_tripped:
            self.frozen_tripped = False
            return None, True
        return None, False

    def _stream(self, r: Reading, now: float) -> str:
        if not r.running:
            return ""
        if not r.stream_alive:
            return "the setpoint stream thread is gone"
        stale_ms = (now - r.stream_tick) * 1e3
        if stale_ms > self.stream_limit_ms:
            return (f"the setpoint stream has not ticked for {stale_ms:.0f} ms "
                    f"(watchdog.stream_timeout_ms {self.stream_limit_ms})")
        return ""

    def _ping(self, r: Reading, now: float) -> bool:
        if self.ping_every_s is None or now - self._last_ping < self.ping_every_s:
            return False
        healthy = (now - r.capture_beat <= self.frame_timeout_s
                   and (self.frames_tripped or now - r.processed <= self.frame_timeout_s)
                   and now - r.stream_tick <= self.stream_stale_s)
        if healthy:
            self._last_ping = now
        return healthy
