"""Mesh -> training samples of the prior: signed distances near the surface and in the unit cube, surface colours.

Samples follow DeepSDF (Park et al. 2019, §5): surface points perturbed at two scales plus uniform points. The
sign comes from ray parity voted over several ray directions (Open3D's embree ray caster), which is robust to
rays grazing edges; the share of points whose votes disagree measures how closed the mesh is, and a mesh above
``SamplingConfig.max_sign_disagreement`` is refused. Results are cached on disk, one ``.npz`` per instance,
keyed by the mesh source and the sampling config, written atomically, computed in parallel with a progress bar.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shapo_cli.errors import ShapoError
from shapo_cli.io.atomic import atomic_path
from shapo_cli.mesh import ObjectMesh
from shapo_cli.prior.config import SamplingConfig
from shapo_cli.shape_metrics import sample_surface

#: How far (canonical units) a NOCS release model's own frame may be from the tight unit-diagonal one.
NOCS_FRAME_TOLERANCE = 0.02
#: Bump when the sample layout or the sampling procedure changes: old cache files are then ignored.
SAMPLES_VERSION = 1


@dataclass
class InstanceSamples:
    """One instance's samples, canonical frame.

    sdf_points (S, 3) float32, sdf (S,) float32 (negative inside), surface_points (C, 3) float32,
    surface_colors (C, 3) float32 in [0, 1].
    """

    name: str
    category: str
    sdf_points: np.ndarray
    sdf: np.ndarray
    surface_points: np.ndarray
    surface_colors: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)


def _rotations(n: int) -> list[np.ndarray]:
    """n fixed, well-spread rotations: each gives the ray caster another ray direction for the parity vote."""
    from scipy.spatial.transform import Rotation

    out = [np.eye(3)]
    rng = np.random.default_rng(12345)
    out += [Rotation.random(random_state=rng).as_matrix() for _ in range(n - 1)]
    return out


def signed_distance(mesh: ObjectMesh, points: np.ndarray, votes: int = 3) -> tuple[np.ndarray, float]:
    """Signed distance of points (N, 3) to a mesh -> (sdf (N,) float32, share of points whose votes disagree).

    |sdf| is the exact distance to the triangles; the sign is the majority over ``votes`` ray-parity tests,
    each cast in another direction (the mesh and points rotated together).
    """
    import open3d as o3d

    pts = np.asarray(points, dtype=np.float32)
    verts = mesh.vertices.astype(np.float32)
    tris = mesh.faces.astype(np.uint32)
    inside = np.zeros(len(pts), dtype=np.int32)
    dist = None
    for R in _rotations(max(1, votes)):
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(verts @ R.T.astype(np.float32)), o3d.core.Tensor(tris))
        q = o3d.core.Tensor(np.ascontiguousarray(pts @ R.T.astype(np.float32)))
        if dist is None:
            dist = scene.compute_distance(q).numpy()
        inside += scene.compute_occupancy(q).numpy().astype(np.int32)
    votes = max(1, votes)
    disagreement = float(np.mean((inside > 0) & (inside < votes)))
    sign = np.where(2 * inside > votes, -1.0, 1.0).astype(np.float32)
    return (dist * sign).astype(np.float32), disagreement


def _sample_seed(name: str) -> int:
    return int.from_bytes(hashlib.sha256(f"shapo-prior-samples:{name}".encode()).digest()[:8], "little")


def sample_mesh(
    mesh: ObjectMesh, cfg: SamplingConfig, color_mesh: ObjectMesh | None = None
) -> InstanceSamples:
    """SDF and colour samples of one mesh (already in the canonical frame); ShapoError if it cannot be signed.

    ``color_mesh`` (default: ``mesh``) is sampled for the surface colours: the same surface, full appearance.
    """
    lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
    # The NOCS release's models keep their own normalisation (the frame of its NOCS maps), close to the tight one.
    tol = NOCS_FRAME_TOLERANCE if mesh.meta.get("frame", "tight") != "tight" else 1e-3
    if np.linalg.norm(hi - lo) > 1.0 + tol or np.abs((hi + lo) / 2).max() > tol:
        raise ShapoError(
            f"mesh {mesh.name!r}: not in the canonical frame (bbox centre {(hi + lo) / 2}, "
            f"diagonal {np.linalg.norm(hi - lo):.4f}); normalise it first"
        )
    seed = _sample_seed(mesh.name)
    rng = np.random.default_rng(seed)
    n_near = cfg.n_near_coarse + cfg.n_near_fine
    surf, _, _ = sample_surface(mesh, n_near, seed=seed)
    sigma = np.concatenate(
        [np.full(cfg.n_near_coarse, cfg.sigma_coarse), np.full(cfg.n_near_fine, cfg.sigma_fine)]
    )
    near = surf + rng.normal(size=surf.shape) * sigma[:, None]
    uniform = rng.uniform(-0.5, 0.5, size=(cfg.n_uniform, 3))
    pts = np.concatenate([near, uniform]).astype(np.float32)
    sdf, disagreement = signed_distance(mesh, pts, cfg.sign_votes)
    if disagreement > cfg.max_sign_disagreement:
        raise ShapoError(
            f"mesh {mesh.name!r}: not watertight enough to sign ({100 * disagreement:.1f}% of sample points get "
            f"contradicting inside/outside votes, limit {100 * cfg.max_sign_disagreement:.1f}%)"
        )
    if not np.any(sdf < 0):
        raise ShapoError(f"mesh {mesh.name!r}: no sample point is inside it; is it a closed solid?")
    color_mesh = color_mesh or mesh
    cpts, fids, bary = sample_surface(color_mesh, cfg.n_surface, seed=seed + 1)
    colors = color_mesh.colors_at(fids, bary).astype(np.float32)
    return InstanceSamples(
        mesh.name,
        mesh.category,
        pts,
        sdf,
        cpts.astype(np.float32),
        np.clip(colors, 0.0, 1.0),
        {"sign_disagreement": disagreement},
    )


# ----------------------------------------------------------------------------------------------- mesh sources


@dataclass(frozen=True)
class MeshSource:
    """Where an instance's mesh comes from: a procedural ``synth`` object (category, seed) or CAD ``file``s.

    Picklable, so that worker processes load (or generate) the mesh themselves. ``up``/``front`` are the
    orientation hints of a CAD model (``shapo_cli.io.meshes``).
    """

    kind: str  # "synth" | "file"
    name: str
    category: str
    seed: int | None = None
    library: str = "classic"  # a synth instance's object library (synth.shapes.LIBRARIES)
    files: tuple[str, ...] = ()
    up: str = "+y"
    front: str | None = None
    frame: str = "tight"  # io.meshes.MESH_FRAMES: "nocs_*" keeps the NOCS release's own normalisation

    @property
    def path(self) -> str | None:
        return self.files[0] if self.files else None

    def load(self) -> tuple[ObjectMesh, ObjectMesh]:
        """(mesh to sign, mesh to take colours from): a CAD model is closed by ``check_sdf_ready`` for the
        signs, while its colours come from the original textures."""
        if self.kind == "synth":
            from shapo_cli.synth.shapes import generate_object

            mesh = generate_object(self.category, int(self.seed), self.library)
            return mesh, mesh
        if self.kind == "file":
            from shapo_cli.io import meshes as io_meshes

            src = io_meshes.MeshSource(
                self.category,
                self.name,
                tuple(Path(f) for f in self.files),
                io_meshes.MeshHints(self.up, self.front),
                self.frame,
            )
            mesh = io_meshes.load_cad_mesh(src)
            try:
                return io_meshes.check_sdf_ready(mesh), mesh
            except ShapoError:
                if self.frame == "tight":
                    raise
                # ShapeNet models are often open; the ray-parity vote's disagreement decides (sample_mesh)
                return mesh, mesh
        raise ShapoError(f"unknown mesh source kind {self.kind!r}")

    def identity(self) -> str:
        """A string that changes whenever the mesh could: generator source code, or file paths/sizes/mtimes."""
        if self.kind == "synth":
            library = "" if self.library == "classic" else f"{self.library}:"
            return f"synth:{library}{self.category}:{self.seed}:{synth_code_hash()}"
        parts = []
        for f in self.files:
            p = Path(f)
            try:
                st = p.stat()
            except OSError as exc:
                raise ShapoError(f"{p}: cannot read mesh ({exc.strerror})") from None
            parts.append(f"{p.resolve()}:{st.st_size}:{st.st_mtime_ns}")
        frame = "" if self.frame == "tight" else f"{self.frame}:"
        return f"file:{frame}{self.up}:{self.front}:" + "|".join(parts)


def folder_sources(root: str | os.PathLike, subsets: Sequence[str] | None = None) -> list[MeshSource]:
    """MeshSources of every instance of a CAD folder (layout: ``shapo_cli.io.meshes.scan_mesh_folder``), or of
    the ``subsets`` of a NOCS release ``obj_models`` folder (``scan_nocs_models``; default train, real_train)."""
    from shapo_cli.io.meshes import is_nocs_models, scan_mesh_folder, scan_nocs_models

    out = []
    if is_nocs_models(root):
        if subsets:
            subs = tuple(subsets)
        else:  # the default: the training models that exist
            subs = tuple(s for s in ("train", "real_train") if (Path(root) / s).is_dir()) or ("train",)
        for src in scan_nocs_models(root, subs):
            name = src.name if src.name.startswith(src.category) else f"{src.category}_{src.name}"
            out.append(
                MeshSource(
                    "file", name, src.category, files=tuple(str(f) for f in src.files), frame=src.frame
                )
            )
        return out
    for src in scan_mesh_folder(root):
        out.append(
            MeshSource(
                "file",
                f"{src.category}_{src.name}" if not src.name.startswith(src.category) else src.name,
                src.category,
                files=tuple(str(f) for f in src.files),
                up=src.hints.up,
                front=src.hints.front,
            )
        )
    return out


def synth_sources(
    categories: Sequence[str], seeds: Sequence[int], library: str = "classic"
) -> list[MeshSource]:
    """MeshSources of procedural instances of ``library``, every category x every seed."""
    from shapo_cli.synth.splits import instance_name

    return [
        MeshSource("synth", instance_name(c, s, library), c, seed=int(s), library=library)
        for c in categories
        for s in seeds
    ]


_SYNTH_HASH: str | None = None


def synth_code_hash() -> str:
    global _SYNTH_HASH
    if _SYNTH_HASH is None:
        import shapo_cli.synth.shapes as shapes_pkg

        h = hashlib.sha256()
        root = Path(shapes_pkg.__file__).parent
        for f in sorted(root.glob("*.py")) + sorted(root.glob("wide/*.py")):
            h.update(f.relative_to(root).as_posix().encode())
            h.update(f.read_bytes())
        for extra in ("textures.py",):
            f = root.parent / extra
            if f.exists():
                h.update(f.read_bytes())
        _SYNTH_HASH = h.hexdigest()[:16]
    return _SYNTH_HASH


def cache_key(source: MeshSource, cfg: SamplingConfig) -> str:
    blob = json.dumps({"v": SAMPLES_VERSION, "src": source.identity(), "cfg": asdict(cfg)}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def _save(path: Path, s: InstanceSamples) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(
                fh,
                sdf_points=s.sdf_points,
                sdf=s.sdf,
                surface_points=s.surface_points,
                surface_colors=s.surface_colors,
                meta=np.array(json.dumps({"name": s.name, "category": s.category, **s.meta})),
            )


def _load(path: Path) -> InstanceSamples:
    with np.load(path) as z:
        meta = json.loads(str(z["meta"]))
        return InstanceSamples(
            meta.pop("name"),
            meta.pop("category"),
            z["sdf_points"],
            z["sdf"],
            z["surface_points"],
            z["surface_colors"],
            meta,
        )


def _work(source: MeshSource, cfg: SamplingConfig, path: str) -> str:
    mesh, color_mesh = source.load()
    mesh.category = color_mesh.category = source.category
    mesh.name = color_mesh.name = source.name
    _save(Path(path), sample_mesh(mesh, cfg, color_mesh))
    return path


def load_or_sample(
    sources: Sequence[MeshSource],
    cfg: SamplingConfig,
    cache_dir: str | os.PathLike,
    workers: int = 2,
    progress: Callable[[int, int, str], None] | None = None,
    failures: list[tuple[str, str]] | None = None,
) -> list[InstanceSamples]:
    """Samples of every source, in order: read from ``cache_dir`` when present, else computed in ``workers``
    processes and cached. ``progress(done, total, name)`` is called after each instance.

    A mesh that cannot be sampled (unreadable, too open to sign) is an error naming it; with a ``failures`` list
    it is left out of the result instead and (name, reason) appended there.
    """
    cache = Path(cache_dir)
    cache.mkdir(parents=True, exist_ok=True)
    paths = [cache / f"{s.name}-{cache_key(s, cfg)}.npz" for s in sources]
    todo = [(s, p) for s, p in zip(sources, paths, strict=True) if not p.exists()]
    done = len(sources) - len(todo)
    if progress:
        progress(done, len(sources), "cached")
    if todo:
        failed: set[Path] = set()
        if workers <= 1 or len(todo) == 1:
            for s, p in todo:
                try:
                    _run_one(s, cfg, p)
                except ShapoError as exc:
                    if failures is None:
                        raise
                    failures.append((s.name, str(exc)))
                    failed.add(p)
                done += 1
                if progress:
                    progress(done, len(sources), s.name)
        else:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                futures = {pool.submit(_work, s, cfg, str(p)): s for s, p in todo}
                for fut in as_completed(futures):
                    s = futures[fut]
                    try:
                        try:
                            fut.result()
                        except ShapoError:
                            raise
                        except Exception as exc:  # a worker's failure names the instance it was on
                            raise ShapoError(f"sampling {s.name} ({s.path or s.kind}): {exc}") from exc
                    except ShapoError as exc:
                        if failures is None:
                            raise
                        failures.append((s.name, str(exc)))
                        failed.add(paths[sources.index(s)])
                    done += 1
                    if progress:
                        progress(done, len(sources), s.name)
        return [_load(p) for p in paths if p not in failed]
    return [_load(p) for p in paths]


def _run_one(s: MeshSource, cfg: SamplingConfig, p: Path) -> None:
    try:
        _work(s, cfg, str(p))
    except ShapoError:
        raise
    except Exception as exc:
        raise ShapoError(f"sampling {s.name} ({s.path or s.kind}): {exc}") from exc


__all__ = [
    "SAMPLES_VERSION",
    "InstanceSamples",
    "MeshSource",
    "folder_sources",
    "load_or_sample",
    "sample_mesh",
    "signed_distance",
    "synth_code_hash",
    "synth_sources",
]
