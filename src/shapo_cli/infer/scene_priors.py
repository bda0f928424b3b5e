"""The scene priors: closed-form corrections of the detector's estimates, read off the same frame's depth.

``apply_scene_priors(poses, depth, ScenePriorConfig(...))`` runs between detection and refinement, in five
steps, each one switchable:

1. **size check** (``size_check``): a detection whose box has proportions that no object of its class has
   (height over width outside ``categories.ASPECT_RANGE``, widened by ``ASPECT_MARGIN``) takes its most probable
   other class that has them (``recategorised``; laptops, whose proportions follow the lid, are left alone);
2. **upright** (``upright``: plane | objects | off): every object's up axis snapped to the scene's, the normal of
   the support plane fitted to the depth outside the objects' masks (``geometry.upright.snap_frame_upright``);
3. **box faces** (``box_faces``): upright cameras and laptops turned about their up axis, by at most 45°, so that
   the flat faces seen in their masked depth lie on their canonical axes (``geometry.faces.face_heading``);
4. **closed top** (``closed_top``): an upright mug whose depth shows a lid near its axis is a can
   (``geometry.lid.lid_cue``): its category, box and codes become a can's (``mug_to_can``);
5. **mug handle** (``mug_handle``): upright mugs turned about their up axis to face the handle seen in their
   masked depth (``geometry.handle.handle_azimuth``).

It returns the corrected ``FramePoses`` (each correction recorded in the pose JSON's ``extras``: ``SIZE_KEY``,
``UPRIGHT_KEY``, ``FACES_KEY``, ``LID_KEY``, ``HANDLE_KEY``) and one typed ``ObjectHint`` per object, which the refinement reads
(``refine.run.refine_frame(..., hints=...)``). ``hints_from_poses`` reads the same hints back from a pose file's
records (``shapo optimize`` on a saved single-shot estimate). After refinement, ``resnap_refined`` snaps the up
axes onto the scene's again, ``settle_refined`` grows a box that floats above the plane around its mask down
onto it (``SETTLE_KEY``), and ``score_by_handle_agreement`` lowers the score of a mug whose refined shape puts
its handle several degrees from where its heading does (``HANDLE_KEY``'s ``shape_turn_deg``).

Frames: camera frame (OpenCV), ``camera_T_object`` (4, 4); depth (H, W) metres; masks (H, W) bool.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace

import numpy as np

from shapo_cli.categories import ASPECT_RANGE, SYMMETRIC_CATEGORIES, box_aspect
from shapo_cli.errors import ShapoError
from shapo_cli.geometry.handle import BODY_CIRCLES  # NumPy only
from shapo_cli.io.masks import rle_decode
from shapo_cli.types import FramePoses, ObjectPose

# The rest of the geometry is imported where it is used: it imports torch, which a worker of ``infer.batch``
# (importing this module for ``ScenePriorConfig``) must load only after its parent-death setup (``infer.pool``).

#: How the up axes are snapped: "plane": to the normal of the support plane fitted to the depth (the objects'
#: consensus where no plane is found); "objects": to the objects' consensus only; "off": each object keeps its own.
UPRIGHT_MODES = ("plane", "objects", "off")
#: How far around its mask's bounding box (times the box's larger side) a mug's handle is looked for, the other
#: objects' masks left out (``handle_search_region``): the detector's mask often stops short of the handle.
#: Single-shot estimates of the 240-frame test splits, handle-visible mugs within 10° of their heading (the mask's
#: points only -> the widened box): wide library 76.9 -> 88.5 %, classic 93.0 -> 96.3 %, real meshes 8 -> 9 of
#: 9; 0.5 was no better than 0.25.
HANDLE_SEARCH_PAD = 0.25
#: The categories built from boxes whose faces lie on their canonical axes (geometry.faces).
BOX_CATEGORIES = ("camera", "laptop")
#: Pose-JSON ``extras`` key of a camera or laptop turned onto the faces seen in its depth:
#: {"turned_deg", "concentration", "normals"}.
FACES_KEY = "box_faces"
#: Pose-JSON ``extras`` key of a mug turned to the handle seen in its depth: {"turned_deg", "points"}.
HANDLE_KEY = "handle_heading"
#: Pose-JSON ``extras`` key of a detection given another class by its box's proportions:
#: {"from", "aspect", "probability"}.
SIZE_KEY = "size_check"
#: The size check's tolerance: a box's aspect is its class's when within ``ASPECT_RANGE`` widened by this factor
#: both ways (the detector's extents are estimates).
ASPECT_MARGIN = 1.1
#: ... and the other class must have at least this probability at the detection's centre (``extras.class_scores``).
SIZE_CHECK_MIN_PROBABILITY = 0.1
#: Classes whose proportions do not tell them: a laptop's follow how far its lid is open and how much is seen.
SIZE_CHECK_EXEMPT = ("laptop",)
#: Pose-JSON ``extras`` key of a mug made a can by the lid seen in its depth:
#: {"from", "lid_share", "axis_points", "shift_m"}.
LID_KEY = "closed_top"
#: Pose-JSON ``extras`` key of a refined box grown down onto the plane it stands on (``settle_refined``):
#: {"gap_m", "growth"}.
SETTLE_KEY = "settled"
#: What set an object's heading about its up axis: the detector, the box faces, or the mug handle.
HEADINGS = ("detector", "faces", "handle")


def check_upright_mode(mode: str, name: str = "upright") -> None:
    """ShapoError naming ``name`` (an option or argument) unless ``mode`` is one of ``UPRIGHT_MODES``."""
    if mode not in UPRIGHT_MODES:
        raise ShapoError(f"{name} {mode}: expected one of {', '.join(UPRIGHT_MODES)}")


@dataclass(frozen=True, kw_only=True)
class ScenePriorConfig:
    """Which scene priors run, and their parameters (the defaults are what ``shapo infer`` uses)."""

    upright: str = "plane"  # UPRIGHT_MODES
    box_faces: bool = True  # turn upright cameras and laptops (BOX_CATEGORIES) onto their seen faces
    box_erode_px: int = 3  # mask erosion before the normals, so that they do not straddle the silhouette
    size_check: bool = True  # a box with proportions no object of its class has takes a class that has them
    closed_top: bool = True  # an upright mug with a lid seen near its axis is a can
    mug_handle: bool = True  # turn upright mugs to their seen handle
    handle_erode_px: int = 2  # mask erosion against the detector's edge bleed
    # the handle is looked for in the mask's bounding box widened by this share of its larger side, less the other
    # objects' masks (HANDLE_SEARCH_PAD)
    handle_search_pad: float = HANDLE_SEARCH_PAD
    # the seen handle points' mean moved this far (canonical units) away from the camera's side, back onto the
    # handle's mid-plane (0: not moved; geometry.handle.PROCEDURAL_HALF_THICKNESS suits the procedural mugs)
    handle_half_thickness: float = 0.0
    # how the mug's body circle is fitted (geometry.handle.BODY_CIRCLES): seen, the algebraic or the geometric fit,
    # whichever hides fewer seen points behind its near wall; algebraic, that fit alone
    handle_circle: str = "seen"
    # after refinement, a box whose lowest corner floats more than settle_tolerance_m metres above the plane
    # fitted around its mask is grown about its top onto it (geometry.support.settle_box), by at most
    # settle_max_growth times; 0 tolerance is refused (noise), settle false runs none
    settle: bool = True
    settle_tolerance_m: float = 0.01
    settle_max_growth: float = 1.5
    # after refinement, a mug whose heading its seen handle set scores exp(-max(0, |t| - free) / scale) times
    # less, t the turn (degrees) at which its refined shape's SDF is lowest at the handle's points
    # (geometry.handle.shape_heading_turn): where shape and handle read disagree, the heading is less often right
    # (docs/experiments.md, "Mugs whose shape disagrees with their handle read"); handle_agreement false: kept
    handle_agreement: bool = True
    handle_agreement_free_deg: float = 6.0
    handle_agreement_scale_deg: float = 3.0

    def __post_init__(self) -> None:
        check_upright_mode(self.upright)
        if min(self.box_erode_px, self.handle_erode_px) < 0:
            raise ShapoError("scene priors: box_erode_px and handle_erode_px must be >= 0")
        if not 0.0 <= self.handle_search_pad <= 2.0:
            raise ShapoError(f"scene priors: handle_search_pad {self.handle_search_pad} must be in [0, 2]")
        if not 0.0 <= self.handle_half_thickness <= 0.1:
            raise ShapoError(
                f"scene priors: handle_half_thickness {self.handle_half_thickness} must be in [0, 0.1]"
            )
        if self.handle_circle not in BODY_CIRCLES:
            raise ShapoError(
                f"scene priors: handle_circle {self.handle_circle!r}: expected one of {', '.join(BODY_CIRCLES)}"
            )
        if not 0.0 < self.settle_tolerance_m <= 0.1:
            raise ShapoError(
                f"scene priors: settle_tolerance_m {self.settle_tolerance_m} must be in (0, 0.1]"
            )
        if not 1.0 < self.settle_max_growth <= 4.0:
            raise ShapoError(f"scene priors: settle_max_growth {self.settle_max_growth} must be in (1, 4]")
        if not 0.0 <= self.handle_agreement_free_deg <= 90.0:
            raise ShapoError(
                f"scene priors: handle_agreement_free_deg {self.handle_agreement_free_deg} must be in [0, 90]"
            )
        if not 0.0 < self.handle_agreement_scale_deg <= 90.0:
            raise ShapoError(
                f"scene priors: handle_agreement_scale_deg {self.handle_agreement_scale_deg} must be in (0, 90]"
            )

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True, kw_only=True, eq=False)
class ObjectHint:
    """What the scene priors found out about one object, for the refinement to read."""

    instance_id: int
    camera_T_object: np.ndarray  # (4, 4) the pose after the scene priors
    upright: bool = False  # its up axis is the scene's (snapped onto it)
    tilt_deg: float = 0.0  # how far the up axis was turned onto the scene's
    heading: str = "detector"  # HEADINGS: what set its heading about the up axis
    heading_turn_deg: float = 0.0  # the turn that cue applied, as recorded in the pose JSON's extras

    def __post_init__(self) -> None:
        if self.heading not in HEADINGS:
            raise ShapoError(
                f"object {self.instance_id}: heading {self.heading!r}: expected one of {HEADINGS}"
            )

    @property
    def heading_trusted(self) -> bool:
        """The heading was read off the depth, from flat faces (cameras, laptops: to about a degree) or a seen
        handle (mugs): the refinement moves it at ``lr_rotation_seen_heading`` times the rotation rate (the infer
        preset: 0, held; freeing mugs' handle headings lost 10deg10cm on synth frames, docs/experiments.md)."""
        return self.heading in ("faces", "handle")


@dataclass(frozen=True, eq=False)
class ScenePriorResult:
    """The corrected estimates and one hint per object, in the order of ``poses.objects``."""

    poses: FramePoses
    hints: tuple[ObjectHint, ...]


# ------------------------------------------------------------------------------------------------ steps
def upright_poses(poses: FramePoses, depth: np.ndarray, mode: str = "plane") -> FramePoses:
    """Single-shot estimates snapped to the scene's up axis (``geometry.upright.snap_frame_upright``) by ``mode``
    (``UPRIGHT_MODES``); ``depth`` (H, W) metres; the support plane is fitted outside the objects' masks."""
    from shapo_cli.geometry.upright import snap_frame_upright

    check_upright_mode(mode)
    if mode == "off":
        return poses
    if mode == "objects":
        return snap_frame_upright(poses)
    exclude = np.zeros(depth.shape, bool)
    for o in poses.objects:
        if o.mask is not None and o.mask.rle:
            exclude |= rle_decode(o.mask.rle, f"object {o.instance_id} mask")
    return snap_frame_upright(poses, depth, exclude)


def _mask(o: ObjectPose) -> np.ndarray:
    """An object's RLE mask (H, W) bool."""
    return rle_decode(o.mask.rle, f"object {o.instance_id} mask").astype(bool)


def _eroded_mask(o: ObjectPose, erode_px: int, mask: np.ndarray | None = None) -> np.ndarray:
    """An object's mask (H, W) bool (``mask``, else its RLE decoded), eroded by ``erode_px`` pixels (against edge
    bleed) unless 0."""
    import cv2

    m = _mask(o) if mask is None else mask
    if not erode_px:
        return m
    kernel = np.ones((2 * erode_px + 1, 2 * erode_px + 1), np.uint8)
    return cv2.erode(m.astype(np.uint8), kernel).astype(bool)


def _turned(o: ObjectPose, angle: float, key: str, record: dict) -> tuple[ObjectPose, float]:
    """``o`` turned by ``angle`` radians about its own up axis (``R @ Ry(angle)``), ``record`` under ``key``, and
    the record's ``turned_deg``."""
    from shapo_cli.geometry.rotations import rotation_about_y

    T = np.array(o.camera_T_object, dtype=np.float64)
    T[:3, :3] = o.rotation @ rotation_about_y(angle)
    return replace(o, camera_T_object=T, extras={**o.extras, key: record}), record["turned_deg"]


def box_face_turn(
    o: ObjectPose, depth: np.ndarray, K: np.ndarray, erode_px: int = 3
) -> tuple[ObjectPose, float] | None:
    """An upright camera or laptop turned about its up axis so that the faces seen in its masked depth lie on its
    canonical axes, with its ``FACES_KEY`` record, and the turn in degrees; None where its normals do not
    cluster. ``K`` (3, 3) of the ``depth`` (H, W) metres."""
    from shapo_cli.geometry.faces import STENCIL_PX, depth_normals, face_heading

    seen = _eroded_mask(o, erode_px)
    rows, cols = np.nonzero(seen)
    if len(rows) == 0:
        return None
    # normals of the mask's bounding box only (with the stencil's margin): a frame's full map costs ~10x more
    v0, u0 = max(rows.min() - STENCIL_PX, 0), max(cols.min() - STENCIL_PX, 0)
    v1, u1 = rows.max() + STENCIL_PX + 1, cols.max() + STENCIL_PX + 1
    Kc = np.array(K, dtype=np.float64)
    Kc[0, 2] -= u0
    Kc[1, 2] -= v0
    normals = depth_normals(depth[v0:v1, u0:u1], Kc)[seen[v0:v1, u0:u1]]
    cue = face_heading(normals @ o.rotation)
    if cue is None:
        return None
    delta, concentration, n = cue
    record = {
        "turned_deg": round(float(np.degrees(-delta)), 3),
        "concentration": round(concentration, 4),
        "normals": n,
    }
    return _turned(o, -delta, FACES_KEY, record)


def recategorised(
    o: ObjectPose,
    category: str,
    size: np.ndarray,
    key: str,
    record: dict,
    codes=None,
    camera_T_object: np.ndarray | None = None,
) -> ObjectPose:
    """``o`` as an object of ``category``: its box ``size`` (3,) metres and the scale that is its diagonal, the
    category-mean codes (``codes(category) -> (z_sdf, z_tex)``, or None: left to the refinement's start),
    ``camera_T_object`` (None: kept), and ``record`` under ``key`` in its extras."""
    z_sdf = z_tex = None
    if codes is not None:
        z_sdf, z_tex = (np.asarray(z, dtype=np.float32) for z in codes(category))
    size = np.asarray(size, dtype=np.float64)
    return replace(
        o,
        category=category,
        camera_T_object=o.camera_T_object if camera_T_object is None else camera_T_object,
        size=size,
        scale=float(np.linalg.norm(size)),
        z_sdf=z_sdf,
        z_tex=z_tex,
        extras={**o.extras, key: record},
    )


def aspect_fits(category: str, aspect: float, margin: float = ASPECT_MARGIN) -> bool:
    """Whether a box of height over larger horizontal extent ``aspect`` (``categories.box_aspect``) fits
    ``category``'s ``ASPECT_RANGE`` widened by ``margin`` both ways."""
    lo, hi = ASPECT_RANGE[category]
    return lo / margin <= aspect <= hi * margin


def size_check(o: ObjectPose, codes=None) -> ObjectPose | None:
    """``o`` given the most probable other class (``extras.class_scores``, at least
    ``SIZE_CHECK_MIN_PROBABILITY``) whose proportions its box has, when its own class's do not
    (``aspect_fits``), with its ``SIZE_KEY`` record; None where its class fits, is exempt
    (``SIZE_CHECK_EXEMPT``) or no other class does. The box keeps its height; a class symmetric about y gets
    the mean of its width and depth as both."""
    ext = np.asarray(o.size, dtype=np.float64)
    aspect = box_aspect(ext)
    if o.category in SIZE_CHECK_EXEMPT or aspect_fits(o.category, aspect):
        return None
    scores = o.extras.get("class_scores")
    if not isinstance(scores, Mapping):
        return None
    fitting = [
        (float(p), c)
        for c, p in scores.items()
        if c != o.category
        and c in ASPECT_RANGE
        and c not in SIZE_CHECK_EXEMPT
        and isinstance(p, (int, float))
        and p >= SIZE_CHECK_MIN_PROBABILITY
        and aspect_fits(c, aspect)
    ]
    if not fitting:
        return None
    p, category = max(fitting)
    size = ext.copy()
    if category in SYMMETRIC_CATEGORIES:
        size[0] = size[2] = 0.5 * (ext[0] + ext[2])
    record = {"from": o.category, "aspect": round(aspect, 3), "probability": round(p, 4)}
    return recategorised(o, category, size, SIZE_KEY, record, codes)


def mug_to_can(
    o: ObjectPose, depth: np.ndarray, K: np.ndarray, erode_px: int = 2, codes=None
) -> ObjectPose | None:
    """An upright mug whose eroded mask's depth shows a closed top (``geometry.lid.lid_cue``) as a can, with its
    ``LID_KEY`` record; None where the top is open or unseen. ``K`` (3, 3) of the ``depth`` (H, W) metres;
    ``codes``: the category-mean codes of a category, ``codes("can") -> (z_sdf (D,), z_tex (D,))``, or None
    (the can's codes are then left to the refinement's start, the category mean).

    The can keeps the up axis and heading (it is symmetric about y), its centre moves onto the body circle's axis
    (a mug's box centre lies off its body, towards the handle), and its box is the mug's without the handle: the
    mug's canonical height and depth (its z extent, across the body) times its scale, depth also as the width."""
    from shapo_cli.geometry.camera import backproject
    from shapo_cli.geometry.lid import lid_cue

    P, _ = backproject(depth, K, _eroded_mask(o, erode_px))
    cue = lid_cue((P - o.translation) @ o.rotation / o.scale)
    if cue is None or not cue.closed:
        return None
    ext = o.canonical_size
    size = np.array([ext[2], ext[1], ext[2]]) * o.scale
    shift = o.rotation @ np.array([cue.centre[0], 0.0, cue.centre[1]]) * o.scale
    T = np.array(o.camera_T_object, dtype=np.float64)
    T[:3, 3] += shift
    record = {
        "from": o.category,
        "lid_share": round(cue.lid_share, 4),
        "axis_points": cue.axis_points,
        "shift_m": round(float(np.linalg.norm(shift)), 4),
    }
    return recategorised(o, "can", size, LID_KEY, record, codes, T)


def handle_search_region(mask: np.ndarray, others: np.ndarray | None, pad: float) -> np.ndarray:
    """Where a mug's handle is looked for beside its mask (H, W) bool: the mask's bounding box widened by ``pad``
    times its larger side, less the mask itself and ``others`` (H, W) bool (the other objects' masks)."""
    rows, cols = np.nonzero(mask)
    region = np.zeros(mask.shape, bool)
    if len(rows) == 0:
        return region
    p = int(round(pad * max(np.ptp(rows) + 1, np.ptp(cols) + 1)))
    region[max(rows.min() - p, 0) : rows.max() + p + 1, max(cols.min() - p, 0) : cols.max() + p + 1] = True
    region &= ~mask
    if others is not None:
        region &= ~others
    return region


def _object_masks(poses: FramePoses) -> list[np.ndarray | None]:
    """Every object's decoded mask (H, W) bool, None where it has none."""
    return [_mask(p) if p.mask is not None and p.mask.rle else None for p in poses.objects]


def _others(masks: list[np.ndarray | None], i: int, shape: tuple[int, int]) -> np.ndarray:
    """The union (H, W) bool of every mask but the ``i``-th."""
    others = np.zeros(shape, bool)
    for j, m in enumerate(masks):
        if j != i and m is not None:
            others |= m
    return others


def _handle_points(
    o: ObjectPose,
    depth: np.ndarray,
    K: np.ndarray,
    erode_px: int,
    others: np.ndarray | None,
    search_pad: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A mug's points in its own frame at its pose (canonical units): its eroded mask's (N, 3), those of its mask
    and ``handle_search_region`` (M, 3), and the camera centre (3,)."""
    from shapo_cli.geometry.camera import backproject

    full = _mask(o)
    P, _ = backproject(depth, K, _eroded_mask(o, erode_px, full))
    A, _ = backproject(depth, K, full | handle_search_region(full, others, search_pad))
    t, R, s = o.translation, o.rotation, o.scale
    return (P - t) @ R / s, (A - t) @ R / s, -t @ R / s


def handle_turn(
    o: ObjectPose,
    depth: np.ndarray,
    K: np.ndarray,
    erode_px: int = 2,
    others: np.ndarray | None = None,
    search_pad: float = HANDLE_SEARCH_PAD,
    half_thickness: float = 0.0,
    circle: str = "seen",
) -> tuple[ObjectPose, float] | None:
    """An upright mug turned about its up axis so that its canonical +x (the handle side) points at the handle
    seen in its depth, with its ``HANDLE_KEY`` record, and the handle's azimuth in degrees (the record's
    ``turned_deg``); None where no handle is seen. The body is its eroded mask's points; the handle is looked for
    there and in ``handle_search_region`` (``search_pad``), which leaves out
    ``others`` (H, W) bool, the other objects' masks. ``half_thickness``: how far the seen handle's mean is moved
    away from the camera's side (canonical units, 0: not moved; ``geometry.handle.PROCEDURAL_HALF_THICKNESS``).
    ``circle``: how the body circle is fitted (``geometry.handle.BODY_CIRCLES``)."""
    from shapo_cli.geometry.handle import handle_azimuth

    body, around, camera = _handle_points(o, depth, K, erode_px, others, search_pad)
    cue = handle_azimuth(body, around=around, camera=camera, half_thickness=half_thickness, circle=circle)
    if cue is None:
        return None
    phi, n = cue
    return _turned(o, -phi, HANDLE_KEY, {"turned_deg": round(float(np.degrees(phi)), 3), "points": n})


# ------------------------------------------------------------------------------------------------ stage
def apply_scene_priors(
    poses: FramePoses, depth: np.ndarray, config: ScenePriorConfig | None = None, codes=None
) -> ScenePriorResult:
    """The detector's estimates of one frame with the scene priors of ``config`` applied (see the module
    docstring), and one ``ObjectHint`` per object. Only objects whose up axis is the scene's are turned or
    relabelled: without a known up axis a heading about it, or the top of a body, means nothing. ``codes``: the
    prior's category-mean codes for a relabelled object (``mug_to_can``), or None."""
    from shapo_cli.geometry.upright import UPRIGHT_KEY

    config = config or ScenePriorConfig()
    if config.size_check:
        poses = replace(poses, objects=tuple(size_check(o, codes) or o for o in poses.objects))
    poses = upright_poses(poses, depth, config.upright)
    K = poses.intrinsics.K
    # every object's mask, decoded when the first mug needs the others'
    masks: list[np.ndarray | None] | None = None
    objects = []
    for i, o in enumerate(poses.objects):
        if (
            UPRIGHT_KEY in o.extras and o.mask is not None and o.mask.rle
        ):  # geometry.upright's record of the snap
            turned = None
            if config.closed_top and o.category == "mug":
                o = mug_to_can(o, depth, K, config.handle_erode_px, codes) or o
            if config.box_faces and o.category in BOX_CATEGORIES:
                turned = box_face_turn(o, depth, K, config.box_erode_px)
            if config.mug_handle and o.category == "mug":
                if masks is None:
                    masks = _object_masks(poses)
                others = _others(masks, i, depth.shape)
                turned = handle_turn(
                    o,
                    depth,
                    K,
                    config.handle_erode_px,
                    others,
                    config.handle_search_pad,
                    config.handle_half_thickness,
                    config.handle_circle,
                )
            if turned is not None:
                o = turned[0]
        objects.append(o)
    poses = replace(poses, objects=tuple(objects))
    # the hints are what the records each step wrote into the objects' extras stand for
    return ScenePriorResult(poses, hints_from_poses(poses, "scene priors"))


def resnap_refined(poses: FramePoses, config: ScenePriorConfig | None = None) -> FramePoses:
    """Refined estimates snapped again onto the up axis the upright step found (``resnap_frame_upright``), unless
    ``config.upright`` is off."""
    from shapo_cli.geometry.upright import resnap_frame_upright

    config = config or ScenePriorConfig()
    return poses if config.upright == "off" else resnap_frame_upright(poses)


def settle_refined(
    poses: FramePoses, depth: np.ndarray, config: ScenePriorConfig | None = None
) -> FramePoses:
    """Refined estimates whose box floats above the plane around its mask grown down onto it
    (``geometry.support.settle_box``, ``config.settle_tolerance_m``, ``config.settle_max_growth``), each with its
    ``SETTLE_KEY`` record; unchanged where ``config.settle`` is off, an object has no mask or no plane is found
    under it (within 10° of its up axis: an object on its side has none). ``depth`` (H, W) metres.

    The refinement fits the seen surface with the detector's scale held: a box whose bottom is hidden follows its
    seen top upwards (docs/experiments.md, "Settling refined boxes")."""
    from shapo_cli.geometry.support import object_support_plane, settle_box

    config = config or ScenePriorConfig()
    if not config.settle:
        return poses
    K = poses.intrinsics.K
    objects = []
    for o in poses.objects:
        if o.mask is not None and o.mask.rle:
            # one generator per object: an object's plane does not depend on the others
            rng = np.random.default_rng(0)
            plane = object_support_plane(depth, K, _mask(o), o.camera_T_object, o.scale, rng)
            settled = (
                None
                if plane is None
                else settle_box(
                    o.camera_T_object,
                    o.size,
                    o.scale,
                    plane,
                    config.settle_tolerance_m,
                    config.settle_max_growth,
                )
            )
            if settled is not None:
                T, size, scale, gap = settled
                record = {"gap_m": round(gap, 4), "growth": round(scale / o.scale, 4)}
                o = replace(
                    o, camera_T_object=T, size=size, scale=scale, extras={**o.extras, SETTLE_KEY: record}
                )
        objects.append(o)
    return replace(poses, objects=tuple(objects))


def handle_shape_turn(
    o: ObjectPose,
    depth: np.ndarray,
    K: np.ndarray,
    sdf_at,
    erode_px: int = 2,
    others: np.ndarray | None = None,
    search_pad: float = HANDLE_SEARCH_PAD,
    circle: str = "seen",
) -> float | None:
    """How far (degrees) a mug's shape would turn its handle from where its pose puts it
    (``geometry.handle.shape_heading_turn`` at the handle seen in its depth, read as ``handle_turn`` reads it, in
    the mug's frame at its pose); None where no handle is seen. ``sdf_at``: points (A, M, 3) of the canonical
    frame -> the mug's SDF there (A, M), at its shape code."""
    from shapo_cli.geometry.handle import seen_handle, shape_heading_turn

    body, around, camera = _handle_points(o, depth, K, erode_px, others, search_pad)
    handle = seen_handle(body, around=around, camera=camera, circle=circle)
    return None if handle is None else shape_heading_turn(sdf_at, handle)


def agreement_factor(turn_deg: float, free_deg: float, scale_deg: float) -> float:
    """exp(-max(0, |turn_deg| - free_deg) / scale_deg) (``scale_deg`` > 0): a refined mug's score factor from
    ``handle_shape_turn``."""
    return float(np.exp(-max(0.0, abs(turn_deg) - free_deg) / scale_deg))


def score_by_handle_agreement(
    poses: FramePoses, depth: np.ndarray, sdf_for_code, config: ScenePriorConfig | None = None
) -> FramePoses:
    """Refined estimates with each mug whose heading the handle read set (``HANDLE_KEY``) scored
    ``agreement_factor`` times lower by how far its shape would turn its handle (``handle_shape_turn``), the turn
    and the factor added to its ``HANDLE_KEY`` record (``shape_turn_deg``, ``score_factor``); unchanged where
    ``config.handle_agreement`` is off. ``sdf_for_code(z_sdf (D,)) -> sdf_at``, the mug's SDF at its
    code (``handle_shape_turn``). Only the scores change: what is ranked, not what is estimated."""
    config = config or ScenePriorConfig()
    if not config.handle_agreement:
        return poses
    K = poses.intrinsics.K
    masks: list[np.ndarray | None] | None = None
    objects = []
    for i, o in enumerate(poses.objects):
        record = o.extras.get(HANDLE_KEY)
        if isinstance(record, Mapping) and o.mask is not None and o.mask.rle and o.z_sdf is not None:
            if masks is None:
                masks = _object_masks(poses)
            others = _others(masks, i, depth.shape)
            turn = handle_shape_turn(
                o,
                depth,
                K,
                sdf_for_code(o.z_sdf),
                config.handle_erode_px,
                others,
                config.handle_search_pad,
                config.handle_circle,
            )
            if turn is not None:
                f = agreement_factor(
                    turn, config.handle_agreement_free_deg, config.handle_agreement_scale_deg
                )
                record = {**record, "shape_turn_deg": round(turn, 3), "score_factor": round(f, 6)}
                o = replace(o, score=o.score * f, extras={**o.extras, HANDLE_KEY: record})
        objects.append(o)
    return replace(poses, objects=tuple(objects))


def _number(record, key: str, where: str) -> float:
    """``record[key]`` (0 when absent) of a scene-prior record read from a pose file; ShapoError naming ``where``
    unless the record is a mapping and the value a number."""
    value = record.get(key, 0.0) if isinstance(record, Mapping) else None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ShapoError(f"{where}: expected a mapping with a numeric {key}, got {record!r}")
    return float(value)


def hints_from_poses(poses: FramePoses, source: str = "poses") -> tuple[ObjectHint, ...]:
    """The hints that the scene priors' records in each object's ``extras`` (``UPRIGHT_KEY``, ``FACES_KEY``,
    ``HANDLE_KEY``) stand for, one per object (what ``apply_scene_priors`` returned for them); objects without
    records get the detector's heading. ``source`` names the file in errors."""
    from shapo_cli.geometry.upright import UPRIGHT_KEY

    hints = []
    for i, o in enumerate(poses.objects):
        where = f"{source}: objects/{i}/extras"
        up = o.extras.get(UPRIGHT_KEY)
        tilt = 0.0 if up is None else _number(up, "tilt_deg", f"{where}/{UPRIGHT_KEY}")
        heading, turn = "detector", 0.0
        if FACES_KEY in o.extras:
            heading, turn = "faces", _number(o.extras[FACES_KEY], "turned_deg", f"{where}/{FACES_KEY}")
        elif HANDLE_KEY in o.extras:
            heading, turn = "handle", _number(o.extras[HANDLE_KEY], "turned_deg", f"{where}/{HANDLE_KEY}")
        hints.append(
            ObjectHint(
                instance_id=o.instance_id,
                camera_T_object=np.asarray(o.camera_T_object, dtype=np.float64),
                upright=up is not None,
                tilt_deg=tilt,
                heading=heading,
                heading_turn_deg=turn,
            )
        )
    return tuple(hints)


__all__ = [
    "ASPECT_MARGIN",
    "BOX_CATEGORIES",
    "FACES_KEY",
    "HANDLE_KEY",
    "HANDLE_SEARCH_PAD",
    "HEADINGS",
    "LID_KEY",
    "SETTLE_KEY",
    "SIZE_KEY",
    "UPRIGHT_MODES",
    "ObjectHint",
    "ScenePriorConfig",
    "ScenePriorResult",
    "apply_scene_priors",
    "agreement_factor",
    "aspect_fits",
    "box_face_turn",
    "check_upright_mode",
    "handle_search_region",
    "handle_shape_turn",
    "handle_turn",
    "hints_from_poses",
    "mug_to_can",
    "recategorised",
    "resnap_refined",
    "score_by_handle_agreement",
    "settle_refined",
    "size_check",
    "upright_poses",
]
