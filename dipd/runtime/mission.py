"""The mission state machine: IDLE → POINTING → POSE → TARGET → APPROACH → IDLE.

Pure and clock-injected: it is fed one :class:`Percept` per processed frame (what perception
saw, stamped with the frame's monotonic time) and :meth:`Mission.tick` calls for timeouts, and
it answers with :class:`Transition` records.  It never touches hardware; the daemon turns its
state into which perception runs and whether thrust may be non-neutral (only in APPROACH).

* IDLE: waiting for the pointing gate (already debounced by the gate) to open.
* POINTING: the diver points; wait for the pointing arm's elbow and wrist to be visible.
* POSE: build the area of interest and look for the object, frame after frame.
* TARGET: an object was found; confirm it: found in ``confirm_k`` of the next ``confirm_n``
  frames with boxes overlapping the first candidate.  Then the tracker starts on it.
* APPROACH: the controller drives toward the tracked box until it arrives, the track is lost
  for ``lost_timeout_s``, ``max_approach_s`` passes, or a person comes into the path (outcome
  ``person``: dipd never closes on a person).

The diver stays in command: the cancel gesture (``Percept.cancel`` in ``cancel_frames``
consecutive frames) ends the mission from any state (outcome ``cancelled``); pointing
``redirect_deg`` away from the candidate's direction during TARGET restarts the selection; and
after any mission ends, a new one needs a new gesture: the gate must close before it counts as
open again (a held pose never starts mission after mission). An operator stop wins from any
state.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, field

from dipd.config import MissionConfig

Box = tuple[int, int, int, int]  # x, y, w, h


class State(enum.Enum):
    IDLE = "IDLE"
    POINTING = "POINTING"
    POSE = "POSE"
    TARGET = "TARGET"
    APPROACH = "APPROACH"


@dataclass(frozen=True)
class Percept:
    """What perception reported for one frame (fields irrelevant to the state stay default)."""

    t: float  # the frame's monotonic capture time, seconds
    frame: int
    gate_open: bool = False  # IDLE: the (debounced) pointing gate is open
    gate_closed: bool = False  # IDLE: the debounced gate itself is closed (the gesture ended)
    cancel: bool | None = None  # not IDLE: this frame shows the cancel gesture (None: not looked)
    pointing_angle: float | None = None  # POSE/TARGET: the pointing direction, rad
    arm_visible: bool = False  # POINTING and later: elbow and wrist visible enough
    target: Box | None = None  # POSE/TARGET: the object found in the area of interest
    track_ok: bool = False  # APPROACH: the tracker holds the target
    track_box: Box | None = None
    arrived: bool = False  # APPROACH: the controller says the target fills its share
    person: str = ""  # APPROACH: why a person is in the path ("" = none): ends the approach


@dataclass(frozen=True)
class Transition:
    """One state change, with why and when (frame time and frame index)."""

    src: State
    dst: State
    reason: str
    t: float
    frame: int | None = None
    mission_ended: bool = False  # a mission ended: an approach (arrived, lost, …) or cancelled
    outcome: str = ""  # "arrived", "lost", "timeout", "stopped", "person", "cancelled", …


def iou(a: Box, b: Box) -> float:
    ax1, ay1, bx1, by1 = a[0] + a[2], a[1] + a[3], b[0] + b[2], b[1] + b[3]
    iw = max(0, min(ax1, bx1) - max(a[0], b[0]))
    ih = max(0, min(ay1, by1) - max(a[1], b[1]))
    inter = iw * ih
    union = a[2] * a[3] + b[2] * b[3] - inter
    return inter / union if union > 0 else 0.0


@dataclass
class _Confirm:
    candidate: Box
    angle: float | None = None  # the pointing direction when the candidate was found
    hits: deque[bool] = field(default_factory=deque)
    latest: Box | None = None


class Mission:
    """The state machine; see the module docstring."""

    def __init__(self, cfg: MissionConfig, t0: float = 0.0) -> None:
        if cfg.confirm_k > cfg.confirm_n:
            raise ValueError(
                f"mission.confirm_k ({cfg.confirm_k}) exceeds confirm_n ({cfg.confirm_n})"
            )
        self.cfg = cfg
        self.state = State.IDLE
        self.entered = t0  # time the current state was entered
        self.last_progress = t0  # last time the current state saw what it waits for
        self.target_box: Box | None = None  # confirmed box (APPROACH starts the tracker on it)
        self.missions_ended = 0
        self._confirm: _Confirm | None = None
        self._cancel_frames = 0  # consecutive frames showing the cancel gesture
        # After a mission ends the gate must close before it may start another one.
        self.awaiting_new_gesture = False

    # ------------------------------------------------------------------ transitions

    def _go(self, dst: State, reason: str, t: float, frame: int | None = None,
            outcome: str = "") -> Transition:
        tr = Transition(self.state, dst, reason, t, frame, mission_ended=bool(outcome),
                        outcome=outcome)
        if outcome:
            self.missions_ended += 1
        self.state = dst
        self.entered = self.last_progress = t
        if dst is not State.TARGET:
            self._confirm = None
        if dst in (State.IDLE, State.POINTING, State.POSE):
            self.target_box = None
        if dst is State.IDLE and tr.src is not State.IDLE:
            self.awaiting_new_gesture = True
            self._cancel_frames = 0
        return tr

    def stop(self, reason: str, t: float) -> Transition | None:
        """Operator stop: back to IDLE from anywhere (None when already idle)."""
        if self.state is State.IDLE:
            return None
        outcome = "stopped" if self.state is State.APPROACH else ""
        return self._go(State.IDLE, f"operator stop: {reason}", t, outcome=outcome)

    def reset(self, reason: str, t: float, outcome: str = "fault") -> Transition | None:
        """A fault (frame watchdog, link loss, no progress) or the pilot taking over: IDLE.

        ``outcome`` names how an approach ended ("fault", "pilot", "no progress").
        """
        if self.state is State.IDLE:
            return None
        return self._go(State.IDLE, reason, t,
                        outcome=outcome if self.state is State.APPROACH else "")

    # ------------------------------------------------------------------ inputs

    def tick(self, t: float) -> Transition | None:
        """Timeouts that must fire even when frames bring nothing new."""
        cfg = self.cfg
        waited = t - self.last_progress
        if self.state is State.POINTING and waited > cfg.pointing_timeout_s:
            return self._go(State.IDLE, f"no visible elbow and wrist for {waited:.1f} s", t)
        if self.state in (State.POSE, State.TARGET) and waited > cfg.object_timeout_s:
            return self._go(State.IDLE, f"no object in the area of interest for {waited:.1f} s",
                            t)
        if self.state is State.APPROACH:
            if waited > cfg.lost_timeout_s:
                return self._go(State.IDLE, f"track lost for {waited:.2f} s", t, outcome="lost")
            if t - self.entered > cfg.max_approach_s:
                return self._go(State.IDLE, f"approach took over {cfg.max_approach_s:.0f} s", t,
                                outcome="timeout")
        return None

    def on_percept(self, p: Percept) -> list[Transition]:
        """Advance on one frame's percept; may pass through several states at once."""
        out: list[Transition] = []
        timeout = self.tick(p.t)
        if timeout is not None:
            out.append(timeout)
        s = self.state
        if s is not State.IDLE:
            if p.cancel is not None:
                self._cancel_frames = self._cancel_frames + 1 if p.cancel else 0
            if self._cancel_frames >= self.cfg.cancel_frames:
                out.append(self._go(State.IDLE, f"cancel gesture in {self._cancel_frames} "
                                    "frames: both forearms raised above the head", p.t, p.frame,
                                    outcome="cancelled"))
                return out
        if s is State.IDLE:
            if self.awaiting_new_gesture and p.gate_closed:
                self.awaiting_new_gesture = False
            if p.gate_open and not self.awaiting_new_gesture:
                out.append(self._go(State.POINTING, "pointing gate open", p.t, p.frame))
                s = self.state
        if s is State.POINTING and p.arm_visible:
            out.append(self._go(State.POSE, "elbow and wrist visible", p.t, p.frame))
            s = self.state
        if s is State.POSE:
            if p.arm_visible:
                self.last_progress = p.t
            if p.target is not None:
                out.append(self._go(State.TARGET, f"object candidate at {list(p.target)}", p.t,
                                    p.frame))
                self._confirm = _Confirm(p.target, p.pointing_angle)
                self._record(p.target)
                self.last_progress = p.t
                return out  # the candidate itself is the first of the n frames
        if s is State.TARGET:
            tr = self._confirm_step(p)
            if tr is not None:
                out.append(tr)
            return out
        if s is State.APPROACH:
            if p.person:
                out.append(self._go(State.IDLE, f"a person in the path: {p.person}", p.t,
                                    p.frame, outcome="person"))
            elif p.arrived:
                out.append(self._go(State.IDLE, "arrived: target fills its share of the image",
                                    p.t, p.frame, outcome="arrived"))
            elif p.track_ok:
                self.last_progress = p.t
                self.target_box = p.track_box or self.target_box
        return out

    def _record(self, box: Box | None) -> None:
        c = self._confirm
        assert c is not None
        hit = box is not None and iou(box, c.candidate) >= self.cfg.confirm_iou
        c.hits.append(hit)
        if hit:
            c.latest = box

    def _confirm_step(self, p: Percept) -> Transition | None:
        c = self._confirm
        assert c is not None
        if c.angle is not None and p.pointing_angle is not None:
            off = abs(math.remainder(p.pointing_angle - c.angle, math.tau))
            if off > math.radians(self.cfg.redirect_deg):
                return self._go(State.POSE, f"the diver points elsewhere: "
                                f"{math.degrees(off):.0f}° from the candidate's direction",
                                p.t, p.frame)
        self._record(p.target)
        if p.target is not None:
            self.last_progress = p.t
        hits = sum(c.hits)
        if hits >= self.cfg.confirm_k:
            self.target_box = c.latest
            return self._go(
                State.APPROACH,
                f"object confirmed in {hits} of {len(c.hits)} frames at {list(c.latest or ())}",
                p.t, p.frame,
            )
        if len(c.hits) >= self.cfg.confirm_n:
            return self._go(
                State.POSE, f"object not confirmed: {hits} of {len(c.hits)} frames", p.t, p.frame
            )
        return None
