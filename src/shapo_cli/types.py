"""Small typed records shared by every stage: camera intrinsics, per-object poses, a frame's poses.

Frames and conventions (see docs/formats.md, "Conventions"):
- camera: OpenCV (x right, y down, z forward), metres;
- object: NOCS canonical frame, centred on the tight bounding box, y up, bbox diagonal 1;
- ``camera_T_object`` is rigid (R, t); a canonical point x lands at ``R @ (scale * x) + t``;
- ``size`` is the 3-D extents of the object in metres (= scale * canonical extents).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shapo_cli.categories import class_id_of


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels; pixel (u, v) has its centre at integer coordinates (u, v)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def from_K(cls, K: np.ndarray, width: int, height: int) -> Intrinsics:
        K = np.asarray(K, dtype=np.float64)
        return cls(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(width), int(height))

    def scaled(self, factor: float) -> Intrinsics:
        """Intrinsics of the image resized by ``factor`` (pixel centres at integers are kept consistent)."""
        return Intrinsics(
            self.fx * factor,
            self.fy * factor,
            (self.cx + 0.5) * factor - 0.5,
            (self.cy + 0.5) * factor - 0.5,
            round(self.width * factor),
            round(self.height * factor),
        )

    def to_dict(self) -> dict[str, float | int]:
        return {
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "width": self.width,
            "height": self.height,
        }


#: REAL275's camera (the NOCS authors' intrinsics for the real split), 640x480.
REAL275_INTRINSICS = Intrinsics(591.0125, 590.16775, 322.525, 244.11084, 640, 480)
#: CAMERA25's synthetic camera, 640x480.
CAMERA25_INTRINSICS = Intrinsics(577.5, 577.5, 319.5, 239.5, 640, 480)


@dataclass(frozen=True)
class MaskRef:
    """Where an object's mask lives: an id in an instance-mask PNG, and/or a COCO uncompressed RLE.

    ``file`` is relative to the pose JSON's folder (None: the frame's own ``XXXX_mask.png``).
    ``rle`` is ``{"size": [H, W], "counts": [...]}``, column-major run lengths starting with background.
    """

    id: int | None = None
    file: str | None = None
    rle: dict[str, Any] | None = None


@dataclass(frozen=True, eq=False)
class ObjectPose:
    """One object's pose, size and (optionally) latent codes — ground truth and predictions alike."""

    instance_id: int
    category: str
    camera_T_object: np.ndarray  # (4, 4) float64, rigid
    size: np.ndarray  # (3,) extents in metres
    scale: float  # bbox diagonal in metres
    score: float = 1.0
    z_sdf: np.ndarray | None = None  # (64,)
    z_tex: np.ndarray | None = None  # (64,)
    mask: MaskRef | None = None
    model_id: str | None = None
    handle_visible: bool | None = None  # mugs: is the handle seen in this frame (NOCS symmetric eval)
    visible_pixels: int | None = None
    bbox_2d: tuple[int, int, int, int] | None = None  # (x0, y0, x1, y1) pixels, inclusive-exclusive
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def class_id(self) -> int:
        return class_id_of(self.category)

    @property
    def rotation(self) -> np.ndarray:
        return self.camera_T_object[:3, :3]

    @property
    def translation(self) -> np.ndarray:
        return self.camera_T_object[:3, 3]

    @property
    def canonical_size(self) -> np.ndarray:
        """Extents in the unit-diagonal canonical frame (NOCS ``scales``)."""
        return self.size / self.scale

    def sRT(self) -> np.ndarray:
        """(4, 4) similarity transform with the scale folded into the rotation block (NOCS ``RTs``)."""
        m = self.camera_T_object.copy()
        m[:3, :3] = m[:3, :3] * self.scale
        return m


@dataclass(frozen=True, eq=False)
class FramePoses:
    """Every object of one frame, plus the camera it was seen with."""

    intrinsics: Intrinsics
    objects: tuple[ObjectPose, ...]
    frame_id: str | None = None
    extras: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class MetaRow:
    """One line of a NOCS ``XXXX_meta.txt``: an instance id of the mask PNG and what object it is.

    ``class_id`` is the NOCS class id (1..6; 0 marks a distractor/background object in CAMERA).
    ``synset_id`` is the ShapeNet synset (CAMERA lines only; REAL lines have three fields).
    """

    instance_id: int
    class_id: int
    model_id: str
    synset_id: str | None = None


@dataclass(frozen=True, eq=False)
class RGBDFrame:
    """One RGB-D frame in memory, from a user capture or a NOCS-layout dataset frame.

    color: (H, W, 3) uint8 RGB; depth: (H, W) float32 metres, 0 = no measurement;
    mask: (H, W) int32 instance ids, 0 = background (ids match ``meta`` rows and ``poses`` objects);
    nocs: (H, W, 3) float32 canonical coordinates in [-0.5, 0.5] (the object frame of ObjectMesh),
    0 where ``mask`` is 0; poses: ground truth from the frame's pose JSON when there is one.
    """

    color: np.ndarray
    depth: np.ndarray
    intrinsics: Intrinsics
    frame_id: str | None = None
    mask: np.ndarray | None = None
    nocs: np.ndarray | None = None
    meta: tuple[MetaRow, ...] = ()
    poses: FramePoses | None = None
    source: str | None = None  # the file or frame prefix it was read from, for error messages

    @property
    def height(self) -> int:
        return int(self.depth.shape[0])

    @property
    def width(self) -> int:
        return int(self.depth.shape[1])
