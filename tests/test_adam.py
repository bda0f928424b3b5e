"""GroupAdam is torch.optim.Adam step for step (so the refinement's numbers do not depend on which one runs)."""

from __future__ import annotations

import torch

from shapo_cli.adam import GroupAdam


def test_group_adam_matches_torch_adam_bit_for_bit():
    torch.manual_seed(0)
    a = [
        torch.randn(5, requires_grad=True),
        torch.randn(3, requires_grad=True),
        torch.randn(2, requires_grad=True),
    ]
    b = [x.detach().clone().requires_grad_(True) for x in a]
    groups = lambda ps: [  # noqa: E731
        {"params": [ps[0]], "lr": 0.05, "base_lr": 0.05},
        {"params": [ps[1]], "lr": 0.0},  # a frozen group still keeps its moments
        {"params": [ps[2]], "lr": 0.01},
    ]
    ta, tb = torch.optim.Adam(groups(a)), GroupAdam(groups(b))
    for it in range(60):
        for ps, opt in ((a, ta), (b, tb)):
            opt.param_groups[0]["lr"] = 0.05 * 0.98**it
            opt.zero_grad(set_to_none=True)
            loss = (ps[0] ** 3).sum() + (ps[1] * ps[0][:3]).sum()
            if it % 3:  # a parameter without a gradient is left alone, as torch does
                loss = loss + (ps[2] ** 2).sum()
            loss.backward()
            opt.step()
    for x, y in zip(a, b, strict=True):
        assert torch.equal(x, y)
    assert tb.param_groups[0]["base_lr"] == 0.05
