"""Test-time refinement of every object of a frame (ShAPO §3.5): codes, rotation, translation and scale by Adam.

Parametrization per object i (named parameter groups ``z_sdf/i``, ``z_tex/i``, ``rotation/i``,
``translation/i``, ``scale/i``, plus a shared ``texture_net`` in fine-tuning mode, appendix B):
- ``R = exp([omega]_x) R0``: an so(3) increment on the initial rotation, about the object's centre;
- ``t = t0 + s0 * dt``: translation increment in units of the initial scale (one learning rate fits all sizes);
- ``s = s0 * exp(log_s)``: the scale stays positive;
- ``z_sdf = mean + spread * u`` (and z_tex likewise): whitened by the category's training-code statistics
  (``code_statistics``), starting from the initial estimate or the category mean (u = 0).
Per-object learning rates are multiplied by the object's mask confidence (the paper's weighting), and decay
geometrically to ``lr.final_factor`` over the budget. All objects share the network calls of one iteration.
The losses of the config's mode (``fast``, ``hybrid``, ``paper``; see ``refine.config``) come from
``refine.losses``; the paper and hybrid modes extract the surface with ``extract.octree`` (or the dense grid).

Stages: after the main run (fast or hybrid), ``finish.iterations`` fast-mode iterations on pose, scale and shape
with the shape prior's weight ``finish.w_code_sdf`` (``_finish``; default 200 after 60 hybrid ones).

Robustness: an object whose observation has fewer than ``observe.min_valid_pixels`` points keeps its initial
estimate (flag ``insufficient_depth``). The best iterate of each object is kept; an object whose loss becomes
non-finite or exceeds ``guard.diverge_factor`` times its best, or whose scale leaves ``guard.scale_bounds`` times
the initial one, is rolled back to its best iterate and stopped (flag ``diverged``). An object stops early
(``converged``) when its best loss has not improved by ``schedule.rel_tol`` (relative) for ``schedule.patience``
iterations after ``schedule.min_iterations``.

Parts: ``RefineState`` holds what one run changes (the parameters ``_Params``, their Adam groups, the fields, the
observation draws of ``ObservationSampler``, the extraction cache) on one device; ``refine.stopping.step`` decides
early stop and divergence from each object's loss history alone; ``refine.losses`` computes the terms on an
``ObservationBatch``. ``_refine`` is the loop that ties them together.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from shapo_cli.adam import GroupAdam
from shapo_cli.categories import is_symmetric
from shapo_cli.errors import ShapoError
from shapo_cli.extract.dense import dense_extract
from shapo_cli.extract.octree import SurfacePoints, octree_extract, project_to_surface
from shapo_cli.geometry.rotations import axis_angle_to_matrix_torch
from shapo_cli.prior.fields import field_device
from shapo_cli.refine.config import RefineConfig
from shapo_cli.refine.losses import ObservationBatch, PoseBatch, code_losses, fast_losses, paper_losses
from shapo_cli.refine.observe import Observation
from shapo_cli.refine.stopping import CONVERGED, DIVERGED, StopState, step
from shapo_cli.runtime import resolve_precision

FLAG_INSUFFICIENT = "insufficient_depth"
FLAG_DIVERGED = "diverged"
FLAG_CONVERGED = "converged"
FLAG_BUDGET = "budget"


@dataclass(frozen=True, eq=False)
class ObjectInit:
    """One object's initial estimate: pose (4, 4), scale (bbox diagonal, m), codes (D,) or None, confidence."""

    category: str
    camera_T_object: np.ndarray
    scale: float
    z_sdf: np.ndarray | None = None
    z_tex: np.ndarray | None = None
    confidence: float = 1.0
    # rate factor of the rotation about the object's own up axis (its heading), on top of lr_rotation (1: free)
    yaw_factor: float = 1.0
    # key of the object's random draws (observed points, free-space rays, support columns, extracted cells), so that
    # they do not depend on the other objects of the batch; None: its index in the batch. A rival start shares its
    # object's key: both ends are refined against the same draws.
    draw_key: int | None = None


def draw_keys(inits: Sequence[ObjectInit]) -> list[int]:
    """Each object's ``draw_key``, its index in ``inits`` where it has none."""
    return [i if o.draw_key is None else int(o.draw_key) for i, o in enumerate(inits)]


@dataclass(eq=False)
class RefinedObject:
    """The refined estimate of one object, with its loss trajectory and flags."""

    camera_T_object: np.ndarray
    scale: float
    z_sdf: np.ndarray
    z_tex: np.ndarray
    iterations: int
    losses: list[float]
    final_terms: dict[str, float]
    flags: list[str]
    best_iteration: int = 0


@dataclass(eq=False)
class RefineResult:
    objects: list[RefinedObject]
    seconds: float
    texture_state: dict[str, torch.Tensor] | None = None  # fine-tuned texture weights, if any
    stats: dict[str, float] = field(default_factory=dict)


def code_statistics(
    prior, category: str, whiten: bool = True
) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
    """Per-dimension mean and spread (D,) of the category's training codes, for z_sdf and z_tex.

    The codes are optimized whitened, ``z = mean + spread * u``: one learning rate then means the same step in
    every dimension and for every prior, and ``mean(u^2)`` is the Gaussian prior of the category's code
    distribution. The spread is floored at a tenth of its average (dimensions the training never moved); a
    prior without instance codes (the tests' analytic ones) gets mean = category codes, spread = 1.
    """
    mean_sdf, mean_tex = prior.category_codes(category)
    out = {}
    table = {"z_sdf": getattr(prior, "z_sdf", None), "z_tex": getattr(prior, "z_tex", None)}
    cats = list(getattr(prior, "categories", []) or [])
    idx = [i for i, c in enumerate(cats) if c == category]
    for kind, mean in (("z_sdf", mean_sdf), ("z_tex", mean_tex)):
        codes = table[kind]
        if codes is None or len(idx) < 2 or not whiten:
            out[kind] = (mean.float(), torch.ones_like(mean, dtype=torch.float32))
            continue
        sd = codes[idx].float().std(dim=0)
        out[kind] = (mean.float(), sd.clamp(min=0.1 * float(sd.mean()) + 1e-8))
    return out


class _Params:
    """Leaf tensors of every object, and the frozen initial pose they are increments on."""

    def __init__(
        self,
        inits: list[ObjectInit],
        prior,
        device: torch.device,
        whiten: bool = True,
        tilt_factor: float = 1.0,
    ) -> None:
        self.device = device
        f32 = {"dtype": torch.float32, "device": device}
        self.R0 = torch.tensor(np.stack([o.camera_T_object[:3, :3] for o in inits]), **f32)
        # Rotation increments of non-symmetric objects with tilt_factor != 1 or a yaw_factor != 1 live in the object
        # frame, their x and z components (tilting the up axis) scaled by tilt_factor and their y component (the
        # heading) by the object's yaw_factor; every other increment is a camera-frame axis-angle.
        in_object = [
            (tilt_factor != 1.0 or o.yaw_factor != 1.0) and not is_symmetric(o.category) for o in inits
        ]
        self.in_object = torch.tensor(in_object, dtype=torch.bool, device=device)
        self.axis_scale = torch.tensor(
            [[tilt_factor, float(o.yaw_factor), tilt_factor] for o in inits], **f32
        )
        self.t0 = torch.tensor(np.stack([o.camera_T_object[:3, 3] for o in inits]), **f32)
        self.s0 = torch.tensor([float(o.scale) for o in inits], **f32)
        self.categories = [o.category for o in inits]
        self.leaves: dict[str, list[torch.Tensor]] = {
            k: [] for k in ("z_sdf", "z_tex", "rotation", "translation", "scale")
        }
        self.mu: dict[str, torch.Tensor] = {}
        self.sd: dict[str, torch.Tensor] = {}
        mus, sds = {"z_sdf": [], "z_tex": []}, {"z_sdf": [], "z_tex": []}
        for o in inits:
            stats = code_statistics(prior, o.category, whiten)
            given = {"z_sdf": o.z_sdf, "z_tex": o.z_tex}
            for kind in ("z_sdf", "z_tex"):
                mu, sd = stats[kind]
                z = mu if given[kind] is None else prior.check_code(kind, given[kind])
                mu, sd = mu.to(device), sd.to(device)
                u = (z.float().to(device) - mu) / sd
                self.leaves[kind].append(u.detach().clone().requires_grad_(True))
                mus[kind].append(mu)
                sds[kind].append(sd)
            self.leaves["rotation"].append(torch.zeros(3, device=device, requires_grad=True))
            self.leaves["translation"].append(torch.zeros(3, device=device, requires_grad=True))
            self.leaves["scale"].append(torch.zeros(1, device=device, requires_grad=True))
        for kind in ("z_sdf", "z_tex"):
            self.mu[kind] = torch.stack(mus[kind])
            self.sd[kind] = torch.stack(sds[kind])

    def whitened(self, idx: list[int]) -> tuple[torch.Tensor, torch.Tensor]:
        """The optimized codes u (b, D) of the objects ``idx``: z = mu + sd * u."""
        return (
            torch.stack([self.leaves["z_sdf"][i] for i in idx]),
            torch.stack([self.leaves["z_tex"][i] for i in idx]),
        )

    def stacked(self, idx: list[int]):
        """(z_sdf (b, D), z_tex (b, D), R (b, 3, 3), t (b, 3), s (b,)) of the objects ``idx``."""
        L = self.leaves
        us, ut = self.whitened(idx)
        zs = self.mu["z_sdf"][idx] + self.sd["z_sdf"][idx] * us
        zt = self.mu["z_tex"][idx] + self.sd["z_tex"][idx] * ut
        om = torch.stack([L["rotation"][i] for i in idx])
        dt = torch.stack([L["translation"][i] for i in idx])
        ls = torch.cat([L["scale"][i] for i in idx])
        R0, in_object = self.R0[idx], self.in_object[idx]
        if bool(in_object.any()):  # exp(R0 w) R0 = R0 exp(w): w in the object frame, tilt and heading scaled
            w_object = torch.einsum("bij,bj->bi", R0, om * self.axis_scale[idx])
            om = torch.where(in_object[:, None], w_object, om)
        R = axis_angle_to_matrix_torch(om) @ R0
        s0 = self.s0[idx]
        return zs, zt, R, self.t0[idx] + s0[:, None] * dt, s0 * torch.exp(ls)

    def codes(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        with torch.no_grad():
            zs, zt, *_ = self.stacked([i])
        return zs[0].cpu().numpy().copy(), zt[0].cpu().numpy().copy()

    def snapshot(self, i: int) -> dict[str, torch.Tensor]:
        return {k: v[i].detach().clone() for k, v in self.leaves.items()}

    def restore(self, i: int, snap: dict[str, torch.Tensor]) -> None:
        with torch.no_grad():
            for k, v in snap.items():
                self.leaves[k][i].copy_(v)

    def scale_ratio(self, i: int) -> float:
        return float(torch.exp(self.leaves["scale"][i].detach())[0])

    def poses(self, idx: list[int]) -> tuple[torch.Tensor, torch.Tensor, PoseBatch]:
        """(z_sdf (b, D), z_tex (b, D), their PoseBatch) of the objects ``idx``."""
        zs, zt, R, t, s = self.stacked(idx)
        return zs, zt, PoseBatch(R, t, s)

    def pose(self, i: int) -> tuple[np.ndarray, float]:
        with torch.no_grad():
            _, _, R, t, s = self.stacked([i])
        T = np.eye(4)
        # Re-orthonormalize in float64: the pose JSON checks det(R) = +1 to 1e-3 and we chain float32 products.
        U, _, Vt = np.linalg.svd(R[0].double().cpu().numpy())
        T[:3, :3] = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
        T[:3, 3] = t[0].double().cpu().numpy()
        return T, float(s[0])


def build_optimizer(
    params: _Params,
    cfg: RefineConfig,
    confidences: list[float],
    texture_net: torch.nn.Module | None = None,
    categories: list[str] | None = None,
) -> GroupAdam:
    """Adam over named parameter groups ``KIND/i`` (and ``texture_net``), learning rates from the config.

    ``categories`` (one per object): rotations of y-symmetric ones get ``cfg.lr.rotation_symmetric`` times the rate.
    """
    lrs = {
        "z_sdf": cfg.lr.z_sdf,
        "z_tex": cfg.lr.z_tex,
        "rotation": cfg.lr.rotation,
        "translation": cfg.lr.translation,
        "scale": cfg.lr.scale,
    }
    groups = []
    for kind, leaves in params.leaves.items():
        for i, leaf in enumerate(leaves):
            conf = min(1.0, max(cfg.lr.min_confidence, confidences[i])) if cfg.lr.confidence_lr else 1.0
            lr = lrs[kind] * conf if kind in cfg.optimize else 0.0
            if kind == "rotation" and categories is not None and is_symmetric(categories[i]):
                lr *= cfg.lr.rotation_symmetric
            groups.append({"params": [leaf], "lr": lr, "base_lr": lr, "name": f"{kind}/{i}", "object": i})
    if texture_net is not None and any(True for _ in texture_net.parameters()):
        groups.append(
            {
                "params": list(texture_net.parameters()),
                "lr": cfg.lr.texture_net,
                "base_lr": cfg.lr.texture_net,
                "name": "texture_net",
                "object": -1,
            }
        )
    return GroupAdam(groups)


def _pad_rows(arrays: list[np.ndarray], n: int, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    out = torch.zeros(len(arrays), n, 3, device=device)
    valid = torch.zeros(len(arrays), n, dtype=torch.bool, device=device)
    for i, a in enumerate(arrays):
        k = min(n, len(a))
        out[i, :k] = torch.as_tensor(a[:k], dtype=torch.float32, device=device)
        valid[i, :k] = True
    return out, valid


class ObservationSampler:
    """Fixed-size random subsets of each object's ``Observation`` as an ``ObservationBatch`` on ``device``.

    The observed points and sensor-hole targets are drawn once; the free-space rays and support columns are redrawn
    by ``draw_free`` (a fixed set leaves gaps between rays where a sliver of the model can hide).
    """

    def __init__(
        self,
        obs: list[Observation],
        cfg: RefineConfig,
        gens: Sequence[np.random.Generator],
        device: torch.device,
    ) -> None:
        # one generator per object: its draws do not depend on the other objects
        self.obs, self.cfg, self.gens, self.device = obs, cfg, list(gens), device
        n = cfg.observe.n_surface_points
        pts, cols = [], []
        for o, gen in zip(obs, self.gens, strict=True):
            k = min(n, len(o.points))
            idx = gen.choice(len(o.points), size=k, replace=False) if len(o.points) else np.zeros(0, int)
            pts.append(o.points[idx])
            cols.append(o.colors[idx])
        self.points, self.valid = _pad_rows(pts, n, device)
        self.colors, _ = _pad_rows(cols, n, device)
        self.holes = self.holes_valid = None
        if cfg.mode != "fast" and any(len(o.holes) for o in obs):  # Chamfer targets only
            rows = []
            for o, gen in zip(obs, self.gens, strict=True):
                k = min(cfg.observe.n_hole_points, len(o.holes))
                rows.append(o.holes[gen.choice(len(o.holes), size=k, replace=False)] if k else o.holes[:0])
            self.holes, self.holes_valid = _pad_rows(rows, max(1, cfg.observe.n_hole_points), device)
        self.draw_free()

    def draw_free(self) -> None:
        """New free-space rays and support columns."""
        fs, dev = self.cfg.free_space, self.device
        S, R = fs.free_samples_per_ray, max(1, fs.n_free_rays)
        self.free = torch.zeros(len(self.obs), R, S, 3, device=dev)
        self.free_valid = torch.zeros(len(self.obs), R, dtype=torch.bool, device=dev)
        for i, o in enumerate(self.obs):
            f = min(R, len(o.free))
            if f:
                sel = o.free[self.gens[i].choice(len(o.free), size=f, replace=False)]
                self.free[i, :f] = torch.as_tensor(sel, dtype=torch.float32, device=dev)
                self.free_valid[i, :f] = True
        self.support = self.support_valid = None
        if self.cfg.weights.support > 0:
            P = max(1, fs.n_support_columns)
            self.support = torch.zeros(len(self.obs), P, S, 3, device=dev)
            self.support_valid = torch.zeros(len(self.obs), P, dtype=torch.bool, device=dev)
            for i, o in enumerate(self.obs):
                cols = o.support
                f = min(P, len(cols))
                if f and cols.shape[1] == S:
                    sel = cols[self.gens[i].choice(len(cols), size=f, replace=False)]
                    self.support[i, :f] = torch.as_tensor(sel, dtype=torch.float32, device=dev)
                    self.support_valid[i, :f] = True

    def batch(self, idx: list[int]) -> ObservationBatch:
        """The current draws of the objects ``idx``."""
        return ObservationBatch(
            self.points,
            self.colors,
            self.valid,
            self.free,
            self.free_valid,
            self.support,
            self.support_valid,
            self.holes,
            self.holes_valid,
        ).rows(idx)


def refine_objects(
    prior,
    inits: list[ObjectInit],
    observations: list[Observation],
    cfg: RefineConfig | None = None,
    progress: Callable[[int, float], None] | None = None,
    precision: str = "auto",
    device: str | torch.device | None = None,
) -> RefineResult:
    """Refine every object of a frame together; see the module docstring. ``progress(iteration, loss)``.

    ``precision`` (``shapo_cli.runtime.PRECISIONS``) is that of the SDF network; the texture SIREN always runs in
    float32. It runs on the caller's torch threads. ``device``: where the parameters and observation tensors live
    (None: the prior's, ``default_device``); the prior's networks must be there too.
    """
    cfg = cfg or RefineConfig()
    if len(inits) != len(observations):
        raise ShapoError(f"refine: {len(inits)} initial estimates but {len(observations)} observations")
    # each object's draws keyed by its place in the caller's batch (kept by the finishing stage's subset)
    inits = [replace(o, draw_key=k) for o, k in zip(inits, draw_keys(inits), strict=True)]
    dev = torch.device(device) if device is not None else default_device(prior)
    bf16 = resolve_precision(precision, str(dev), warn=None) == "bf16"
    t_start = time.perf_counter()
    result = _refine(prior, inits, observations, cfg, progress, t_start, bf16, dev)
    if cfg.finish_budget > 0:
        result = _finish(prior, inits, observations, cfg, progress, t_start, result, bf16, dev)
    return result


def finish_config(cfg: RefineConfig) -> RefineConfig:
    """The finishing stage's config: fast mode, a fixed budget, the texture network's weights left as they are."""
    return cfg.override(
        mode="fast",
        iterations=cfg.finish.iterations,
        min_iterations=cfg.finish.iterations,
        finish_iterations=0,
        fine_tune_texture=False,
        w_code_sdf=cfg.finish.w_code_sdf,
        color_points=cfg.finish.color_points,
    )


def prior_with_texture(prior, texture_state: dict[str, torch.Tensor] | None):
    """``prior`` itself, or a shallow copy carrying a frame's fine-tuned texture network (appendix B)."""
    if texture_state is None:
        return prior
    out = copy.copy(prior)
    out.texture = copy.deepcopy(prior.texture)
    out.texture.load_state_dict(texture_state)
    return out


def _finish(
    prior, inits, observations, cfg, progress, t_start, first: RefineResult, bf16: bool, device: torch.device
) -> RefineResult:
    """Go on from the main run's best iterates with the fast terms alone (``finish_iterations``).

    Measured on synth test frames: a hybrid run settles at "a thinner object nearer the camera" (bottles 1 cm too
    narrow and 0.5-0.7 cm too close) and stays there after 600 iterations, with or without the shape prior, while
    the same codes fitted at the true pose recover the width to 1-3 mm. There the surface term is 10x lower than at
    the hybrid result, but the Chamfer term (its floor set by a few hundred extracted model points) is the same at
    both and 20x larger. The fast terms alone, with no shape prior, leave that valley. Each object's flags are the
    main run's, then this stage's prefixed ``finish_``; its loss trajectory runs on.
    """
    fcfg = finish_config(cfg)
    todo = [i for i, r in enumerate(first.objects) if FLAG_INSUFFICIENT not in r.flags]
    if not todo:
        return first
    starts = [
        replace(
            inits[i],
            camera_T_object=first.objects[i].camera_T_object,
            scale=first.objects[i].scale,
            z_sdf=first.objects[i].z_sdf,
            z_tex=first.objects[i].z_tex,
        )
        for i in todo
    ]
    offset = int(first.stats.get("iterations", 0))
    stage_progress = None if progress is None else (lambda it, loss: progress(offset + it, loss))
    # The appearance goes on against the main run's fine-tuned texture network, if it has one.
    tuned = prior_with_texture(prior, first.texture_state)
    second = _refine(
        tuned, starts, [observations[i] for i in todo], fcfg, stage_progress, t_start, bf16, device
    )
    objects = list(first.objects)
    for i, r in zip(todo, second.objects):
        a = first.objects[i]
        objects[i] = RefinedObject(
            camera_T_object=r.camera_T_object,
            scale=r.scale,
            z_sdf=r.z_sdf,
            z_tex=r.z_tex,
            iterations=a.iterations + r.iterations,
            losses=a.losses + r.losses,
            final_terms=r.final_terms,
            flags=a.flags + [f"finish_{f}" for f in r.flags],
            best_iteration=a.iterations + r.best_iteration,
        )
    stats = {**first.stats, "iterations": float(offset + second.stats.get("iterations", 0))}
    return RefineResult(objects, second.seconds, first.texture_state, stats)


def default_device(prior) -> torch.device:
    """Where the refinement runs: the device of the prior's SDF network (CPU for a field without parameters)."""
    return field_device(getattr(prior, "sdf", None))


class _SurfaceCache:
    """The last extraction of the paper and hybrid modes, and which objects (in batch order) it holds.

    Every ``extract.extract_every`` iterations the occupancy search runs again; in between, its grid points are
    re-projected with the current codes (the projection is cheap, the search is not). Objects that stopped leave
    the batch: the others keep their grid points until the next scheduled extraction (re-extracting all of them
    whenever one converged cost a fifth of the extractions of a 5-object frame).
    """

    def __init__(self, cfg: RefineConfig, seeds: Sequence[int]) -> None:
        self.cfg = cfg
        # one per object, on the CPU whatever the device: the cell draws (extract.octree._subsample) are made there
        self.generators = [torch.Generator().manual_seed(int(seed)) for seed in seeds]
        self.surface: SurfacePoints | None = None
        self.objects: list[int] = []

    def surface_for(
        self, sdf, texture, zs, zt, active: list[int], it: int, with_color: bool
    ) -> SurfacePoints:
        """Surface points of the objects ``active`` at iteration ``it`` for codes zs, zt (b, D)."""
        if self.surface is not None and self.objects != active and set(active) <= set(self.objects):
            self.surface = _select_rows(self.surface, [self.objects.index(i) for i in active])
            self.objects = list(active)
        if self.surface is None or it % self.cfg.extract.extract_every == 0 or self.objects != active:
            gens = [self.generators[i] for i in active]
            self.surface = _extract(sdf, texture, zs, zt, self.cfg, gens, with_color)
            self.objects = list(active)
            return self.surface
        return _reproject(sdf, texture, self.surface, zs, zt, with_color)


@dataclass(eq=False)
class RefineState:
    """Everything one refinement run changes or reads per iteration: the objects' parameters and their Adam groups,
    the fields (the SDF possibly under bf16, the texture possibly a fine-tuned copy), the observation draws, the
    extraction cache and the device all their tensors live on."""

    cfg: RefineConfig
    params: _Params
    opt: GroupAdam
    sdf: Callable
    texture: torch.nn.Module
    texture_net: torch.nn.Module | None
    sampler: ObservationSampler
    surfaces: _SurfaceCache
    device: torch.device

    @classmethod
    def start(cls, prior, inits, observations, cfg: RefineConfig, bf16: bool, device: torch.device):
        torch.manual_seed(cfg.seed)
        seeds = [np.random.SeedSequence([cfg.seed, k]) for k in draw_keys(inits)]
        params = _Params(inits, prior, device, cfg.whiten_codes, cfg.lr.rotation_tilt)
        texture, texture_net = prior.texture, None
        if cfg.fine_tune_texture and "z_tex" in cfg.optimize:
            texture_net = copy.deepcopy(prior.texture).requires_grad_(True)
            texture = texture_net
        opt = build_optimizer(
            params, cfg, [o.confidence for o in inits], texture_net, [o.category for o in inits]
        )
        sdf = _bf16_sdf(prior.sdf) if bf16 else prior.sdf
        sampler = ObservationSampler(observations, cfg, [np.random.default_rng(q) for q in seeds], device)
        surfaces = _SurfaceCache(cfg, [int(q.generate_state(1, np.uint64)[0] >> 1) for q in seeds])
        return cls(cfg, params, opt, sdf, texture, texture_net, sampler, surfaces, device)

    @property
    def with_color(self) -> bool:
        return "z_tex" in self.cfg.optimize or self.texture_net is not None

    def losses(self, active: list[int], it: int) -> dict[str, torch.Tensor]:
        """Per-object (b,) loss terms of the objects ``active`` at iteration ``it`` (the config's mode)."""
        cfg = self.cfg
        zs, zt, pose = self.params.poses(active)
        obs = self.sampler.batch(active)
        terms: dict[str, torch.Tensor] = {}
        if cfg.mode != "paper" or cfg.weights.free > 0 or cfg.weights.support > 0:
            # Observed-point terms (fast, hybrid) and free space (every mode where it is weighted); in paper mode
            # the observed points are left out (its surface term is the Chamfer distance).
            terms = fast_losses(
                self.sdf,
                self.texture,
                zs,
                zt,
                pose,
                obs,
                observed=cfg.mode != "paper",
                with_color=self.with_color,
                huber_delta=cfg.weights.huber_delta,
                color_points=cfg.observe.color_points,
            )
        if cfg.mode != "fast":
            # the model points' colours enter only the paper mode's colour term (hybrid colours the observed
            # points, in fast_losses): elsewhere a texture pass over them would be thrown away
            model_color = self.with_color and cfg.mode == "paper"
            cells = self.surfaces.surface_for(self.sdf, self.texture, zs, zt, active, it, model_color)
            terms.update(
                paper_losses(cells, pose, obs, with_color=model_color, visible_only=cfg.extract.visible_only)
            )
        terms.update(code_losses(*self.params.whitened(active)))
        return {k: v.float() for k, v in terms.items()}

    def set_learning_rates(self, it: int) -> None:
        """Geometric decay from the base rates to ``lr.final_factor`` of them over the budget."""
        decay = self.cfg.lr.final_factor ** (it / max(1, self.cfg.schedule.iterations - 1))
        for g in self.opt.param_groups:
            g["lr"] = g["base_lr"] * decay

    def descend(self, loss: torch.Tensor) -> None:
        """One Adam step on ``loss``; non-finite gradient entries count as zero."""
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        for g in self.opt.param_groups:
            for p in g["params"]:
                if p.grad is not None:
                    torch.nan_to_num_(p.grad, nan=0.0, posinf=0.0, neginf=0.0)
        self.opt.step()


def _refine(
    prior, inits, observations, cfg: RefineConfig, progress, t_start, bf16: bool, device: torch.device
) -> RefineResult:
    """One run (the main one, or the finishing stage): the loop over iterations; see the module docstring."""
    B = len(inits)
    state = RefineState.start(prior, inits, observations, cfg, bf16, device)
    params = state.params
    weights = cfg.weights.term_weights()
    lo, hi = cfg.guard.scale_bounds

    flags: list[list[str]] = [[] for _ in range(B)]
    done = [False] * B
    for i, o in enumerate(observations):
        if len(o.points) < cfg.observe.min_valid_pixels:
            flags[i].append(FLAG_INSUFFICIENT)
            done[i] = True
    stops = [StopState() for _ in range(B)]
    best_snap = [params.snapshot(i) for i in range(B)]
    best_terms: list[dict[str, float]] = [{} for _ in range(B)]
    trajectory: list[list[float]] = [[] for _ in range(B)]
    n_iter = 0

    for it in range(cfg.schedule.iterations):
        active = [i for i in range(B) if not done[i]]
        if not active:
            break
        n_iter = it + 1
        every = cfg.free_space.free_resample_every
        if every > 0 and it > 0 and it % every == 0:
            state.sampler.draw_free()
        state.set_learning_rates(it)
        terms = state.losses(active, it)
        per_obj = sum(weights[k] * v for k, v in terms.items())  # (b,)
        values = per_obj.detach().cpu().numpy()
        stop_now = []
        for j, i in enumerate(active):
            raw = float(values[j])
            trajectory[i].append(raw)
            after = step(stops[i], raw, cfg.schedule, cfg.guard)
            if after.verdict == DIVERGED or not lo <= params.scale_ratio(i) <= hi:
                # rolled back to the best iterate before this one (the scale check is not the loss's)
                stops[i] = replace(stops[i], verdict=DIVERGED)
                flags[i].append(FLAG_DIVERGED)
                stop_now.append(i)
                continue
            stops[i] = after
            if after.improved:
                best_snap[i] = params.snapshot(i)
                best_terms[i] = {k: float(t_[j].detach()) for k, t_ in terms.items()}
            if after.verdict == CONVERGED:
                flags[i].append(FLAG_CONVERGED)
                stop_now.append(i)
        if progress is not None:
            progress(it, float(np.nansum(values)))
        keep = [j for j, i in enumerate(active) if i not in stop_now]
        if keep:
            state.descend(per_obj[keep].sum())
        for i in stop_now:
            done[i] = True
    for i in range(B):
        if not done[i]:
            flags[i].append(FLAG_BUDGET)
        params.restore(i, best_snap[i])

    objects = []
    for i in range(B):
        T, s = params.pose(i)
        if FLAG_INSUFFICIENT in flags[i]:
            T, s = np.asarray(inits[i].camera_T_object, dtype=np.float64), float(inits[i].scale)
        zs, zt = params.codes(i)
        objects.append(
            RefinedObject(
                camera_T_object=T,
                scale=s,
                z_sdf=zs,
                z_tex=zt,
                iterations=len(trajectory[i]),
                losses=trajectory[i],
                final_terms=best_terms[i],
                flags=flags[i],
                best_iteration=stops[i].best_iteration,
            )
        )
    tex_state = None
    if state.texture_net is not None:
        tex_state = {k: v.detach().clone() for k, v in state.texture_net.state_dict().items()}
    seconds = time.perf_counter() - t_start
    return RefineResult(objects, seconds, tex_state, {"iterations": float(n_iter)})


def _bf16_sdf(field):
    """The SDF network under bfloat16 autocast, returning float32 (2-2.5x faster on CPUs with AMX/AVX512-BF16).

    Only the SDF: the texture SIREN's sin(omega0 x) loses its phase in bfloat16.
    """

    def sdf(points: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        with torch.autocast(points.device.type, dtype=torch.bfloat16):
            return field(points, z).float()

    return sdf


def _extract(sdf, texture, zs, zt, cfg: RefineConfig, gen, with_color: bool):
    kw = dict(max_points=cfg.extract.max_model_points, generator=gen)
    if cfg.extract.extractor == "dense":
        surface = dense_extract(sdf, zs, cfg.extract.dense_resolution, cfg.extract.dense_band, **kw)
    else:
        surface = octree_extract(
            sdf, zs, cfg.extract.start_lod, cfg.extract.end_lod, occupancy=cfg.extract.occupancy, **kw
        )
    if with_color:  # colour moves the appearance only (see losses.fast_losses)
        surface.colors = texture(surface.points.detach(), zs.detach(), zt)
    return surface


def _select_rows(surface: SurfacePoints, rows: list[int]) -> SurfacePoints:
    """The SurfacePoints of the objects ``rows`` (indices into its batch), detached: their grid points only."""

    def pick(t):
        return None if t is None else t[rows].detach()

    return SurfacePoints(
        pick(surface.points),
        pick(surface.normals),
        pick(surface.sdf),
        surface.valid[rows],
        [surface.counts[r] for r in rows],
        [surface.evaluated[r] for r in rows],
        pick(surface.colors),
        surface.per_level,
    )


def _reproject(sdf, texture, surface: SurfacePoints, zs, zt, with_color: bool) -> SurfacePoints:
    """The last extraction's grid points projected again with the current codes zs (and coloured with zt)."""
    x = (surface.points + surface.normals * surface.sdf[..., None]).detach()  # the grid points again
    p, n, s = project_to_surface(sdf, x, zs)
    colors = texture(p.detach(), zs.detach(), zt) if with_color else None
    return SurfacePoints(p, n, s, surface.valid, surface.counts, surface.evaluated, colors, surface.per_level)


__all__ = [
    "FLAG_BUDGET",
    "FLAG_CONVERGED",
    "FLAG_DIVERGED",
    "FLAG_INSUFFICIENT",
    "ObjectInit",
    "ObservationSampler",
    "RefineResult",
    "RefineState",
    "RefinedObject",
    "build_optimizer",
    "default_device",
    "draw_keys",
    "refine_objects",
]
