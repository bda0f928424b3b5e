"""Frozen configs of the single-shot detector (ShAPO §3.1-3.2, appendix C) and its training.

Precedence: CLI options > YAML file (``--config``, read by ``shapo_cli.io.config``) > a preset (``PRESETS``) > these
defaults. A run folder stores
``config_to_dict(cfg)``; a checkpoint stores the model config so that loading checks the architecture.

Presets: ``default`` is sized for a 2-core laptop CPU (320x240 input, ResNet width 32, FPN 64 channels);
``tiny`` is for tests (a few seconds per step).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shapo_cli.errors import ShapoError
from shapo_cli.io.config import config_from_mapping, config_to_mapping, read_config_file

#: Heatmap / code / pose output stride R (the paper's 8).
OUTPUT_STRIDE = 8
#: Frames the pose head's rotation can be regressed in (``TargetConfig.rotation_frame``).
ROTATION_FRAMES = ("allocentric", "egocentric")


@dataclass(frozen=True)
class ModelConfig:
    """Architecture: RGB-D stem, ResNet stages (strides 4, 8, 16, 32), FPN, panoptic-FPN-style heads."""

    width: int = 32  # channels of the first ResNet stage; stage k has width * 2^k
    # Channels of each of the stem's two streams (colour, depth), which see 4x4-pixel blocks (48 and 32 values):
    # 32 keeps the fine detail that yaw needs (a mug's handle); detectors saved before this field used width / 2.
    stem_channels: int = 32
    blocks: tuple[int, ...] = (1, 1, 2, 1)  # BasicBlocks per stage
    fpn_channels: int = 64  # FPN outputs P2..P5 and the merged semantic feature
    head_channels: int = 64  # hidden width of the heatmap, code and mask heads
    # Hidden width of the pose head: rotation is the hardest target (detectors saved before this field used
    # head_channels); 128 costs no measurable time at stride 8.
    pose_head_channels: int = 128
    latent_dim: int = 64  # z_sdf and z_tex length (the paper's 64)
    num_classes: int = 6  # foreground classes; the mask head predicts num_classes + 1 (0 = background)
    max_depth: float = 4.0  # input depth is clipped to this many metres

    def __post_init__(self) -> None:
        if self.width < 8 or self.width % 4:
            raise ShapoError(f"model width {self.width}: expected a multiple of 4, at least 8")
        if self.stem_channels < 2 or self.pose_head_channels < 1:
            raise ShapoError(
                f"model stem_channels {self.stem_channels}, pose_head_channels {self.pose_head_channels}: "
                "expected at least 2 and 1"
            )
        if len(self.blocks) != 4 or min(self.blocks) < 1:
            raise ShapoError(f"model blocks {self.blocks}: expected 4 stages of at least one block")


@dataclass(frozen=True)
class TargetConfig:
    """How ground truth becomes dense targets (§3.1: Gaussian heatmaps, σ from each object's extent)."""

    sigma_scale: float = 0.15  # σ (cells) = sigma_scale * sqrt(w * h of the projected 3-D box) / R
    min_sigma: float = 0.8  # cells
    code_threshold: float = 0.3  # codes and pose are supervised where the target heatmap exceeds this
    # Frame of the regressed rotation: "allocentric" (relative to the viewing ray through the object's centre,
    # turned back into the camera frame at decoding) or "egocentric" (the camera-frame rotation itself; detectors
    # saved before this option existed). A convolutional network sees the same object the same way wherever it
    # sits in the image, so only the allocentric rotation is a function of what it sees.
    rotation_frame: str = "allocentric"

    def __post_init__(self) -> None:
        if self.rotation_frame not in ROTATION_FRAMES:
            raise ShapoError(
                f"targets rotation_frame {self.rotation_frame!r}: expected one of {', '.join(ROTATION_FRAMES)}"
            )


@dataclass(frozen=True)
class LossConfig:
    """Loss weights (§3.2: λ_inst = 100, λ_sdf = λ_tex = λ_P = 1) and the pose term's inner weights."""

    inst: float = 100.0
    sdf: float = 1.0
    tex: float = 1.0
    pose: float = 1.0
    mask: float = 1.0
    rot: float = (
        2.0  # 9-D rotation entries (2: a 10° error moves them by ~0.04 on average, little beside the codes)
    )
    offset: float = 1.0  # sub-cell centre offset (cells)
    depth: float = 1.0  # depth residual (decimetres)
    scale: float = 1.0  # log bbox diagonal
    extents: float = 2.0  # canonical extents (unit diagonal)


@dataclass(frozen=True)
class AugmentConfig:
    """Training-time augmentation; geometric changes update the intrinsics (poses stay as they are)."""

    enabled: bool = True
    max_shift: float = 0.1  # random shift (crop / pad), fraction of the image size; keeps the focal length
    brightness: float = 0.25
    contrast: float = 0.25
    saturation: float = 0.25
    color_noise: float = 3.0  # per-pixel Gaussian noise std, 8-bit levels
    # random hue turn, up to this fraction of the colour circle either way (0.5: any hue); 0 draws nothing
    hue: float = 0.0
    depth_noise: float = 0.004  # relative axial noise std (σ_z = depth_noise * z)
    depth_holes: float = 0.02  # fraction of pixels dropped in random blobs
    # probability of a left-right mirrored frame (targets mirrored with it: detect.targets.mirror_target); 0 keeps
    # the random draws, and so a seed's augmentations, exactly as they were without the option
    flip: float = 0.0


@dataclass(frozen=True)
class DecodeConfig:
    """Peak detection and output (§3.1: local maxima of the heatmap)."""

    peak_threshold: float = 0.3
    # Chebyshev cells (of stride R) a peak must be the maximum over. 2 lost objects whose centres project within
    # 2 cells of another's (71 of 105 misses on 240 test frames had a neighbour closer than 3 cells); 1 finds them:
    # shipped detector, 240 test frames, IoU25 / IoU50 92.3 / 89.7 -> 95.0 / 92.4, 10deg10cm 71.0 -> 70.4.
    min_distance: int = 1
    max_detections: int = 32
    mask_radius: float = 0.8  # a pixel joins a detection within this many (predicted) bbox diagonals
    # also run the network on the left-right mirrored input and average the two (decode.flip_average_outputs):
    # heatmap, class logits, centre offsets, depth, scale and extents; rotation and codes from the plain input
    flip_average: bool = False


@dataclass(frozen=True)
class TrainConfig:
    """Optimizer, schedule, data and bookkeeping."""

    input_width: int = 320  # the network sees frames resized to this size (intrinsics scaled alike)
    input_height: int = 240
    # Canonical focal length (pixels, at the input size): frames are resized so that fx equals it, then cropped or
    # padded (None: plain resize to the input size). 295.5 = REAL275's 591 px at 640x480 -> 320x240 exactly.
    focal: float | None = 295.50625
    batch_size: int = 8  # global batch; split across ranks under torchrun
    epochs: int = 30  # the paper's 30, with early stopping on validation mAP
    time_budget_min: float | None = None  # fit the epochs (and so the lr schedule) to this many minutes
    max_steps: int | None = None  # stop after this many optimizer steps (tests, smoke runs)
    lr: float = 6e-4  # the paper's learning rate
    weight_decay: float = 1e-4
    poly_power: float = 0.9  # lr = lr0 * (1 - step / total) ^ power
    warmup_steps: int = 100
    grad_clip: float = 5.0
    patience: int = 5  # epochs without validation improvement before stopping
    # Largest share of training instances whose model has no codes in the prior: those are left out of the
    # targets (counted); above it training stops (a prior fitted on other models than the data's).
    max_missing_codes: float = 0.02
    val_metric: str = "mean_iou50_10deg10cm"  # mean of IoU50 and 10°10cm mAP
    checkpoint_every: int = 200  # steps; also at every epoch end
    checkpoint_seconds: float = 180.0  # and when this long passed since the last one (0: by steps only)
    log_every: int = 10  # steps
    seed: int = 0
    max_val_frames: int = 200


@dataclass(frozen=True)
class DetectConfig:
    """Everything the detector stage needs; ``model`` is what a checkpoint must match to load."""

    model: ModelConfig = field(default_factory=ModelConfig)
    targets: TargetConfig = field(default_factory=TargetConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    decode: DecodeConfig = field(default_factory=DecodeConfig)
    train: TrainConfig = field(default_factory=TrainConfig)


PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "default": {},
    # Tests and smoke runs: a narrow network on 160x120 inputs.
    "tiny": {
        "model": {
            "width": 8,
            "stem_channels": 4,
            "blocks": (1, 1, 1, 1),
            "fpn_channels": 16,
            "head_channels": 16,
            "pose_head_channels": 16,
        },
        "train": {
            "input_width": 160,
            "input_height": 120,
            "focal": 147.753125,  # REAL275 at 160x120
            "batch_size": 2,
            "warmup_steps": 0,
        },
    },
}


def upgrade_saved_model(model: dict[str, Any]) -> dict[str, Any]:
    """A saved model section (or a checkpoint's ``model_config``) with the values older files implied:
    ``stem_channels`` (absent: width / 2) and ``pose_head_channels`` (absent: head_channels)."""
    out = dict(model)
    if "stem_channels" not in out and "width" in out:
        out["stem_channels"] = int(out["width"]) // 2
    if "pose_head_channels" not in out and "head_channels" in out:
        out["pose_head_channels"] = int(out["head_channels"])
    return out


#: Options of older configs that are runtime settings now (``shapo_cli.runtime``): (section, key) -> hint.
RETIRED_OPTIONS: dict[tuple[str, str], str] = {
    ("train", "bf16"): "the precision is a runtime setting now: --precision auto|fp32|bf16",
    (
        "train",
        "threads",
    ): "threads are a runtime setting now: --threads N (Python: train_detector(threads=...))",
    ("augment", "scale_range"): "the random zoom was measured and left off (docs/experiments.md); delete it",
}


def upgrade_saved_config(saved: dict[str, Any]) -> dict[str, Any]:
    """A config dict saved by an older shapo, with the values it implied for options added since:
    ``targets.rotation_frame`` (absent: those detectors regressed camera-frame rotations) and the model section's
    (``upgrade_saved_model``); present values stay as they are; retired options (``RETIRED_OPTIONS``) are dropped.
    """
    out = dict(saved)
    for section, key in RETIRED_OPTIONS:
        if isinstance(out.get(section), dict) and key in out[section]:
            out[section] = {k: v for k, v in out[section].items() if k != key}
    if out.get("model"):
        out["model"] = upgrade_saved_model(out["model"])
    targets = dict(out.get("targets") or {})
    if "rotation_frame" not in targets:
        out["targets"] = {**targets, "rotation_frame": "egocentric"}
    return out


def config_to_dict(cfg: DetectConfig) -> dict[str, Any]:
    """Plain, YAML-safe dict (tuples become lists)."""
    return config_to_mapping(cfg)


def config_from_dict(
    data: dict[str, Any], base: DetectConfig | None = None, where: str = "detector config"
) -> DetectConfig:
    """Nested dict (as written by ``config_to_dict``, possibly partial) over ``base`` -> DetectConfig; ``where``
    names the source in errors."""
    retired = {f"{section}.{key}": hint for (section, key), hint in RETIRED_OPTIONS.items()}
    return config_from_mapping(DetectConfig, data, where, base or DetectConfig(), retired)


def load_detect_config(
    preset: str = "default",
    path: str | Path | None = None,
    overrides: dict[str, dict[str, Any]] | None = None,
) -> DetectConfig:
    """Defaults, then the preset, then the YAML file (``yaml.safe_load``), then non-None overrides."""
    if preset not in PRESETS:
        raise ShapoError(f"unknown detector preset {preset!r}; expected one of {', '.join(PRESETS)}")
    cfg = config_from_dict(PRESETS[preset], where=f"detector preset {preset}")
    if path is not None:
        data = read_config_file(path, "detector config")
        if isinstance(data.get("config"), dict):
            # a run folder's config.yaml: a full dump, so an older run's implied values apply (its resume keeps them)
            data = upgrade_saved_config(data["config"])
        cfg = config_from_dict(data, cfg, str(path))
    if overrides:
        clean = {s: {k: v for k, v in d.items() if v is not None} for s, d in overrides.items()}
        cfg = config_from_dict(clean, cfg, "detector options")
    return cfg
