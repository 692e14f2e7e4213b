"""The interface every thruster link implements.

The daemon calls :meth:`ThrusterLink.send` at a fixed rate (``link.rate_hz``) whether or not the
setpoint changed, because every board and autopilot on the vehicle falls back to neutral when
the stream stops: that fall-back is the last line of safety when dipd itself dies.  Calls are
synchronous and short (a serial write, a CAN frame); the daemon runs them off its event loop.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

from dipd.control.setpoint import NEUTRAL, Setpoint
from dipd.errors import DipdError


class LinkError(DipdError):
    """The link cannot be opened or has failed (device gone, write error)."""


@dataclass
class LinkStatus:
    """Health and counters of a link, for watchdogs, telemetry and tests."""

    connected: bool = False
    armed: bool = False
    last_rx_age_s: float | None = None  # since the last ack/heartbeat/status from the far end
    sent: int = 0  # setpoints sent
    received: int = 0  # valid messages received
    dropped: int = 0  # malformed/corrupt/replayed messages received and discarded
    reconnects: int = 0
    detail: dict[str, object] = field(default_factory=dict)  # backend-specific figures
    # What an autopilot's own HEARTBEAT says (None from a board, or before the first one):
    # the human's arming and mode, which dipd obeys and never overrides.
    vehicle_armed: bool | None = None
    mode: int | None = None
    # Since the ground station's last HEARTBEAT / pilot input (MANUAL_CONTROL) seen on this
    # link; None: never seen.
    gcs_age_s: float | None = None
    pilot_input_age_s: float | None = None


@dataclass(frozen=True)
class FarEnd:
    """What the far end itself reported after a given moment; None: it cannot tell that.

    The stop path (:mod:`dipd.runtime.stop_path`) counts a stop as made only from this, never
    from what was sent: a write that "succeeded" may have been dropped as a replay.
    """

    heard: bool = False  # anything from the far end since then
    neutral: bool | None = None  # its outputs are neutral (a board's STATUS)
    disarmed: bool | None = None  # it says disarmed (a board's STATUS, an autopilot's HEARTBEAT)


class ThrusterLink(abc.ABC):
    """A connection to whatever turns setpoints into thrust."""

    name: str = "link"
    # Whether setpoints stream in every state.  A dedicated board wants neutral all the time;
    # an autopilot shared with a pilot and a ground station must only hear from dipd while dipd
    # holds control (an endless override stream would fight the pilot's joystick and hide the
    # loss of the ground station from the autopilot's failsafe).
    streams_when_idle: bool = True
    # Whether a human arms the far end (an autopilot with a pilot) rather than dipd (a board
    # that only dipd drives).  See :class:`dipd.runtime.arming.Arming`.
    pilot_arms: bool = False

    @abc.abstractmethod
    def open(self) -> None:
        """Open the device and say hello; raise :class:`LinkError` naming the device."""

    @abc.abstractmethod
    def send(self, setpoint: Setpoint) -> None:
        """Send one setpoint now (called at the stream rate)."""

    @abc.abstractmethod
    def poll(self, now: float) -> LinkStatus:
        """Read what the far end sent (non-blocking) and return the link's health.

        ``now`` is the caller's monotonic time in seconds.
        """

    @abc.abstractmethod
    def arm(self) -> None:
        """Allow thrust (autopilots and boards that have an armed state)."""

    @abc.abstractmethod
    def disarm(self) -> None:
        """Forbid thrust."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the device.  Callers stop it first: :func:`dipd.runtime.stop_path.stop_link`."""

    def neutral(self) -> None:
        """Send neutral now."""
        self.send(NEUTRAL)

    def release(self) -> None:  # noqa: B027 - optional: only an autopilot has a pilot
        """Hand the controls back to the pilot (an autopilot's RC overrides); boards: nothing."""

    def request_report(self) -> None:  # noqa: B027 - optional: a board that reports on demand
        """Ask the far end to report its state now (a board's HEARTBEAT → STATUS)."""

    def far_end(self, status: LinkStatus, now: float, since: float) -> FarEnd:
        """What the far end reported at or after ``since`` (``status`` is ``poll(now)``'s).

        This default knows only that something was heard; links whose far end reports its
        outputs or its arming say more.
        """
        age = status.last_rx_age_s
        return FarEnd(heard=status.connected and age is not None and now - age >= since - 1e-9)
