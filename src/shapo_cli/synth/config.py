"""Configuration of the synthetic data engine (`shapo synth`), a frozen dataclass read from commented YAML.

Precedence: CLI options > YAML file (``--config``, read by ``shapo_cli.io.config``) > these defaults.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from shapo_cli.categories import CATEGORIES
from shapo_cli.errors import ShapoError
from shapo_cli.io.config import config_from_mapping, read_config_file
from shapo_cli.types import REAL275_INTRINSICS, Intrinsics

#: Metric size (bbox diagonal, metres) range per category, close to NOCS's real objects.
DEFAULT_SCALE_RANGES: dict[str, tuple[float, float]] = {
    "bottle": (0.20, 0.34),
    "bowl": (0.15, 0.26),
    "camera": (0.13, 0.21),
    "can": (0.11, 0.20),
    "laptop": (0.32, 0.50),
    "mug": (0.12, 0.19),
}

#: Depth models: exact, the structured-light noise model (``synth.noise``), simulated active stereo
#: (``synth.stereo``).
DEPTH_NOISE_MODES: tuple[str, ...] = ("none", "kinect", "stereo")


@dataclass(frozen=True)
class SynthConfig:
    """Everything that decides what a synthetic dataset contains; the seed fixes every random draw."""

    intrinsics: Intrinsics = REAL275_INTRINSICS
    categories: tuple[str, ...] = CATEGORIES
    objects_per_frame: tuple[int, int] = (1, 8)  # inclusive range of objects per scene
    frames_per_scene: int = 4  # camera viewpoints per object layout (CAMERA25 has 10)
    instances_per_category: int = 64  # size of each split's object pool per category (seeds start..start+n)
    camera_distance: tuple[float, float] = (0.4, 1.2)  # metres from the look-at point (REAL275-like)
    camera_elevation_deg: tuple[float, float] = (10.0, 70.0)  # above the table plane
    camera_roll_deg: float = 5.0  # max absolute roll jitter
    max_layout_radius: float = 0.6  # metres; objects must fit inside this disc on the table
    packing_density: float = 0.3  # fraction of the layout disc covered by object footprints
    scale_ranges: dict[str, tuple[float, float]] = field(default_factory=lambda: dict(DEFAULT_SCALE_RANGES))
    depth_noise: str = "none"  # "none", "kinect" (axial noise, edge holes, dropout), "stereo" (active IR)
    stereo_baseline: float = 0.05  # metres between the IR cameras of depth_noise "stereo" (D435: 50 mm)
    color_noise: float = 2.0  # std of per-pixel colour noise, in 8-bit levels
    shadows: bool = True
    depth_encoding: str = "real"  # "real": uint16 mm PNG; "camera": NOCS CAMERA's 3-channel encoding
    min_visible_pixels: int = 50  # objects seen by fewer pixels are left out of the ground truth
    meshes: str | None = None  # folder of CAD models (CATEGORY/INSTANCE...) instead of procedural objects
    meshes_split: bool = True  # split those models 80/10/10 into train/val/test; False: every split uses all
    library: str = "classic"  # procedural objects: "classic" | "wide" (docs/object_library.md)

    def __post_init__(self) -> None:
        unknown = [c for c in self.categories if c not in CATEGORIES]
        if unknown or not self.categories:
            raise ShapoError(f"unknown categories {unknown}; expected a subset of {', '.join(CATEGORIES)}")
        lo, hi = self.objects_per_frame
        if not 1 <= lo <= hi:
            raise ShapoError(f"objects per frame range {lo}..{hi} is empty or below 1")
        if self.depth_noise not in DEPTH_NOISE_MODES:
            raise ShapoError(
                f"depth noise {self.depth_noise!r}: expected one of {', '.join(map(repr, DEPTH_NOISE_MODES))}"
            )
        if not self.stereo_baseline > 0:
            raise ShapoError(
                f"stereo baseline {self.stereo_baseline!r}: expected a positive distance in metres"
            )
        if self.library not in ("classic", "wide"):
            raise ShapoError(f"object library {self.library!r}: expected 'classic' or 'wide'")
        if self.depth_encoding not in ("real", "camera"):
            raise ShapoError(f"depth encoding {self.depth_encoding!r}: expected 'real' or 'camera'")
        if self.frames_per_scene < 1 or self.instances_per_category < 1:
            raise ShapoError("frames_per_scene and instances_per_category must be >= 1")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["intrinsics"] = self.intrinsics.to_dict()
        return d


def load_synth_config(path: str | Path | None = None, **overrides: Any) -> SynthConfig:
    """Defaults, then the YAML file (if any), then non-None keyword overrides. ``scale_ranges`` and
    ``intrinsics`` are merged key by key over the defaults."""
    cfg = SynthConfig()
    if path is not None:
        cfg = config_from_mapping(
            SynthConfig, read_config_file(path, "synth config"), str(path), cfg, what="synth option"
        )
    given = {k: v for k, v in overrides.items() if v is not None}
    return config_from_mapping(SynthConfig, given, "synth options", cfg, what="synth option")
