"""Link health and reconnects, as pure decisions (like :class:`~dipd.runtime.arming.Arming`).

The daemon feeds every :class:`~dipd.links.base.LinkStatus` to :meth:`LinkSupervisor.observe`
and does what the answer says (log, telemetry, end the mission, start a reconnect on the link's
thread); nothing here does I/O or reads a clock.  The rules:

* healthy: the far end has answered on this connection, within ``link.health_timeout_ms``;
* a healthy link that stops answering ends the mission at once (``lost``);
* "link silent" is declared once per episode (``alarm``): when a healthy link goes quiet, when
  the link is not connected, or when a fresh connection has heard nothing for the timeout;
* reconnects follow the same backoff as the camera's (:class:`~dipd.sources.camera.Reopener`):
  the first ``link.reconnect_backoff_s`` after the alarm, then doubling up to
  :data:`RECONNECT_MAX_S`, one at a time, until the far end answers again.
"""

from __future__ import annotations

from dataclasses import dataclass

from dipd.config import LinkConfig
from dipd.links.base import LinkStatus
from dipd.sources.camera import Reopener

RECONNECT_MAX_S = 5.0


@dataclass(frozen=True)
class LinkVerdict:
    """What one status means; each flag is true once, at the moment it happens."""

    healthy: bool
    answering: bool = False  # healthy again (or for the first time)
    resolved: bool = False  # ... and a "link silent" episode is over
    lost: bool = False  # a healthy link stopped answering: end the mission
    alarm: str = ""  # "link silent" declared now: what was (not) heard
    reconnect: bool = False  # start a reconnect now


class LinkSupervisor:
    """See the module docstring."""

    def __init__(self, cfg: LinkConfig, now: float) -> None:
        self.timeout_s = cfg.health_timeout_ms / 1e3
        self._backoff = Reopener(cfg.reconnect_backoff_s, RECONNECT_MAX_S, clock=self._now)
        self._t = now
        self.ok = False  # healthy: the far end has answered recently (nothing heard: no)
        self.alarm = False  # a "link silent" episode has been declared
        self.reconnecting = False
        self._opened_at = now

    def _now(self) -> float:
        return self._t  # the backoff runs on the statuses' clock

    def healthy(self, status: LinkStatus) -> bool:
        """The far end has answered on this connection, recently enough."""
        if not status.connected or status.detail.get("heard") is False:
            return False
        age = status.last_rx_age_s
        return age is not None and age <= self.timeout_s

    def observe(self, status: LinkStatus, now: float) -> LinkVerdict:
        self._t = now
        if self.healthy(status):
            if self.ok:
                return LinkVerdict(True)
            self.ok = True
            self._backoff.succeeded()
            resolved, self.alarm = self.alarm, False
            return LinkVerdict(True, answering=True, resolved=resolved)
        was_ok, self.ok = self.ok, False
        alarm = ""
        grace_over = now - self._opened_at > self.timeout_s
        if not self.alarm and (was_ok or grace_over or not status.connected):
            self.alarm = True
            age = status.last_rx_age_s
            alarm = ("nothing heard since it opened" if age is None or
                     status.detail.get("heard") is False else f"last reply {age:.2f} s ago")
            self._backoff.lost()
        reconnect = self.alarm and not self.reconnecting and self._backoff.due()
        if reconnect:
            self.reconnecting = True
            self._backoff.failed()  # the next attempt, should this one not bring it back
        return LinkVerdict(False, lost=was_ok, alarm=alarm, reconnect=reconnect)

    def reconnected(self, now: float, ok: bool) -> float:
        """A reconnect ended (``ok``: the link opened); the wait before the next attempt."""
        self._t = now
        self.reconnecting = False
        if ok:
            self._opened_at = now
        return self._backoff.seconds_left()
