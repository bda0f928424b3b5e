"""Training of the prior (ShAPO §3.3): the SDF auto-decoder with per-instance codes, then the texture field.

Phase 1 learns G and every z_sdf jointly (DeepSDF): clamped L1 on signed distances, a zero-mean Gaussian prior
on the codes, and the paper's contrastive term ``[m_pos - s_p]_+ + [s_n - m_neg]_+`` on cosine similarities of
codes, so that categories separate in the latent space. Phase 2 freezes G and the z_sdf table and learns the
texture field with a z_tex per instance by MSE on surface colours. Checkpoints are written atomically every
``checkpoint_every`` steps and every ``checkpoint_seconds``; a run given the same checkpoint path resumes from it
(the checkpoint settings themselves may differ).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from shapo_cli.errors import ShapoError
from shapo_cli.io.atomic import atomic_path
from shapo_cli.io.torch_files import load_torch_dict
from shapo_cli.prior.config import PriorConfig, TrainConfig, config_to_dict
from shapo_cli.prior.database import Prior
from shapo_cli.prior.fields import SDFField, TextureField
from shapo_cli.prior.sampling import InstanceSamples
from shapo_cli.runtime import autocast, resolve_precision

#: progress(phase, step, total_steps, losses) — called every few steps.
ProgressFn = Callable[[str, int, int, dict[str, float]], None]
CHECKPOINT_VERSION = 1


@dataclass
class SampleTensors:
    """Every instance's samples stacked: sdf_points (I, S, 3), sdf (I, S), surface (I, C, 3), colors (I, C, 3)."""

    sdf_points: torch.Tensor
    sdf: torch.Tensor
    surface: torch.Tensor
    colors: torch.Tensor
    names: list[str]
    categories: list[str]

    @classmethod
    def stack(cls, samples: Sequence[InstanceSamples]) -> SampleTensors:
        if not samples:
            raise ShapoError("no training instances")
        s_n = {len(s.sdf) for s in samples}
        c_n = {len(s.surface_points) for s in samples}
        if len(s_n) != 1 or len(c_n) != 1:
            raise ShapoError("instances were sampled with different sample counts; clear the sample cache")
        names = [s.name for s in samples]
        if len(set(names)) != len(names):
            raise ShapoError("duplicate instance names in the training set")
        return cls(
            torch.from_numpy(np.stack([s.sdf_points for s in samples])).float(),
            torch.from_numpy(np.stack([s.sdf for s in samples])).float(),
            torch.from_numpy(np.stack([s.surface_points for s in samples])).float(),
            torch.from_numpy(np.stack([s.surface_colors for s in samples])).float(),
            names,
            [s.category for s in samples],
        )


# ------------------------------------------------------------------------------------------------------ losses


def clamped_l1(pred: torch.Tensor, gt: torch.Tensor, delta: float) -> torch.Tensor:
    """DeepSDF's |clamp(pred, delta) - clamp(gt, delta)|, averaged."""
    return (pred.clamp(-delta, delta) - gt.clamp(-delta, delta)).abs().mean()


def contrastive_loss(codes: torch.Tensor, labels: torch.Tensor, m_pos: float, m_neg: float) -> torch.Tensor:
    """ShAPO's L_contrastive = [m_pos - s_p]_+ + [s_n - m_neg]_+ over all pairs of codes (I, D).

    s is the cosine similarity; positives are pairs of one category, negatives pairs of different ones. Each
    term is averaged over its pairs (zero when a term has no pairs).
    """
    zn = torch.nn.functional.normalize(codes, dim=-1)
    sim = zn @ zn.T
    same = labels[:, None] == labels[None, :]
    eye = torch.eye(len(codes), dtype=torch.bool, device=codes.device)
    pos, neg = same & ~eye, ~same
    zero = codes.sum() * 0.0
    l_pos = torch.relu(m_pos - sim[pos]).mean() if pos.any() else zero
    l_neg = torch.relu(sim[neg] - m_neg).mean() if neg.any() else zero
    return l_pos + l_neg


def sdf_losses(
    net: SDFField,
    codes: torch.Tensor,
    labels: torch.Tensor,
    idx: torch.Tensor,
    pts: torch.Tensor,
    gt: torch.Tensor,
    cfg: TrainConfig,
    precision: str = "fp32",
) -> dict[str, torch.Tensor]:
    """Named loss terms of one SDF step: instances idx (B,), points (B, P, 3), ground truth (B, P);
    ``precision`` fp32 | bf16 of the SDF network's forward pass."""
    z = codes[idx]
    with autocast(precision):
        pred = net(pts, z)
    return {
        "sdf": clamped_l1(pred.float(), gt, cfg.clamp_delta),
        "code_reg": cfg.code_reg * (z**2).sum(-1).mean(),
        "contrastive": cfg.contrastive_weight
        * contrastive_loss(codes, labels, cfg.margin_pos, cfg.margin_neg),
    }


def texture_losses(
    net: TextureField,
    z_sdf: torch.Tensor,
    z_tex: torch.Tensor,
    pts: torch.Tensor,
    colors: torch.Tensor,
    cfg: TrainConfig,
) -> dict[str, torch.Tensor]:
    """Named loss terms of one texture step: codes (B, D), points (B, P, 3), colours (B, P, 3)."""
    pred = net(pts, z_sdf, z_tex)
    return {"rgb": ((pred - colors) ** 2).mean(), "code_reg": cfg.code_reg * (z_tex**2).sum(-1).mean()}


# --------------------------------------------------------------------------------------------------- training


def _lr_factor(step: int, total: int, decay_at: Sequence[float]) -> float:
    return 0.5 ** sum(step >= f * total for f in decay_at)


def _batches(n: int, b: int, gen: torch.Generator):
    """Endless instance batches (B,), each instance at most once per epoch."""
    b = min(b, n)
    while True:
        perm = torch.randperm(n, generator=gen)
        for i in range(0, n - b + 1, b):
            yield perm[i : i + b]


#: TrainConfig keys that say when to save, not what is trained: a run resumes across a change of them.
#: Train settings a resume may change: the checkpoint schedule, and the threads older checkpoints recorded.
CHECKPOINT_KEYS = ("checkpoint_every", "checkpoint_seconds", "threads")


def _same_run(ident: Any) -> Any:
    """A checkpoint's identity without its checkpoint settings (what must match for a resume)."""
    if not isinstance(ident, dict) or not isinstance(ident.get("config"), dict):
        return ident
    config = dict(ident["config"])
    if isinstance(config.get("train"), dict):
        config["train"] = {k: v for k, v in config["train"].items() if k not in CHECKPOINT_KEYS}
    if isinstance(config.get("latent"), dict):  # older checkpoints recorded latent.threads too
        config["latent"] = {k: v for k, v in config["latent"].items() if k != "threads"}
    return {**ident, "config": config}


def _save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


def train_prior(
    samples: Sequence[InstanceSamples],
    cfg: PriorConfig,
    checkpoint: str | os.PathLike | None = None,
    progress: ProgressFn | None = None,
    meta: dict[str, Any] | None = None,
    precision: str = "auto",
    threads: int = 1,
) -> Prior:
    """Train both networks and all codes on the instances' samples; returns the Prior (not yet saved).

    With ``checkpoint`` set, state is saved there every ``cfg.train.checkpoint_every`` steps, every
    ``cfg.train.checkpoint_seconds`` and at each phase end, and an existing checkpoint of the same data and config
    is resumed. ``precision`` (``shapo_cli.runtime.PRECISIONS``) is the SDF network's; the texture SIREN trains in
    float32. ``threads``: torch CPU threads (measured: with other jobs on a 2-core CPU, 2 OpenMP threads ran 3-10x
    slower than 1).
    """
    tc = cfg.train
    precision = resolve_precision(precision, warn=None)
    data = SampleTensors.stack(samples)
    n = len(data.names)
    cat_names = sorted(set(data.categories))
    labels = torch.tensor([cat_names.index(c) for c in data.categories])
    old_threads = torch.get_num_threads()
    torch.set_num_threads(max(1, int(threads)))
    torch.manual_seed(tc.seed)
    gen = torch.Generator().manual_seed(tc.seed)

    sdf_net = SDFField(cfg.sdf)
    tex_net = TextureField(cfg.texture)
    z_sdf = torch.nn.Parameter(torch.randn(n, cfg.sdf.latent_dim, generator=gen) * tc.code_init_std)
    z_tex = torch.nn.Parameter(torch.randn(n, cfg.texture.latent_dim, generator=gen) * tc.code_init_std)
    opt_sdf = torch.optim.Adam(
        [
            {"name": "fields", "params": sdf_net.parameters(), "lr": tc.lr_net},
            {"name": "codes", "params": [z_sdf], "lr": tc.lr_codes},
        ]
    )
    opt_tex = torch.optim.Adam(
        [
            {"name": "fields", "params": tex_net.parameters(), "lr": tc.lr_tex_net},
            {"name": "codes", "params": [z_tex], "lr": tc.lr_tex_codes},
        ]
    )
    base_lrs = {id(opt_sdf): [tc.lr_net, tc.lr_codes], id(opt_tex): [tc.lr_tex_net, tc.lr_tex_codes]}
    ident = {"config": config_to_dict(cfg), "names": data.names}
    last_save = [time.monotonic()]
    phase, step, elapsed = "sdf", 0, {"sdf": 0.0, "texture": 0.0}
    history: list[dict[str, Any]] = []
    ckpt = Path(checkpoint) if checkpoint else None

    if ckpt is not None and ckpt.exists():
        st = load_torch_dict(ckpt, "prior checkpoint (delete it to start over)")
        if st.get("version") != CHECKPOINT_VERSION or _same_run(st.get("ident")) != _same_run(ident):
            raise ShapoError(
                f"{ckpt}: checkpoint of another training set or config; delete it or use another --out"
            )
        try:
            sdf_net.load_state_dict(st["sdf"])
            tex_net.load_state_dict(st["texture"])
            with torch.no_grad():
                z_sdf.copy_(st["z_sdf"])
                z_tex.copy_(st["z_tex"])
            opt_sdf.load_state_dict(st["opt_sdf"])
            opt_tex.load_state_dict(st["opt_tex"])
            gen.set_state(st["gen"])
            phase, step, elapsed, history = st["phase"], st["step"], dict(st["elapsed"]), list(st["history"])
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
            raise ShapoError(
                f"{ckpt}: damaged checkpoint ({type(exc).__name__} in its contents); delete it to start over"
            ) from None

    def snapshot() -> None:
        if ckpt is None:
            return
        last_save[0] = time.monotonic()
        _save_checkpoint(
            ckpt,
            {
                "version": CHECKPOINT_VERSION,
                "ident": ident,
                "sdf": sdf_net.state_dict(),
                "texture": tex_net.state_dict(),
                "z_sdf": z_sdf.detach().clone(),
                "z_tex": z_tex.detach().clone(),
                "opt_sdf": opt_sdf.state_dict(),
                "opt_tex": opt_tex.state_dict(),
                "gen": gen.get_state(),
                "phase": phase,
                "step": step,
                "elapsed": elapsed,
                "history": history,
            },
        )

    def run_phase(
        name: str, total: int, opt: torch.optim.Optimizer, one_step: Callable[[], dict[str, torch.Tensor]]
    ):
        nonlocal step
        t0 = time.perf_counter() - elapsed[name]
        running: dict[str, float] = {}
        while step < total:
            f = _lr_factor(step, total, tc.lr_decay_at)
            for group, lr in zip(opt.param_groups, base_lrs[id(opt)], strict=True):
                group["lr"] = lr * f
            losses = one_step()
            loss = sum(losses.values())
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            step += 1
            vals = {k: float(v.detach()) for k, v in losses.items()}
            running = {k: 0.9 * running.get(k, v) + 0.1 * v for k, v in vals.items()}
            if step % 25 == 0 or step == total:
                if progress:
                    progress(name, step, total, running)
            if step % max(1, total // 50) == 0 or step == total:
                history.append({"phase": name, "step": step, **{k: round(v, 6) for k, v in running.items()}})
            elapsed[name] = time.perf_counter() - t0
            due = tc.checkpoint_seconds > 0 and time.monotonic() - last_save[0] >= tc.checkpoint_seconds
            if ckpt is not None and (step % tc.checkpoint_every == 0 or step == total or due):
                snapshot()
        return running

    try:
        batches_sdf = _batches(n, tc.instances_per_batch, gen)
        final: dict[str, dict[str, float]] = {}
        if phase == "sdf":
            sdf_net.train()

            def sdf_step() -> dict[str, torch.Tensor]:
                idx = next(batches_sdf)
                pidx = torch.randint(data.sdf.shape[1], (len(idx), tc.points_per_instance), generator=gen)
                pts = data.sdf_points[idx[:, None], pidx]
                gt = data.sdf[idx[:, None], pidx]
                return sdf_losses(sdf_net, z_sdf, labels, idx, pts, gt, tc, precision)

            final["sdf"] = run_phase("sdf", tc.sdf_steps, opt_sdf, sdf_step)
            phase, step = "texture", 0
            snapshot()

        sdf_net.eval().requires_grad_(False)
        z_sdf_frozen = z_sdf.detach()
        batches_tex = _batches(n, tc.instances_per_batch, gen)

        def tex_step() -> dict[str, torch.Tensor]:
            idx = next(batches_tex)
            pidx = torch.randint(data.surface.shape[1], (len(idx), tc.tex_points_per_instance), generator=gen)
            pts = data.surface[idx[:, None], pidx]
            pts = pts + torch.randn(pts.shape, generator=gen) * tc.tex_surface_jitter
            return texture_losses(
                tex_net, z_sdf_frozen[idx], z_tex[idx], pts, data.colors[idx[:, None], pidx], tc
            )

        final["texture"] = run_phase("texture", tc.tex_steps, opt_tex, tex_step)
    finally:
        torch.set_num_threads(old_threads)

    info = {**(meta or {}), "precision": precision}
    info.update(
        {
            "train_seconds": {k: round(v, 1) for k, v in elapsed.items()},
            "final_losses": final,
            "history": history,
            "n_instances": n,
        }
    )
    info["torch_version"] = str(torch.__version__)
    return Prior(
        cfg,
        sdf_net,
        tex_net,
        data.names,
        data.categories,
        z_sdf.detach().clone(),
        z_tex.detach().clone(),
        meta=info,
    )


__all__ = ["SampleTensors", "clamped_l1", "contrastive_loss", "sdf_losses", "texture_losses", "train_prior"]
