"""MAVLink link to ArduSub: RC channel overrides, as on the real LoCO (DESIGN §2).

ArduSub mixes the body axes itself, so this link sends axes, not thruster commands: one
``RC_CHANNELS_OVERRIDE`` per :meth:`MavlinkLink.send`, with an explicit axis → channel map.

Facts that shape it (ArduSub / MAVLink common.xml):

* PWM = ``pwm_neutral + round(sign · cmd · pwm_range)``, clamped symmetrically to
  ``[neutral − range, neutral + range]`` and always into 1100–1900 µs.
* Signs: ArduSub's channel 5 (forward) and 4 (yaw) rise for forward and for a clockwise turn,
  like dipd's surge and yaw; channel 3 (throttle) rises to **ascend**, but dipd's heave > 0 is
  *down*, so heave is negated (:data:`AXIS_SIGN`).
* Channels we do not drive are sent as ``UINT16_MAX`` (65535) = "ignore this field" for every
  channel.  ``0`` *releases* channels 1–8 back to the pilot (for 9–18, 0 also means ignore and
  ``UINT16_MAX − 1`` releases): :meth:`MavlinkLink.release` sends that for the driven channels
  when dipd hands control back, so no 1500 µs stays in force until ``RC_OVERRIDE_TIME``.
* ArduSub takes overrides only from its GCS system id (``SYSID_MYGCS``, default 255; newer
  firmware ``MAV_GCS_SYSID``) and treats each accepted override as pilot input
  (``FS_PILOT_TIMEOUT``) *and* as a sign of life of the GCS.  Its GCS failsafe also counts any
  HEARTBEAT from that system id, whatever its type.  Our heartbeat therefore carries type
  ``MAV_TYPE_ONBOARD_CONTROLLER`` / ``MAV_AUTOPILOT_INVALID`` and the companion identity
  (``mavlink.system_id`` / ``component_id``, 191); the overrides may be sent from another system
  id (``override_system_id``) so the heartbeat never impersonates the GCS.
* Arming is ``COMMAND_LONG(MAV_CMD_COMPONENT_ARM_DISARM)``: :meth:`arm` / :meth:`disarm` send
  it and return at once; the ``COMMAND_ACK`` is collected, retried (bounded) and reported in
  ``status.detail["command"]``; :meth:`wait_command` blocks, bounded, for callers that may block
  (CLI, shutdown, tests).  Whether to arm at all is not this class's business: the pilot arms
  (:mod:`dipd.runtime.arming`).  ``status.vehicle_armed`` and ``status.mode`` are the
  autopilot's own HEARTBEAT, never our guess.
* The ground station: its HEARTBEAT (system ``override_system_id`` = ``SYSID_MYGCS``, any
  component but ours) and its pilot input (``MANUAL_CONTROL`` with a deflected stick or a
  button) are tracked as ``status.gcs_age_s`` / ``status.pilot_input_age_s``.
* Bytes are read and parsed by a reader thread of the link's own, at most ``RX_BUDGET`` bytes
  between yields, so a flooded line never holds the setpoint stream's lock; :meth:`poll` only
  takes a snapshot.  A failed read or write marks the link down until it is reopened.

pymavlink keeps global state (``MAVLINK20`` in the environment, a module-level dialect).  The
link uses mavutil only to open the device and encodes/decodes with its own MAVLink 2
``ardupilotmega`` instances, so it neither reads nor changes that global state.
"""

from __future__ import annotations

import contextlib
import os
import select
import socket
import stat
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from dipd.config import LinkConfig, MavlinkLinkConfig
from dipd.control.setpoint import Setpoint
from dipd.links.base import FarEnd, LinkError, LinkStatus, ThrusterLink
from dipd.links.serial_write import write_all

UINT16_MAX = 65535
CHANNEL_IGNORE = UINT16_MAX  # "ignore this field" on every channel, 1–18
CHANNEL_RELEASE_1_8 = 0  # back to the RC radio, channels 1–8 (never sent by this link)
CHANNEL_RELEASE_9_18 = UINT16_MAX - 1  # back to the RC radio, channels 9–18 (never sent)
N_CHANNELS = 18
PWM_MIN = 1100
PWM_MAX = 1900

#: dipd axis sign → ArduSub channel direction (heave > 0 is down, ArduSub's throttle up is up).
AXIS_SIGN: dict[str, int] = {"surge": 1, "yaw": 1, "heave": -1}

ACK_RETRY_S = 0.5  # resend an unanswered COMMAND_LONG after this long
ACK_TRIES = 3  # sends in all before the command counts as timed out
_READ_CHUNK = 4096
RX_BUDGET = 16384  # bytes parsed by the reader thread before it yields the GIL
_RX_WAIT_S = 0.02  # the reader's longest wait for bytes (bounds how fast it notices a close)
TCP_LINGER_S = 0.2  # reading before a TCP close, so the last words are taken (see close)
MANUAL_CONTROL_FULL = 1000  # MANUAL_CONTROL axes are −1000..1000 (z: 0..1000, 500 = neutral)
#: The longest a ``tcp:`` open may take: one connect attempt (the daemon's backoff retries).
TCP_CONNECT_S = 1.0
WRITE_TIMEOUT_S = 0.1  # a serial autopilot with no room for this long has stopped reading


def pwm_for(cmd: float, neutral: int, pwm_range: int, sign: int = 1) -> int:
    """One axis command in [−1, 1] → PWM µs, clamped symmetrically and into 1100–1900."""
    if cmd != cmd:  # NaN never reaches a thruster
        cmd = 0.0
    cmd = max(-1.0, min(1.0, cmd))
    pwm = neutral + round(sign * cmd * pwm_range)
    lo = max(PWM_MIN, neutral - pwm_range)
    hi = min(PWM_MAX, neutral + pwm_range)
    return max(lo, min(hi, pwm))


def axis_channels(m: MavlinkLinkConfig) -> dict[str, int]:
    """The 1-based RC channel of each axis; raises :class:`LinkError` on a bad map."""
    chans = {"surge": m.surge_channel, "yaw": m.yaw_channel, "heave": m.heave_channel}
    if len(set(chans.values())) != len(chans):
        raise LinkError(f"mavlink {m.port}: two axes share one RC channel: {chans}")
    for axis, ch in chans.items():
        if not 1 <= ch <= N_CHANNELS:
            raise LinkError(f"mavlink {m.port}: {axis}_channel {ch} is not in 1..{N_CHANNELS}")
    return chans


def override_values(sp: Setpoint, m: MavlinkLinkConfig) -> list[int]:
    """The 18 ``chanN_raw`` fields for ``sp``: driven axes in PWM, the rest ``UINT16_MAX``."""
    values = [CHANNEL_IGNORE] * N_CHANNELS
    for axis, ch in axis_channels(m).items():
        values[ch - 1] = pwm_for(getattr(sp, axis), m.pwm_neutral, m.pwm_range, AXIS_SIGN[axis])
    return values


def release_values(m: MavlinkLinkConfig) -> list[int]:
    """The 18 fields that hand dipd's channels back to the pilot and leave the rest alone."""
    values = [CHANNEL_IGNORE] * N_CHANNELS
    for ch in axis_channels(m).values():
        values[ch - 1] = CHANNEL_RELEASE_1_8 if ch <= 8 else CHANNEL_RELEASE_9_18
    return values


def is_pilot_input(msg: Any, threshold: float) -> bool:
    """A MANUAL_CONTROL with a stick off centre by more than ``threshold`` or a button held."""
    limit = threshold * MANUAL_CONTROL_FULL
    z_off = msg.z - MANUAL_CONTROL_FULL / 2  # ArduSub's throttle: 0..1000, 500 holds depth
    return (max(abs(msg.x), abs(msg.y), abs(msg.r), abs(z_off)) > limit
            or bool(getattr(msg, "buttons", 0)) or bool(getattr(msg, "buttons2", 0)))


class _BoundedTcp(mavutil.mavtcp):
    """mavutil's TCP client with one connect attempt, bounded by :data:`TCP_CONNECT_S`.

    mavutil's own retries sleep a second each inside ``open()`` (about 5 s against a peer that
    refuses), and a peer that drops the SYN blocks the connect for the kernel's timeout
    (minutes): a reconnect must not hang the link's thread that long.
    """

    def do_connect(self) -> None:
        try:
            self.port = socket.create_connection(self.destination_addr, timeout=TCP_CONNECT_S)
        except OSError as exc:
            raise LinkError(f"mavlink tcp:{self.destination_addr[0]}:{self.destination_addr[1]}: "
                            f"cannot connect within {TCP_CONNECT_S:g} s: {exc}") from exc
        self.port.setblocking(False)
        self.port.set_inheritable(False)
        self.port.setsockopt(socket.SOL_TCP, socket.TCP_NODELAY, 1)


def connect_bounded(device: str, **kw: Any) -> Any:
    """``mavutil.mavlink_connection``, except that a ``tcp:`` open is bounded (see above)."""
    if device.startswith("tcp:"):
        return _BoundedTcp(device[len("tcp:"):], source_system=kw.get("source_system", 255),
                           source_component=kw.get("source_component", 0))
    return mavutil.mavlink_connection(device, **kw)


@dataclass
class CommandState:
    """An arm/disarm request and what became of it."""

    arm: bool
    state: str = "pending"  # pending | accepted | rejected | timeout
    tries: int = 0
    sent_at: float = 0.0
    result: int | None = None  # MAV_RESULT of the ACK
    result_name: str | None = None

    @property
    def done(self) -> bool:
        return self.state != "pending"

    def as_dict(self) -> dict[str, object]:
        return {"arm": self.arm, "state": self.state, "tries": self.tries,
                "result": self.result, "result_name": self.result_name}


class _Writer:
    """The file the MAVLink encoders write to: raises instead of printing, never blocks long.

    mavutil's own ``write`` swallows serial errors (it prints "Device is dead"); the daemon
    needs an exception to reconnect, and ``on_fail`` marks the link down until it is reopened.
    """

    def __init__(self, conn: Any, port: str, on_fail: Callable[[], None]) -> None:
        self.conn = conn
        self.port = port
        self.on_fail = on_fail

    def write(self, buf: bytes | bytearray) -> None:
        ser = getattr(self.conn, "port", None)
        try:
            if isinstance(self.conn, mavutil.mavserial):
                write_all(ser, bytes(buf), WRITE_TIMEOUT_S)
            else:
                self.conn.write(bytes(buf))
        except Exception as exc:  # pyserial raises SerialException/SerialTimeoutException
            self.on_fail()
            raise LinkError(f"mavlink {self.port}: write failed: {exc}") from exc


class MavlinkLink(ThrusterLink):
    """ArduSub over MAVLink 2: RC overrides, a companion heartbeat, arm/disarm with acks.

    ``override_system_id`` is the system id the overrides come from (ArduSub's
    ``SYSID_MYGCS``); ``None`` takes ``link.mavlink.override_system_id`` when the config has that
    key, else ``link.mavlink.system_id``.  ``clock`` times heartbeats sent from :meth:`send`
    and command retries started outside :meth:`poll`; use the same time base as ``poll(now)``.
    """

    name = "mavlink"
    streams_when_idle = False  # see ThrusterLink: overrides only while dipd holds control
    pilot_arms = True  # a pilot and a ground station share this vehicle

    def __init__(
        self,
        cfg: LinkConfig,
        *,
        override_system_id: int | None = None,
        clock: Callable[[], float] = time.monotonic,
        connect: Callable[..., Any] = connect_bounded,
    ) -> None:
        self.cfg = cfg
        self.m = cfg.mavlink
        if override_system_id is None:
            override_system_id = getattr(self.m, "override_system_id", None) or self.m.system_id
        if not 1 <= override_system_id <= 255:
            raise LinkError(f"mavlink {self.m.port}: override system id {override_system_id}")
        self.override_system_id = int(override_system_id)
        self._clock = clock
        self._connect = connect
        self._channels = axis_channels(self.m)
        if not PWM_MIN <= self.m.pwm_neutral <= PWM_MAX:
            raise LinkError(
                f"mavlink {self.m.port}: pwm_neutral {self.m.pwm_neutral} is outside "
                f"{PWM_MIN}..{PWM_MAX}"
            )
        period = 1.0 / cfg.rate_hz
        if period * 3 > self.m.pilot_timeout_s:
            raise LinkError(
                f"mavlink {self.m.port}: link.rate_hz {cfg.rate_hz} leaves fewer than three "
                f"overrides per FS_PILOT_TIMEOUT ({self.m.pilot_timeout_s} s): the autopilot "
                "would fail safe between setpoints"
            )
        self._warnings: list[str] = []
        if cfg.health_timeout_ms < 2500:
            self._warnings.append(
                f"health_timeout_ms {cfg.health_timeout_ms} < 2500: ArduSub heartbeats come at "
                "1 Hz, so a healthy autopilot may look dead unless it streams other messages"
            )
        if self.override_system_id == self.m.system_id:
            self._warnings.append(
                f"heartbeat and overrides share system id {self.m.system_id}: ArduSub takes "
                "overrides only from SYSID_MYGCS, and then counts this heartbeat as the GCS's"
            )
        self._conn: Any = None
        self._mav: Any = None  # companion identity: heartbeat, commands, parsing
        self._pilot: Any = None  # override identity (same object when the ids agree)
        self._status = LinkStatus()
        self._last_hb_sent: float | None = None
        self._ap_last_rx: float | None = None  # any message from the autopilot
        self._ap_last_hb: float | None = None
        self._ap_info: dict[str, object] = {}
        self._command: CommandState | None = None
        self._seq: dict[tuple[int, int], int] = {}
        self._seq_lost = 0
        self._garbage_bytes = 0
        self._last_pwm: list[int] | None = None
        self._statustext: str | None = None
        self._hb_armed: bool | None = None  # the autopilot's HEARTBEAT, never our guess
        self._mode: int | None = None
        self._gcs_last_hb: float | None = None
        self._pilot_last_input: float | None = None
        # The reader thread and the stream thread share the parsed state under this lock.
        self._lock = threading.RLock()
        self._reader: threading.Thread | None = None
        self._rx_error: LinkError | None = None
        self._failed = False  # a read or write failed: down until the next open()

    # ---------------------------------------------------------------------------- lifecycle

    def open(self) -> None:
        """Open the device, take over the encoders, send a first heartbeat."""
        port = self.m.port
        with contextlib.suppress(OSError):
            if stat.S_ISREG(os.stat(port).st_mode):  # mavutil would read it as a log file
                raise LinkError(f"mavlink {port}: is a regular file, not a serial device")
        try:
            conn = self._connect(
                port, baud=self.m.baud, source_system=self.m.system_id,
                source_component=self.m.component_id, autoreconnect=False,
            )
        except LinkError:
            raise
        except Exception as exc:
            raise LinkError(f"mavlink {port}: cannot open: {exc}") from exc
        ser = getattr(conn, "port", None)
        if isinstance(conn, mavutil.mavserial) and ser is not None:
            ser.write_timeout = WRITE_TIMEOUT_S  # a peer that stops reading must not hang us
        writer = _Writer(conn, port, self._mark_failed)
        self._mav = mavlink2.MAVLink(writer, srcSystem=self.m.system_id,
                                     srcComponent=self.m.component_id)
        self._mav.robust_parsing = True
        if self.override_system_id == self.m.system_id:
            self._pilot = self._mav
        else:
            self._pilot = mavlink2.MAVLink(writer, srcSystem=self.override_system_id,
                                           srcComponent=self.m.component_id)
        conn.mav = self._mav  # nothing in mavutil may parse with its v1 default
        conn.WIRE_PROTOCOL_VERSION = "2.0"
        conn.first_byte = False
        with self._lock:
            self._conn = conn
            self._ap_last_rx = None  # health counts only what this connection hears
            self._hb_armed = self._mode = None
            self._rx_error = None
            self._failed = False
            self._status.connected = True
            self._status.detail["port"] = port
        self._reader = threading.Thread(target=self._read_loop, args=(conn,),
                                        name="dipd-mavlink-rx", daemon=True)
        self._reader.start()
        self._heartbeat(self._clock())

    def close(self) -> None:
        """Drain what is written (so a last neutral/disarm gets out), then release the device."""
        with self._lock:
            conn, self._conn = self._conn, None
            self._status.connected = False
        reader, self._reader = self._reader, None
        if reader is not None and reader is not threading.current_thread():
            reader.join(4 * _RX_WAIT_S + 0.5)  # it checks self._conn between reads
        if conn is None:
            return
        ser = getattr(conn, "port", None)
        if isinstance(conn, mavutil.mavserial) and ser is not None:
            with contextlib.suppress(Exception):
                ser.flush()
        elif isinstance(conn, mavutil.mavtcp):
            _drain_socket(conn, TCP_LINGER_S)
        try:
            conn.close()
        except Exception as exc:
            raise LinkError(f"mavlink {self.m.port}: close failed: {exc}") from exc

    # ---------------------------------------------------------------------------- commands

    def send(self, setpoint: Setpoint) -> None:
        """One RC_CHANNELS_OVERRIDE for ``setpoint`` (and our heartbeat when it is due)."""
        self._require_open()
        values = override_values(setpoint, self.m)
        msg = self._pilot.rc_channels_override_encode(
            self.m.target_system, self.m.target_component, *values
        )
        self._send(self._pilot, msg)
        self._last_pwm = values
        self._status.sent += 1
        self._heartbeat_if_due(self._clock())

    def release(self) -> None:
        """Give dipd's channels back to the pilot now (0 on 1–8, ``UINT16_MAX − 1`` on 9–18)."""
        self._require_open()
        msg = self._pilot.rc_channels_override_encode(
            self.m.target_system, self.m.target_component, *release_values(self.m)
        )
        self._send(self._pilot, msg)
        self._last_pwm = None

    def arm(self) -> None:
        """Ask the autopilot to arm; the ACK arrives through :meth:`poll`."""
        self._start_command(True)

    def disarm(self) -> None:
        """Ask the autopilot to disarm; the ACK arrives through :meth:`poll`."""
        self._start_command(False)

    def wait_command(self, timeout_s: float = 2.0) -> CommandState | None:
        """Block (bounded) until the last arm/disarm request is answered or gives up."""
        deadline = time.monotonic() + timeout_s
        while self._command is not None and not self._command.done:
            if time.monotonic() >= deadline:
                break
            self.poll(self._clock())
            time.sleep(min(0.01, max(0.0, deadline - time.monotonic())))
        return self._command

    def far_end(self, status: LinkStatus, now: float, since: float) -> FarEnd:
        """The autopilot's own HEARTBEAT at or after ``since``: heard, and whether it is armed.

        ArduSub does not echo the overrides it applies on this link, so neutral is unknown.
        """
        age = status.detail.get("heartbeat_age_s")
        if not status.connected or not isinstance(age, (int, float)) or \
                now - age < since - 1e-9:
            return FarEnd()
        return FarEnd(heard=True, disarmed=None if status.vehicle_armed is None
                      else not status.vehicle_armed)

    # ---------------------------------------------------------------------------- polling

    def poll(self, now: float) -> LinkStatus:
        """The autopilot as the reader thread last heard it; command retries and heartbeat."""
        with self._lock:
            err = self._rx_error
            if err is not None:
                self._rx_error = None  # raised once; the link stays down until reopened
                raise err
            if self._conn is not None and not self._failed:
                self._retry_command(now)
                self._heartbeat_if_due(now)
            return self._snapshot(now)

    # ---------------------------------------------------------------------------- internals

    def _read_loop(self, conn: Any) -> None:
        """The reader thread: bytes → messages → state, ``RX_BUDGET`` bytes between yields.

        It parses with a MAVLink instance of its own, so parsing never holds the lock that
        sending takes.
        """
        rx = mavlink2.MAVLink(None, srcSystem=self.m.system_id, srcComponent=self.m.component_id)
        rx.robust_parsing = True
        while self._conn is conn:
            try:
                self._wait_readable(conn, _RX_WAIT_S)
                parsed = 0
                while parsed < RX_BUDGET and self._conn is conn:
                    data = conn.recv(_READ_CHUNK)
                    if not data:
                        break
                    parsed += len(data)
                    msgs = rx.parse_buffer(bytearray(data)) or ()  # outside the lock
                    with self._lock:
                        now = self._clock()
                        for msg in msgs:
                            self._handle(msg, now)
                if parsed == 0 and getattr(conn, "fd", None) is None and \
                        not hasattr(getattr(conn, "port", None), "fileno"):
                    time.sleep(_RX_WAIT_S)  # nothing to select on: poll gently
                time.sleep(0)  # let the setpoint stream run between budgets
            except Exception as exc:
                if self._conn is not conn:
                    return  # closed under us: not a fault
                with self._lock:
                    self._mark_failed()
                    self._rx_error = LinkError(f"mavlink {self.m.port}: read failed: {exc}")
                return

    def _mark_failed(self) -> None:
        self._failed = True
        self._status.connected = False

    def _require_open(self) -> None:
        if self._conn is None:
            raise LinkError(f"mavlink {self.m.port}: not open")
        if self._failed:
            raise LinkError(f"mavlink {self.m.port}: link down after an I/O error (reopen it)")

    def _send(self, mav: Any, msg: Any) -> None:
        mav.send(msg)

    def _heartbeat(self, now: float) -> None:
        msg = self._mav.heartbeat_encode(
            mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink2.MAV_STATE_ACTIVE,
        )
        self._send(self._mav, msg)
        self._last_hb_sent = now

    def _heartbeat_if_due(self, now: float) -> None:
        if self._conn is None:
            return
        period = 1.0 / self.m.heartbeat_hz
        if self._last_hb_sent is None or now - self._last_hb_sent >= period or (
            now < self._last_hb_sent  # the caller's clock went back: restart the schedule
        ):
            self._heartbeat(now)

    def _start_command(self, arm: bool) -> None:
        self._require_open()
        self._command = CommandState(arm=arm)
        self._send_command(self._clock())

    def _send_command(self, now: float) -> None:
        c = self._command
        assert c is not None
        msg = self._mav.command_long_encode(
            self.m.target_system, self.m.target_component,
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, c.tries,  # confirmation counts resends
            1.0 if c.arm else 0.0, 0, 0, 0, 0, 0, 0,
        )
        self._send(self._mav, msg)
        c.tries += 1
        c.sent_at = now

    def _retry_command(self, now: float) -> None:
        c = self._command
        if c is None or c.done or now - c.sent_at < ACK_RETRY_S:
            return
        if c.tries >= ACK_TRIES:
            c.state = "timeout"
        else:
            self._send_command(now)

    def _from_autopilot(self, msg: Any) -> bool:
        tc = self.m.target_component
        return msg.get_srcSystem() == self.m.target_system and (
            tc == 0 or msg.get_srcComponent() == tc
        )

    def _handle(self, msg: Any, now: float) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self._status.dropped += 1
            if msg.reason == "Bad prefix":
                self._garbage_bytes += len(msg.data)
            return
        self._status.received += 1
        self._track_seq(msg)
        if msg.get_srcSystem() == self.override_system_id and \
                msg.get_srcComponent() != self.m.component_id:
            self._from_gcs(msg, mtype, now)
            return
        if not self._from_autopilot(msg):
            return
        self._ap_last_rx = now
        if mtype == "HEARTBEAT":
            if msg.autopilot == mavlink2.MAV_AUTOPILOT_INVALID:
                return  # not the autopilot itself (a peripheral using its ids)
            self._ap_last_hb = now
            self._status.armed = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
            self._hb_armed = self._status.armed
            self._mode = int(msg.custom_mode)
            self._ap_info = {"type": msg.type, "autopilot": msg.autopilot,
                             "custom_mode": msg.custom_mode, "system_status": msg.system_status}
        elif mtype == "COMMAND_ACK":
            self._handle_ack(msg)
        elif mtype == "STATUSTEXT":
            self._statustext = str(msg.text)

    def _from_gcs(self, msg: Any, mtype: str, now: float) -> None:
        """The ground station (the pilot's side): its heartbeat and its sticks."""
        if mtype == "HEARTBEAT":
            self._gcs_last_hb = now
        elif mtype == "MANUAL_CONTROL" and \
                is_pilot_input(msg, self.m.pilot_input_threshold):
            self._pilot_last_input = now

    def _handle_ack(self, msg: Any) -> None:
        c = self._command
        if c is None or c.done or msg.command != mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            return
        ts, tc = getattr(msg, "target_system", 0), getattr(msg, "target_component", 0)
        if ts not in (0, self.m.system_id) or tc not in (0, self.m.component_id):
            return  # an answer to somebody else's request (the GCS's)
        if msg.result == mavlink2.MAV_RESULT_IN_PROGRESS:
            return
        c.result = int(msg.result)
        enum = mavlink2.enums["MAV_RESULT"].get(c.result)
        c.result_name = enum.name if enum is not None else str(c.result)
        if c.result == mavlink2.MAV_RESULT_ACCEPTED:
            c.state = "accepted"
            self._status.armed = c.arm  # the next heartbeat confirms it
        else:
            c.state = "rejected"

    def _track_seq(self, msg: Any) -> None:
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        seq = msg.get_seq()
        last = self._seq.get(key)
        if last is not None:
            self._seq_lost += (seq - last - 1) % 256
        self._seq[key] = seq

    @staticmethod
    def _wait_readable(conn: Any, timeout: float) -> None:
        fd = getattr(conn, "fd", None)
        if fd is None:
            port = getattr(conn, "port", None)
            fd = port.fileno() if hasattr(port, "fileno") else None
        if fd is None or timeout <= 0:
            return
        with contextlib.suppress(OSError, ValueError):
            select.select([fd], [], [], timeout)

    def _snapshot(self, now: float) -> LinkStatus:
        s = self._status
        s.last_rx_age_s = None if self._ap_last_rx is None else max(0.0, now - self._ap_last_rx)
        d = s.detail
        d["heartbeat_age_s"] = (
            None if self._ap_last_hb is None else max(0.0, now - self._ap_last_hb)
        )
        d["alive"] = (
            s.last_rx_age_s is not None
            and s.last_rx_age_s * 1000.0 <= self.cfg.health_timeout_ms
        )
        d["autopilot"] = dict(self._ap_info)
        d["command"] = None if self._command is None else self._command.as_dict()
        d["seq_lost"] = self._seq_lost
        d["garbage_bytes"] = self._garbage_bytes
        d["override_system_id"] = self.override_system_id
        d["warnings"] = list(self._warnings)
        d["last_statustext"] = self._statustext
        d["pwm"] = (
            None if self._last_pwm is None
            else {ch: self._last_pwm[ch - 1] for ch in sorted(self._channels.values())}
        )
        return LinkStatus(
            connected=s.connected, armed=s.armed, last_rx_age_s=s.last_rx_age_s, sent=s.sent,
            received=s.received, dropped=s.dropped, reconnects=s.reconnects, detail=dict(d),
            vehicle_armed=self._hb_armed, mode=self._mode,
            gcs_age_s=_age(self._gcs_last_hb, now),
            pilot_input_age_s=_age(self._pilot_last_input, now),
        )


def _drain_socket(conn: Any, seconds: float) -> None:
    """Keep reading (and dropping) what the autopilot sends for a moment before a TCP close.

    Closing a socket whose receive queue holds unread bytes makes the kernel answer with a RST,
    and a peer that gets the RST may drop what it had not read yet: on ArduSub SITL the final
    neutral (and the release) never reached the motors in 2 runs of 3, while the telemetry said
    they were sent.  Reading for a moment lets the peer take them first.
    """
    sock = getattr(conn, "port", None)
    if sock is None:
        return
    deadline = time.monotonic() + seconds
    with contextlib.suppress(OSError, ValueError):
        while (left := deadline - time.monotonic()) > 0:
            ready, _, _ = select.select([sock], [], [], left)
            if ready and not sock.recv(65536):
                return  # the peer closed: nothing more will come


def _age(t: float | None, now: float) -> float | None:
    return None if t is None else max(0.0, now - t)
