"""The one stop path: neutral, release, disarm only what dipd armed, then the far end's word.

ArduPilot keeps one ``AP_Arming::disarm(method)``; dipd keeps :func:`stop_link`.  The daemon's
final stop, ``dipd safe-stop`` (after a kill) and every test that ends a link go through it, so
the steps, their order and the wait cannot drift apart again (they once did: a safe-stop that
printed "disarmed" while the board dropped every frame of it as a replay).

What it reports is what the far end *said* after the stop began (a board's STATUS, an
autopilot's HEARTBEAT: :meth:`~dipd.links.base.ThrusterLink.far_end`), never what was written.
While the far end answers "not yet" (still armed, outputs not neutral), neutral and the disarm
go out again, once per such answer; while it says nothing, every :data:`RESEND_S`.  It blocks
at most :data:`CONFIRM_S` and returns as soon as everything asked for is confirmed.

Who decides what to ask for: the caller (:class:`StopPlan`), from :class:`~dipd.runtime.arming.
Arming` in the daemon and from the daemon's runtime note in ``safe-stop``.  Neutral and the
release go out only when dipd had control: an autopilot the pilot flies never hears a 1500
override from a stop.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from dipd.links.base import FarEnd, LinkStatus, ThrusterLink

#: The longest wait for the far end's word: an autopilot heartbeats at 1 Hz (two chances to see
#: one); a board answers within milliseconds.
CONFIRM_S = 2.0
#: How often neutral and the disarm go out again while the far end says nothing at all.
RESEND_S = 0.25
_POLL_S = 0.01


@dataclass(frozen=True)
class StopPlan:
    """What this stop sends: neutral and the release when dipd had control, the disarm only
    when dipd armed (a board only dipd drives: always)."""

    neutral: bool = True
    release: bool = False
    disarm: bool = False

    @property
    def empty(self) -> bool:
        return not (self.neutral or self.release or self.disarm)


@dataclass
class StopReport:
    """What was asked, what failed, and what the far end confirmed."""

    link: str
    plan: StopPlan
    far_end: FarEnd = field(default_factory=FarEnd)
    errors: list[str] = field(default_factory=list)
    status: LinkStatus | None = None  # the last poll: the daemon feeds it to Arming
    elapsed_s: float = 0.0

    @property
    def confirmed(self) -> bool:
        """The far end answered after the stop, and did not say it still drives or is armed
        (what it cannot report, a DroneCAN ESC's arming, it cannot deny)."""
        if self.plan.empty:
            return True
        f = self.far_end
        return f.heard and f.neutral is not False and \
            (not self.plan.disarm or f.disarmed is not False)

    @property
    def ok(self) -> bool:
        return self.confirmed and not self.errors

    def text(self) -> str:
        """One line for the log and for ``safe-stop``'s output."""
        if self.plan.empty:
            return f"{self.link}: nothing sent (dipd did not have control and had not armed it)"
        f, parts = self.far_end, []
        if self.plan.neutral:
            parts.append({True: "neutral (confirmed)", False: "NOT neutral"}.get(
                f.neutral, "neutral sent (the far end does not report it)"))
        if self.plan.release:
            parts.append("released")
        if self.plan.disarm:
            parts.append({True: "disarmed (confirmed)", False: "NOT disarmed"}.get(
                f.disarmed, "disarm sent (the far end does not report it)"))
        if not f.heard:
            parts.append(f"nothing heard from the far end in {self.elapsed_s:.1f} s")
        text = f"{self.link}: " + ", ".join(parts)
        return text + ("; " + "; ".join(self.errors) if self.errors else "")


def stop_link(link: ThrusterLink, plan: StopPlan, *, clock: Callable[[], float] = time.monotonic,
              confirm_s: float = CONFIRM_S, close: bool = True) -> StopReport:
    """Send ``plan``, wait (bounded) for the far end to confirm it, close; never raises.

    ``clock`` is the link's time base (``poll(now)``); the wait itself is bounded in real time.
    """
    report = StopReport(link.name, plan)
    start = time.monotonic()
    errors: dict[str, None] = {}  # ordered and without repeats: resends fail the same way

    def step(what: str, fn: Callable[[], object]) -> None:
        try:
            fn()
        except Exception as exc:  # keep going: the next step may still make it safe
            errors.setdefault(f"{what}: {exc}")

    def send() -> float:
        # The report is asked for before the disarm (a board answers a DISARM with a STATUS
        # anyway), and never right after one: a DISARM, then a HEARTBEAT is a new connection's
        # hello (docs/protocol.md §6), which a stop is not.  Its answer gives a new session
        # the board's numbering (§3).
        if plan.neutral:
            step("neutral", link.neutral)
        step("report", link.request_report)
        if plan.release:
            step("release", link.release)
        if plan.disarm:
            step("disarm", link.disarm)
        return clock()

    if not plan.empty:
        # What is already waiting predates the stop: taken now, it cannot pass for an answer.
        step("poll", lambda: link.poll(clock()))
        since = last_sent = send()
        last_sent_real = time.monotonic()
        while True:
            now = clock()
            try:
                report.status = link.poll(now)
            except Exception as exc:
                errors.setdefault(f"poll: {exc}")
                break
            report.far_end = link.far_end(report.status, now, since)
            if report.confirmed or time.monotonic() - start >= confirm_s:
                break
            latest = link.far_end(report.status, now, last_sent)
            not_yet = latest.heard and (latest.neutral is False or
                                        (plan.disarm and latest.disarmed is False))
            if not_yet or time.monotonic() - last_sent_real >= RESEND_S:
                last_sent, last_sent_real = send(), time.monotonic()
            time.sleep(_POLL_S)
    if close:
        step("close", link.close)
    report.errors = list(errors)
    report.elapsed_s = time.monotonic() - start
    return report
