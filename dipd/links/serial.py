"""The ``serial`` link: a raw thruster board speaking docs/protocol.md over a serial port.

All the protocol state (seq numbers, replay window, re-arming, health) lives in
:class:`dipd.links.protocol.HostSession`; this class only moves its bytes through pyserial,
never blocking for long: reads take what is waiting, writes give up after a short timeout
(a wedged USB adapter must not stall the control loop).  A device failure closes the device:
``open``/``send``/``arm``/``disarm`` raise :class:`LinkError` naming the port, and ``poll``
reports ``connected=False`` with the error instead of raising, so the daemon's health check goes
to neutral and reconnects with :meth:`close` then :meth:`open`.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from typing import Any

import serial

from dipd.config import LinkConfig
from dipd.control.setpoint import Setpoint
from dipd.links.base import FarEnd, LinkError, LinkStatus, ThrusterLink
from dipd.links.protocol import HostSession
from dipd.links.serial_write import write_all


class SerialLink(ThrusterLink):
    """ThrusterLink over pyserial; ``link.serial.port`` may be a device or a pyserial URL."""

    name = "serial"

    def __init__(self, cfg: LinkConfig, *, clock: Callable[[], float] = time.monotonic) -> None:
        self.cfg = cfg
        self.port = cfg.serial.port
        self._clock = clock
        self._ser: Any = None
        self._opens = 0
        self.last_error: str | None = None  # the last device failure, for status and logs
        # a write may take at most half a stream period: a stuck adapter is a failed write
        self.write_timeout_s = max(0.02, 0.5 / cfg.rate_hz)
        self.session = HostSession(
            cfg.serial.board_timeout_ms, health_timeout_s=cfg.health_timeout_ms / 1000.0
        )

    @property
    def is_open(self) -> bool:
        return self._ser is not None

    def open(self) -> None:
        if self._ser is not None:
            return
        ser = None
        try:
            ser = serial.serial_for_url(
                self.port,
                baudrate=self.cfg.serial.baud,
                timeout=0,
                write_timeout=self.write_timeout_s,
                exclusive=True,  # a second dipd (or a stray terminal) must not share the board
            )
            ser.reset_input_buffer()  # whatever was queued belongs to an earlier session
        except (serial.SerialException, OSError, ValueError) as exc:
            if ser is not None:
                with contextlib.suppress(Exception):
                    ser.close()
            raise LinkError(f"serial link {self.port}: cannot open: {exc}") from exc
        self._ser = ser
        self._opens += 1
        self.last_error = None
        self._write(self.session.reset(self._clock()))

    def close(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except (serial.SerialException, OSError) as exc:
                raise LinkError(f"serial link {self.port}: closing: {exc}") from exc

    def send(self, setpoint: Setpoint) -> None:
        self._write(self.session.setpoint(setpoint, self._clock()))

    def arm(self) -> None:
        self._write(self.session.arm(self._clock()))

    def disarm(self) -> None:
        self._write(self.session.disarm(self._clock()))

    def request_report(self) -> None:
        self._write(self.session.heartbeat(self._clock()))

    def far_end(self, status: LinkStatus, now: float, since: float) -> FarEnd:
        return self.session.far_end(since)

    def poll(self, now: float) -> LinkStatus:
        """Never raises: a failed device shows as ``connected=False`` (``detail["error"]``)."""
        if self._ser is not None:
            try:
                data = self._read()
                if data:
                    self.session.receive(data, now)
                beat = self.session.heartbeat_if_due(now)
                if beat:
                    self._write(beat)
            except LinkError as exc:
                self.last_error = str(exc)
        st = self.session.link_status(
            now, connected=self._ser is not None, reconnects=max(0, self._opens - 1)
        )
        st.detail["error"] = self.last_error
        return st

    # -- device --------------------------------------------------------------------------------

    def _read(self) -> bytes:
        try:
            # read(≥1) with timeout 0 returns at once, and reports a hung-up device (a pulled
            # USB cable, a closed pty) that in_waiting alone would hide
            return bytes(self._ser.read(max(1, self._ser.in_waiting)))
        except (serial.SerialException, OSError) as exc:
            raise self._fail(f"read failed: {exc}") from exc

    def _write(self, data: bytes) -> None:
        if self._ser is None:
            raise LinkError(f"serial link {self.port}: not open")
        try:
            write_all(self._ser, data, self.write_timeout_s)
        except serial.SerialTimeoutException as exc:
            raise self._fail(str(exc)) from exc
        except (serial.SerialException, OSError) as exc:
            raise self._fail(f"write failed: {exc}") from exc

    def _fail(self, what: str) -> LinkError:
        """Close a failed device at once, so later calls say "not open" instead of guessing."""
        ser, self._ser = self._ser, None
        if ser is not None:
            with contextlib.suppress(Exception):  # already gone; closing is best effort
                ser.close()
        self.last_error = f"serial link {self.port}: {what}"
        return LinkError(self.last_error)
