"""Analytic stand-ins for the learned prior: exact sphere and box SDFs whose codes set the shape and colour.

They have the prior's call signatures and ``category_codes``, so the extractor and the refinement run on them
unchanged; their zero level sets are known in closed form, which makes them the fixtures of the extraction and
recovery tests and the sanity rows of the benchmark. Both respect the canonical convention (a box's bbox
diagonal is 1 for every code), so size stays identifiable from scale.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from shapo_cli.mesh import ObjectMesh

LATENT_DIM = 64
#: Unit-diagonal box extents of the zero code (a non-cubic box: its rotation is observable up to 180° flips).
BOX_BASE = np.array([0.45, 0.75, 0.6])


class SphereSDF(nn.Module):
    """G(x, z) = |x| - r(z), r = 0.25 + 0.1 tanh(z_0): a sphere whose radius the first code entry sets."""

    def forward(self, points: torch.Tensor, z_sdf: torch.Tensor) -> torch.Tensor:
        r = 0.25 + 0.1 * torch.tanh(z_sdf[:, :1])
        return points.norm(dim=-1) - r


def box_extents(z_sdf: torch.Tensor) -> torch.Tensor:
    """(B, D) codes -> (B, 3) canonical extents: ``BOX_BASE * exp(0.5 z[:3])`` scaled to a unit diagonal."""
    base = torch.as_tensor(BOX_BASE, dtype=z_sdf.dtype, device=z_sdf.device)
    e = base * torch.exp(0.5 * z_sdf[:, :3])
    return e / e.norm(dim=-1, keepdim=True)


class BoxSDF(nn.Module):
    """Exact SDF of an axis-aligned box centred at the origin with extents ``box_extents(z)``."""

    def forward(self, points: torch.Tensor, z_sdf: torch.Tensor) -> torch.Tensor:
        half = 0.5 * box_extents(z_sdf)[:, None, :]
        q = points.abs() - half
        outside = q.clamp(min=0).norm(dim=-1)
        inside = q.max(dim=-1).values.clamp(max=0)
        return outside + inside


class LinearTexture(nn.Module):
    """t(x, z_sdf, z_tex) = sigmoid(z_tex[:3] + 2 x_y): a colour that the code sets, shaded along the height."""

    def forward(self, points: torch.Tensor, z_sdf: torch.Tensor, z_tex: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(z_tex[:, None, :3] + 2.0 * points[..., 1:2])


@dataclass(eq=False)
class AnalyticPrior:
    """A Prior look-alike: ``sdf``, ``texture``, ``category_codes`` (zero codes for every category)."""

    sdf: nn.Module
    texture: nn.Module = field(default_factory=LinearTexture)
    latent_dim: int = LATENT_DIM

    def category_codes(self, category: str) -> tuple[torch.Tensor, torch.Tensor]:
        return torch.zeros(self.latent_dim), torch.zeros(self.latent_dim)

    def check_code(self, name: str, z) -> torch.Tensor:
        return torch.as_tensor(z, dtype=torch.float32).flatten()


def box_prior() -> AnalyticPrior:
    return AnalyticPrior(BoxSDF())


def sphere_prior() -> AnalyticPrior:
    return AnalyticPrior(SphereSDF())


def box_mesh(z_sdf: np.ndarray, z_tex: np.ndarray, category: str = "camera", name: str = "box") -> ObjectMesh:
    """The box of a code as a finely tessellated, vertex-coloured ObjectMesh (the exact GT of ``BoxSDF``)."""
    import trimesh

    ext = box_extents(torch.as_tensor(np.asarray(z_sdf, np.float32))[None])[0].numpy().astype(np.float64)
    m = trimesh.creation.box(extents=ext)
    m = m.subdivide().subdivide().subdivide()
    v = np.asarray(m.vertices)
    rgb = LinearTexture()(
        torch.as_tensor(v, dtype=torch.float32)[None], None, torch.as_tensor(z_tex)[None].float()
    )
    colors = (rgb[0].numpy() * 255).round().astype(np.uint8)
    return ObjectMesh(v, np.asarray(m.faces), category, name, vertex_colors=colors)


__all__ = [
    "AnalyticPrior",
    "BoxSDF",
    "LinearTexture",
    "SphereSDF",
    "box_extents",
    "box_mesh",
    "box_prior",
    "sphere_prior",
]


def render_boxes(
    intrinsics,
    boxes: list[tuple[np.ndarray, np.ndarray, np.ndarray, float]],
    depth_noise: bool = False,
    seed: int = 0,
    wall_depth: float = 1.5,
    floor: bool = False,
):
    """Render analytic boxes (z_sdf, z_tex, camera_T_object (4, 4), scale) in front of a grey wall.

    ``floor``: also a table plane under the first box (through its bottom face, normal along its +y axis).

    Flat lighting (ambient 1) so pixel colours equal the texture field's. Returns an ``RGBDFrame`` with the
    instance mask (ids 1..n) and the depth in metres (``depth_noise``: the synth stage's Kinect model).
    """
    from shapo_cli.synth.noise import kinect_depth_noise
    from shapo_cli.synth.render import Backdrop, Lighting, Renderer, RenderObject
    from shapo_cli.types import RGBDFrame

    objs = [
        RenderObject(box_mesh(zs, zt, name=f"box{i}"), i + 1, np.asarray(T, np.float64), float(s))
        for i, (zs, zt, T, s) in enumerate(boxes)
    ]
    wall = Backdrop(
        origin=np.array([-4.0, -4.0, wall_depth]),
        axis_u=np.array([1.0, 0.0, 0.0]),
        axis_v=np.array([0.0, 1.0, 0.0]),
        width=8.0,
        height=8.0,
        texture=np.full((8, 8, 3), 90, np.uint8),
        tile=1.0,
    )
    backdrops = [wall]
    if floor and boxes:
        zs, _zt, T, s = boxes[0]
        T = np.asarray(T, np.float64)
        half_h = 0.5 * s * float(box_extents(torch.as_tensor(np.asarray(zs, np.float32))[None])[0, 1])
        bottom = T[:3, 3] - half_h * T[:3, 1]
        backdrops.append(
            Backdrop(
                origin=bottom - 2.0 * T[:3, 0] - 2.0 * T[:3, 2],
                axis_u=T[:3, 0],
                axis_v=T[:3, 2],
                width=4.0,
                height=4.0,
                texture=np.full((8, 8, 3), 140, np.uint8),
                tile=1.0,
            )
        )
    light = Lighting(ambient=1.0, diffuse=0.0, specular=0.0, shadows=False)
    out = Renderer(intrinsics).render(objs, backdrops, light)
    depth = out.depth
    if depth_noise:
        depth = kinect_depth_noise(depth, np.random.default_rng(seed))
    return RGBDFrame(out.color, depth, intrinsics, frame_id="boxes", mask=out.instance)
