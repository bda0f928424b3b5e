"""Frozen configs of the shape/appearance prior (ShAPO §3.3): sampling, both networks, training, latent fitting.

Precedence: CLI options > a preset (``PRESETS``) > the dataclass defaults. Change a config with
``dataclasses.replace``; the prior database stores ``asdict`` of every config it was trained with.

Two presets: ``default`` is sized for a 2-core laptop CPU (trains in well under 30 min, fits a novel object's
codes in under a second); ``paper`` is the architecture of the paper (SDF MLP 8x512, SIREN 6x512 with
first-layer omega_0 = 128, 2000 epochs) — correct, but hours on a CPU.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from shapo_cli.errors import ShapoError
from shapo_cli.io.config import config_from_mapping, config_to_mapping

#: Length of z_sdf and z_tex (the paper's 64).
LATENT_DIM = 64


@dataclass(frozen=True)
class SamplingConfig:
    """How a mesh becomes training samples, in the canonical frame (bbox diagonal 1)."""

    n_near_coarse: int = 7000  # surface points perturbed by N(0, sigma_coarse^2) per axis
    n_near_fine: int = 7000  # surface points perturbed by N(0, sigma_fine^2) per axis
    n_uniform: int = 2000  # uniform in the unit cube [-0.5, 0.5]^3
    sigma_coarse: float = 0.025  # DeepSDF's sqrt(0.0025) for a unit sphere, halved for a unit diagonal
    sigma_fine: float = 0.005  # concentrates samples where the zero level set is decided
    n_surface: int = 8000  # surface points with colours (texture training, evaluation)
    sign_votes: int = 3  # ray-parity votes per point (Open3D nsamples): robust on slightly open meshes
    # share of points whose ray votes disagree above which a mesh is refused as too open to sign
    max_sign_disagreement: float = 0.02


@dataclass(frozen=True)
class SDFNetConfig:
    """The SDF auto-decoder G(x, z_sdf) -> s: a ReLU MLP over a Fourier encoding of x and the code."""

    width: int = 192
    depth: int = 4  # hidden layers
    skip: tuple[int, ...] = ()  # hidden layers (0-based) that see [h, gamma(x), z] again (DeepSDF: middle)
    pe_octaves: int = 5  # gamma(x) = [x, sin(2^k pi x), cos(2^k pi x)], k < pe_octaves; 0 disables
    activation: str = "relu"  # relu | softplus (beta 100: smooth normals, ~1.7x slower)
    latent_dim: int = LATENT_DIM


@dataclass(frozen=True)
class TextureNetConfig:
    """The texture field t(x, z_sdf, z_tex) -> rgb: a SIREN (Sitzmann et al. 2020)."""

    width: int = 128
    depth: int = 3  # hidden sine layers after the first
    omega0_first: float = 30.0  # frequency of the first layer on x (the paper: 128)
    omega0_hidden: float = 30.0
    # z_tex enters as code_scale * z_tex: codes are stored compactly, so that the Table 4 protocol's Adam steps
    # (lr 1e-3, 200 iterations) span a category's spread of appearances (measured: at scale 1, 1000 iterations
    # gained 1.8 dB held-out PSNR over 200; the step budget, not the field, was the limit)
    code_scale: float = 4.0
    latent_dim: int = LATENT_DIM


@dataclass(frozen=True)
class TrainConfig:
    """The DeepSDF-style auto-decoder recipe, then the texture field on the frozen shape space."""

    sdf_steps: int = (
        6000  # ~11 min at ~0.1 s/step (192x4, 16k points, bf16 on an AMX CPU, 1 thread, shared CPU)
    )
    # 16 x 1024 points per step; the texture phase: 16 x tex_points_per_instance
    instances_per_batch: int = 16
    points_per_instance: int = 1024
    lr_net: float = 1e-3
    lr_codes: float = 2e-3
    lr_decay_at: tuple[float, ...] = (0.5, 0.8)  # fractions of the run where both learning rates are halved
    clamp_delta: float = 0.1  # the clamped-L1 delta of L_SDF
    code_init_std: float = 0.02
    code_reg: float = 1e-4  # weight of mean ||z||^2 (DeepSDF's zero-mean Gaussian prior on codes)
    contrastive_weight: float = 0.1
    margin_pos: float = 0.5  # same-category cosine similarity should be at least this
    margin_neg: float = 0.0  # different-category cosine similarity should be at most this
    # measured on 300 instances: width 160 x 9000 steps fitted worse (train 20.9 dB, held-out 18.4 dB) than
    # width 128 x 6000 steps (22.6 / 20.2 dB); lr 1e-3 is high for a wider SIREN
    tex_steps: int = 6000
    tex_points_per_instance: int = 512
    lr_tex_net: float = 1e-3
    lr_tex_codes: float = 2e-3
    # colour samples moved off the surface by N(0, s^2) per axis, so that t is defined near the surface too
    tex_surface_jitter: float = 0.004
    checkpoint_every: int = 500
    # also save a checkpoint when this many seconds passed since the last one (0: by steps only): an interrupted
    # run loses at most a few minutes, however slow its steps
    checkpoint_seconds: float = 180.0
    seed: int = 0


@dataclass(frozen=True)
class LatentFitConfig:
    """The paper's Table 4 protocol: frozen networks, codes from the category mean, Adam, 200 iterations, shape and
    appearance losses weighted 1 and 0.3.

    The steps are larger than the paper's lr 1e-3: our codes start at std 0.02 in a latent space about ten times
    tighter, so 200 steps of 1e-3 leave the fit unconverged. Measured on 18 held-out objects with the shipped
    prior (PSNR dB / CD x1e-2): lr 1e-3: 20.8 / 0.043; 1e-2: 21.6 / 0.044; 5e-2 decaying to 5 %: 22.6 / 0.070
    (the shape drifts); shape 1.5e-2 + appearance 5e-2, both decaying to 5 %: 22.4 / 0.047 (the default).
    """

    iterations: int = 200
    lr: float = 1.5e-2  # the shape code's Adam step
    lr_texture: float | None = 5e-2  # the appearance code's step (None: lr)
    lr_final_factor: float = 0.05  # both steps decay geometrically to this fraction over the iterations
    shape_weight: float = 1.0
    texture_weight: float = 0.3
    points_per_iteration: int = 256  # per field per iteration; ~0.7 s CPU per object (384: ~1.0 s)
    code_reg: float = 0.0
    # let the colour loss move z_sdf too (off: colour cannot bend the shape)
    texture_updates_shape: bool = False


@dataclass(frozen=True)
class PriorConfig:
    """Everything that decides a trained prior."""

    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    sdf: SDFNetConfig = field(default_factory=SDFNetConfig)
    texture: TextureNetConfig = field(default_factory=TextureNetConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    latent: LatentFitConfig = field(default_factory=LatentFitConfig)


PRESETS: dict[str, PriorConfig] = {
    "default": PriorConfig(),
    "paper": PriorConfig(
        sdf=SDFNetConfig(width=512, depth=8, skip=(4,), pe_octaves=0, activation="relu"),
        texture=TextureNetConfig(width=512, depth=5, omega0_first=128.0, omega0_hidden=30.0, code_scale=1.0),
        train=TrainConfig(sdf_steps=200_000, tex_steps=100_000, lr_net=5e-4, lr_codes=1e-3),
    ),
    # Seconds, not minutes: the tests and a smoke run of the CLI.
    "tiny": PriorConfig(
        sampling=SamplingConfig(n_near_coarse=1500, n_near_fine=1500, n_uniform=500, n_surface=1500),
        sdf=SDFNetConfig(width=64, depth=3, pe_octaves=3),
        texture=TextureNetConfig(width=48, depth=2),
        train=TrainConfig(
            sdf_steps=300,
            instances_per_batch=4,
            points_per_instance=512,
            tex_steps=200,
            tex_points_per_instance=256,
            lr_net=3e-3,
            lr_codes=5e-3,
            lr_tex_net=3e-3,
            lr_tex_codes=5e-3,
            checkpoint_every=100,
        ),
        latent=LatentFitConfig(points_per_iteration=256),
    ),
}


def preset(name: str) -> PriorConfig:
    """The named preset; ShapoError naming the choices for an unknown one."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ShapoError(f"unknown prior preset {name!r}; expected one of {', '.join(PRESETS)}") from None


def config_to_dict(cfg: PriorConfig) -> dict[str, Any]:
    """Plain nested dict (tuples become lists) for the database file and YAML specs."""
    return config_to_mapping(cfg)


#: Keys that files saved by older versions carry and that are runtime settings now (``shapo_cli.runtime``):
#: dropped on reading (train.bf16: the SDF's precision is --precision; the threads are --threads).
RETIRED_KEYS: frozenset[str] = frozenset({"train.bf16", "train.threads", "latent.threads"})


def config_from_dict(data: dict[str, Any], where: str = "prior config") -> PriorConfig:
    """Inverse of ``config_to_dict``; missing keys take today's defaults, unknown keys are an error."""
    return config_from_mapping(PriorConfig, data, where, PriorConfig(), drop=RETIRED_KEYS)


__all__ = [
    "LATENT_DIM",
    "PRESETS",
    "LatentFitConfig",
    "PriorConfig",
    "SDFNetConfig",
    "SamplingConfig",
    "TextureNetConfig",
    "TrainConfig",
    "config_from_dict",
    "config_to_dict",
    "preset",
    "replace",
]
