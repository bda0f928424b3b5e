"""Frozen config of test-time refinement (ShAPO §3.5 "Inference"), in named sections.

Precedence: CLI options > a YAML file > a preset (``PRESETS``) > the dataclass defaults; the file is read by the
shared loader (``shapo_cli.io.config``). ``presets/refine.yaml`` in the package is the default preset with a
comment per key. Change a config with ``RefineConfig.override(iterations=40, ...)`` (flat option names, as in
older files and the CLI) or ``dataclasses.replace`` on a section.

Sections: ``schedule`` (budget, early stop), ``lr`` (Adam rates and their factors), ``weights`` (loss weights),
``observe`` (which observed points enter), ``free_space`` (free-space rays and the support columns beneath the
object), ``extract`` (the surface extraction of the paper and hybrid modes), ``finish`` (the fast finishing
stage), ``guard`` (divergence and runaway checks), ``headings`` (quarter-turn heading hypotheses of box-built
objects before the run), ``score`` (a refined object's score from how well it fits its data); top-level:
``mode``, ``optimize``, ``fine_tune_texture``, ``whiten_codes``, ``size_from``, ``seed``.

Three modes:
- ``fast``: the SDF is evaluated directly at the observed depth points mapped into the canonical frame
  (observed surface => G = 0) plus a free-space term on points in front of the observed depth; one network pass
  per iteration, no normals, no extraction.
- ``paper``: the paper's formulation; every ``extract.extract_every`` iterations the surface is extracted by the
  octree (Algorithm 1, or the dense grid baseline), the camera-facing points are matched to the observed points
  by a Chamfer distance and coloured by the texture field.
- ``hybrid`` (default): the fast terms plus the paper's visibility-aware Chamfer on a coarse octree extraction that is
  refreshed every ``extract.extract_every`` iterations and re-projected with the current code in between; then
  ``finish.iterations`` fast-mode iterations from its best iterate (``refine.optimizer._finish``).

fast and hybrid also keep the object out of the space just beneath its supporting plane (``weights.support``;
fitted to the depth around the mask) and, in the Chamfer, let the model's rim match mask pixels whose depth the
sensor lost (``observe.fill_holes``); the paper preset has neither. Why the presets differ: docs/experiments.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from shapo_cli.errors import ShapoError
from shapo_cli.io.config import config_from_mapping, config_to_mapping, read_config_file, unknown_key

MODES = ("fast", "paper", "hybrid")
EXTRACTORS = ("octree", "dense")
PARAM_GROUPS = ("z_sdf", "z_tex", "rotation", "translation", "scale")
#: Where a refined object's size (3-D extents) comes from: its refined shape's tight box ("shape", the paper), or
#: the start's canonical extents (size / scale; a detection's size head) times the refined scale ("detector").
SIZE_SOURCES = ("shape", "detector")


@dataclass(frozen=True)
class ScheduleConfig:
    """The iteration budget of the main run and its early stop (``refine.optimizer.stop_decision``)."""

    iterations: int = 60
    min_iterations: int = 30
    patience: int = 12
    rel_tol: float = 2e-3
    abs_tol: float = 1e-6
    ema: float = 0.8

    def __post_init__(self) -> None:
        if self.iterations < 0 or self.min_iterations < 0 or self.patience < 1:
            raise ShapoError("refine: iterations and min_iterations must be >= 0 and patience >= 1")


@dataclass(frozen=True)
class LearningRates:
    """Adam learning rates per parameter group; translation is in units of the initial scale, scale and rotation
    are log / radians, codes in units of the category's code spread."""

    z_sdf: float = 0.05
    z_tex: float = 0.2
    rotation: float = 0.03
    translation: float = 0.02
    scale: float = 0.02
    texture_net: float = 1e-5
    # rotation rate factor for the y-symmetric categories (bottle, bowl, can), whose rotation has only the 2
    # degrees of freedom of the up axis; 1 = like every object
    rotation_symmetric: float = 1.0
    # rotation rate factor for tilting the up axis of the other categories (camera, laptop, mug): their increment is
    # taken in the object frame and its x and z components scaled by this; 1 = one isotropic rate (camera frame)
    rotation_tilt: float = 1.0
    # rotation rate factor for the heading (about the up axis) of objects whose heading ``infer``'s scene priors read
    # off their depth: cameras and laptops turned onto their seen flat faces, mugs turned to their seen handle;
    # 1 = like any other heading
    rotation_seen_heading: float = 1.0
    final_factor: float = 0.1
    confidence_lr: bool = True
    min_confidence: float = 0.1

    def __post_init__(self) -> None:
        if min(self.rotation_symmetric, self.rotation_tilt, self.rotation_seen_heading) < 0:
            raise ShapoError(
                "refine: lr_rotation_symmetric, lr_rotation_tilt and lr_rotation_seen_heading must be >= 0"
            )


@dataclass(frozen=True)
class LossWeights:
    """Weight of each loss term (``refine.losses``), and the Huber threshold of the surface term."""

    surface: float = 1.0
    huber_delta: float = 0.05
    free: float = 1.0
    support: float = 3.0
    chamfer: float = 1.0
    color: float = 0.3
    code_sdf: float = 1e-3
    code_tex: float = 1e-4

    def term_weights(self) -> dict[str, float]:
        """Loss term name -> weight."""
        return {
            "surface": self.surface,
            "free": self.free,
            "support": self.support,
            "chamfer": self.chamfer,
            "color": self.color,
            "code_sdf": self.code_sdf,
            "code_tex": self.code_tex,
        }


@dataclass(frozen=True)
class ObserveConfig:
    """Which observed depth points enter the refinement (``refine.observe``) and how many per iteration."""

    n_surface_points: int = 256
    color_points: int = 0
    mask_erode_px: int = 0
    fill_holes: bool = True
    hole_max_px: int = 4
    n_hole_points: int = 64
    min_valid_pixels: int = 30
    outlier_radius: float = 1.0

    def __post_init__(self) -> None:
        if self.n_surface_points < 8:
            raise ShapoError("refine: n_surface_points must be >= 8")


@dataclass(frozen=True)
class FreeSpaceConfig:
    """Free-space rays in front of the observed depth, and support columns beneath the supporting plane."""

    n_free_rays: int = 64
    free_samples_per_ray: int = 6
    free_resample_every: int = 1
    free_margin_m: float = 0.01
    free_ring: float = 0.15
    n_support_columns: int = 32
    support_ring: float = 0.5
    support_inlier_m: float = 0.005
    support_max_tilt_deg: float = 25.0
    support_margin_m: float = 0.003
    support_depth: float = 0.1


@dataclass(frozen=True)
class ExtractConfig:
    """Surface extraction of the paper and hybrid modes (``extract.octree``, ``extract.dense``)."""

    extractor: str = "octree"
    start_lod: int = 3
    end_lod: int = 5
    occupancy: float = 1.0
    dense_resolution: int = 60
    dense_band: float = 0.03
    max_model_points: int = 512
    extract_every: int = 20
    visible_only: bool = True

    def __post_init__(self) -> None:
        if self.extractor not in EXTRACTORS:
            raise ShapoError(f"refine extractor {self.extractor!r}: expected one of {', '.join(EXTRACTORS)}")
        if not 1 <= self.start_lod <= self.end_lod <= 10:
            raise ShapoError(
                f"refine: need 1 <= start_lod ({self.start_lod}) <= end_lod ({self.end_lod}) <= 10"
            )
        if self.extract_every < 1:
            raise ShapoError("refine: extract_every must be >= 1")


@dataclass(frozen=True)
class FinishConfig:
    """After the main run (fast, hybrid), this many fast-mode iterations on pose, scale and shape, no early stop."""

    iterations: int = 200
    w_code_sdf: float = 0.0
    color_points: int = 64

    def __post_init__(self) -> None:
        if self.iterations < 0:
            raise ShapoError("refine: finish_iterations must be >= 0")


def _check_categories(name: str, categories: tuple[str, ...]) -> None:
    """A one-line ShapoError where the option ``name`` lists a category that shapo does not know."""
    from shapo_cli.categories import CATEGORIES

    bad = [c for c in categories if c not in CATEGORIES]
    if bad:
        raise ShapoError(
            f"refine {name}: unknown {', '.join(map(str, bad))}; expected some of {', '.join(CATEGORIES)}"
        )


@dataclass(frozen=True)
class GuardConfig:
    """Divergence of one object during the run, and the runaway check of the whole refinement (refine/guard.py)."""

    diverge_factor: float = 4.0
    diverge_floor: float = 1e-3
    scale_bounds: tuple[float, float] = (0.5, 2.0)
    # an object whose end scale is outside 1/x..x of its start, or whose centre moved more than this fraction of
    # its start scale, is rolled back to its start
    runaway_scale: float = 1.5
    runaway_shift: float = 0.5
    # objects of these categories go back to their single-shot estimate where its fit check is start_fit_margin
    # (a fraction) below their refined end's (refine/guard.py, start_fit_reason); none: off
    start_fit: tuple[str, ...] = ()
    start_fit_margin: float = 0.2

    def __post_init__(self) -> None:
        _check_categories("start_fit", self.start_fit)
        if not 0 <= self.start_fit_margin < 1:
            raise ShapoError(f"refine: start_fit_margin ({self.start_fit_margin}) must be in [0, 1)")
        lo, hi = self.scale_bounds
        if not 0 < lo < 1 < hi:
            raise ShapoError(f"refine scale_bounds {self.scale_bounds}: expected 0 < low < 1 < high")
        if not (self.runaway_scale > 1 and self.runaway_shift > 0):
            raise ShapoError(
                f"refine: runaway_scale ({self.runaway_scale}) must be > 1 and runaway_shift "
                f"({self.runaway_shift}) > 0 (.inf: off)"
            )


#: What a rival end is judged by (``HeadingConfig.rival_judge``).
RIVAL_JUDGES = ("terms", "fit")


@dataclass(frozen=True)
class HeadingConfig:
    """Quarter-turn heading hypotheses before the run (refine/headings.py): objects of ``categories`` are turned
    about their up axis to the one of ``turns`` headings whose observed-data score is lowest, when it beats their
    own by ``margin`` (a fraction of it). With ``rival``, each is also refined from the half turn of that start
    and ends at the rival's refined pose when its final surface + free-space terms are ``rival_margin`` below
    its own. Where the heading test itself turned the start by a half turn, the rival is the detector's own
    heading, and the rival ends there when its terms are ``turned_rival_margin`` (0: simply lower) below the
    turned end's: the margin protects a heading against the noisier final terms, and the test's half turn is no
    heading to protect (it tells front from back poorly; docs/experiments.md, "Half-turned cameras"). With
    ``detector_rival``, an object the test turned by a quarter turn is also refined from the detector's own
    heading and from its half turn; the better of those two (by ``rival_margin``, the detector's heading
    standing as an untested object's does) replaces the object's end when its terms are
    ``detector_rival_margin`` (0: simply lower) below that end's (docs/experiments.md, "The detector's heading
    beside a quarter turn"). ``turns`` 1 or no categories: off (the rivals too).

    Objects of ``seen_rival`` whose heading the scene priors read off their depth (refined at
    ``lr.rotation_seen_heading`` times the rate; held in the ``infer`` preset) are also refined from the same
    start with that heading at ``seen_rival_rate`` times the rate, and end there when its final surface + free
    terms are ``seen_rival_margin`` below the held end's. Objects of ``seen_blend`` (a subset of ``seen_rival``)
    end instead ``seen_blend_weight`` of the way from the held end to the freed one (rotation along the
    geodesic; ``refine.run.blended_end``) where the two ends are within ``refine.run.MAX_BLEND_DEG`` of each
    other (else the margin chooses). Independent of ``turns``; no categories: off.

    ``rival_judge``: what the two ends' margins compare: ``terms``, their final surface + free-space terms (on
    the run's subset of observed points and one draw of free-space rays), or ``fit``, their fit check
    (``refine.run.fit_check``: every observed point and ``score.free_rays`` of the free-space rays, at each end's
    pose, scale and code). Both are recorded."""

    categories: tuple[str, ...] = (
        "camera",
    )  # laptops: no gain (docs/experiments.md, "Quarter-turn headings")
    turns: int = 4
    margin: float = 0.3
    rival: bool = True
    rival_margin: float = 0.3
    turned_rival_margin: float = 0.0
    detector_rival: bool = True
    detector_rival_margin: float = 0.0
    seen_rival: tuple[str, ...] = ()
    seen_rival_rate: float = 0.3
    seen_rival_margin: float = 0.1
    seen_blend: tuple[str, ...] = ()
    seen_blend_weight: float = 0.5
    rival_judge: str = "terms"

    def __post_init__(self) -> None:
        if self.rival_judge not in RIVAL_JUDGES:
            raise ShapoError(
                f"refine: heading_rival_judge {self.rival_judge!r} is not one of {', '.join(RIVAL_JUDGES)}"
            )

        for name, cats in (
            ("heading_categories", self.categories),
            ("heading_seen_rival", self.seen_rival),
            ("heading_seen_blend", self.seen_blend),
        ):
            _check_categories(name, cats)
        if self.turns < 1 or not all(
            0 <= m < 1
            for m in (
                self.margin,
                self.rival_margin,
                self.turned_rival_margin,
                self.detector_rival_margin,
                self.seen_rival_margin,
            )
        ):
            raise ShapoError(
                f"refine: heading_turns ({self.turns}) must be >= 1, heading_margin ({self.margin}), "
                f"heading_rival_margin ({self.rival_margin}), heading_turned_rival_margin "
                f"({self.turned_rival_margin}), heading_detector_rival_margin ({self.detector_rival_margin}) "
                f"and heading_seen_rival_margin ({self.seen_rival_margin}) in [0, 1)"
            )
        if not 0.0 <= self.seen_blend_weight <= 1.0:
            raise ShapoError(
                f"refine: heading_seen_blend_weight ({self.seen_blend_weight}) must be in [0, 1]"
            )
        if not self.seen_rival_rate >= 0:
            raise ShapoError(f"refine: heading_seen_rival_rate ({self.seen_rival_rate}) must be >= 0")

    @property
    def enabled(self) -> bool:
        return self.turns > 1 and bool(self.categories)


@dataclass(frozen=True)
class ScoreConfig:
    """A refined object's score: its detection score times ``exp(-data / fit_scale)``, ``data`` the surface term
    at every observed point plus the free-space term over ``free_rays`` of its free-space rays, at its refined
    pose, scale and code (``refine.run.fit_check``; canonical units). An object that ends off its data (a wrong
    class, a mask on its neighbour, a half-turned box) falls in the ranking of its class. Off with ``fit_scale``
    0; objects the refinement left at their start (too few depth points, rolled back) keep their detection
    score. ``extras.refine.score`` records the detection score, ``data`` and the factor."""

    fit_scale: float = 0.002
    # free-space rays of the check: an even subset of the object's pool (4096; all of them when fewer)
    free_rays: int = 1024

    def __post_init__(self) -> None:
        if not (math.isfinite(self.fit_scale) and self.fit_scale >= 0):
            raise ShapoError(f"refine: score_fit_scale ({self.fit_scale}) must be a number >= 0 (0: off)")
        if self.free_rays < 1:
            raise ShapoError(f"refine: score_free_rays ({self.free_rays}) must be >= 1")


#: Section name -> its dataclass, in the order of the preset file.
SECTIONS: dict[str, type] = {
    "schedule": ScheduleConfig,
    "lr": LearningRates,
    "weights": LossWeights,
    "observe": ObserveConfig,
    "free_space": FreeSpaceConfig,
    "extract": ExtractConfig,
    "finish": FinishConfig,
    "guard": GuardConfig,
    "headings": HeadingConfig,
    "score": ScoreConfig,
}


@dataclass(frozen=True)
class RefineConfig:
    """Every knob of the refinement; ``presets/refine.yaml`` comments each key."""

    mode: str = "hybrid"
    optimize: tuple[str, ...] = PARAM_GROUPS
    fine_tune_texture: bool = False
    whiten_codes: bool = True
    size_from: str = "shape"  # SIZE_SOURCES
    seed: int = 0
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    lr: LearningRates = field(default_factory=LearningRates)
    weights: LossWeights = field(default_factory=LossWeights)
    observe: ObserveConfig = field(default_factory=ObserveConfig)
    free_space: FreeSpaceConfig = field(default_factory=FreeSpaceConfig)
    extract: ExtractConfig = field(default_factory=ExtractConfig)
    finish: FinishConfig = field(default_factory=FinishConfig)
    guard: GuardConfig = field(default_factory=GuardConfig)
    headings: HeadingConfig = field(default_factory=HeadingConfig)
    score: ScoreConfig = field(default_factory=ScoreConfig)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ShapoError(f"refine mode {self.mode!r}: expected one of {', '.join(MODES)}")
        if self.size_from not in SIZE_SOURCES:
            raise ShapoError(
                f"refine size_from {self.size_from!r}: expected one of {', '.join(SIZE_SOURCES)}"
            )
        bad = [g for g in self.optimize if g not in PARAM_GROUPS]
        if bad:
            raise ShapoError(
                f"refine optimize: unknown groups {bad}; expected a subset of {', '.join(PARAM_GROUPS)}"
            )

    @property
    def finish_budget(self) -> int:
        """Iterations of the finishing stage this config runs: ``finish.iterations``, none in paper mode."""
        return 0 if self.mode == "paper" else self.finish.iterations

    def override(self, **options: Any) -> RefineConfig:
        """A copy with ``options`` set: flat names (``iterations=40``, ``lr_z_sdf=0.1``: ``FLAT_KEYS``), top-level
        fields or whole sections; None values are skipped."""
        return _apply(self, {k: v for k, v in options.items() if v is not None}, "refine options")

    def to_dict(self) -> dict[str, Any]:
        """Nested, YAML-safe (tuples become lists): what ``shapo optimize`` writes to refine_config.yaml."""
        return config_to_mapping(self)


def _flat_keys() -> dict[str, tuple[str, str]]:
    # The flat option names of refine configs before the sections (and of the CLI): section fields that repeat
    # their section's prefix lost it (lr_z_sdf -> lr.z_sdf, w_surface -> weights.surface, finish_iterations ->
    # finish.iterations); the others kept their names.
    prefix = {"lr": "lr_", "weights": "w_", "finish": "finish_", "headings": "heading_", "score": "score_"}
    keep = {"confidence_lr", "min_confidence", "huber_delta"}
    out = {}
    for section, cls in SECTIONS.items():
        for f in fields(cls):
            flat = f.name if f.name in keep else prefix.get(section, "") + f.name
            out[flat] = (section, f.name)
    assert len(out) == sum(len(fields(c)) for c in SECTIONS.values()), "flat refine option names collide"
    return out


#: Flat option name (older files, CLI overrides) -> (section, field). ``lr_rotation_box_faces`` is the earlier name
#: of ``lr_rotation_seen_heading`` (box-faced headings only; since mugs' handle headings are held too).
FLAT_KEYS: dict[str, tuple[str, str]] = {
    **_flat_keys(),
    "lr_rotation_box_faces": ("lr", "rotation_seen_heading"),
}

#: Earlier names of section keys, read as their new ones.
RENAMED_SECTION_KEYS: dict[tuple[str, str], str] = {("lr", "rotation_box_faces"): "rotation_seen_heading"}

#: Keys of older refine configs: runtime settings of every stage now (``shapo_cli.runtime``), or options that were
#: measured and left off (docs/experiments.md). A file that still sets one gets a one-line hint.
RETIRED_KEYS: dict[str, str] = {
    "bf16": "the precision is a runtime setting now: --precision auto|fp32|bf16 (Python: precision=...)",
    "threads": "threads are a runtime setting now: --threads N (Python: threads=...)",
    **{
        key: 'measured and left off, see docs/experiments.md ("Options measured and left off"); delete the key'
        for key in (
            "yaw_hypotheses",
            "yaw_hypothesis_categories",
            "yaw_hypothesis_iterations",
            "code_search",
            "pose_first",
            "w_contact",
            "n_contact_points",
            "contact_height_m",
            "normal_grad",
            "chamfer_min_cos",
            "resample_every",
        )
    },
}


def _apply(cfg: RefineConfig, values: dict[str, Any], where: str) -> RefineConfig:
    """``values`` (sections, top-level fields and flat names, mixed) over ``cfg``."""
    top = {f.name for f in fields(RefineConfig)}
    nested: dict[str, Any] = {}
    flat: dict[str, dict[str, Any]] = {}
    for (section, old), new in RENAMED_SECTION_KEYS.items():
        given = values.get(section)
        if isinstance(given, dict) and old in given:
            values[section] = {(new if k == old else k): v for k, v in given.items()}
    for key, value in values.items():
        if key in RETIRED_KEYS:
            raise ShapoError(f"{where}: refine option {key!r} was removed; {RETIRED_KEYS[key]}")
        if key in top:
            nested[key] = value
        elif key in FLAT_KEYS:
            section, name = FLAT_KEYS[key]
            flat.setdefault(section, {})[name] = value
        else:
            raise unknown_key(where, key, [*top, *FLAT_KEYS], "refine option")
    for section, entries in flat.items():  # a flat key wins over the same key in its section
        given = nested.get(section)
        if given is not None and not isinstance(given, dict):
            raise ShapoError(f"{where}: refine section {section!r}: expected a mapping")
        nested[section] = {**(given or {}), **entries}
    for section, given in nested.items():
        if section in SECTIONS and isinstance(given, dict):
            for key in given:
                if key in RETIRED_KEYS:
                    raise ShapoError(f"{where}: refine option {key!r} was removed; {RETIRED_KEYS[key]}")
    return config_from_mapping(RefineConfig, nested, where, cfg)


PRESETS: dict[str, RefineConfig] = {
    "hybrid": RefineConfig(),
    # The support term costs a third more per iteration in fast mode and did not help it (docs/experiments.md).
    "fast": RefineConfig().override(mode="fast", iterations=150, finish_iterations=0, w_support=0.0),
    # `shapo infer`'s default, for detector starts: a stronger code prior, the symmetric categories' rotation and
    # the depth-read headings held (laptops' and mugs' also refined at 0.3 as a rival, laptops ending between the
    # two; a laptop whose start fits its depth better stays there), less tilt, eroded masks, no finishing stage,
    # the detector's scale and extents kept (docs/experiments.md, "infer").
    "infer": RefineConfig().override(
        iterations=40,
        finish_iterations=0,
        extract_every=10,
        lr_z_tex=0.05,
        w_code_sdf=1e-2,
        lr_rotation_symmetric=0.0,
        lr_rotation_tilt=0.3,
        lr_rotation_seen_heading=0.0,
        heading_seen_rival=("laptop", "mug"),
        heading_seen_blend=("laptop",),
        start_fit=("laptop",),
        mask_erode_px=2,
        lr_scale=0.0,
        size_from="detector",
    ),
    # ShAPO's Table 4 protocol: octree LoD 3 -> 6 every iteration, Adam, 200 iterations, weights 1 / 0.3.
    "paper": RefineConfig().override(
        mode="paper",
        iterations=200,
        min_iterations=200,
        finish_iterations=0,
        lr_final_factor=1.0,
        w_free=0.0,
        w_support=0.0,
        fill_holes=False,
        heading_turns=1,
        end_lod=6,
        extract_every=1,
        max_model_points=100_000,
    ),
}


def load_refine_config(
    path: str | Path | None = None, preset: str = "hybrid", **overrides: Any
) -> RefineConfig:
    """The preset, then the YAML file (if any; sectioned, or the flat keys of older files), then the non-None
    keyword overrides (flat names)."""
    try:
        cfg = PRESETS[preset]
    except KeyError:
        raise ShapoError(f"unknown refine preset {preset!r}; expected one of {', '.join(PRESETS)}") from None
    if path is not None:
        cfg = _apply(cfg, read_config_file(path, "refine config"), str(path))
    return cfg.override(**overrides)


__all__ = [
    "EXTRACTORS",
    "FLAT_KEYS",
    "MODES",
    "PARAM_GROUPS",
    "PRESETS",
    "RETIRED_KEYS",
    "SECTIONS",
    "SIZE_SOURCES",
    "ExtractConfig",
    "FinishConfig",
    "FreeSpaceConfig",
    "GuardConfig",
    "HeadingConfig",
    "LearningRates",
    "LossWeights",
    "ObserveConfig",
    "RefineConfig",
    "ScheduleConfig",
    "load_refine_config",
    "replace",
]
