"""The raw thruster board protocol of docs/protocol.md: messages, framing and a streaming decoder.

Both ends (the host link and the board) share this module, so what the tests prove about the
encoding holds for both.  Nothing here does I/O or keeps time; the replay window
(:class:`SeqWindow`) is here because both ends apply the same rule.
"""

from __future__ import annotations

import binascii
import math
import struct
from collections import OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass, fields
from enum import IntEnum
from typing import ClassVar

from dipd.control.allocation import allocate
from dipd.control.setpoint import Setpoint
from dipd.links.base import FarEnd, LinkStatus

VERSION = 1
DELIMITER = b"\x00"
SEQ_MOD = 1 << 16
THRUST_MAX = 1000  # thruster commands are per-mille of full thrust
TIMEOUT_MIN_MS = 50
TIMEOUT_MAX_MS = 5000
MAX_ENCODED = 64  # longest run of bytes between delimiters a receiver keeps

HEADER = struct.Struct("<BBH")  # version, type, seq
CRC = struct.Struct("<H")


class MsgType(IntEnum):
    SETPOINT = 0x01
    HEARTBEAT = 0x02
    ARM = 0x03
    DISARM = 0x04
    ACK = 0x80
    STATUS = 0x81


class AckResult(IntEnum):
    OK = 0
    NOT_ARMED = 1
    BAD_VALUE = 2
    UNSUPPORTED = 3


FLAG_ARMED = 0x01
FLAG_TIMED_OUT = 0x02


def cobs_encode(data: bytes) -> bytes:
    """COBS: each run of up to 254 non-zero bytes is preceded by its length + 1; no 0x00 remains.

    Written here rather than taken from PyPI's ``cobs``, whose current release is a C extension
    built at install time (a compiler on the vehicle for 20 lines of Python).
    """
    out = bytearray(b"\x00")
    code_at, code = 0, 1
    for i, byte in enumerate(data):
        if byte:
            out.append(byte)
            code += 1
        if not byte or (code == 0xFF and i + 1 < len(data)):
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
    out[code_at] = code
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`; raises ``ValueError`` on anything it cannot produce."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        end = i + code
        if code == 0 or end > n:
            raise ValueError(f"bad COBS code {code} at offset {i} of {n}")
        block = data[i + 1 : end]
        if 0 in block:
            raise ValueError(f"zero byte inside a COBS block at offset {i}")
        out += block
        i = end
        if code < 0xFF and i < n:
            out.append(0)
    return bytes(out)


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final XOR)."""
    return binascii.crc_hqx(data, 0xFFFF)


def seq_newer(a: int, b: int) -> bool:
    """True when seq ``a`` comes after ``b`` modulo 2¹⁶ (RFC 1982 serial-number arithmetic)."""
    d = (a - b) % SEQ_MOD
    return 0 < d < SEQ_MOD // 2


def seq_next(seq: int) -> int:
    return (seq + 1) % SEQ_MOD


# --------------------------------------------------------------------------------------------
# Messages
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SetpointMsg:
    """Three thruster commands in [−1000, 1000]; + pushes the vehicle forward (aft) / down."""

    seq: int
    aft_left: int
    aft_right: int
    vertical: int
    TYPE: ClassVar[MsgType] = MsgType.SETPOINT
    BODY: ClassVar[struct.Struct] = struct.Struct("<hhh")

    @property
    def outputs(self) -> tuple[int, int, int]:
        return (self.aft_left, self.aft_right, self.vertical)

    def in_range(self) -> bool:
        return all(-THRUST_MAX <= v <= THRUST_MAX for v in self.outputs)


@dataclass(frozen=True)
class HeartbeatMsg:
    """Asks the board for a STATUS; changes nothing on the board."""

    seq: int
    TYPE: ClassVar[MsgType] = MsgType.HEARTBEAT
    BODY: ClassVar[struct.Struct] = struct.Struct("<")


@dataclass(frozen=True)
class ArmMsg:
    """Allow thrust; ``timeout_ms`` is the board's own timeout to neutral (50–5000)."""

    seq: int
    timeout_ms: int
    TYPE: ClassVar[MsgType] = MsgType.ARM
    BODY: ClassVar[struct.Struct] = struct.Struct("<H")

    def in_range(self) -> bool:
        return TIMEOUT_MIN_MS <= self.timeout_ms <= TIMEOUT_MAX_MS


@dataclass(frozen=True)
class DisarmMsg:
    seq: int
    TYPE: ClassVar[MsgType] = MsgType.DISARM
    BODY: ClassVar[struct.Struct] = struct.Struct("<")


@dataclass(frozen=True)
class AckMsg:
    """The board's answer to one host message, named by its seq."""

    seq: int
    acked_seq: int
    result: int
    TYPE: ClassVar[MsgType] = MsgType.ACK
    BODY: ClassVar[struct.Struct] = struct.Struct("<HB")


@dataclass(frozen=True)
class StatusMsg:
    """The board's state and error counters (counters wrap at 2³²)."""

    seq: int
    flags: int
    out_aft_left: int
    out_aft_right: int
    out_vertical: int
    timeout_ms: int
    last_seq: int
    uptime_ms: int
    timeouts: int
    crc_errors: int
    framing_errors: int
    malformed: int
    replays: int
    rejected: int
    TYPE: ClassVar[MsgType] = MsgType.STATUS
    BODY: ClassVar[struct.Struct] = struct.Struct("<BhhhHHI6I")

    @property
    def armed(self) -> bool:
        return bool(self.flags & FLAG_ARMED)

    @property
    def timed_out(self) -> bool:
        return bool(self.flags & FLAG_TIMED_OUT)

    @property
    def outputs(self) -> tuple[int, int, int]:
        return (self.out_aft_left, self.out_aft_right, self.out_vertical)


Message = SetpointMsg | HeartbeatMsg | ArmMsg | DisarmMsg | AckMsg | StatusMsg
MESSAGE_CLASSES: dict[int, type] = {
    cls.TYPE: cls for cls in (SetpointMsg, HeartbeatMsg, ArmMsg, DisarmMsg, AckMsg, StatusMsg)
}
HOST_TO_BOARD = frozenset({MsgType.SETPOINT, MsgType.HEARTBEAT, MsgType.ARM, MsgType.DISARM})
BOARD_TO_HOST = frozenset({MsgType.ACK, MsgType.STATUS})


def _body_values(msg: Message) -> tuple[int, ...]:
    return tuple(getattr(msg, f.name) for f in fields(msg) if f.name != "seq")


# --------------------------------------------------------------------------------------------
# Encoding
# --------------------------------------------------------------------------------------------


def pack_packet(msg_type: int, seq: int, body: bytes, version: int = VERSION) -> bytes:
    """Header · body · CRC, before COBS (also used by tests to build malformed packets)."""
    head = HEADER.pack(version, msg_type, seq % SEQ_MOD) + body
    return head + CRC.pack(crc16(head))


def frame_packet(packet: bytes) -> bytes:
    """Wrap a packet for the wire: delimiter · COBS · delimiter."""
    return DELIMITER + cobs_encode(packet) + DELIMITER


def encode_packet(msg: Message) -> bytes:
    """The packet of ``msg``; raises ``struct.error`` when a field does not fit its type."""
    return pack_packet(msg.TYPE, msg.seq, msg.BODY.pack(*_body_values(msg)))


def encode(msg: Message) -> bytes:
    """The wire frame of ``msg``."""
    return frame_packet(encode_packet(msg))


# --------------------------------------------------------------------------------------------
# Decoding
# --------------------------------------------------------------------------------------------


class DecodeError(ValueError):
    """A packet that is not a valid message; ``kind`` names the counter it goes to."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


def decode_packet(packet: bytes) -> Message:
    """Parse one packet (after COBS); raise :class:`DecodeError` with its kind."""
    if len(packet) < HEADER.size + CRC.size:
        raise DecodeError("framing", f"packet too short ({len(packet)} bytes)")
    head, (crc,) = packet[: -CRC.size], CRC.unpack(packet[-CRC.size :])
    if crc16(head) != crc:
        raise DecodeError("crc", "CRC mismatch")
    version, msg_type, seq = HEADER.unpack_from(head)
    if version != VERSION:
        raise DecodeError("malformed", f"protocol version {version}, expected {VERSION}")
    cls = MESSAGE_CLASSES.get(msg_type)
    if cls is None:
        raise DecodeError("malformed", f"unknown message type 0x{msg_type:02x}")
    body = head[HEADER.size :]
    if len(body) != cls.BODY.size:
        raise DecodeError(
            "malformed", f"{cls.TYPE.name} body of {len(body)} bytes, expected {cls.BODY.size}"
        )
    return cls(seq, *cls.BODY.unpack(body))


def decode_frame(data: bytes) -> Message:
    """Parse the bytes between two delimiters (COBS-encoded)."""
    try:
        packet = cobs_decode(data)
    except ValueError as exc:
        raise DecodeError("framing", f"bad COBS: {exc}") from None
    return decode_packet(packet)


@dataclass
class DecoderCounters:
    frames: int = 0  # valid messages
    framing_errors: int = 0
    crc_errors: int = 0
    malformed: int = 0

    @property
    def dropped(self) -> int:
        return self.framing_errors + self.crc_errors + self.malformed


class FrameDecoder:
    """Turns a byte stream cut anywhere into messages; bad input is counted, never raised.

    A receiver cannot trust a serial line: garbage, truncated frames and bit errors are
    expected, and none of them may stop the frames that follow from decoding.
    """

    def __init__(self, max_encoded: int = MAX_ENCODED) -> None:
        self.max_encoded = max_encoded
        self.counters = DecoderCounters()
        self._buf = bytearray()
        self._overflow = False
        self.last_error: str | None = None

    def reset(self) -> None:
        """Forget a partial frame (after reopening a device: its bytes belong to nobody)."""
        self._buf.clear()
        self._overflow = False

    def feed(self, data: bytes | bytearray | memoryview) -> list[Message]:
        out: list[Message] = []
        view = bytes(data)
        start = 0
        while True:
            end = view.find(0, start)
            if end < 0:
                self._append(view[start:])
                return out
            self._append(view[start:end])
            msg = self._finish()
            if msg is not None:
                out.append(msg)
            start = end + 1

    def _append(self, chunk: bytes) -> None:
        if self._overflow or not chunk:
            return
        if len(self._buf) + len(chunk) > self.max_encoded:
            self._overflow = True  # discard up to the next delimiter, buffer nothing
            self._buf.clear()
            return
        self._buf += chunk

    def _finish(self) -> Message | None:
        if self._overflow:
            self._overflow = False
            self._count("framing", f"more than {self.max_encoded} bytes without a delimiter")
            return None
        if not self._buf:
            return None  # idle fill between delimiters
        data = bytes(self._buf)
        self._buf.clear()
        try:
            msg = decode_frame(data)
        except DecodeError as exc:
            self._count(exc.kind, str(exc))
            return None
        self.counters.frames += 1
        return msg

    def _count(self, kind: str, why: str) -> None:
        self.last_error = why
        if kind == "crc":
            self.counters.crc_errors += 1
        elif kind == "malformed":
            self.counters.malformed += 1
        else:
            self.counters.framing_errors += 1


def decode_stream(chunks: Iterable[bytes]) -> tuple[list[Message], DecoderCounters]:
    """Decode a whole recorded stream (tests, log tools)."""
    dec = FrameDecoder()
    msgs: list[Message] = []
    for chunk in chunks:
        msgs.extend(dec.feed(chunk))
    return msgs, dec.counters


class SeqWindow:
    """The replay rule of docs/protocol.md §3: accept only seqs newer than the last accepted."""

    def __init__(self) -> None:
        self.last: int | None = None

    def reset(self) -> None:
        self.last = None

    def is_fresh(self, seq: int) -> bool:
        return self.last is None or seq_newer(seq, self.last)

    def accept(self, seq: int) -> None:
        self.last = seq % SEQ_MOD

    def check_and_accept(self, seq: int) -> bool:
        if not self.is_fresh(seq):
            return False
        self.accept(seq)
        return True


class SeqCounter:
    """The sender's side: 0, 1, … 65535, 0, …"""

    def __init__(self, start: int = 0) -> None:
        self._next = start % SEQ_MOD

    def take(self) -> int:
        seq = self._next
        self._next = seq_next(seq)
        return seq

    @property
    def peek(self) -> int:
        return self._next


# --------------------------------------------------------------------------------------------
# Setpoint → thruster commands
# --------------------------------------------------------------------------------------------


def _permille(v: float) -> int:
    if not math.isfinite(v):
        return 0  # a NaN must never reach a thruster
    return round(max(-1.0, min(1.0, v)) * THRUST_MAX)


def setpoint_outputs(sp: Setpoint) -> tuple[int, int, int]:
    """The SETPOINT body for a body-axis setpoint: (aft_left, aft_right, vertical) in ‰."""
    cmd = allocate(sp)
    return (_permille(cmd.aft_left), _permille(cmd.aft_right), _permille(cmd.vertical))


# --------------------------------------------------------------------------------------------
# The host end, without I/O
# --------------------------------------------------------------------------------------------


@dataclass
class HostCounters:
    sent: int = 0  # SETPOINTs
    received: int = 0  # valid, fresh ACK/STATUS
    replays: int = 0
    unexpected: int = 0  # valid messages the host does not take (board → host types only)
    unmatched_acks: int = 0  # ACKs naming a seq we have no record of
    arm_resends: int = 0  # ARMs re-sent because the board was not confirmed armed
    disarm_resends: int = 0  # DISARMs sent because the board is armed and nobody asked for it
    resyncs: int = 0  # numbering moved past the board's last_seq (a session taken over)
    board_disarms: int = 0  # the board disarmed itself after confirming an arm (its timeout)
    ack_ok: int = 0
    ack_not_armed: int = 0
    ack_bad_value: int = 0
    ack_unsupported: int = 0


_ACK_COUNTER = {
    AckResult.OK: "ack_ok",
    AckResult.NOT_ARMED: "ack_not_armed",
    AckResult.BAD_VALUE: "ack_bad_value",
    AckResult.UNSUPPORTED: "ack_unsupported",
}


class HostSession:
    """The host end of the protocol as a pure object: frames to write, bytes read, health.

    Links wrap it around their device (a serial port, an in-process board), so the health rule,
    the counters and re-arming are the same whatever carries the bytes.  ``want_armed`` is what
    the caller asked for; ``board_armed`` what the board last said (None: not heard yet).  While
    the caller wants the board armed and the board has not yet confirmed it, each setpoint is
    preceded by a new ARM at most every ``arm_retry_s`` (an ARM lost on the wire).  Once the board
    has confirmed, a board that then says "disarmed" disarmed *itself* (its own timeout, a
    reboot): the wish to be armed is dropped, and only a new explicit :meth:`arm` re-arms it, so
    a stalled control loop never silently resumes thrust.  A new connection (:meth:`reset`)
    starts disarmed: after a reconnect the caller arms again, explicitly.

    A new process takes over a session the board still holds (docs/protocol.md §3): every
    STATUS carries the board's ``last_seq``, and when it is not behind this host's next seq the
    numbering moves past it, so the next DISARM or SETPOINT is fresh to the board instead of a
    replay.  A board that says "armed" when the caller does not want it armed (a session left
    by a dead process) gets a DISARM before each setpoint, at most every ``arm_retry_s``.
    """

    def __init__(
        self,
        board_timeout_ms: int = 500,
        *,
        health_timeout_s: float = 1.0,
        arm_retry_s: float = 0.25,
        heartbeat_s: float | None = None,
    ) -> None:
        self.board_timeout_ms = board_timeout_ms
        self.health_timeout_s = health_timeout_s
        self.arm_retry_s = arm_retry_s
        self.heartbeat_s = heartbeat_s if heartbeat_s is not None else health_timeout_s / 4
        self.counters = HostCounters()
        self.decoder = FrameDecoder()
        self.window = SeqWindow()
        self.want_armed = False
        self.board_armed: bool | None = None
        self.last_status: StatusMsg | None = None
        self.last_rtt_s: float | None = None
        self.last_setpoint_seq: int | None = None
        self._tx = SeqCounter()
        self._pending: OrderedDict[int, tuple[MsgType, float]] = OrderedDict()
        self._opened_at: float | None = None
        self._last_rx: float | None = None
        self._last_tx: float | None = None
        self._last_arm_tx: float | None = None
        self._last_disarm_tx: float | None = None
        self._last_status_rx: float | None = None
        self._arm_confirmed = False  # the board said "armed" since the last arm()

    def reset(self, now: float) -> bytes:
        """A fresh connection: forget partial frames and the board's seq (it may have rebooted).

        Returns the hello to write: a lone delimiter (flushes the board's partial frame), a
        DISARM (both ends start a connection disarmed, whatever the last one left behind) and a
        HEARTBEAT, so the board answers with a STATUS at once.
        """
        self.decoder.reset()
        self.window.reset()
        self.want_armed = False
        self.board_armed = None
        self._pending.clear()
        self._opened_at = now
        self._last_rx = None
        self._last_arm_tx = None
        self._last_disarm_tx = None
        self._last_status_rx = None
        self.last_status = None
        self._arm_confirmed = False
        return (DELIMITER + self._frame(DisarmMsg(self._tx.take()), now)
                + self._frame(HeartbeatMsg(self._tx.take()), now))

    # -- what to write -------------------------------------------------------------------------

    def setpoint(self, sp: Setpoint, now: float) -> bytes:
        out = b""
        if self.want_armed and self.board_armed is not True and (
            self._last_arm_tx is None or now - self._last_arm_tx >= self.arm_retry_s
        ):
            self.counters.arm_resends += 1
            out = self._arm_frame(now)
        elif not self.want_armed and self.board_armed is True and (
            self._last_disarm_tx is None or now - self._last_disarm_tx >= self.arm_retry_s
        ):
            self.counters.disarm_resends += 1
            out = self.disarm(now)
        self.counters.sent += 1
        self.last_setpoint_seq = self._tx.take()
        return out + self._frame(SetpointMsg(self.last_setpoint_seq, *setpoint_outputs(sp)), now)

    def arm(self, now: float) -> bytes:
        self.want_armed = True
        self._arm_confirmed = False
        return self._arm_frame(now)

    def disarm(self, now: float) -> bytes:
        self.want_armed = False
        self._arm_confirmed = False
        self._last_disarm_tx = now
        return self._frame(DisarmMsg(self._tx.take()), now)

    def heartbeat(self, now: float) -> bytes:
        """A HEARTBEAT: the board answers with a STATUS at once."""
        return self._frame(HeartbeatMsg(self._tx.take()), now)

    def heartbeat_if_due(self, now: float) -> bytes:
        if self._last_tx is not None and now - self._last_tx < self.heartbeat_s:
            return b""
        return self.heartbeat(now)

    def _arm_frame(self, now: float) -> bytes:
        self._last_arm_tx = now
        return self._frame(ArmMsg(self._tx.take(), self.board_timeout_ms), now)

    def _frame(self, msg: Message, now: float) -> bytes:
        self._last_tx = now
        if not isinstance(msg, HeartbeatMsg):
            self._pending[msg.seq] = (msg.TYPE, now)
            while len(self._pending) > 256:
                self._pending.popitem(last=False)
        return encode(msg)

    # -- what was read -------------------------------------------------------------------------

    def receive(self, data: bytes, now: float) -> list[Message]:
        """Bytes from the board; returns the messages accepted (valid, fresh, board → host)."""
        accepted: list[Message] = []
        for msg in self.decoder.feed(data):
            if msg.TYPE not in BOARD_TO_HOST:
                self.counters.unexpected += 1
                continue
            if not self.window.check_and_accept(msg.seq):
                self.counters.replays += 1
                continue
            self.counters.received += 1
            self._last_rx = now
            if isinstance(msg, AckMsg):
                self._on_ack(msg, now)
            elif isinstance(msg, StatusMsg):
                self.last_status = msg
                self._last_status_rx = now
                self._number_past(msg.last_seq)
                self._board_says(msg.armed)
            accepted.append(msg)
        return accepted

    def _number_past(self, board_last: int) -> None:
        """Keep the next seq newer than the board's last accepted one (a session taken over)."""
        if not seq_newer(self._tx.peek, board_last):
            self._tx = SeqCounter(seq_next(board_last))
            self.counters.resyncs += 1

    def _board_says(self, armed: bool) -> None:
        """The board's own word on arming; a confirmed arm that is gone is not re-armed."""
        self.board_armed = armed
        if armed and self.want_armed:
            self._arm_confirmed = True
        elif not armed and self.want_armed and self._arm_confirmed:
            self.want_armed = False  # it disarmed itself: only a new arm() may re-arm it
            self._arm_confirmed = False
            self.counters.board_disarms += 1

    def _on_ack(self, msg: AckMsg, now: float) -> None:
        name = _ACK_COUNTER.get(msg.result)  # type: ignore[call-overload]
        if name is not None:
            setattr(self.counters, name, getattr(self.counters, name) + 1)
        sent = self._pending.pop(msg.acked_seq, None)
        if sent is None:
            self.counters.unmatched_acks += 1
            return
        kind, t_sent = sent
        self.last_rtt_s = now - t_sent
        if msg.result == AckResult.NOT_ARMED:
            self._board_says(False)
        elif msg.result == AckResult.OK and kind in (MsgType.ARM, MsgType.DISARM):
            self._board_says(kind == MsgType.ARM)

    # -- health --------------------------------------------------------------------------------

    def far_end(self, since: float) -> FarEnd:
        """What the board's own STATUS said, if one came at or after ``since`` (the stop path
        confirms neutral and disarmed from it, never from what was sent)."""
        st, t = self.last_status, self._last_status_rx
        if st is None or t is None or t < since:
            return FarEnd()
        return FarEnd(heard=True, neutral=st.outputs == (0, 0, 0), disarmed=not st.armed)

    def rx_age(self, now: float) -> float | None:
        """Seconds since the board was last heard; since the connection opened if never."""
        ref = self._last_rx if self._last_rx is not None else self._opened_at
        return None if ref is None else max(0.0, now - ref)

    def link_status(self, now: float, *, connected: bool, reconnects: int) -> LinkStatus:
        c = self.counters
        d = self.decoder.counters
        age = self.rx_age(now) if connected else None
        st = self.last_status
        detail: dict[str, object] = {
            "healthy": connected and age is not None and age <= self.health_timeout_s,
            "heard": self._last_rx is not None,
            "want_armed": self.want_armed,
            "framing_errors": d.framing_errors,
            "crc_errors": d.crc_errors,
            "malformed": d.malformed,
            "replays": c.replays,
            "unexpected": c.unexpected,
            "unmatched_acks": c.unmatched_acks,
            "arm_resends": c.arm_resends,
            "disarm_resends": c.disarm_resends,
            "resyncs": c.resyncs,
            "board_disarms": c.board_disarms,
            "ack_ok": c.ack_ok,
            "ack_not_armed": c.ack_not_armed,
            "ack_bad_value": c.ack_bad_value,
            "ack_unsupported": c.ack_unsupported,
            "rtt_ms": None if self.last_rtt_s is None else round(self.last_rtt_s * 1000, 3),
            "board": None if st is None else {
                "armed": st.armed, "timed_out": st.timed_out, "outputs": list(st.outputs),
                "timeout_ms": st.timeout_ms, "uptime_ms": st.uptime_ms,
                "timeouts": st.timeouts, "crc_errors": st.crc_errors,
                "framing_errors": st.framing_errors, "malformed": st.malformed,
                "replays": st.replays, "rejected": st.rejected,
            },
        }
        return LinkStatus(
            connected=connected,
            armed=bool(self.board_armed),
            last_rx_age_s=age,
            sent=c.sent,
            received=c.received,
            dropped=d.dropped + c.replays,
            reconnects=reconnects,
            detail=detail,
        )
