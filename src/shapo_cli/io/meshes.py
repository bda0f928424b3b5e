"""CAD mesh folders as object sources: find the instances of each NOCS category, load them into ObjectMesh.

Folder layout (``ROOT``), category folders named by NOCS name (``bottle`` ... ``mug``) or by the ShapeNet
synset id of that class (``SHAPENET_SYNSETS``):

- ``ROOT/CATEGORY/INSTANCE.{obj,ply,glb,gltf,off,stl}``: one file per instance;
- ``ROOT/CATEGORY/INSTANCE/``: every mesh file below it is a part of one object (merged), with its
  materials and textures beside it; ShapeNet's ``INSTANCE/models/model_normalized.obj`` is taken alone.

Orientation hints, ``ROOT/shapo_meshes.yaml`` (optional; read with ``yaml.safe_load``)::

    default: {up: +y, front: +z}    # every instance (this is also the built-in default: ShapeNet/NOCS)
    mug: {up: +z}                   # a category, by NOCS name or synset id
    mug/cup_07: {up: -y, front: +x} # one instance, CATEGORY/INSTANCE; most specific wins, key by key

``up`` is the model's axis that becomes canonical +y; ``front`` the model's axis that becomes canonical +z.
Without ``front`` the smallest rotation taking ``up`` to +y is used (so a Z-up model's -y becomes +z, the
Blender convention). The rotation is applied before normalisation; units (mm/cm/m) do not matter, since
``mesh.normalize_to_canonical`` centres the tight bbox and scales its diagonal to 1.

The NOCS release's ``obj_models`` (``scan_nocs_models``) keeps the models' own normalisation instead, the frame
of the NOCS maps and so of the labels' scales: CAMERA's ShapeNet models ``train|val/SYNSET/MODEL/model.obj``
with z negated (object-deformnet ``preprocess/shape_data.py``: "flip z-axis in CAMERA"), REAL's scans
``real_train|real_test/NAME.obj`` divided by the norm of the box dimensions in ``NAME.txt`` (metres); no
re-centring, no hints.

Appearance: a single image texture is kept as ``uv`` + ``texture`` (tiling UVs too: lookups wrap around);
several materials are packed into one atlas by trimesh (solid-colour materials become patches); when that is
not possible (tiling UVs in a multi-material model, per-vertex colours beside textures) everything is baked
into vertex colours.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from shapo_cli.categories import CATEGORIES
from shapo_cli.errors import ShapoError
from shapo_cli.io.limits import (
    allow_outside_paths,
    check_pixels,
    header_size,
    max_image_pixels,
    max_input_bytes,
    read_regular_file,
)
from shapo_cli.mesh import ObjectMesh, normalize_to_canonical, sample_texture

MESH_SUFFIXES: tuple[str, ...] = (".obj", ".ply", ".glb", ".gltf", ".off", ".stl")
#: How a source's vertices become canonical: ``tight`` (hints, then centred on the tight box, diagonal 1),
#: ``nocs_camera`` (CAMERA model: z negated, kept as it is), ``nocs_real`` (REAL scan / norm of NAME.txt).
MESH_FRAMES = ("tight", "nocs_camera", "nocs_real")
#: Subsets of the NOCS release's ``obj_models``: CAMERA ones (SYNSET/MODEL/model.obj) and REAL ones (NAME.obj).
NOCS_CAMERA_SUBSETS = ("train", "val")
NOCS_REAL_SUBSETS = ("real_train", "real_test")
#: The CAMERA train mug object-deformnet leaves out ("improper mug model").
NOCS_IMPROPER_MODELS = frozenset({"b9be7cfe653740eb7633a2dd89cec754"})
HINTS_FILE = "shapo_meshes.yaml"
#: ShapeNetCore synset ids of the six NOCS classes.
SHAPENET_SYNSETS: dict[str, str] = {
    "02876657": "bottle",
    "02880940": "bowl",
    "02942699": "camera",
    "02946921": "can",
    "03642806": "laptop",
    "03797390": "mug",
}
_AXES = {"x": 0, "y": 1, "z": 2}
_HINT_KEYS = ("up", "front")


@dataclass(frozen=True)
class MeshHints:
    """How a model sits in its file: which of its axes is up (-> canonical +y) and front (-> canonical +z)."""

    up: str = "+y"
    front: str | None = None

    def rotation(self) -> np.ndarray:
        """(3, 3) rotation taking model coordinates to the canonical orientation."""
        return hint_rotation(self.up, self.front)


@dataclass(frozen=True)
class MeshSource:
    """One object instance of a mesh folder: its NOCS category, its name and the files that make it."""

    category: str
    name: str
    files: tuple[Path, ...]
    hints: MeshHints = MeshHints()
    frame: str = "tight"  # one of MESH_FRAMES

    @property
    def key(self) -> str:
        return f"{self.category}/{self.name}"

    @property
    def instance(self) -> str:
        """Alias of ``name`` (the instance's name in its category folder)."""
        return self.name


# ------------------------------------------------------------------------------------------------- hints


def parse_axis(text: str, source: str = "hint") -> np.ndarray:
    """``'+y'``, ``'y'``, ``'-Z'`` -> unit vector (3,)."""
    t = str(text).strip().lower()
    sign = -1.0 if t.startswith("-") else 1.0
    t = t.lstrip("+-")
    if t not in _AXES:
        raise ShapoError(f"{source}: axis {text!r} is not one of +x, -x, +y, -y, +z, -z")
    v = np.zeros(3)
    v[_AXES[t]] = sign
    return v


def hint_rotation(up: str, front: str | None = None, source: str = "hint") -> np.ndarray:
    """Rotation R with R @ up = +y and (when given) R @ front = +z; else the smallest rotation of up to +y."""
    u = parse_axis(up, source)
    ey = np.array([0.0, 1.0, 0.0])
    if front is None:
        if np.allclose(u, ey):
            return np.eye(3)
        if np.allclose(u, -ey):
            return np.diag([1.0, -1.0, -1.0])  # half turn about x
        axis = np.cross(u, ey)  # u is axis-aligned and perpendicular to y here: a quarter turn
        axis /= np.linalg.norm(axis)
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        return np.eye(3) + K + K @ K  # Rodrigues with angle 90 degrees
    f = parse_axis(front, source)
    if abs(float(u @ f)) > 1e-9:
        raise ShapoError(f"{source}: up {up!r} and front {front!r} must be perpendicular axes")
    return np.stack([np.cross(u, f), u, f])  # rows: the model axes that become canonical x, y, z


def _parse_hint(value: Any, source: str, key: str) -> dict[str, str]:
    if not isinstance(value, dict):
        raise ShapoError(f"{source}: entry {key!r} must be a mapping like {{up: +z, front: -y}}")
    unknown = sorted(set(value) - set(_HINT_KEYS))
    if unknown:
        raise ShapoError(f"{source}: entry {key!r} has unknown keys {unknown}; expected up, front")
    for k in _HINT_KEYS:
        if k in value:
            parse_axis(value[k], f"{source}: entry {key!r}")
    return {k: str(v) for k, v in value.items()}


def category_of_folder(name: str) -> str | None:
    """NOCS category of a folder named by NOCS name (any case) or ShapeNet synset id, else None."""
    low = name.lower()
    if low in CATEGORIES:
        return low
    return SHAPENET_SYNSETS.get(name)


def read_mesh_hints(root: str | os.PathLike) -> dict[str, dict[str, str]]:
    """``ROOT/shapo_meshes.yaml`` -> {"default" | CATEGORY | CATEGORY/INSTANCE: {up, front}}; {} when absent."""
    path = Path(root) / HINTS_FILE
    if not path.exists():
        return {}
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (OSError, UnicodeDecodeError) as exc:
        raise ShapoError(f"{path}: cannot read ({exc})") from None
    except yaml.YAMLError as exc:
        raise ShapoError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise ShapoError(f"{path}: expected a mapping of category names to {{up, front}}")
    table: dict[str, dict[str, str]] = {}
    for key, value in data.items():
        key = str(key)
        cat, _, inst = key.partition("/")
        if key != "default":
            category = category_of_folder(cat)
            if category is None:
                raise ShapoError(f"{path}: {key!r} is not 'default', a NOCS category or CATEGORY/INSTANCE")
            key = f"{category}/{inst}" if inst else category
        table[key] = _parse_hint(value, str(path), key)
    return table


def hints_for(table: dict[str, dict[str, str]], category: str, name: str) -> MeshHints:
    """Merge default < category < instance entries of a hint table, key by key."""
    merged: dict[str, str] = {}
    for key in ("default", category, f"{category}/{name}"):
        merged.update(table.get(key, {}))
    hints = MeshHints(up=merged.get("up", "+y"), front=merged.get("front"))
    hint_rotation(hints.up, hints.front, f"hints for {category}/{name}")  # perpendicularity check
    return hints


# -------------------------------------------------------------------------------------------------- scan


def _mesh_files(folder: Path) -> list[Path]:
    shapenet = folder / "models" / "model_normalized.obj"
    if shapenet.is_file():
        return [shapenet]
    files = []
    for dirpath, dirnames, filenames in os.walk(folder):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        files += [
            Path(dirpath) / f
            for f in filenames
            if Path(f).suffix.lower() in MESH_SUFFIXES and not f.startswith(".")
        ]
    return sorted(files)


def scan_mesh_folder(root: str | os.PathLike) -> list[MeshSource]:
    """Every instance under a mesh folder (layout in the module docstring), sorted by category id then name.

    Folders that are not categories are ignored; an instance folder without mesh files is skipped.
    Raises ShapoError when ``root`` is not a folder, has no instance at all, or names one instance twice.
    """
    root = Path(root)
    if not root.is_dir():
        raise ShapoError(f"{root}: not a folder")
    table = read_mesh_hints(root)
    sources: dict[tuple[str, str], MeshSource] = {}
    for cat_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        category = category_of_folder(cat_dir.name)
        if category is None:
            continue
        for entry in sorted(cat_dir.iterdir()):
            if entry.name.startswith("."):
                continue
            if entry.is_file() and entry.suffix.lower() in MESH_SUFFIXES:
                name, files = entry.stem, [entry]
            elif entry.is_dir():
                name, files = entry.name, _mesh_files(entry)
                if not files:
                    continue
            else:
                continue
            if (category, name) in sources:
                raise ShapoError(f"{entry}: instance {category}/{name} appears twice in {root}")
            sources[(category, name)] = MeshSource(
                category, name, tuple(files), hints_for(table, category, name)
            )
    if not sources:
        raise ShapoError(
            f"{root}: no meshes found (expected CATEGORY/INSTANCE.obj or CATEGORY/INSTANCE/ folders, "
            f"CATEGORY one of {', '.join(CATEGORIES)} or a ShapeNet synset id)"
        )
    return [sources[k] for k in sorted(sources, key=lambda k: (CATEGORIES.index(k[0]), k[1]))]


def is_nocs_models(root: str | os.PathLike) -> bool:
    """Whether ``root`` is laid out like the NOCS release's ``obj_models`` (any of its subset folders)."""
    root = Path(root)
    return any((root / sub).is_dir() for sub in NOCS_CAMERA_SUBSETS + NOCS_REAL_SUBSETS)


def real_model_category(name: str) -> str | None:
    """Category of a REAL scan by its name's prefix (``mug_daniel_norm`` -> mug), else None."""
    head = name.split("_", 1)[0].lower()
    return head if head in CATEGORIES else None


def scan_nocs_models(
    root: str | os.PathLike, subsets: tuple[str, ...] = ("train", "real_train")
) -> list[MeshSource]:
    """The instances of a NOCS ``obj_models`` folder's ``subsets``, by subset order, then category id and name.

    CAMERA subsets: ``SUBSET/SYNSET/MODEL/model.obj`` for the six NOCS synsets (distractor synsets ignored; the
    improper CAMERA mug left out, as object-deformnet does); REAL subsets: ``SUBSET/NAME.obj`` with ``NAME.txt``.
    Names are the model ids the labels and meta files use. Raises ShapoError for an unknown subset, a
    missing subset folder, a REAL scan without its ``.txt``, or no instance at all.
    """
    root = Path(root)
    out: list[MeshSource] = []
    for sub in subsets:
        folder = root / sub
        if sub not in NOCS_CAMERA_SUBSETS + NOCS_REAL_SUBSETS:
            raise ShapoError(
                f"{root}: unknown obj_models subset {sub!r}; expected some of "
                f"{', '.join(NOCS_CAMERA_SUBSETS + NOCS_REAL_SUBSETS)}"
            )
        if not folder.is_dir():
            raise ShapoError(f"{folder}: no such obj_models subset folder")
        found = []
        if sub in NOCS_CAMERA_SUBSETS:
            for synset, category in SHAPENET_SYNSETS.items():
                for obj in sorted((folder / synset).glob("*/model.obj")):
                    if obj.parent.name not in NOCS_IMPROPER_MODELS:
                        found.append(MeshSource(category, obj.parent.name, (obj,), frame="nocs_camera"))
        else:
            for obj in sorted(folder.glob("*.obj")):
                category = real_model_category(obj.stem)
                if category is None:
                    continue
                if not obj.with_suffix(".txt").is_file():
                    raise ShapoError(
                        f"{obj}: no {obj.with_suffix('.txt').name} with its box dimensions beside it"
                    )
                found.append(MeshSource(category, obj.stem, (obj,), frame="nocs_real"))
        out += sorted(found, key=lambda s: (CATEGORIES.index(s.category), s.name))
    if not out:
        raise ShapoError(f"{root}: no NOCS models in {', '.join(subsets)}")
    return out


def source_from_path(
    path: str | os.PathLike, category: str | None = None, name: str | None = None
) -> MeshSource:
    """A MeshSource for one mesh file or instance folder outside a scan.

    ``category`` defaults to the category folder it sits in (``.../CATEGORY/INSTANCE[.obj]``, ShapeNet's
    ``.../SYNSET/INSTANCE/models/model_normalized.obj`` included) and ``name`` to the instance name; hints come
    from that folder's parent ``shapo_meshes.yaml`` when there is one.
    """
    path = Path(path)
    if path.is_dir():
        inst_path, files = path, _mesh_files(path)
        if not files:
            raise ShapoError(f"{path}: no mesh files in the folder")
    else:
        if not path.is_file():
            raise ShapoError(f"{path}: no such file")
        files = [path]
        inst_path = path.parent.parent if path.parent.name == "models" else path
    cat_dir = inst_path.parent
    found = category_of_folder(cat_dir.name)
    category = category or found
    if category is None:
        raise ShapoError(f"{path}: cannot tell the category (not inside a NOCS category or synset folder)")
    resolved = category_of_folder(category)
    if resolved is None:
        raise ShapoError(f"{path}: unknown category {category!r}; expected one of {', '.join(CATEGORIES)}")
    category = resolved
    name = name or (inst_path.stem if inst_path.is_file() else inst_path.name)
    table = read_mesh_hints(cat_dir.parent) if found is not None else {}
    return MeshSource(category, name, tuple(files), hints_for(table, category, name))


# -------------------------------------------------------------------------------------------------- load


def _resolver(path: Path, search_root: Path):
    """A trimesh asset resolver for ``path`` that may look anywhere inside ``search_root``, and nowhere else.

    ShapeNet's ``models/model_normalized.mtl`` names its textures ``../images/...``, outside the OBJ's folder,
    which trimesh's default resolver refuses; assets are also looked up by file name in ``search_root``. Every
    candidate is judged by its real path (symlinks resolved), so a link inside the folder to a file outside it
    is refused like the outside path itself (``shapo --allow-outside-paths`` admits both); assets must be
    regular files under the input size limit, and images under the pixel limit.
    """
    import trimesh

    class InstanceResolver(trimesh.resolvers.FilePathResolver):
        def get(self, name: str) -> bytes:
            text = name.strip()
            base = Path(text.replace("\\", "/")).name
            candidates = [path.parent / text] if text else []
            candidates += sorted(search_root.rglob(base)) if base else []
            for candidate in candidates:
                try:
                    real = candidate.resolve()
                    if not real.is_relative_to(search_root.resolve()) and not allow_outside_paths():
                        continue
                    data = read_regular_file(real, str(path))
                except (OSError, RuntimeError, ShapoError):  # symlink loops; missing, FIFO, too large
                    continue
                size = header_size(data, f"{path}: asset {text!r}")  # None: not an image (an MTL, a buffer)
                if size is not None:
                    check_pixels(size[0], size[1], f"{path}: asset {text!r}")
                return data
            raise FileNotFoundError(name)

    return InstanceResolver(str(path))


def _load_parts(path: Path, search_root: Path | None = None) -> list[Any]:
    """All triangle meshes of one file, scene transforms applied (trimesh.Trimesh list)."""
    import trimesh

    if not path.is_file():
        raise ShapoError(f"{path}: no such file")
    size = path.stat().st_size
    if size == 0:
        raise ShapoError(f"{path}: empty file")
    if size > max_input_bytes():
        raise ShapoError(
            f"{path}: {size / 2**20:.0f} MiB, more than the input limit of {max_input_bytes() / 2**20:.0f} MiB"
        )
    import warnings

    from PIL import Image

    pil_limit = Image.MAX_IMAGE_PIXELS
    try:
        resolver = _resolver(path, search_root or path.parent)
        # textures embedded in the file (GLB) are decoded by Pillow: it refuses twice its limit, so halve ours
        Image.MAX_IMAGE_PIXELS = max_image_pixels() // 2
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            scene = trimesh.load(path, force="scene", process=False, resolver=resolver)
        parts = [g for g in scene.dump(concatenate=False) if isinstance(g, trimesh.Trimesh)]
    except ShapoError:
        raise
    except Image.DecompressionBombError:
        raise ShapoError(
            f"{path}: a texture in the file declares more than {max_image_pixels() / 1e6:.0f} megapixels"
        ) from None
    except Exception as exc:  # trimesh raises many types on malformed files
        raise ShapoError(f"{path}: cannot load mesh ({type(exc).__name__}: {exc})") from None
    finally:
        Image.MAX_IMAGE_PIXELS = pil_limit
    parts = [p for p in parts if len(p.faces) and len(p.vertices)]
    if not parts:
        raise ShapoError(f"{path}: no triangles in the file (empty or not a surface mesh)")
    return parts


def _texture_of(part: Any) -> np.ndarray | None:
    """(H, W, 3) uint8 RGB image texture of a part (Simple or PBR material; PBR base colour factor applied)."""
    visual = part.visual
    if getattr(visual, "kind", None) != "texture" or getattr(visual, "uv", None) is None:
        return None
    material = visual.material
    image = getattr(material, "image", None)
    if image is None:
        image = getattr(material, "baseColorTexture", None)
    if image is None:
        return None
    rgb = np.asarray(image.convert("RGB"), dtype=np.uint8)
    factor = getattr(material, "baseColorFactor", None)
    if factor is not None:
        f = np.asarray(factor, dtype=np.float64)[:3]
        f = f / 255.0 if f.max() > 1.0 else f
        if not np.allclose(f, 1.0):
            rgb = np.clip(np.rint(rgb * f), 0, 255).astype(np.uint8)
    return rgb


def _solid_color(part: Any) -> np.ndarray | None:
    """The part's single colour when it has one (an untextured material, or uniform vertex colours)."""
    visual = part.visual
    if getattr(visual, "kind", None) == "texture" or (hasattr(visual, "material") and visual.kind is None):
        material = getattr(visual, "material", None)
        color = getattr(material, "main_color", None)
        return None if color is None else np.asarray(color[:3], dtype=np.uint8)
    if getattr(visual, "kind", None) in ("vertex", "face"):
        cols = np.asarray(visual.vertex_colors)[:, :3]
        if len(cols) and np.all(cols == cols[0]):
            return cols[0].astype(np.uint8)
        return None
    return None


def _vertex_colors(part: Any) -> np.ndarray | None:
    """Per-vertex RGB uint8 of a part (textures sampled at vertices), or None when it has no colour at all."""
    tex = _texture_of(part)
    if tex is not None:
        return (
            (sample_texture(tex, np.asarray(part.visual.uv, dtype=np.float64)) * 255).round().astype(np.uint8)
        )
    if getattr(part.visual, "kind", None) in ("vertex", "face"):
        return np.asarray(part.visual.vertex_colors)[:, :3].astype(np.uint8)
    solid = _solid_color(part)
    return None if solid is None else np.tile(solid, (len(part.vertices), 1))


def _merge_appearance(parts: list[Any]) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Concatenate parts -> (vertices, faces, appearance kwargs for ObjectMesh)."""
    import trimesh

    textured = [_texture_of(p) is not None for p in parts]
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts])
    vertices = np.concatenate([p.vertices for p in parts])
    faces = np.concatenate([np.asarray(p.faces) + o for p, o in zip(parts, offsets[:-1], strict=True)])
    if any(textured):
        tiling = any(
            t and (p.visual.uv.min() < -1e-6 or p.visual.uv.max() > 1 + 1e-6)
            for p, t in zip(parts, textured, strict=True)
        )
        solids_ok = all(
            t or _solid_color(p) is not None or getattr(p.visual, "kind", None) is None
            for p, t in zip(parts, textured, strict=True)
        )
        if len(parts) == 1:  # UVs outside [0, 1] tile: ObjectMesh's texture lookup wraps around
            return vertices, faces, {"uv": np.asarray(parts[0].visual.uv), "texture": _texture_of(parts[0])}
        if not tiling and solids_ok:
            try:
                prepared = []
                for p, t in zip(parts, textured, strict=True):
                    if not t:
                        color = _solid_color(p)
                        color = np.array([178, 178, 178], np.uint8) if color is None else color
                        material = trimesh.visual.material.SimpleMaterial(diffuse=np.append(color, 255))
                        p = trimesh.Trimesh(
                            p.vertices,
                            p.faces,
                            visual=trimesh.visual.TextureVisuals(
                                uv=np.full((len(p.vertices), 2), 0.5), material=material
                            ),
                            process=False,
                        )
                    prepared.append(p)
                merged = trimesh.util.concatenate(prepared)
                tex = _texture_of(merged)
                if tex is not None and len(merged.vertices) == len(vertices):
                    return (
                        np.asarray(merged.vertices),
                        np.asarray(merged.faces),
                        {"uv": np.asarray(merged.visual.uv), "texture": tex},
                    )
            except Exception:  # atlas packing failed: fall back to baking below
                pass
    colors = [_vertex_colors(p) for p in parts]
    if all(c is None for c in colors):
        return vertices, faces, {}
    grey = np.array([178, 178, 178], np.uint8)
    baked = np.concatenate(
        [np.tile(grey, (len(p.vertices), 1)) if c is None else c for p, c in zip(parts, colors, strict=True)]
    )
    return vertices, faces, {"vertex_colors": baked}


def load_cad_mesh(
    source: MeshSource | str | os.PathLike, hints: MeshHints | dict[str, str] | None = None
) -> ObjectMesh:
    """Load and merge a source's files into an ObjectMesh in the canonical frame (y up, bbox diagonal 1).

    ``hints`` (default: ``source.hints``) rotates the model first; then ``normalize_to_canonical``.
    ``source`` may also be a file or instance-folder path (see ``source_from_path``); a dict ``hints`` may
    then carry ``category`` and ``name`` besides ``up``/``front``.
    ``meta`` records the files, the hint rotation, and the original bbox centre and diagonal (file units).
    Raises ShapoError naming the file for an empty, broken or surface-less mesh.
    """
    if isinstance(source, MeshSource) and source.frame != "tight":
        return _load_nocs_mesh(source)
    if not isinstance(source, MeshSource):
        extra = hints if isinstance(hints, dict) else {}
        source = source_from_path(source, extra.get("category"), extra.get("name"))
        if isinstance(hints, dict):
            hints = {k: v for k, v in hints.items() if k not in ("category", "name")} or None
    if hints is None:
        hints = source.hints
    elif isinstance(hints, dict):
        unknown = sorted(set(hints) - set(_HINT_KEYS))
        if unknown:
            raise ShapoError(f"hints for {source.key}: unknown keys {unknown}; expected up, front")
        hints = MeshHints(up=hints.get("up", "+y"), front=hints.get("front"))
    R = hint_rotation(hints.up, hints.front, f"hints for {source.key}")
    if not source.files:
        raise ShapoError(f"instance {source.key}: no mesh files")
    files = [Path(f) for f in source.files]
    search_root = Path(os.path.commonpath([str(f.parent) for f in files]))
    if search_root.name == "models" and len(files) == 1:  # ShapeNet: textures in ../images
        search_root = search_root.parent
    parts = [p for f in files for p in _load_parts(f, search_root)]
    vertices, faces, appearance = _merge_appearance(parts)
    vertices = np.asarray(vertices, dtype=np.float64) @ R.T
    if not np.all(np.isfinite(vertices)):
        raise ShapoError(f"{source.files[0]}: mesh has non-finite vertex coordinates")
    try:
        canonical, centre, diagonal = normalize_to_canonical(vertices)
    except ShapoError:
        raise ShapoError(
            f"{source.files[0]}: mesh has a degenerate bounding box (all vertices coincide)"
        ) from None
    meta = {
        "files": [str(f) for f in source.files],
        "hint_rotation": R.tolist(),
        "source_centre": centre.tolist(),
        "source_diagonal": diagonal,
    }
    return ObjectMesh(canonical, np.asarray(faces), source.category, source.name, meta=meta, **appearance)


def _load_nocs_mesh(source: MeshSource) -> ObjectMesh:
    """A NOCS ``obj_models`` model in the frame of the NOCS maps (module docstring); hints do not apply."""
    if source.frame not in MESH_FRAMES:
        raise ShapoError(f"instance {source.key}: unknown mesh frame {source.frame!r}")
    path = Path(source.files[0])
    parts = _load_parts(path, path.parent)
    vertices, faces, appearance = _merge_appearance(parts)
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if source.frame == "nocs_camera":
        vertices = vertices * np.array([1.0, 1.0, -1.0])
        faces = faces[:, ::-1].copy()  # a reflection: keep the winding outward
        factor = 1.0
    else:
        from shapo_cli.io.nocs_labels import read_real_box

        factor = float(np.linalg.norm(read_real_box(path.with_suffix(".txt"))))
        vertices = vertices / factor
    if not np.all(np.isfinite(vertices)):
        raise ShapoError(f"{path}: mesh has non-finite vertex coordinates")
    lo, hi = vertices.min(0), vertices.max(0)
    meta = {
        "files": [str(path)],
        "frame": source.frame,
        "source_diagonal": factor,
        "tight_centre": ((lo + hi) / 2).tolist(),
        "tight_diagonal": float(np.linalg.norm(hi - lo)),
    }
    return ObjectMesh(vertices, faces, source.category, source.name, meta=meta, **appearance)


# --------------------------------------------------------------------------------------------- watertight


def _edge_counts(faces: np.ndarray) -> tuple[int, int]:
    """(open edges: used by one face, non-manifold edges: used by more than two) of a triangle list."""
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return int(np.sum(counts == 1)), int(np.sum(counts > 2))


def check_sdf_ready(mesh: ObjectMesh, tol: float = 1e-7) -> ObjectMesh:
    """Return a closed, consistently outward-oriented copy of ``mesh`` whose inside/outside can be signed.

    Vertices closer than ``tol`` (canonical units) are welded (UV seams and split parts share positions),
    degenerate and duplicate faces dropped, small holes filled (trimesh ``fill_holes``) and winding fixed
    (``fix_normals``). Vertex positions are not moved, so the canonical frame is unchanged; appearance is
    kept as vertex colours (textures sampled at the vertices) - for full texture detail sample colours
    from the input mesh. Raises ShapoError "... not watertight enough to sign (N open edges)" when holes
    remain, or when edges are shared by more than two faces.
    """
    import trimesh

    colors = mesh.vertex_colors
    if colors is None and mesh.uv is not None and mesh.texture is not None:
        colors = (sample_texture(mesh.texture, mesh.uv) * 255).round().astype(np.uint8)
    keys = np.round(mesh.vertices / tol).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    vertices = mesh.vertices[first]
    faces = inverse[mesh.faces]
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])
    faces = faces[keep]
    _, unique_rows = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
    faces = faces[np.sort(unique_rows)]
    if len(faces) == 0:
        raise ShapoError(f"mesh {mesh.category}/{mesh.name}: no non-degenerate faces")
    welded_colors = None
    if colors is not None:
        sums = np.zeros((len(vertices), 3))
        np.add.at(sums, inverse, colors.astype(np.float64))
        welded_colors = (
            (sums / np.bincount(inverse, minlength=len(vertices))[:, None]).round().astype(np.uint8)
        )
    tm = trimesh.Trimesh(vertices, faces, process=False)
    open_edges, nonmanifold = _edge_counts(np.asarray(tm.faces))
    if open_edges:
        trimesh.repair.fill_holes(tm)
        open_edges, nonmanifold = _edge_counts(np.asarray(tm.faces))
    if nonmanifold:
        raise ShapoError(
            f"mesh {mesh.category}/{mesh.name} is not watertight enough to sign "
            f"({nonmanifold} edges shared by more than two faces)"
        )
    if open_edges:
        raise ShapoError(
            f"mesh {mesh.category}/{mesh.name} is not watertight enough to sign ({open_edges} open edges)"
        )
    trimesh.repair.fix_normals(tm)
    if len(tm.vertices) != len(vertices):
        raise ShapoError(f"mesh {mesh.category}/{mesh.name}: repair changed the vertex set unexpectedly")
    meta = dict(mesh.meta, sdf_ready=True)
    return replace(
        mesh,
        vertices=np.asarray(tm.vertices),
        faces=np.asarray(tm.faces),
        vertex_colors=welded_colors,
        uv=None,
        texture=None,
        meta=meta,
    )
