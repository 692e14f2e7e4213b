"""CAN link: DroneCAN ESCs driven with ``uavcan.equipment.esc.RawCommand`` (DESIGN §2).

No autopilot mixes here, so the setpoint is mixed into the three thruster commands with
:func:`dipd.control.allocation.allocate` and each goes into its RawCommand slot
(``can.esc_indices``: aft-left, aft-right, vertical), scaled to −8191..8191.  Slots below the
highest one that are not ours are sent as 0: RawCommand is one vector for every ESC on the bus,
so an ESC at such an index is held stopped.

Arming: RawCommand has no arm message.  The link's armed state is local: :meth:`CanLink.arm`
allows non-zero commands, :meth:`CanLink.disarm` sends zeros at once and keeps sending only
zeros (ESCs stop on 0, and they stop by themselves when the RawCommand stream ends; that timeout
is the ESC's own setting).  The link starts disarmed.

Health: the ESCs' ``uavcan.equipment.esc.Status`` broadcasts.  A node that has sent one counts as
an ESC; ``last_rx_age_s`` is the time since the last Status or NodeStatus from any ESC node
(``None`` until one is heard).  NodeStatus of other nodes is reported in ``detail["nodes"]``
but never counts as ESC health.

Our own ``uavcan.protocol.NodeStatus`` goes out at 1 Hz as node ``can.node_id`` (health OK, mode
OPERATIONAL, vendor-specific status code bit 0 = armed).

Serialisation: the ``dronecan`` package (its DSDL definitions ship inside the wheel; nothing is
fetched at run time) encodes and decodes the payloads and splits/joins multi-frame transfers
(tail byte, toggle, transfer id, transfer CRC seeded with the data type signature).  The frame
reassembly and its error counting are done here, because a corrupt line must be counted, never
raised.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can
import dronecan
from dronecan.transport import Frame, Transfer

from dipd.config import LinkConfig
from dipd.control.allocation import ThrusterCommands, allocate
from dipd.control.setpoint import Setpoint
from dipd.links.base import LinkError, LinkStatus, ThrusterLink

ESC_CMD_MAX = 8191  # RawCommand: int14, −8192..8191; −8191 keeps it symmetric
MAX_ESC_SLOTS = 20  # RawCommand.cmd is int14[<=20]

PRIORITY_ESC_COMMAND = 8  # libcanard's HIGH: thruster commands win arbitration
PRIORITY_NODE_STATUS = 24  # LOW
NODE_STATUS_PERIOD_S = 1.0
TRANSFER_TIMEOUT_S = 2.0  # an unfinished multi-frame transfer is dropped after this

HEALTH_OK = 0
MODE_OPERATIONAL = 0

_RawCommand = dronecan.uavcan.equipment.esc.RawCommand
_NodeStatus = dronecan.uavcan.protocol.NodeStatus
_EscStatus = dronecan.uavcan.equipment.esc.Status


def _dtid(cls: Any) -> int:
    return int(dronecan.get_dronecan_data_type(cls()).default_dtid)


DTID_RAW_COMMAND = _dtid(_RawCommand)  # 1030
DTID_NODE_STATUS = _dtid(_NodeStatus)  # 341
DTID_ESC_STATUS = _dtid(_EscStatus)  # 1034
_DECODED = {DTID_NODE_STATUS, DTID_ESC_STATUS}

_MAX_FRAMES_PER_POLL = 2000
_MAX_ACTIVE_TRANSFERS = 64


def esc_value(cmd: float) -> int:
    """A thruster command in [−1, 1] → RawCommand value, symmetric and clamped (NaN → 0)."""
    if cmd != cmd:
        return 0
    cmd = max(-1.0, min(1.0, cmd))
    return max(-ESC_CMD_MAX, min(ESC_CMD_MAX, round(cmd * ESC_CMD_MAX)))


def raw_command_values(cmds: ThrusterCommands, esc_indices: tuple[int, ...]) -> list[int]:
    """The RawCommand vector: aft-left, aft-right, vertical at their slots, 0 elsewhere."""
    if len(esc_indices) != 3:
        raise LinkError(f"can: esc_indices needs 3 slots (aft-left, aft-right, vertical), "
                        f"got {list(esc_indices)}")
    if len(set(esc_indices)) != 3:
        raise LinkError(f"can: esc_indices {list(esc_indices)} gives two thrusters one slot")
    if max(esc_indices) >= MAX_ESC_SLOTS or min(esc_indices) < 0:
        raise LinkError(f"can: esc_indices {list(esc_indices)} must be in 0..{MAX_ESC_SLOTS - 1}")
    values = [0] * (max(esc_indices) + 1)
    for slot, cmd in zip(esc_indices, (cmds.aft_left, cmds.aft_right, cmds.vertical),
                         strict=True):
        values[slot] = esc_value(cmd)
    return values


def _to_messages(payload: Any, node_id: int, transfer_id: int, priority: int) -> list[can.Message]:
    t = Transfer(transfer_id=transfer_id, source_node_id=node_id, payload=payload,
                 transfer_priority=priority)
    return [can.Message(arbitration_id=f.message_id, data=bytes(f.bytes), is_extended_id=True)
            for f in t.to_frames()]


def encode_raw_command(values: list[int], node_id: int, transfer_id: int,
                       priority: int = PRIORITY_ESC_COMMAND) -> list[can.Message]:
    """The CAN frames of one RawCommand broadcast (one frame for up to 4 slots)."""
    return _to_messages(_RawCommand(cmd=list(values)), node_id, transfer_id % 32, priority)


def encode_node_status(uptime_s: int, node_id: int, transfer_id: int, *, health: int = HEALTH_OK,
                       mode: int = MODE_OPERATIONAL, vendor_code: int = 0,
                       priority: int = PRIORITY_NODE_STATUS) -> list[can.Message]:
    """The CAN frame of one NodeStatus broadcast."""
    msg = _NodeStatus(uptime_sec=uptime_s & 0xFFFFFFFF, health=health, mode=mode, sub_mode=0,
                      vendor_specific_status_code=vendor_code & 0xFFFF)
    return _to_messages(msg, node_id, transfer_id % 32, priority)


@dataclass
class _Partial:
    frames: list[Frame]
    started: float


class CanLink(ThrusterLink):
    """DroneCAN ESCs over python-can.  ``bus_factory`` defaults to :func:`can.Bus`."""

    name = "can"

    def __init__(
        self,
        cfg: LinkConfig,
        *,
        clock: Callable[[], float] = time.monotonic,
        bus_factory: Callable[..., can.BusABC] = can.Bus,
    ) -> None:
        self.cfg = cfg
        self.c = cfg.can
        raw_command_values(ThrusterCommands(), self.c.esc_indices)  # validate the slot map now
        self._clock = clock
        self._bus_factory = bus_factory
        self._bus: can.BusABC | None = None
        self._status = LinkStatus()
        self._armed = False
        self._tid: dict[int, int] = {}
        self._opened_at = 0.0
        self._last_ns: float | None = None
        self._partials: dict[tuple[int, int], _Partial] = {}
        self._esc_nodes: dict[int, float] = {}  # node id → last message time
        self._esc: dict[int, dict[str, Any]] = {}  # esc_index → last Status
        self._nodes: dict[int, dict[str, Any]] = {}  # node id → last NodeStatus
        self._counts = {"error_frames": 0, "other": 0, "incomplete": 0, "node_id_conflicts": 0}
        self._last_values: list[int] | None = None

    @property
    def _where(self) -> str:
        return f"can {self.c.interface}:{self.c.channel}"

    # ---------------------------------------------------------------------------- lifecycle

    def open(self) -> None:
        """Open the bus and announce the node."""
        try:
            self._bus = self._bus_factory(interface=self.c.interface, channel=self.c.channel,
                                          bitrate=self.c.bitrate)
        except Exception as exc:  # CanError, OSError, ImportError of a missing backend…
            raise LinkError(f"{self._where}: cannot open: {exc}") from exc
        self._status.connected = True
        self._armed = False  # a new connection starts disarmed, as the other links do
        self._status.detail["bus"] = f"{self.c.interface}:{self.c.channel}"
        now = self._clock()
        self._opened_at = now
        self._node_status(now)

    def close(self) -> None:
        """Release the bus (callers stop it first: :func:`dipd.runtime.stop_path.stop_link`)."""
        bus, self._bus = self._bus, None
        self._status.connected = False
        if bus is not None:
            try:
                bus.shutdown()
            except Exception as exc:
                raise LinkError(f"{self._where}: close failed: {exc}") from exc

    # ---------------------------------------------------------------------------- commands

    def send(self, setpoint: Setpoint) -> None:
        """One RawCommand for ``setpoint`` (zeros while disarmed), NodeStatus when due."""
        cmds = allocate(setpoint) if self._armed else ThrusterCommands()
        self._send_values(raw_command_values(cmds, self.c.esc_indices))
        self._status.sent += 1
        self._node_status_if_due(self._clock())

    def arm(self) -> None:
        """Allow non-zero commands from the next :meth:`send` on."""
        self._armed = True
        self._status.armed = True

    def disarm(self) -> None:
        """Forbid non-zero commands and send zeros now (when the bus is open)."""
        self._armed = False
        self._status.armed = False
        if self._bus is not None:
            self._send_values(raw_command_values(ThrusterCommands(), self.c.esc_indices))

    # ---------------------------------------------------------------------------- polling

    def poll(self, now: float) -> LinkStatus:
        """Read every pending frame (non-blocking), track the ESCs, return the health."""
        bus = self._bus
        if bus is not None:
            for _ in range(_MAX_FRAMES_PER_POLL):
                try:
                    msg = bus.recv(timeout=0.0)
                except Exception as exc:
                    self._status.connected = False
                    raise LinkError(f"{self._where}: receive failed: {exc}") from exc
                if msg is None:
                    break
                self._frame(msg, now)
            self._expire(now)
            self._node_status_if_due(now)
        return self._snapshot(now)

    # ---------------------------------------------------------------------------- sending

    def _next_tid(self, dtid: int) -> int:
        tid = self._tid.get(dtid, 0)
        self._tid[dtid] = (tid + 1) % 32
        return tid

    def _write(self, frames: list[can.Message]) -> None:
        if self._bus is None:
            raise LinkError(f"{self._where}: not open")
        try:
            for f in frames:
                self._bus.send(f, timeout=0.05)
        except Exception as exc:
            self._status.connected = False  # down until reopened: no flapping "healthy"
            raise LinkError(f"{self._where}: send failed: {exc}") from exc

    def _send_values(self, values: list[int]) -> None:
        self._write(encode_raw_command(values, self.c.node_id, self._next_tid(DTID_RAW_COMMAND)))
        self._last_values = values

    def _node_status(self, now: float) -> None:
        uptime = int(max(0.0, now - self._opened_at))
        self._write(encode_node_status(uptime, self.c.node_id, self._next_tid(DTID_NODE_STATUS),
                                       vendor_code=1 if self._armed else 0))
        self._last_ns = now

    def _node_status_if_due(self, now: float) -> None:
        if self._bus is None:
            return
        if self._last_ns is None or now - self._last_ns >= NODE_STATUS_PERIOD_S or (
            now < self._last_ns
        ):
            self._node_status(now)

    # ---------------------------------------------------------------------------- receiving

    def _frame(self, msg: can.Message, now: float) -> None:
        if msg.is_error_frame:
            self._counts["error_frames"] += 1
            return
        data = bytes(msg.data)
        if not msg.is_extended_id or msg.is_remote_frame or not data or len(data) > 8:
            self._status.dropped += 1  # not a DroneCAN (classic CAN) frame
            return
        mid = msg.arbitration_id
        if mid & 0x80:  # a service transfer: never addressed to a link that offers none
            self._counts["other"] += 1
            return
        source = mid & 0x7F
        if source == 0:  # anonymous (node-id allocation)
            self._counts["other"] += 1
            return
        if source == self.c.node_id:
            self._counts["node_id_conflicts"] += 1  # somebody else uses our node id
            return
        dtid = (mid >> 8) & 0xFFFF
        if dtid not in _DECODED:
            self._counts["other"] += 1
            return
        tail = data[-1]
        sot, eot, tid = bool(tail & 0x80), bool(tail & 0x40), tail & 0x1F
        key = (mid, tid)  # every frame of a transfer carries the same CAN id and transfer id
        frame = Frame(message_id=mid, data=data, ts_monotonic=now)
        if sot:
            if key in self._partials:
                self._status.dropped += 1  # restarted before it ended
                del self._partials[key]
            frames, started = [frame], now
        else:
            partial = self._partials.pop(key, None)
            if partial is None:
                self._status.dropped += 1  # a continuation without a start
                return
            frames, started = [*partial.frames, frame], partial.started
        if not eot:
            if len(self._partials) >= _MAX_ACTIVE_TRANSFERS:
                self._status.dropped += 1  # a flood of starts: keep memory bounded
                return
            self._partials[key] = _Partial(frames, started)
            return
        self._transfer(frames, source, dtid, now)

    def _transfer(self, frames: list[Frame], source: int, dtid: int, now: float) -> None:
        t = Transfer()
        try:
            t.from_frames(frames)  # checks toggle, SOT/EOT, transfer id and the transfer CRC
        except (dronecan.UAVCANException, ValueError, IndexError, KeyError, TypeError,
                AssertionError):  # TransferError (CRC, toggle…) or a payload too short to decode
            self._status.dropped += 1
            return
        p = t.payload
        self._status.received += 1
        if dtid == DTID_ESC_STATUS:
            self._esc_nodes[source] = now
            self._esc[int(p.esc_index)] = {
                "node": source, "t": now, "error_count": int(p.error_count),
                "voltage": float(p.voltage), "current": float(p.current),
                "temperature_k": float(p.temperature), "rpm": int(p.rpm),
                "power_rating_pct": int(p.power_rating_pct),
            }
        elif dtid == DTID_NODE_STATUS:
            self._nodes[source] = {"t": now, "uptime_s": int(p.uptime_sec),
                                   "health": int(p.health), "mode": int(p.mode),
                                   "vendor_code": int(p.vendor_specific_status_code)}
            if source in self._esc_nodes:
                self._esc_nodes[source] = now

    def _expire(self, now: float) -> None:
        for key in [k for k, p in self._partials.items() if now - p.started > TRANSFER_TIMEOUT_S]:
            del self._partials[key]
            self._counts["incomplete"] += 1
            self._status.dropped += 1

    def _snapshot(self, now: float) -> LinkStatus:
        s = self._status
        esc_slots = {i: self._esc_ages(i, now) for i in self.c.esc_indices}
        # Healthy only when every thruster's ESC reports: one live ESC of three is no vehicle.
        # The link's age is the oldest slot's; a slot never heard makes it "nothing heard".
        ages = [e["age_s"] if e is not None else None for e in esc_slots.values()]
        s.last_rx_age_s = None if None in ages else max(ages)  # type: ignore[type-var]
        d = s.detail
        d.update(self._counts)
        limit_s = self.cfg.health_timeout_ms / 1000.0
        d["silent_escs"] = [i for i, a in zip(esc_slots, ages, strict=True)
                            if a is None or a > limit_s]
        d["alive"] = (s.last_rx_age_s is not None
                      and s.last_rx_age_s * 1000.0 <= self.cfg.health_timeout_ms)
        d["esc_nodes"] = sorted(self._esc_nodes)
        d["esc"] = esc_slots
        d["nodes"] = {n: {**v, "age_s": max(0.0, now - v["t"])} for n, v in self._nodes.items()}
        d["raw_command"] = None if self._last_values is None else list(self._last_values)
        return LinkStatus(
            connected=s.connected, armed=s.armed, last_rx_age_s=s.last_rx_age_s, sent=s.sent,
            received=s.received, dropped=s.dropped, reconnects=s.reconnects, detail=dict(d),
        )

    def _esc_ages(self, index: int, now: float) -> dict[str, Any] | None:
        e = self._esc.get(index)
        return None if e is None else {**e, "age_s": max(0.0, now - e["t"])}
