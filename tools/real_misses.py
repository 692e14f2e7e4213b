#!/usr/bin/env python3
"""Why ``dipd eval --real``'s configured selection misses: scoring or features?

For each placement the configured ``pointed`` misses, this says whether any candidate (a
cluster of SIFT keypoints) lies on the object at all, and if none does, whether any keypoint
does. A miss with no keypoint on the object cannot be fixed by scoring the candidates
differently; one whose candidate is outscored can (docs/eval.md, section 7)::

    .venv/bin/python tools/real_misses.py           # about 15 s on 2 cores
    .venv/bin/python tools/real_misses.py --list    # and every miss, one line each

It uses the eval's own scenes, composites and person detections, and dipd's own finder; the
hit is the eval's.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dipd.config import Config, load_config
from dipd.eval import realscene as rs
from dipd.eval.dataset import _HeldPose
from dipd.geometry import AreaOfInterest
from dipd.perception import objects as ob
from dipd.perception.dip import DipPipeline


class SeeingFinder(ob.ObjectFinder):
    """dipd's finder, keeping the last call's keypoints, candidates and scores."""

    seen: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def pointed_scores(self, cands: list[ob.Candidate], kp: ob.Keypoints, colour: np.ndarray,
                       region: ob.SearchRegion, aoi: AreaOfInterest) -> np.ndarray:
        score = super().pointed_scores(cands, kp, colour, region, aoi)
        self.seen = (kp.xy, np.array([c.centre for c in cands]), score)
        return score


def why(case: rs.Case, seen: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
        share: float) -> str:
    """One miss's kind: a candidate on the object outscored, or none on it (and why)."""
    if seen is None:
        return "no keypoint in the search"
    kps, centres, score = seen
    on = [i for i, c in enumerate(centres) if rs.is_hit(case, (float(c[0]), float(c[1])))]
    if on:
        best = max(float(score[i]) for i in on)
        low = best < share * float(np.max(score))
        return "a candidate on it, outscored" + (f" (below {share:g} of the best)" if low else "")
    if any(rs.is_hit(case, (float(k[0]), float(k[1]))) for k in kps):
        return "keypoints on it, in a cluster centred off it"
    return "no keypoint on it"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", type=Path, help="YAML configuration (default: built-in)")
    ap.add_argument("--photos", type=Path, default=rs.DEFAULT_PHOTOS)
    ap.add_argument("--list", action="store_true", help="also print every miss")
    args = ap.parse_args(argv)
    cfg: Config = load_config(args.config) if args.config else Config()
    composites = rs.load_composites(cfg, args.photos)
    scenes, cases = composites.scenes, composites.cases
    held, persons = _HeldPose(), rs._HeldPersons()
    kinds: collections.Counter[str] = collections.Counter()
    by: collections.Counter[tuple[str, str]] = collections.Counter()
    placed = 0
    for case in cases:
        if not case.kind:
            continue
        placed += 1
        s = scenes[case.scene]
        held.current, persons.current = s.pose, s.persons
        pipe = DipPipeline(dataclasses.replace(cfg, dip=dataclasses.replace(cfg.dip, arm=s.side)),
                           pose=held, persons=persons)  # type: ignore[arg-type]
        finder = SeeingFinder(pipe.cfg.objects)
        pipe.objects = finder
        target = pipe.step(case.image).target
        point = None if target is None else (float(target.point[0]), float(target.point[1]))
        if rs.is_hit(case, point):
            continue
        kind = why(case, finder.seen, cfg.objects.nearest_share)
        kinds[kind] += 1
        by[(case.kind, kind)] += 1
        if args.list:
            print(f"{s.name} {case.kind} {case.distance:g} forearms {case.angle_deg:+g}°: {kind}"
                  f"; picked {'nothing' if point is None else tuple(round(v) for v in point)}")
    print(f"{sum(kinds.values())} misses of {placed} placements (the configured selection):")
    for kind, n in kinds.most_common():
        objs = ", ".join(f"{o} {m}" for (o, k), m in sorted(by.items()) if k == kind)
        print(f"  {n:3d} {kind} ({objs})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
