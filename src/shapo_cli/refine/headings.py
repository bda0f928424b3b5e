"""Heading hypotheses: which quarter turn about its up axis explains an object's depth best?

A camera's heading from the detector is wrong by a quarter or half turn about its up axis more often than by a
few degrees (shipped weights, classic test split: of 139 matched cameras, 26 were 73-180° off and 4 were 5-13°
off): the front and side of a camera body look alike at 320x240. The scene priors' box-face turn (at most 45°)
keeps such an error, and a gradient refinement cannot leave its basin. Before the refinement, each object of
``HeadingConfig.categories`` (default: cameras; laptops gained nothing) is scored at its estimate turned by
``k * 360° / turns`` (k = 0..turns-1) about its own up axis (object-frame y), with its own code, centre and
scale, on what the camera saw of it (``refine.observe.Observation``):

    score_k = mean Huber(G(x_obs)) + w_free * mean relu(-min G along free-space rays)

(canonical units; the refinement's ``surface`` and ``free`` terms), and turned to the best quarter when its
score is below ``(1 - margin)`` times the unturned one. There is no colour term: the detector's appearance code
follows its own heading, so on the test splits colour preferred the detector's turn more often than not.

The front and back of many cameras (compacts, action and instant cameras of the wide library: a box with a short
lens) differ too little at the detector's code for this test: of 137 matched cameras of the wide test split, 23
were still wrong after refinement, 22 of them by a half turn. So each tested object also has a **rival**: it is
refined a second time, in the same batch, from the half turn of its start (``refine.run.refine_frame``), and
ends at the rival's refined pose and codes when the rival's final surface + free-space terms are
``rival_margin`` below its own. Refined, the code follows the data and the two ends differ more than the two
starts did (wide test split, 137 matched cameras: the better of the two ends is right for 133, the own end for
114); the margin was chosen on the validation splits (docs/experiments.md, "Half-turn rivals"). Where this
test itself turned the start by a half turn, the rival is the detector's heading, and the lower terms choose
(``turned_rival_margin``: the margin would hold back the detector's heading behind the test's weaker guess).
Where it turned the start a quarter, the detector's heading and its half turn are refined too, and the better of
them replaces the object's end where its terms are lower (``detector_rival``; ``refine.run._judge_detector_ends``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from shapo_cli.refine.losses import PoseBatch, bounded_sdf, ray_term, surface_term


@dataclass(frozen=True)
class HeadingChoice:
    """The scores of the tried turns (turns,), the chosen turn index (0: unturned) and its angle in degrees."""

    scores: np.ndarray
    turn: int
    degrees: float


def turned_about_up(camera_T_object: np.ndarray, degrees: float) -> np.ndarray:
    """The pose (4, 4) turned by ``degrees`` about the object's own up axis (object-frame +y), centre fixed."""
    a = np.deg2rad(degrees)
    c, s = np.cos(a), np.sin(a)
    Ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    out = np.array(camera_T_object, dtype=np.float64, copy=True)
    out[:3, :3] = out[:3, :3] @ Ry
    return out


@torch.no_grad()
def heading_scores(
    sdf,
    z_sdf: np.ndarray,
    camera_T_object: np.ndarray,
    scale: float,
    points: np.ndarray,
    free: np.ndarray,
    turns: int = 4,
    free_weight: float = 1.0,
    huber_delta: float = 0.05,
    device: torch.device | str = "cpu",
) -> np.ndarray:
    """(turns,) scores of the pose turned by k * 360° / turns about its up axis, k = 0..turns-1 (lower: better).

    ``sdf``: the prior's SDF field G(x (B, N, 3), z (B, D)); ``z_sdf`` (D,); ``points`` (N, 3) observed surface
    points and ``free`` (F, S, 3) free-space ray samples, camera frame, metres; ``device``: the field's.
    """
    poses = np.stack([turned_about_up(camera_T_object, 360.0 * k / turns) for k in range(turns)])
    pose = PoseBatch(
        torch.as_tensor(poses[:, :3, :3], dtype=torch.float32, device=device),
        torch.as_tensor(poses[:, :3, 3], dtype=torch.float32, device=device),
        torch.full((turns,), float(scale), device=device),
    )
    z = torch.as_tensor(np.asarray(z_sdf, np.float32), device=device)[None].expand(turns, -1)
    P = torch.as_tensor(np.asarray(points, np.float32), device=device)[None].expand(turns, -1, -1)
    every = torch.ones(P.shape[:2], dtype=torch.bool, device=device)
    score = surface_term(bounded_sdf(sdf, pose.to_canonical(P), z), every, huber_delta)
    free = np.asarray(free, np.float32)
    if free_weight > 0 and free.size:
        F = torch.as_tensor(free.reshape(1, -1, 3), device=device).expand(turns, -1, -1)
        g = bounded_sdf(sdf, pose.to_canonical(F), z).reshape(turns, free.shape[0], free.shape[1])
        score = score + free_weight * ray_term(g, torch.ones(g.shape[:2], dtype=torch.bool, device=device))
    return score.double().cpu().numpy()


def choose_heading(scores: np.ndarray, margin: float) -> HeadingChoice:
    """The best turn when its score is below ``(1 - margin)`` times the unturned one (index 0), else no turn."""
    scores = np.asarray(scores, dtype=np.float64)
    best = int(np.argmin(scores))
    if best != 0 and scores[best] < (1.0 - margin) * scores[0]:
        return HeadingChoice(scores, best, 360.0 * best / len(scores))
    return HeadingChoice(scores, 0, 0.0)


__all__ = ["HeadingChoice", "choose_heading", "heading_scores", "turned_about_up"]
