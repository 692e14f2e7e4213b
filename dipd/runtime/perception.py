"""What the daemon's perception worker does with one frame, given the mission's state.

Each state needs different work, and the cheapest that answers its question:

* IDLE: the pointing gate (pose gate: pose; SSD gate: the detector only);
* POINTING: pose, to see the pointing arm's elbow and wrist;
* POSE / TARGET: the whole DIP step (pose → area of interest → persons → object);
* APPROACH: the tracker, and at ``mission.person_check_hz`` the person detector over the
  whole frame (a person in the path ends the approach) with, when it finds someone, the pose
  (the cancel gesture); on a thread of its own (``mission.person_check_thread``,
  :mod:`dipd.runtime.person_check`), so that a check never delays a setpoint.

The pointing direction is averaged over the gate's frames and those that follow
(:class:`~dipd.perception.gate.PointingHold`): the area of interest extends along the mean, and
no object is chosen while the direction spreads more than ``gate.max_spread_deg``. The cancel
gesture is looked for on every frame that runs the pose. After a mission the debounced gate is
held open, so that it reads closed only once the gesture has really ended
(``Percept.gate_closed``: the mission needs that before it starts another one).

Synchronous, so it is tested frame by frame (the approach's person check alone may run on a
thread of its own: ``mission.person_check_thread``, runtime/person_check.py); the daemon runs
it in its worker thread.  Frames from the simulator carry scripted landmarks instead of a real
diver, and then the pose model is not run (logged once).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dipd.config import Config
from dipd.geometry import choose_arm, pointing_angle
from dipd.perception.blazepose import Roi
from dipd.perception.dip import DipPipeline, DipResult
from dipd.perception.gate import Debouncer, PointingGate, PointingHold, gate_from_config
from dipd.perception.gestures import cancel_gesture
from dipd.perception.persons import Person, PersonSource, from_landmarks, from_rows, person_in_path
from dipd.perception.pose import BlazePose, Pose
from dipd.perception.tracker_factory import make_tracker
from dipd.runtime.mission import Box, Percept, State
from dipd.runtime.person_check import BackgroundCheck, Verdict

log = logging.getLogger(__name__)


def scripted_pose(landmarks: np.ndarray, width: int, height: int) -> Pose:
    """A :class:`Pose` from the simulator's scripted (33, 3) x, y, visibility landmarks."""
    lm = np.zeros((33, 5), dtype=np.float64)
    lm[:, :2] = landmarks[:, :2]
    lm[:, 3] = landmarks[:, 2]
    lm[:, 4] = landmarks[:, 2]
    return Pose(lm, 1.0, Roi(width / 2, height / 2, float(max(width, height)), 0.0), None)


class _ScriptedPoseSource:
    """Stands in for BlazePose on simulator frames; never used on camera frames."""

    def __init__(self) -> None:
        self.static = False
        self.frame: Any = None

    def reset(self) -> None:
        pass

    def process(self, frame_bgr: np.ndarray, t: float | None = None) -> Pose | None:
        if self.frame is None or self.frame.landmarks is None:
            return None
        h, w = frame_bgr.shape[:2]
        return scripted_pose(self.frame.landmarks, w, h)

    def find(self, frame_bgr: np.ndarray, aoi: object = None) -> list[Person]:
        """The scripted people (the frames carry them as they carry landmarks), and the scripted
        diver, whom the detector would find too."""
        found = from_rows(getattr(self.frame, "persons", None))
        lms = getattr(self.frame, "landmarks", None)
        diver = None if lms is None else from_landmarks(lms)
        return found if diver is None else [*found, diver]


class _ScriptedAndDetected:
    """The scripted people, with the real detector run on the same drawn frame so that
    ``dipd bench --daemon`` pays for it at its configured rate.

    The scene's people are the script's: a drawing is not a person, and the detector's guesses
    about the drawn diver (score 0.31-0.36 on about a third of the frames, its face box three
    times the drawn face) would end the very approach the bench measures.  What a real person
    does to a mission is tested on real photos and in the intruder scenario, not here.
    """

    def __init__(self, scripted: _ScriptedPoseSource, detector: PersonSource) -> None:
        self.scripted = scripted
        self.detector = detector

    def find(self, frame_bgr: np.ndarray, aoi: Any = None) -> list[Person]:
        self.detector.find(frame_bgr, aoi)  # for its cost only
        return self.scripted.find(frame_bgr, aoi)


@dataclass
class WorkResult:
    """One processed frame: the percept for the mission plus what telemetry wants."""

    percept: Percept
    state: State
    dip: DipResult | None = None
    gate_reason: str = ""
    track_reason: str = ""
    person_reason: str = ""  # APPROACH: why a person in the path ends it ("" = none)
    frame_size: tuple[int, int] = (0, 0)
    timings_ms: dict[str, float] = field(default_factory=dict)
    image: np.ndarray | None = None  # the frame itself (not a copy), for frame sinks


class PerceptionWorker:
    """Runs the state's perception on a frame and returns the :class:`Percept`."""

    def __init__(self, cfg: Config, pose: BlazePose | None = None,
                 gate: PointingGate | None = None) -> None:
        self.cfg = cfg
        self._model_pose = pose
        self._scripted = _ScriptedPoseSource()
        self._pipe_model: DipPipeline | None = None
        self._pipe_scripted = DipPipeline(cfg, pose=self._scripted,  # type: ignore[arg-type]
                                          persons=self._scripted)
        self.gate = gate or gate_from_config(cfg)
        self.debounce = Debouncer.from_config(cfg.gate)
        self.hold = PointingHold(cfg.gate.n)  # the pointing direction over the gate's frames
        self.tracker = make_tracker(cfg.tracker)
        self._tracking = False
        self._last_image: np.ndarray | None = None
        self._warned_scripted = False
        self._last_state = State.IDLE
        self._next_person_check = -math.inf  # APPROACH: frame time of the next person check
        self._check = BackgroundCheck()  # mission.person_check_thread

    def load_models(self) -> None:
        """Load (and hash-check) the pose models now rather than on the first real frame."""
        self._pipeline(None)

    def detect_persons_on_sim(self) -> None:
        """On simulator frames, run the real person detector beside the scripted people
        (selecting: the whole frame and its tiles; approaching: at ``mission.person_check_hz``),
        so that a benchmark on the simulated scene pays what the vehicle pays."""
        real = self._pipeline(None).persons
        if real is None:
            raise ValueError("no person detector: the pose stage has none")
        self._pipe_scripted.persons = _ScriptedAndDetected(self._scripted, real)

    def _pipeline(self, frame: Any) -> DipPipeline:
        if getattr(frame, "landmarks", None) is not None or \
                getattr(frame, "persons", None) is not None:
            if not self._warned_scripted:
                log.warning("simulated camera: the diver's landmarks are scripted; the pose "
                            "model is not run on the drawn diver (replay exercises it)")
                self._warned_scripted = True
            self._scripted.frame = frame
            return self._pipe_scripted
        if self._pipe_model is None:
            if self._model_pose is None:
                self._model_pose = BlazePose(self.cfg.pose)
            self._pipe_model = DipPipeline(self.cfg, pose=self._model_pose)
        return self._pipe_model

    def process(self, frame: Any, state: State, target_box: Box | None) -> WorkResult:
        """Perception for ``frame`` (a CameraFrame) in mission ``state``."""
        image = frame.image
        h, w = image.shape[:2]
        t0 = time.perf_counter()
        if state is not self._last_state:
            self._on_state_change(self._last_state, state)
            self._last_state = state
        res = WorkResult(Percept(frame.t, frame.index), state, frame_size=(w, h), image=image)
        if state is State.APPROACH:
            res = self._approach(frame, image, target_box, res)
        elif state is State.IDLE:
            res = self._idle(frame, image, res)
        else:
            res = self._select(frame, image, res)
        self._last_image = image
        res.timings_ms["perception"] = (time.perf_counter() - t0) * 1e3
        res.image = image
        return res

    def _select(self, frame: Any, image: np.ndarray, res: WorkResult) -> WorkResult:
        """POINTING, POSE, TARGET: the DIP step along the held direction; no object while the
        direction spreads over ``gate.max_spread_deg``."""
        pipe = self._pipeline(frame)
        dip = pipe.step(image, frame.t, direction=self.hold.mean)
        res.dip = dip
        res.timings_ms.update((k, v) for k, v in dip.timings_ms.items() if k != "total")
        angle = None
        if dip.arm is not None and dip.arm_visible:
            angle = pointing_angle(dip.arm.elbow, dip.arm.wrist)
            self.hold.add(angle)
        target = dip.target.box if dip.target is not None and dip.arm_visible else None
        bound = self.cfg.gate.max_spread_deg
        if target is not None and self.hold.spread_deg > bound:
            target = None
            dip.note = "; ".join(filter(None, [
                dip.note, f"pointing not held: spread {self.hold.spread_deg:.1f}° over "
                f"{len(self.hold)} frames > {bound:g}°"]))
        res.percept = Percept(frame.t, frame.index, arm_visible=dip.arm_visible, target=target,
                              cancel=cancel_gesture(dip.pose, self.cfg.pose.min_arm_visibility),
                              pointing_angle=angle)
        return res

    def _on_state_change(self, old: State, new: State) -> None:
        if new is State.IDLE:
            # The gesture that started the mission may still be held: the gate reads closed
            # only after it has really ended (n − k + 1 frames without pointing).
            self.debounce.hold_open()
            self.gate.reset()
            self.hold.reset()
        if old is State.APPROACH:
            self._check.drop()  # its detector and pose are the next state's
        if new is State.APPROACH:
            self._next_person_check = -math.inf
        if old is State.APPROACH or new is not State.APPROACH:
            self._tracking = False
            self.tracker.stop()

    def _idle(self, frame: Any, image: np.ndarray, res: WorkResult) -> WorkResult:
        pose = None
        if self.cfg.gate.type == "pose":
            pipe = self._pipeline(frame)
            pose = pipe.pose.process(image, frame.t)
        reading = self.gate.observe(image, pose, frame.t)
        is_open = self.debounce.update(reading.pointing)
        res.gate_reason = reading.reason
        res.percept = Percept(frame.t, frame.index, gate_open=is_open, gate_closed=not is_open)
        if pose is not None:
            arm = choose_arm(pose.xy, pose.visibility, self.cfg.dip.arm,
                             self.cfg.pose.min_arm_visibility)
            res.dip = DipResult(pose=pose, arm=arm,
                                arm_visible=arm.visibility >= self.cfg.pose.min_arm_visibility)
            if reading.pointing:  # the gate's frames start the held direction
                self.hold.add(pointing_angle(arm.elbow, arm.wrist))
        return res

    def _approach(self, frame: Any, image: np.ndarray, box: Box | None,
                  res: WorkResult) -> WorkResult:
        if not self._tracking:
            start_image = self._last_image if self._last_image is not None else image
            if box is None:
                res.track_reason = "no confirmed box to track"
                return res
            started = self.tracker.start(start_image, box)
            if not started.ok:
                res.track_reason = f"tracker cannot start: {started.reason}"
                return res
            self._tracking = True
        tr = self.tracker.update(image)
        res.track_reason = tr.reason
        track_box = tuple(int(v) for v in tr.box) if tr.ok else None
        threaded = self.cfg.mission.person_check_thread
        verdict = self._check.take() if threaded else None  # the check handed over before
        if frame.t >= self._next_person_check:  # a check is due: here, or handed over
            path_box = track_box or box
            if threaded:
                started = self._check.submit(
                    lambda: self._person_check(frame, image, path_box))
            else:
                verdict, started = self._person_check(frame, image, path_box), True
            if started:
                self._next_person_check = frame.t + 1.0 / self.cfg.mission.person_check_hz
        cancel = None
        if verdict is not None:
            res.person_reason, cancel = verdict.person, verdict.cancel
            res.timings_ms["person_check"] = verdict.ms
        res.percept = Percept(frame.t, frame.index, track_ok=tr.ok, track_box=track_box,
                              person=res.person_reason, cancel=cancel)
        return res

    def _person_check(self, frame: Any, image: np.ndarray, box: Box | None) -> Verdict:
        """The person detector over the whole frame: is anyone in the path? And the pose of
        whoever it finds: the cancel gesture."""
        t0 = time.perf_counter()
        mission = self.cfg.mission
        pipe = self._pipeline(frame)
        persons = pipe.persons.find(image) if pipe.persons is not None else []
        h, w = image.shape[:2]
        reason = person_in_path(persons, box, (w, h), mission.person_max_share,
                                self.cfg.objects.person_margin)
        cancel = False
        if persons:
            pose = pipe.pose.process(image, frame.t)
            cancel = cancel_gesture(pose, self.cfg.pose.min_arm_visibility)
        return Verdict(reason, cancel, (time.perf_counter() - t0) * 1e3)
