"""The object-selection ideas measured against ``pointed`` and lost (docs/eval.md, section 7).

Each idea changes one step of ``pointed`` (the features, or the candidates' scores) and keeps
the rest, so its figure on ``dipd eval --real`` is comparable with the default's from the same
run. None is part of dipd: each is here so that its figure can be rerun, not taken on trust.

    .venv/bin/python tools/selection_ideas.py            # every idea, about 5 min on 2 cores
    .venv/bin/python tools/selection_ideas.py --only "global colour contrast" --json

Ideas and their sources:
* forearm-scale SIFT: the crop resized so that the forearm is 30 px (objects are 0.6–1 forearm
  long, so they meet SIFT at one scale whatever the diver's distance);
* feature size: each keypoint's response × (its diameter / forearm)^0.5 (texture is fine-grained);
* per-member strength: a cluster's summed response ÷ √(members) (many weak features: texture);
* distinctive features: each response × the distance of its SIFT descriptor to the nearest one
  outside its own neighbourhood (a repeated texture matches itself elsewhere);
* global colour contrast: × the histogram-contrast saliency of Cheng et al. (CVPR 2011) over a
  disc of 0.3 forearm (a colour rare in the area of interest stands out);
* spectral residual: × (the spectral-residual saliency of Hou & Zhang, CVPR 2007)^0.5;
* feature excess (CFAR): a cluster's response sum less what its surroundings' density predicts
  for its area (a radar's constant-false-alarm-rate detector on feature energy);
* a narrower pointing prior, σ = 0.05 and 0.1 rad (narrower than the paper's Table I, so fitted
  to this set's ±6°: it bounds what the angle alone can do);
* the landmark model's person segmentation instead of, and with, the skeleton;
* the object's centre (Schuetz & Fiehler 2024: people point at an object's centre of mass):
  the cluster's extent centre for the prior and the pick, and × a Gaussian of that centre's
  distance to the ray (σ in forearms);
* a second look only where the first finds nothing: when the plain crop gives no keypoint at
  all, SIFT again on the haze-normalised crop (CLAHE, ``objects.haze_normalise``'s), or with
  half the contrast threshold (haze pulls a whole scene under the absolute threshold, and a
  scene with keypoints keeps its clutter as it is).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dipd.config import Config, ObjectsConfig, load_config
from dipd.eval import realscene as rs
from dipd.geometry import AreaOfInterest
from dipd.perception import objects as ob
from dipd.perception.persons import Person

REPO = Path(__file__).resolve().parents[1]


def _disc_means(image: np.ndarray, centres: np.ndarray, r: float) -> np.ndarray:
    """Mean of ``image`` over the square of half-side ``r`` around each centre (integral image)."""
    ii = cv2.integral(np.ascontiguousarray(image, dtype=np.float64))
    h, w = image.shape[:2]
    x0 = np.clip(np.round(centres[:, 0] - r), 0, w).astype(int)
    x1 = np.clip(np.round(centres[:, 0] + r) + 1, 0, w).astype(int)
    y0 = np.clip(np.round(centres[:, 1] - r), 0, h).astype(int)
    y1 = np.clip(np.round(centres[:, 1] + r) + 1, 0, h).astype(int)
    total = ii[y1, x1] - ii[y0, x1] - ii[y1, x0] + ii[y0, x0]
    return total / np.maximum((x1 - x0) * (y1 - y0), 1)


def histogram_contrast(colour: np.ndarray, mask: np.ndarray, bins: int = 8) -> np.ndarray:
    """Cheng et al.'s HC saliency: a pixel's colour's distance to every colour of the area of
    interest, weighted by how often that colour occurs there; 1 = the rarest, most different."""
    lab = cv2.cvtColor(colour, cv2.COLOR_BGR2LAB) if colour.ndim == 3 else \
        np.repeat(colour[..., None], 3, axis=2)
    q = (lab.astype(np.int32) * bins) // 256
    idx = (q[..., 0] * bins + q[..., 1]) * bins + q[..., 2]
    p = np.bincount(idx[mask > 0].ravel(), minlength=bins ** 3).astype(np.float64)
    p /= max(p.sum(), 1.0)
    g = (np.arange(bins) + 0.5) * 256.0 / bins
    centres = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    used = p > 0
    dist = np.sqrt(((centres[:, None, :] - centres[None, used, :]) ** 2).sum(-1))
    sal = dist @ p[used]
    sal /= max(float(sal[used].max()), 1e-9) if used.any() else 1.0
    return sal[idx]


def spectral_residual(gray: np.ndarray, forearm: float, forearm_px: float = 4.0) -> np.ndarray:
    """Hou & Zhang's saliency at the scale where the forearm is ``forearm_px`` pixels."""
    h, w = gray.shape
    f = forearm / forearm_px
    small = cv2.resize(gray, (max(8, round(w / f)), max(8, round(h / f))),
                       interpolation=cv2.INTER_AREA).astype(np.float64)
    spec = np.fft.fft2(small)
    log_amp = np.log(np.abs(spec) + 1e-9)
    residual = log_amp - cv2.blur(log_amp, (3, 3))
    sal = np.abs(np.fft.ifft2(np.exp(residual + 1j * np.angle(spec)))) ** 2
    sal = cv2.GaussianBlur(sal, (0, 0), 2.0)
    sal /= max(float(sal.max()), 1e-12)
    return cv2.resize(sal.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)


class IdeaFinder(ob.ObjectFinder):
    """``pointed`` with one idea switched on (``idea``); dipd's own steps otherwise."""

    def __init__(self, cfg: ObjectsConfig, idea: str,
                 person: dict[int, np.ndarray] | None = None) -> None:
        super().__init__(cfg)
        self.idea = idea
        self.person = person or {}
        self._gray: np.ndarray | None = None
        self._half = cv2.SIFT_create(nfeatures=cfg.sift_max_features,
                                     contrastThreshold=cfg.sift_contrast_threshold / 2)

    def find(self, frame: np.ndarray, aoi: AreaOfInterest, method: str | None = None,
             landmarks: np.ndarray | None = None, persons: Sequence[Person] = ()
             ) -> ob.Target | None:
        self._landmarks = landmarks
        return super().find(frame, aoi, method, landmarks, persons)

    def pointed_candidates(self, kp: ob.Keypoints, aoi: AreaOfInterest) -> list[ob.Candidate]:
        cands = super().pointed_candidates(kp, aoi)
        if not self.idea.startswith("centroid"):
            return cands
        # The object's centre (the middle of the cluster's extent), not its strongest corner.
        return [dataclasses.replace(c, centre=np.array([c.extent[0] + c.extent[2] / 2,
                                                        c.extent[1] + c.extent[3] / 2]))
                for c in cands]

    def pointed_keypoints(self, crop: np.ndarray, colour: np.ndarray,
                          region: ob.SearchRegion, aoi: AreaOfInterest) -> ob.Keypoints:
        return super().pointed_keypoints(crop, colour, self._segmentation(region), aoi)

    def grey_keypoints(self, crop: np.ndarray, region: ob.SearchRegion, aoi: AreaOfInterest
                       ) -> ob.Keypoints:
        """The feature ideas change the grey crop's keypoints; the colour ones stay dipd's."""
        self._gray = crop
        forearm = aoi.forearm
        if self.idea == "forearm-scale SIFT":
            return self.keypoints(crop, region, factor=forearm / 30.0)
        if self.idea == "distinctive features":
            return self._distinctive(crop, region, forearm)
        kp = super().grey_keypoints(crop, region, aoi)
        if self.idea.startswith("nothing found:") and not len(kp.response):
            if "haze" in self.idea:
                return self.keypoints(ob.haze_normalised(crop, forearm), region)
            return self.keypoints(crop, region, sift=self._half)
        if self.idea == "feature size" and len(kp.response):
            kp = ob.Keypoints(kp.xy, kp.response * np.sqrt(kp.size / forearm), kp.size)
        return kp

    def colour_keypoints(self, colour: np.ndarray, crop: np.ndarray, region: ob.SearchRegion
                         ) -> ob.Keypoints:
        # On the colour thread, beside the grey search: the colour detector, never ``_sift``.
        if self.idea == "colour features at full resolution":
            return ob.Keypoints.concat([self.keypoints(c, region, sift=self._colour_sift)
                                        for c in ob.opponent(colour)])
        if self.idea.startswith("colour features: only "):
            o1, o2 = ob.opponent(colour)
            chan = o1 if "red-green" in self.idea else o2
            return self.keypoints(chan, region, sift=self._colour_sift,
                                  factor=ob.COLOUR_SHRINK * self.shrink_factor(crop))
        return super().colour_keypoints(colour, crop, region)

    def _segmentation(self, region: ob.SearchRegion) -> ob.SearchRegion:
        """The person-segmentation ideas: the landmark model's mask taken off the region."""
        if "segmentation" not in self.idea or self._landmarks is None:
            return region
        person = self.person.get(id(self._landmarks))
        if person is None:
            return region
        h, w = region.shape()
        mask = region.mask.copy()
        mask[person[region.y0:region.y0 + h, region.x0:region.x0 + w]] = 0
        return dataclasses.replace(region, mask=mask)

    def _distinctive(self, crop: np.ndarray, region: ob.SearchRegion, forearm: float
                     ) -> ob.Keypoints:
        kp = self.keypoints(crop, region, describe=True)
        if len(kp.response) < 2 or kp.descriptors is None:
            return kp
        desc = kp.descriptors
        d = desc / np.maximum(np.linalg.norm(desc, axis=1, keepdims=True), 1e-9)
        dist2 = np.maximum(2.0 - 2.0 * d @ d.T, 0.0)
        r = self.cfg.cluster_radius * forearm
        near = ((kp.xy[:, None, :] - kp.xy[None, :, :]) ** 2).sum(-1) <= r * r
        dist2[near] = np.inf
        nn = np.sqrt(dist2.min(axis=1))
        nn[~np.isfinite(nn)] = 1.0
        return ob.Keypoints(kp.xy, kp.response * nn, kp.size)

    def pointed_scores(self, cands: list[ob.Candidate], kp: ob.Keypoints, colour: np.ndarray,
                       region: ob.SearchRegion, aoi: AreaOfInterest) -> np.ndarray:
        forearm = aoi.forearm
        centres = np.array([c.centre for c in cands])
        local = centres - (region.x0, region.y0)
        strength = np.array([c.strength for c in cands])
        angle = ob.off_axis_angle(aoi, centres)
        if self.idea.startswith("prior σ = "):
            sigma = float(self.idea.split("= ")[1].split()[0])
            return strength * np.exp(-0.5 * (angle / sigma) ** 2)
        score = super().pointed_scores(cands, kp, colour, region, aoi)
        r = self.cfg.cluster_radius * forearm
        if "to the ray" in self.idea:  # × a Gaussian of the centre's distance to the ray
            sigma = float(self.idea.split("σ = ")[1].split()[0])
            u = (aoi.wrist - aoi.elbow) / max(forearm, 1e-9)
            d = centres - aoi.wrist
            off = np.abs(u[0] * d[:, 1] - u[1] * d[:, 0]) / forearm
            return score * np.exp(-0.5 * (off / sigma) ** 2)
        if self.idea == "per-member strength":
            members = (((kp.xy[None, :, :] - centres[:, None, :]) ** 2).sum(-1) <= r * r).sum(1)
            return score / np.sqrt(np.maximum(members, 1))
        if self.idea == "global colour contrast":
            sal = histogram_contrast(colour, region.mask)
            return score * _disc_means(sal, local, 0.3 * forearm)
        if self.idea == "spectral residual":
            assert self._gray is not None
            sal = spectral_residual(self._gray, forearm)
            return score * np.sqrt(_disc_means(sal, local, 0.3 * forearm))
        if self.idea == "feature excess (CFAR)":
            inside = (region.mask > 0).astype(np.float64)
            area_in = _disc_means(inside, local, r) * (2 * r + 1) ** 2
            area_out = _disc_means(inside, local, 2 * r) * (4 * r + 1) ** 2 - area_in
            d = np.abs(kp.xy[None, :, :] - centres[:, None, :])
            near = (d <= r).all(-1)
            ring = (d <= 2 * r).all(-1) & ~near
            density = (ring @ kp.response) / np.maximum(area_out, 1.0)
            excess = np.maximum(near @ kp.response - density * area_in, 0.0)
            return excess * ob.pointing_prior(angle) + 1e-9 * score
        return score


IDEAS = (
    "forearm-scale SIFT", "feature size", "per-member strength", "distinctive features",
    "global colour contrast", "spectral residual", "feature excess (CFAR)",
    "prior σ = 0.05 rad (fitted)", "prior σ = 0.1 rad (fitted)",
    "person segmentation, not the skeleton", "person segmentation and the skeleton",
    "centroid: the cluster's extent centre",
    "centroid × its distance to the ray, σ = 0.5 forearm",
    "centroid × its distance to the ray, σ = 1 forearm",
    "weighted centre × its distance to the ray, σ = 0.5 forearm",
    "nothing found: SIFT again haze-normalised",
    "nothing found: SIFT again at half the contrast threshold",
    "colour features at full resolution",
    "colour features: only red-green (R - G)",
    "colour features: only yellow-blue (R + G - 2B)",
)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default=str(REPO / "config" / "dipd.yaml"))
    ap.add_argument("--photos", type=Path, default=rs.DEFAULT_PHOTOS)
    ap.add_argument("--only", action="append", choices=IDEAS, help="run just these ideas")
    ap.add_argument("--json", action="store_true", help="print the report as JSON")
    args = ap.parse_args(argv)
    cfg: Config = load_config(args.config)
    ideas = args.only or list(IDEAS)
    def skeleton(name: str) -> Callable[[Config], Config]:
        keep = name != "person segmentation, not the skeleton"
        return lambda c: dataclasses.replace(  # the old figure: no person boxes either
            c, objects=dataclasses.replace(c.objects, exclude_body=keep,
                                           exclude_persons=c.objects.exclude_persons and keep))

    variants: list[rs.Variant] = [("configured", lambda c: c)]
    variants += [(name, skeleton(name)) for name in ideas]

    def finder_for(name: str, c: Config, scenes: list[rs.Scene]) -> ob.ObjectFinder:
        if name == "configured":
            return ob.ObjectFinder(c.objects)
        person = {id(s.pose.landmarks): s.person for s in scenes  # the finder sees landmarks
                  if s.pose is not None and s.person is not None}
        return IdeaFinder(c.objects, name, person)

    rep = rs.run_real_eval(cfg, args.photos, variants=variants, finder_for=finder_for)
    if args.json:
        print(json.dumps(rep, indent=1))
    else:
        print(rs.format_real(rep))
    return 0


if __name__ == "__main__":
    sys.exit(main())
