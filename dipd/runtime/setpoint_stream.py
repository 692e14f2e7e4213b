"""The setpoint stream: setpoints to the link on a fixed schedule, in a thread of its own.

Every board and autopilot on the vehicle falls back to neutral when the stream stops, so it
goes on whether or not the setpoint changes.  A thread rather than an event-loop task: the
schedule then depends only on the OS timer and the GIL (its switch interval is shortened at
start), not on whatever the loop is busy with.  Link calls from elsewhere (arm, disarm, the
stop) take the same lock; a reconnect only flags the link as closed under it (:attr:`closed`)
and reopens it outside, while the stream ticks on and leaves the link alone.

A new observation need not wait for the next tick: :meth:`nudge` sends it at once, rate-bounded:
one early send per new observation, at least :data:`MIN_GAP_S` after the previous send (a burst
of observations waits that long, never floods the link), none when the tick is due within
:data:`EARLY_SKIP_S`.  So the frame → setpoint latency loses the wait for the tick (up to a
period) and the link hears at most ``link.rate_hz`` plus the camera's frame rate.  (One early
send a period, the first bound tried, left one frame in three waiting for the tick at 30 fps
and 20 Hz: a p99 of 33 ms against 14 ms for the frame's result.)  The scheduled sends alone are
the fixed-rate stream the jitter figures measure.

What to send is the daemon's (:class:`Command`, asked on every send); the stream owns the
schedule, the hand-back of a link that streams only while dipd has control (neutral, then the
release, once, when control ends) and the timing figures.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from dipd.control.setpoint import Setpoint
from dipd.links.base import LinkError, LinkStatus, ThrusterLink
from dipd.runtime.stats import Stats

log = logging.getLogger(__name__)

EARLY_SKIP_S = 0.002  # the tick is this close: it carries the observation itself
MIN_GAP_S = 0.005  # an early send leaves at least this long after the previous send
RESYNC_PERIODS = 5  # this far behind (a suspended process): start the schedule again


@dataclass(frozen=True)
class Command:
    """What the daemon wants on the wire now."""

    setpoint: Setpoint
    frame_t: float | None  # capture time of the observation behind ``setpoint`` (None: none)
    in_control: bool  # dipd holds control: APPROACH or its neutral tail
    pilot_hands: bool = False  # the pilot is on the sticks: no neutral override at hand-back


@dataclass
class StreamHooks:
    """Where the stream reports, from its own thread (the daemon posts them to its loop)."""

    command: Callable[[float], Command]
    status: Callable[[LinkStatus, float], None]  # every poll (and connected=False while closed)
    link_error: Callable[[LinkError], None]
    fault: Callable[[BaseException], None]
    control: Callable[[bool], None]  # dipd's control began or ended (the runtime note)
    sent: Callable[[Setpoint, float], None]  # every send, for telemetry


class SetpointStream:
    """The stream thread; see the module docstring."""

    def __init__(self, link: ThrusterLink, lock: threading.Lock, rate_hz: float, hooks:
                 StreamHooks, stats: Stats, *, overrun_ms: float,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.link = link
        self.lock = lock
        self.period = 1.0 / rate_hz
        self.hooks = hooks
        self.stats = stats
        self.overrun_s = overrun_ms / 1e3
        self.clock = clock
        self.in_control = False  # control counts as handed back only once the release went out
        self.closed = False  # set (under the lock) by a reconnect: touch nothing meanwhile
        self.last_tick = clock()
        self._last_send = -float("inf")  # any send, scheduled or early
        self._pending = False  # a new observation is waiting for MIN_GAP_S to pass
        self._measured_t: float | None = None  # the observation whose latency was taken
        # A bare lock, held while nothing is new: waiting on it is one C call with a timeout,
        # as cheap as time.sleep (a threading.Event's Python-level wait cost jitter, measured).
        self._nudged = threading.Lock()
        self._nudged.acquire()
        self._running = threading.Event()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> None:
        self._running.set()
        self._thread = threading.Thread(target=self._run, name="dipd-stream", daemon=True)
        self._thread.start()

    def stop(self, timeout: float) -> None:
        """Stop ticking (nothing follows the caller's final neutral); joined within timeout."""
        self._running.clear()
        self.nudge()
        if self._thread is not None:
            self._thread.join(timeout)

    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def nudge(self) -> None:
        """A new observation: send it now if the rate bound allows (any thread)."""
        with contextlib.suppress(RuntimeError):  # already nudged
            self._nudged.release()

    # ------------------------------------------------------------------ the thread

    def _run(self) -> None:
        next_t = self.clock()
        try:
            while self._running.is_set():
                now = self.clock()
                wake = next_t
                if self._pending:  # an observation waits for the gap after the last send
                    wake = min(wake, self._last_send + MIN_GAP_S)
                if wake > now and self._nudged.acquire(timeout=wake - now):
                    self._pending = True  # a new observation before the tick
                    continue
                now = self.clock()
                if now < next_t:
                    self._early(now, next_t)
                    continue
                self._pending = False  # the tick carries the newest observation
                self.tick(now, next_t)
                next_t += self.period
                if now - next_t > RESYNC_PERIODS * self.period:
                    next_t = now + self.period
        except Exception as exc:  # any error here is a fault: the watchdog would see it late
            self.hooks.fault(exc)

    def _early(self, now: float, next_t: float) -> None:
        if not self._pending:
            return
        if not self._running.is_set() or next_t - now < EARLY_SKIP_S:
            self._pending = False
            return  # the tick is about due anyway
        if now - self._last_send < MIN_GAP_S:
            return  # the rate bound: sent just now; the loop wakes when the gap has passed
        self._pending = False
        cmd = self.hooks.command(now)
        if cmd.in_control and cmd.frame_t is not None and cmd.frame_t != self._measured_t:
            self._turn(now, cmd, scheduled=False)

    def tick(self, now: float, due: float) -> None:
        """One scheduled turn (tests drive it directly with their own clock)."""
        late = now - due
        self.stats.tick_lateness_ms.append(late * 1e3)
        if late > self.overrun_s:
            self.stats.overruns += 1
            log.debug("setpoint tick %.1f ms late", late * 1e3)
        self.last_tick = now
        self._turn(now, self.hooks.command(now), scheduled=True)

    def _turn(self, now: float, cmd: Command, *, scheduled: bool) -> None:
        stream = self.link.streams_when_idle or cmd.in_control
        # A link that streams only while dipd has control hands the channels back when it ends.
        release = self.in_control and not cmd.in_control and not self.link.streams_when_idle
        t_lock = self.clock()
        try:
            with self.lock:
                t_in = self.clock()
                if self.closed:
                    self.hooks.status(LinkStatus(connected=False), now)
                    return
                if stream:
                    self.link.send(cmd.setpoint)
                elif release:
                    # Neutral, then the channels back to the pilot: without a radio ArduSub
                    # keeps a released channel's last value (measured on its SITL).  Not with
                    # the pilot's hands on the sticks: a 1500 would hold them.
                    if not cmd.pilot_hands:
                        self.link.neutral()
                    self.link.release()
                sent = self.clock()
                status = self.link.poll(sent)
        except LinkError as exc:
            # Control is not counted as handed back until neutral and the release went out:
            # the next tick tries them again (after the reconnect, on an autopilot link that
            # sends nothing while idle, nothing else would).
            self.hooks.link_error(exc)
            return
        if scheduled:
            self.stats.lock_wait_ms.append((t_in - t_lock) * 1e3)
            self.stats.link_call_ms.append((self.clock() - t_in) * 1e3)
        if cmd.in_control != self.in_control:
            self.hooks.control(cmd.in_control)
        self.in_control = cmd.in_control
        if stream:
            self._last_send = sent
            self.stats.setpoints += 1
            if scheduled:
                self.stats.send_times.append(sent)
            else:
                self.stats.early_setpoints += 1
            if cmd.frame_t is not None and cmd.frame_t != self._measured_t:
                # Capture of the frame → its setpoint on the wire (first send only).
                self._measured_t = cmd.frame_t
                self.stats.frame_to_setpoint_ms.append((sent - cmd.frame_t) * 1e3)
            self.hooks.sent(cmd.setpoint, now)
        self.hooks.status(status, sent)
