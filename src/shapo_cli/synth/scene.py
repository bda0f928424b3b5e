"""Scene composer: objects resting on a table (no interpenetration), cameras looking at them, light, backdrops.

World frame: y up, the support plane is y = 0. Each object stands upright (canonical y = world y) with a random
yaw, its bbox bottom on the plane. Footprints are discs (radius = half the scaled xz bbox diagonal) that may not
overlap, so no two objects interpenetrate. Cameras look at the layout from REAL275-like distances and
elevations; ground truth is exact: ``camera_T_object`` maps the canonical mesh onto what is rendered.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from shapo_cli.errors import ShapoError
from shapo_cli.geometry.rotations import axis_angle_to_matrix, look_at, rotation_about_y
from shapo_cli.geometry.se3 import invert_rigid, make_transform
from shapo_cli.mesh import ObjectMesh
from shapo_cli.synth import textures
from shapo_cli.synth.config import SynthConfig
from shapo_cli.synth.noise import color_noise, kinect_depth_noise
from shapo_cli.synth.render import Backdrop, Lighting, Renderer, RenderObject, mesh_extents
from shapo_cli.synth.splits import instance_name, split_seed_range
from shapo_cli.types import FramePoses, MaskRef, ObjectPose

#: Pixels of a mug's handle that must be seen for ``handle_visible`` (NOCS marks hidden handles by hand).
HANDLE_VISIBLE_PIXELS = 20


@dataclass(frozen=True, eq=False)
class PlacedObject:
    """An object of a layout: its mesh, id, metric scale and pose on the table (world frame)."""

    mesh: ObjectMesh
    instance_id: int
    scale: float
    world_T_object: np.ndarray


@dataclass(eq=False)
class SynthFrame:
    """One rendered frame with its exact ground truth.

    color (H, W, 3) uint8 RGB; depth (H, W) float32 metres (noise applied if configured); mask (H, W) int32
    instance ids, 0 = background; nocs (H, W, 3) float32 canonical coordinates; poses: GT in the pose schema.
    """

    color: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    nocs: np.ndarray
    poses: FramePoses


class ObjectSource:
    """Draws object instances of a split: procedural (category, seed) objects or a folder of CAD models.

    Keeps an LRU cache of meshes since scenes reuse a split's pool of instances.
    """

    def __init__(self, cfg: SynthConfig, split: str, cache_size: int = 128):
        self.cfg = cfg
        self.split = split
        self._cache: OrderedDict[tuple[str, str], ObjectMesh] = OrderedDict()
        self._cache_size = cache_size
        self._cad: dict[str, list] = {}
        if cfg.meshes is not None:
            from shapo_cli.io.meshes import scan_mesh_folder

            sources = scan_mesh_folder(cfg.meshes)
            for category in cfg.categories:
                pool = sorted((s for s in sources if s.category == category), key=lambda s: s.instance)
                self._cad[category] = [
                    s for i, s in enumerate(pool) if not cfg.meshes_split or _cad_split(i, len(pool)) == split
                ]
            empty = [c for c in cfg.categories if not self._cad[c]]
            if empty:
                raise ShapoError(f"{cfg.meshes}: no {split} models for categories {', '.join(empty)}")

    def instances(self, category: str) -> list[str]:
        """Names of the split's instances of a category (the pool scenes draw from)."""
        if self.cfg.meshes is not None:
            return [s.instance for s in self._cad[category]]
        start = split_seed_range(self.split).start
        library = self.cfg.library
        return [instance_name(category, start + i, library) for i in range(self.cfg.instances_per_category)]

    def sample(self, category: str, rng: np.random.Generator) -> ObjectMesh:
        if self.cfg.meshes is not None:
            source = self._cad[category][rng.integers(len(self._cad[category]))]
            return self._get((category, source.instance), lambda: _load_cad(source))
        seed = split_seed_range(self.split).start + int(rng.integers(self.cfg.instances_per_category))
        library = self.cfg.library
        name = instance_name(category, seed, library)
        return self._get((category, name), lambda: _procedural(category, seed, library))

    def _get(self, key, make) -> ObjectMesh:
        mesh = self._cache.get(key)
        if mesh is None:
            mesh = make()
            self._cache[key] = mesh
            if len(self._cache) > self._cache_size:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(key)
        return mesh


def _procedural(category: str, seed: int, library: str = "classic") -> ObjectMesh:
    from shapo_cli.synth.shapes import generate_object

    return generate_object(category, seed, library)


def _load_cad(source) -> ObjectMesh:
    from shapo_cli.io.meshes import load_cad_mesh

    return load_cad_mesh(source)


def _cad_split(index: int, count: int) -> str:
    """Deterministic 80/10/10 split of a category's sorted CAD models (every split gets one when count >= 3)."""
    if count < 3:
        return "train"
    n_test = max(1, round(0.1 * count))
    n_val = max(1, round(0.1 * count))
    if index >= count - n_test:
        return "test"
    if index >= count - n_test - n_val:
        return "val"
    return "train"


def footprint_radius(mesh: ObjectMesh, scale: float) -> float:
    """Radius (metres) of the disc that holds the object's footprint under any yaw."""
    ext = mesh_extents(mesh)
    return 0.5 * scale * float(np.hypot(ext[0], ext[2]))


def layout_objects(
    meshes: list[ObjectMesh], scales: list[float], cfg: SynthConfig, rng: np.random.Generator
) -> list[PlacedObject]:
    """Place objects on the plane y = 0 without overlapping footprints; raise ShapoError when they cannot fit."""
    radii = np.array([footprint_radius(m, s) for m, s in zip(meshes, scales)])
    area = float(np.sum(np.pi * radii**2))
    region = max(0.12, float(np.sqrt(area / (np.pi * cfg.packing_density))))
    if region + radii.max() > cfg.max_layout_radius * 1.5 or region > cfg.max_layout_radius:
        raise ShapoError(
            f"cannot place {len(meshes)} objects: their footprints need a {region:.2f} m disc, "
            f"more than max_layout_radius {cfg.max_layout_radius} m"
        )
    order = np.argsort(-radii)  # big objects first: rejection sampling packs better
    for _attempt in range(30):
        centres: dict[int, np.ndarray] = {}
        ok = True
        for i in order:
            for _try in range(200):
                r = region * np.sqrt(rng.random())
                a = rng.uniform(0, 2 * np.pi)
                c = np.array([r * np.cos(a), r * np.sin(a)])
                if all(np.linalg.norm(c - centres[j]) > radii[i] + radii[j] + 0.005 for j in centres):
                    centres[i] = c
                    break
            else:
                ok = False
                break
        if ok:
            break
        region = min(region * 1.1, cfg.max_layout_radius)
    else:
        raise ShapoError(f"cannot place {len(meshes)} objects without overlap within {region:.2f} m")
    placed = []
    for i, (mesh, scale) in enumerate(zip(meshes, scales)):
        height = scale * mesh_extents(mesh)[1]
        centre = np.array([centres[i][0], height / 2.0, centres[i][1]])
        placed.append(
            PlacedObject(
                mesh, i + 1, scale, make_transform(rotation_about_y(rng.uniform(0, 2 * np.pi)), centre)
            )
        )
    return placed


def sample_camera(placed: list[PlacedObject], cfg: SynthConfig, rng: np.random.Generator) -> np.ndarray:
    """camera_T_world (4, 4) of an OpenCV camera looking at the layout from above the table."""
    K = cfg.intrinsics
    centres = np.array([p.world_T_object[:3, 3] for p in placed])
    reach = max(
        float(np.linalg.norm(c[[0, 2]] - centres[:, [0, 2]].mean(0))) + footprint_radius(p.mesh, p.scale)
        for c, p in zip(centres, placed)
    )
    half_fov = np.arctan(min(K.width / K.fx, K.height / K.fy) / 2.0)
    needed = 0.9 * reach / np.tan(half_fov)
    lo, hi = cfg.camera_distance
    distance = rng.uniform(max(lo, needed), max(hi, needed + 0.05))
    elevation = np.radians(rng.uniform(*cfg.camera_elevation_deg))
    azimuth = rng.uniform(0, 2 * np.pi)
    target = np.array([*centres[:, [0]].mean(0), 0.0, *centres[:, [2]].mean(0)])
    target[1] = float(np.mean(centres[:, 1])) * rng.uniform(0.3, 1.0)
    target[[0, 2]] += rng.normal(scale=0.02, size=2)
    eye = target + distance * np.array(
        [np.cos(elevation) * np.sin(azimuth), np.sin(elevation), np.cos(elevation) * np.cos(azimuth)]
    )
    world_R_cam = look_at(eye, target, np.array([0.0, 1.0, 0.0]))
    roll = np.radians(rng.uniform(-cfg.camera_roll_deg, cfg.camera_roll_deg))
    world_R_cam = world_R_cam @ axis_angle_to_matrix(np.array([0.0, 0.0, roll]))
    return invert_rigid(make_transform(world_R_cam, eye))


def make_backdrops(camera_T_world: np.ndarray, rng: np.random.Generator) -> list[Backdrop]:
    """A textured table plane (y = 0) and a photographed wall behind the layout, in the camera frame."""
    world_T_cam = invert_rigid(camera_T_world)
    eye = world_T_cam[:3, 3]
    R, t = camera_T_world[:3, :3], camera_T_world[:3, 3]
    # Table: an 8 m square around the camera's foot point, axes world x and z (so its normal is world +y).
    half = 4.0
    table_origin = np.array([eye[0] - half, 0.0, eye[2] + half])
    table = Backdrop(
        origin=R @ table_origin + t,
        axis_u=R @ np.array([1.0, 0.0, 0.0]),
        axis_v=R @ np.array([0.0, 0.0, -1.0]),
        width=2 * half,
        height=2 * half,
        texture=textures.surface(rng),
        tile=float(rng.uniform(0.3, 1.2)),
    )
    # Wall: vertical, facing the camera, beyond the layout along the horizontal viewing direction.
    forward = world_T_cam[:3, 2].copy()
    forward[1] = 0.0
    forward /= max(np.linalg.norm(forward), 1e-9)
    right = np.cross(np.array([0.0, 1.0, 0.0]), forward)
    wall_width, wall_height = 8.0, 4.0
    foot = eye + forward * (np.linalg.norm(eye[[0, 2]]) + rng.uniform(0.8, 2.0))
    wall_origin = foot - right * wall_width / 2 + np.array([0.0, wall_height - 0.5, 0.0])
    photo = textures.photo(rng)
    wall = Backdrop(
        origin=R @ wall_origin + t,
        axis_u=R @ right,
        axis_v=R @ np.array([0.0, -1.0, 0.0]),  # texture rows run downwards
        width=wall_width,
        height=wall_height,
        texture=photo,
        tile=float(rng.uniform(1.5, 4.0)),
    )
    return [table, wall]


def sample_lighting(camera_T_world: np.ndarray, cfg: SynthConfig, rng: np.random.Generator) -> Lighting:
    """A directional light from the upper hemisphere (world), expressed in the camera frame."""
    elevation = np.radians(rng.uniform(30, 85))
    azimuth = rng.uniform(0, 2 * np.pi)
    towards_world = np.array(
        [np.cos(elevation) * np.sin(azimuth), np.sin(elevation), np.cos(elevation) * np.cos(azimuth)]
    )
    direction = camera_T_world[:3, :3] @ towards_world
    tint = rng.uniform(0.9, 1.1, size=3)
    return Lighting(
        direction=tuple(float(x) for x in direction),
        color=tuple(float(x) for x in tint / tint.mean()),
        ambient=float(rng.uniform(0.25, 0.5)),
        diffuse=float(rng.uniform(0.5, 0.85)),
        specular=float(rng.uniform(0.0, 0.25)),
        shadows=cfg.shadows,
        shadow_strength=float(rng.uniform(0.3, 0.7)),
    )


#: Colour temperatures (K) of indoor light, warm incandescent to overcast daylight, and the share of the
#: colour cast that a camera's auto white balance leaves (docs/object_library.md, "Lighting").
COLOR_TEMPERATURE_K = (2700.0, 6500.0)
WHITE_BALANCE_RESIDUAL = 0.4
#: sRGB of a black body (Mitchell Charity's table, 10-degree observer), normalised to the red channel.
_BLACKBODY_K = np.array([2700.0, 3000.0, 3500.0, 4000.0, 4500.0, 5000.0, 5500.0, 6000.0, 6500.0])
_BLACKBODY_RGB = np.array(
    [[255, 169, 87], [255, 180, 107], [255, 196, 137], [255, 209, 163], [255, 219, 186], [255, 228, 206],
     [255, 236, 224], [255, 243, 239], [255, 249, 253]], dtype=np.float64,
) / 255.0  # fmt: skip


def blackbody_tint(kelvin: float, residual: float = WHITE_BALANCE_RESIDUAL) -> np.ndarray:
    """RGB multiplier (3,), mean 1, of light at ``kelvin`` after white balance leaves ``residual`` of its cast."""
    rgb = np.array([np.interp(kelvin, _BLACKBODY_K, _BLACKBODY_RGB[:, k]) for k in range(3)])
    tint = residual * rgb / rgb.mean() + (1.0 - residual)
    return tint / tint.mean()


def sample_wide_lighting(camera_T_world: np.ndarray, cfg: SynthConfig, rng: np.random.Generator) -> Lighting:
    """The wide library's lighting: a key light from 15-90 deg elevation at an indoor colour temperature, an
    exposure change, often a fill light (a second lamp or a window), and shadows from faint to hard."""
    elevation = np.radians(rng.uniform(15, 90))
    azimuth = rng.uniform(0, 2 * np.pi)
    towards_world = np.array(
        [np.cos(elevation) * np.sin(azimuth), np.sin(elevation), np.cos(elevation) * np.cos(azimuth)]
    )
    exposure = float(rng.uniform(0.75, 1.25))
    tint = blackbody_tint(float(rng.uniform(*COLOR_TEMPERATURE_K)))
    fill = float(rng.uniform(0.1, 0.4)) if rng.random() < 0.6 else 0.0
    fill_elevation = np.radians(rng.uniform(0, 60))
    fill_azimuth = azimuth + np.pi + rng.uniform(-1.0, 1.0)
    fill_world = np.array(
        [
            np.cos(fill_elevation) * np.sin(fill_azimuth),
            np.sin(fill_elevation),
            np.cos(fill_elevation) * np.cos(fill_azimuth),
        ]
    )
    R = camera_T_world[:3, :3]
    return Lighting(
        direction=tuple(float(x) for x in R @ towards_world),
        color=tuple(float(x) for x in tint),
        ambient=float(rng.uniform(0.1, 0.5)) * exposure,
        diffuse=float(rng.uniform(0.45, 1.0)) * exposure,
        specular=float(rng.uniform(0.0, 0.3)),
        shadows=cfg.shadows,
        shadow_strength=float(rng.uniform(0.2, 0.85)),
        fill=fill * exposure,
        fill_direction=tuple(float(x) for x in R @ fill_world),
    )


def transparent_depth_dropout(
    depth: np.ndarray, objects: list[RenderObject], pixels: dict[int, np.ndarray], rng: np.random.Generator
) -> np.ndarray:
    """Depth (H, W) with holes where a depth sensor loses transparent-looking objects (glass, PET).

    Structured light and stereo see little of a clear surface: per such object a smooth random field drops a
    share of its pixels, 20 % plus half its transparency (ClearGrasp, Sajjan et al. 2020, shows much of a
    glass object's depth missing or wrong). Objects without a transparent material are untouched.
    """
    from shapo_cli.synth.render import material_of
    from shapo_cli.synth.textures import field_bank

    out = depth.copy()
    H, W = depth.shape
    for obj in objects:
        mat = material_of(obj.mesh)
        idx = pixels.get(obj.instance_id)
        if mat is None or mat.transparency <= 0 or idx is None or len(idx) == 0:
            continue
        field = field_bank("noise", int(rng.integers(64)))
        v, u = np.divmod(idx, W)
        ox, oy = (int(x) for x in rng.integers(0, 256, size=2))
        values = field[(v + oy) % 256, (u + ox) % 256, 0]
        share = 0.2 + 0.5 * mat.transparency
        cut = np.quantile(values, share)
        out.reshape(-1)[idx[values <= cut]] = 0.0
    return out


def handle_pixels(mesh: ObjectMesh, nocs: np.ndarray) -> int:
    """How many of a mug's pixels (canonical points (N, 3)) lie on its handle.

    The handle faces +x (the library's convention) and is thinner than the body along z, so the body's radius
    is half the z extent and its far side on +x is at ``x_min + 2 r``; points beyond that are handle.
    """
    body_far_x = mesh.meta.get("_body_far_x")
    if body_far_x is None:
        v = mesh.vertices
        body_radius = 0.5 * float(v[:, 2].max() - v[:, 2].min())
        body_far_x = mesh.meta["_body_far_x"] = float(v[:, 0].min()) + 2.0 * body_radius
    return int(np.sum(nocs[:, 0] > body_far_x + 0.01))


def render_scene(
    placed: list[PlacedObject],
    camera_T_world: np.ndarray,
    cfg: SynthConfig,
    renderer: Renderer,
    rng: np.random.Generator,
    frame_id: str | None = None,
) -> SynthFrame:
    """Render one view of a layout and assemble its ground truth."""
    objects = [
        RenderObject(p.mesh, p.instance_id, camera_T_world @ p.world_T_object, p.scale) for p in placed
    ]
    backdrops = make_backdrops(camera_T_world, rng)
    if cfg.library == "wide":
        lighting = sample_wide_lighting(camera_T_world, cfg, rng)
    else:
        lighting = sample_lighting(camera_T_world, cfg, rng)
    out = renderer.render(objects, backdrops, lighting)
    color = out.color
    if cfg.color_noise > 0:
        color = color_noise(color, cfg.color_noise, rng)
    depth = out.depth
    if cfg.depth_noise == "kinect":
        depth = kinect_depth_noise(depth, rng)
    elif cfg.depth_noise == "stereo":
        from shapo_cli.synth.stereo import StereoSensor, simulate_active_stereo

        sensor = StereoSensor(baseline=cfg.stereo_baseline, projector_x=cfg.stereo_baseline / 2)
        depth = simulate_active_stereo(renderer, objects, backdrops, depth, rng, sensor)
    if cfg.library == "wide" and cfg.depth_noise != "none" and out.pixels is not None:
        depth = transparent_depth_dropout(depth, objects, out.pixels, rng)  # after the sensor model

    mask = out.instance.copy()
    nocs = out.nocs  # 0 off the objects already; objects left out of the ground truth are cleared below
    W = out.instance.shape[1]
    gt = []
    for obj in objects:
        count = out.visible_pixels.get(obj.instance_id, 0)
        if out.pixels is not None:
            idx = out.pixels.get(obj.instance_id, np.zeros(0, dtype=np.intp))
        else:
            idx = np.flatnonzero(out.instance == obj.instance_id)
        if count < cfg.min_visible_pixels:
            mask.reshape(-1)[idx] = 0
            nocs.reshape(-1, 3)[idx] = 0.0
            continue
        v, u = np.divmod(idx, W)
        handle_visible = None
        if obj.mesh.category == "mug":
            handle_visible = handle_pixels(obj.mesh, out.nocs.reshape(-1, 3)[idx]) >= HANDLE_VISIBLE_PIXELS
        gt.append(
            ObjectPose(
                instance_id=obj.instance_id,
                category=obj.mesh.category,
                camera_T_object=obj.camera_T_object,
                size=mesh_extents(obj.mesh) * obj.scale,
                scale=obj.scale,
                score=1.0,
                mask=MaskRef(id=obj.instance_id),
                model_id=obj.mesh.name,
                handle_visible=handle_visible,
                visible_pixels=count,
                bbox_2d=(int(u.min()), int(v.min()), int(u.max()) + 1, int(v.max()) + 1),
            )
        )
    poses = FramePoses(cfg.intrinsics, tuple(gt), frame_id=frame_id)
    return SynthFrame(color, depth, mask, nocs, poses)


def compose_scene(source: ObjectSource, cfg: SynthConfig, rng: np.random.Generator) -> list[PlacedObject]:
    """Draw a random layout: object count, categories, instances, metric scales, positions and yaws.

    When a drawn set of objects does not fit on the table, it is drawn again with one object fewer, down to the
    configured minimum; only a minimum that fails five draws is an error (an impossible layout).
    """
    lo, hi = cfg.objects_per_frame
    n = int(rng.integers(lo, hi + 1))
    failures_at_minimum = 0
    while True:
        categories = [cfg.categories[i] for i in rng.integers(len(cfg.categories), size=n)]
        meshes = [source.sample(c, rng) for c in categories]
        if cfg.library == "wide" and cfg.meshes is None:  # real sizes, within a small spread
            scales = [float(m.meta["size_m"] * rng.uniform(0.97, 1.03)) for m in meshes]
        else:
            scales = [float(rng.uniform(*cfg.scale_ranges[c])) for c in categories]
        try:
            return layout_objects(meshes, scales, cfg, rng)
        except ShapoError:
            if n > lo:
                n -= 1
                continue
            failures_at_minimum += 1
            if failures_at_minimum >= 5:
                raise
