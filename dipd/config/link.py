"""``link``: the thrusters: the stream, and the serial, MAVLink and DroneCAN far ends."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from dipd.config.base import setting

# MANUAL_CONTROL's throttle (z, 0..1000) is measured from its centre, 500: full throttle is 0.5
# of full scale, so a pilot_input_threshold must stay below that for every stick to count.
PILOT_INPUT_THRESHOLD_BELOW = 0.5


@dataclass(frozen=True)
class SerialLinkConfig:
    """A raw thruster board speaking docs/protocol.md."""

    port: str = setting("/dev/ttyACM0", "serial device")
    baud: int = setting(115200, "baud rate", min=1200)
    board_timeout_ms: int = setting(
        500, "the board's own timeout to neutral without a setpoint (sent at arm)", min=50,
        max=5000,
    )


@dataclass(frozen=True)
class MavlinkLinkConfig:
    """ArduSub on a Pixhawk, driven with RC channel overrides (as on the real LoCO)."""

    port: str = setting("/dev/ttyACM0", "serial device of the autopilot (or udpin:/udpout: URL)")
    baud: int = setting(115200, "baud rate", min=1200)
    system_id: int = setting(1, "our MAVLink system id (the vehicle's)", min=1, max=255)
    component_id: int = setting(
        191, "our component id: 191 = MAV_COMP_ID_ONBOARD_COMPUTER, never the GCS's", min=1,
        max=255,
    )
    override_system_id: int = setting(
        255,
        "system id the RC overrides come from: must equal ArduSub's SYSID_MYGCS (default 255), "
        "which accepts overrides only from its ground station; the heartbeat keeps system_id",
        min=1, max=255,
    )
    target_system: int = setting(1, "the autopilot's system id", min=1, max=255)
    target_component: int = setting(1, "the autopilot's component id", min=0, max=255)
    surge_channel: int = setting(5, "RC channel (1-based) for surge: ArduSub 5 = forward", min=1,
                                 max=18)
    yaw_channel: int = setting(4, "RC channel for yaw: ArduSub 4", min=1, max=18)
    heave_channel: int = setting(3, "RC channel for heave: ArduSub 3 = throttle", min=1, max=18)
    pwm_neutral: int = setting(
        1500,
        "µs sent for a zero command: ArduSub's RCn_TRIM (1500); bounded to 1450–1550 because a "
        "wrong neutral turns 'stop' into full thrust",
        min=1450, max=1550,
    )
    pwm_range: int = setting(400, "µs from neutral at full command (1500 ± 400 = 1100–1900)",
                             min=1, max=500)
    heartbeat_hz: float = setting(1.0, "our heartbeat rate", gt=0.0, max=10.0)
    pilot_timeout_s: float = setting(
        3.0, "the autopilot's FS_PILOT_TIMEOUT; our stream must be faster", gt=0.0, max=3.0
    )
    arm: bool = setting(
        False,
        "false (default): the pilot arms and disarms; dipd sends thrust only while the "
        "autopilot's heartbeat says armed, in one of allowed_modes, and waits otherwise. true: "
        "dipd may arm a vehicle it sees disarmed when an approach starts, and disarms only "
        "what it armed itself (confirmed by the heartbeat)",
    )
    allowed_modes: tuple[int, ...] = setting(
        (19, 0, 2),
        "ArduSub custom modes (HEARTBEAT custom_mode) in which dipd may thrust: 19 MANUAL, "
        "0 STABILIZE, 2 ALT_HOLD. A mode change during an approach ends it (the pilot wins)",
        min=0, max=1000,
    )
    pilot_input_threshold: float = setting(
        0.1,
        "a MANUAL_CONTROL from the ground station with a stick deflected more than this "
        "fraction of full scale (or any button) is pilot input: the approach ends. Below 0.5: "
        "throttle (z) is measured from its centre, 500 of 1000, so a full throttle stick "
        "reaches 0.5 and a threshold of 0.5 or more would never see it",
        gt=0.0, lt=PILOT_INPUT_THRESHOLD_BELOW,
    )
    pilot_holdoff_s: float = setting(
        10.0,
        "after the pilot took over an approach (mode change, sticks, lost topside), no new "
        "mission until the pilot has left the controls alone this long",
        min=0.0, max=300.0,
    )
    gcs_timeout_s: float = setting(
        2.5,
        "once the ground station's heartbeat (SYSID_MYGCS, a component other than ours) has "
        "been seen, an approach ends when it is older than this: dipd's overrides come from "
        "the GCS id and would otherwise mask a lost topside from ArduSub's GCS failsafe",
        gt=0.0, max=30.0,
    )
    require_gcs: bool = setting(
        False,
        "true: no approach until a ground-station heartbeat is fresh (tethered operation); "
        "false: an untethered vehicle may approach with no topside ever seen",
    )


@dataclass(frozen=True)
class CanLinkConfig:
    """ESCs on CAN, DroneCAN uavcan.equipment.esc.RawCommand."""

    interface: str = setting("socketcan", "python-can interface (socketcan, slcan, virtual, …)")
    channel: str = setting("can0", "python-can channel")
    bitrate: int = setting(1000000, "CAN bit rate", min=10000, max=1000000)
    node_id: int = setting(100, "our DroneCAN node id", min=1, max=127)
    esc_indices: tuple[int, ...] = setting(
        (0, 1, 2), "RawCommand slot of each thruster: aft-left, aft-right, vertical", min=0,
        max=19,
    )
    esc_timeout_ms: int = setting(
        500,
        "the ESCs' own timeout to zero without a RawCommand (their firmware setting): dipd must "
        "stream faster and go neutral before it",
        min=50, max=5000,
    )


@dataclass(frozen=True)
class LinkConfig:
    """The thrusters: which link, how often setpoints stream, when the link counts as dead."""

    type: Literal["fake", "serial", "mavlink", "can"] = setting(
        "mavlink",
        "mavlink: ArduSub on a Pixhawk (the real LoCO); serial: a raw board (docs/protocol.md); "
        "can: DroneCAN ESCs; fake: an in-process board (tests, simulation)",
    )
    rate_hz: float = setting(20.0, "setpoint stream rate, also when nothing changes", min=1.0,
                             max=200.0)
    health_timeout_ms: int = setting(
        2500,
        "no reply from the board for this long → neutral and reconnect (ArduSub heartbeats at "
        "1 Hz: keep it ≥ 1500 for mavlink)",
        min=50, max=10000,
    )
    reconnect_backoff_s: float = setting(0.5, "first wait before reopening a lost link", gt=0.0,
                                         max=60.0)
    state_file: str = setting(
        "",
        "where dipd notes whether it armed the vehicle, for `dipd safe-stop` after a crash; "
        "'' = $RUNTIME_DIRECTORY/link-state.json under systemd, else none (safe-stop then "
        "never disarms)",
    )
    serial: SerialLinkConfig = field(
        default_factory=SerialLinkConfig, metadata={"doc": "raw serial thruster board"}
    )
    mavlink: MavlinkLinkConfig = field(
        default_factory=MavlinkLinkConfig, metadata={"doc": "ArduSub over MAVLink"}
    )
    can: CanLinkConfig = field(default_factory=CanLinkConfig, metadata={"doc": "DroneCAN ESCs"})
