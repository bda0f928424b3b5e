"""Adam over named parameter groups, for the small per-frame optimisations (refinement, latent fitting).

The update is torch.optim.Adam's (single-tensor form, no weight decay, no AMSGrad), step for step, so a
refinement gives the same numbers with either. It exists because constructing any ``torch.optim`` optimizer
imports ``torch._dynamo`` on first use: 1.5-3.5 s of a CPU frame's start-up that a 25-group, few-hundred-step
optimisation has no use for.
"""

from __future__ import annotations

from typing import Any

import torch


class GroupAdam:
    """Adam (Kingma & Ba) with ``param_groups`` like torch's: dicts with ``params`` and ``lr`` (plus any keys the
    caller keeps there, e.g. ``base_lr``); ``zero_grad`` and ``step`` as in ``torch.optim``."""

    def __init__(
        self, groups: list[dict[str, Any]], betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8
    ) -> None:
        self.param_groups = [{**g, "params": list(g["params"])} for g in groups]
        self.betas = betas
        self.eps = eps
        self.state: dict[torch.Tensor, dict[str, Any]] = {}

    def zero_grad(self, set_to_none: bool = True) -> None:
        for g in self.param_groups:
            for p in g["params"]:
                if p.grad is None:
                    continue
                if set_to_none:
                    p.grad = None
                else:
                    p.grad.zero_()

    @torch.no_grad()
    def step(self) -> None:
        beta1, beta2 = self.betas
        for g in self.param_groups:
            lr = g["lr"]
            for p in g["params"]:
                if p.grad is None:
                    continue
                st = self.state.get(p)
                if st is None:
                    st = self.state[p] = {
                        "step": 0,
                        "exp_avg": torch.zeros_like(p, memory_format=torch.preserve_format),
                        "exp_avg_sq": torch.zeros_like(p, memory_format=torch.preserve_format),
                    }
                st["step"] += 1
                grad, m, v = p.grad, st["exp_avg"], st["exp_avg_sq"]
                m.lerp_(grad, 1 - beta1)
                v.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
                bias1 = 1 - beta1 ** st["step"]
                bias2_sqrt = (1 - beta2 ** st["step"]) ** 0.5
                denom = (v.sqrt() / bias2_sqrt).add_(self.eps)
                p.addcdiv_(m, denom, value=-lr / bias1)


__all__ = ["GroupAdam"]
