"""CAD mesh folders: layout scan, textures kept, up-axis hints, units, multi-part merge, watertight check."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from shapo_cli.errors import ShapoError
from shapo_cli.io.meshes import (
    MeshHints,
    MeshSource,
    check_sdf_ready,
    hint_rotation,
    load_cad_mesh,
    scan_mesh_folder,
    source_from_path,
)

# one colour per cube side, keyed by outward normal; the texture is a 3x2 grid of 8 px blocks
SIDE_COLORS = {
    (1, 0, 0): (255, 0, 0),
    (-1, 0, 0): (0, 255, 0),
    (0, 1, 0): (0, 0, 255),
    (0, -1, 0): (255, 255, 0),
    (0, 0, 1): (255, 0, 255),
    (0, 0, -1): (0, 255, 255),
}
CUBE_V = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
# quads (counter-clockwise seen from outside) per outward normal, indices into CUBE_V (1-based in OBJ)
CUBE_QUADS = {
    (1, 0, 0): (4, 6, 7, 5),
    (-1, 0, 0): (0, 1, 3, 2),
    (0, 1, 0): (2, 3, 7, 6),
    (0, -1, 0): (0, 4, 5, 1),
    (0, 0, 1): (1, 5, 7, 3),
    (0, 0, -1): (0, 2, 6, 4),
}


def write_textured_cube(
    folder: Path, name: str = "cube", scale: float = 1.0, extents=(1, 1, 1), drop=()
) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    tex = np.zeros((16, 24, 3), np.uint8)
    lines = [f"mtllib {name}.mtl"] + [
        f"v {' '.join(str(c * e * scale) for c, e in zip(v, extents))}" for v in CUBE_V
    ]
    faces = []
    for k, (normal, quad) in enumerate(CUBE_QUADS.items()):
        col, row = k % 3, k // 3
        tex[row * 8 : row * 8 + 8, col * 8 : col * 8 + 8] = SIDE_COLORS[normal]
        u0, u1 = (col * 8 + 2) / 24, (col * 8 + 6) / 24
        v0, v1 = 1 - (row * 8 + 6) / 16, 1 - (row * 8 + 2) / 16  # OBJ v is up
        lines += [f"vt {u0} {v0}", f"vt {u1} {v0}", f"vt {u1} {v1}", f"vt {u0} {v1}"]
        if normal not in drop:
            faces.append("f " + " ".join(f"{q + 1}/{4 * k + i + 1}" for i, q in enumerate(quad)))
    lines += ["usemtl skin"] + faces
    (folder / f"{name}.obj").write_text("\n".join(lines) + "\n")
    (folder / f"{name}.mtl").write_text(f"newmtl skin\nKd 1 1 1\nmap_Kd {name}.png\n")
    cv2.imwrite(str(folder / f"{name}.png"), tex[:, :, ::-1])
    return folder / f"{name}.obj"


def write_box_obj(path: Path, lo, hi) -> Path:
    """An untextured closed box as OBJ."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = lo + CUBE_V * (hi - lo)
    lines = [f"v {a} {b} {c}" for a, b, c in v]
    lines += ["f " + " ".join(str(q + 1) for q in quad) for quad in CUBE_QUADS.values()]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def side_colors(mesh) -> dict:
    """Colour at each face's centroid, grouped by the face's (axis-aligned) outward normal."""
    tri = mesh.vertices[mesh.faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals = np.rint(normals / np.linalg.norm(normals, axis=1, keepdims=True)).astype(int)
    cols = mesh.colors_at(np.arange(len(mesh.faces)), np.full((len(mesh.faces), 3), 1 / 3))
    out = {}
    for n, c in zip(map(tuple, normals), np.rint(cols * 255).astype(int), strict=True):
        out.setdefault(n, set()).add(tuple(c))
    return out


def test_textured_cube_keeps_its_texture(tmp_path):
    write_textured_cube(tmp_path / "mug")
    (src,) = scan_mesh_folder(tmp_path)
    assert (src.category, src.name) == ("mug", "cube")
    mesh = load_cad_mesh(src)
    assert mesh.uv is not None and mesh.texture is not None and mesh.texture.shape == (16, 24, 3)
    assert len(mesh.faces) == 12
    got = side_colors(mesh)
    assert got == {n: {c} for n, c in SIDE_COLORS.items()}
    assert np.allclose(mesh.vertices.min(0), -mesh.vertices.max(0))
    assert np.isclose(np.linalg.norm(mesh.extents), 1.0)


def test_z_up_model_rotated_to_y_up_by_hints(tmp_path):
    write_textured_cube(tmp_path / "bottle", "tall", extents=(0.2, 0.4, 1.0))  # tallest along z
    (tmp_path / "shapo_meshes.yaml").write_text("bottle: {up: +z}\n")
    (src,) = scan_mesh_folder(tmp_path)
    assert src.hints == MeshHints(up="+z")
    mesh = load_cad_mesh(src)
    ext = mesh.extents / np.linalg.norm(mesh.extents)
    assert np.allclose(ext, np.array([0.2, 1.0, 0.4]) / np.linalg.norm([0.2, 0.4, 1.0]))
    # the model's +z side now faces canonical +y, its -y side canonical +z (Blender's front)
    got = side_colors(mesh)
    assert got[(0, 1, 0)] == {SIDE_COLORS[(0, 0, 1)]} and got[(0, 0, 1)] == {SIDE_COLORS[(0, -1, 0)]}
    no_hint = load_cad_mesh(src, MeshHints())
    assert np.argmax(no_hint.extents) == 2


def test_hint_table_precedence_and_rotations(tmp_path):
    write_box_obj(tmp_path / "camera" / "a.obj", (0, 0, 0), (1, 2, 3))
    write_box_obj(tmp_path / "02942699" / "b.obj", (0, 0, 0), (1, 2, 3))
    write_box_obj(tmp_path / "mug" / "c.obj", (0, 0, 0), (1, 2, 3))
    (tmp_path / "shapo_meshes.yaml").write_text(
        "default: {up: -z}\n02942699: {up: +x}\ncamera/b: {front: +y, up: +x}\n"
    )
    a, b, c = scan_mesh_folder(tmp_path)
    assert (c.name, c.hints) == ("c", MeshHints("-z", None))
    assert (a.name, a.hints) == ("a", MeshHints("+x", None))  # synset key = the category
    assert (b.category, b.hints) == ("camera", MeshHints("+x", "+y"))
    for up, front in [("+z", None), ("-x", None), ("-y", None), ("+x", "-z"), ("-z", "+x")]:
        R = hint_rotation(up, front)
        assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1)
        from shapo_cli.io.meshes import parse_axis

        assert np.allclose(R @ parse_axis(up), [0, 1, 0])
        if front:
            assert np.allclose(R @ parse_axis(front), [0, 0, 1])
    with pytest.raises(ShapoError, match="must be perpendicular"):
        hint_rotation("+z", "-z")
    (tmp_path / "shapo_meshes.yaml").write_text("spoon: {up: +z}\n")
    with pytest.raises(ShapoError, match="shapo_meshes.yaml: 'spoon' is not"):
        scan_mesh_folder(tmp_path)
    (tmp_path / "shapo_meshes.yaml").write_text("mug: {up: +q}\n")
    with pytest.raises(ShapoError, match="axis '\\+q'"):
        scan_mesh_folder(tmp_path)


def test_glb_texture_kept(tmp_path):
    import trimesh

    obj = write_textured_cube(tmp_path / "src")
    (tmp_path / "mug").mkdir()
    trimesh.load(obj, force="mesh", process=False).export(tmp_path / "mug" / "cube.glb")
    (src,) = scan_mesh_folder(tmp_path)
    mesh = load_cad_mesh(src)
    assert mesh.texture is not None
    assert side_colors(mesh) == {n: {c} for n, c in SIDE_COLORS.items()}


def test_units_do_not_matter(tmp_path):
    write_textured_cube(tmp_path / "can", "m_units", extents=(0.3, 1.0, 0.3))
    write_textured_cube(tmp_path / "can", "mm_units", scale=1000.0, extents=(0.3, 1.0, 0.3))
    a, b = scan_mesh_folder(tmp_path)
    ma, mb = load_cad_mesh(a), load_cad_mesh(b)
    assert np.allclose(ma.vertices, mb.vertices, atol=1e-12)
    assert np.isclose(mb.meta["source_diagonal"], 1000 * ma.meta["source_diagonal"])


def test_multi_part_folder_is_merged(tmp_path):
    inst = tmp_path / "mug" / "cup_01"
    write_box_obj(inst / "body.obj", (0, 0, 0), (1, 2, 1))
    write_box_obj(inst / "parts" / "handle.obj", (1, 0.5, 0.4), (1.5, 1.5, 0.6))
    import trimesh

    trimesh.load(inst / "parts" / "handle.obj", process=False).export(inst / "parts" / "handle.ply")
    (inst / "parts" / "handle.obj").unlink()
    (src,) = scan_mesh_folder(tmp_path)
    assert [f.name for f in src.files] == ["body.obj", "handle.ply"]
    mesh = load_cad_mesh(src)
    assert len(mesh.vertices) == 16 and len(mesh.faces) == 24
    ext = mesh.extents / np.linalg.norm(mesh.extents)
    assert np.allclose(ext, np.array([1.5, 2, 1]) / np.linalg.norm([1.5, 2, 1]))


def test_multi_material_packed_into_one_texture(tmp_path):
    inst = tmp_path / "laptop" / "two"
    write_textured_cube(inst, "skin")
    # a second, untextured material: a yellow box beside the cube
    (inst / "lid.mtl").write_text("newmtl lid\nKd 1 1 0\n")
    box = write_box_obj(inst / "lid.obj", (2, 0, 0), (3, 1, 1))
    box.write_text("mtllib lid.mtl\nusemtl lid\n" + box.read_text())
    (src,) = scan_mesh_folder(tmp_path)
    mesh = load_cad_mesh(src)
    assert mesh.texture is not None and mesh.uv is not None and len(mesh.faces) == 24
    cols = mesh.colors_at(np.arange(24), np.full((24, 3), 1 / 3))
    centroid_x = mesh.vertices[mesh.faces].mean(1)[:, 0]
    lid = centroid_x > centroid_x.min() + 0.6 * (centroid_x.max() - centroid_x.min())
    assert np.allclose(cols[lid], [1, 1, 0], atol=0.02)
    got = {tuple(c) for c in np.rint(cols[~lid] * 255).astype(int)}
    assert got == set(SIDE_COLORS.values())


def test_shapenet_layout_and_synset_folder(tmp_path):
    inst = tmp_path / "03797390" / "1a2b3c"
    write_box_obj(inst / "models" / "model_normalized.obj", (0, 0, 0), (1, 1, 1))
    write_box_obj(inst / "models" / "extra_collision.obj", (0, 0, 0), (5, 5, 5))
    (tmp_path / "notes").mkdir()
    (src,) = scan_mesh_folder(tmp_path)
    assert src.category == "mug" and src.name == "1a2b3c"
    assert src.files == (inst / "models" / "model_normalized.obj",)
    assert load_cad_mesh(src).vertex_colors is None
    # ShapeNet's MTL names its texture ../images/texture0.png
    tex_inst = tmp_path / "03797390" / "textured"
    write_textured_cube(tex_inst / "models", "model_normalized")
    (tex_inst / "images").mkdir()
    (tex_inst / "models" / "model_normalized.png").rename(tex_inst / "images" / "texture0.png")
    (tex_inst / "models" / "model_normalized.mtl").write_text(
        "newmtl skin\nKd 1 1 1\nmap_Kd ../images/texture0.png\n"
    )
    src = scan_mesh_folder(tmp_path)[1]
    assert src.name == "textured"
    assert side_colors(load_cad_mesh(src)) == {n: {c} for n, c in SIDE_COLORS.items()}


def test_watertight_repair_and_refusal(tmp_path):
    mesh = load_cad_mesh(MeshSource("mug", "cube", (write_textured_cube(tmp_path / "a"),)))
    ready = check_sdf_ready(mesh)  # UV seams split vertices: welding closes it
    assert len(ready.vertices) == 8 and ready.vertex_colors is not None
    assert ready.to_trimesh().is_watertight and ready.to_trimesh().is_winding_consistent
    assert np.isclose(ready.to_trimesh().volume, mesh.extents.prod())  # outward: positive volume
    holed = load_cad_mesh(
        MeshSource("mug", "holed", (write_textured_cube(tmp_path / "b", drop=[(0, 0, 1)]),))
    )
    assert not holed.to_trimesh().is_watertight
    fixed = check_sdf_ready(holed)
    assert fixed.to_trimesh().is_watertight and len(fixed.faces) == 12
    # an open sheet: a 4x4 grid of quads has a 16-edge boundary that fill_holes cannot close
    g = np.array([[x, y, 0.1 * x * y] for y in range(5) for x in range(5)], float)
    f = []
    for y in range(4):
        for x in range(4):
            a = y * 5 + x
            f += [[a, a + 1, a + 6], [a, a + 6, a + 5]]
    sheet = type(mesh)(g, np.array(f), "laptop", "sheet")
    with pytest.raises(ShapoError, match=r"laptop/sheet is not watertight enough to sign \(\d+ open edges\)"):
        check_sdf_ready(sheet)


def test_load_from_a_path(tmp_path):
    obj = write_textured_cube(tmp_path / "03797390" / "cup", extents=(1, 1, 3))
    (tmp_path / "shapo_meshes.yaml").write_text("mug: {up: +z}\n")
    src = source_from_path(obj.parent)
    assert (src.category, src.name, src.instance, src.hints.up) == ("mug", "cup", "cup", "+z")
    a = load_cad_mesh(obj.parent)
    assert np.argmax(a.extents) == 1  # the file's z became y
    b = load_cad_mesh(obj, {"category": "bowl", "name": "x"})
    assert (b.category, b.name) == ("bowl", "x")
    loose = write_box_obj(tmp_path / "loose" / "box.obj", (0, 0, 0), (1, 1, 1))
    with pytest.raises(ShapoError, match="box.obj: cannot tell the category"):
        load_cad_mesh(loose)
    assert load_cad_mesh(loose, {"category": "can"}).name == "box"


def test_broken_inputs(tmp_path):
    (tmp_path / "bowl").mkdir()
    (tmp_path / "bowl" / "empty.obj").write_text("")
    (tmp_path / "bowl" / "junk.ply").write_bytes(b"ply\nformat nonsense\n\x00\x01")
    (tmp_path / "bowl" / "novertex.obj").write_text("# nothing here\n")
    empty, junk, novertex = scan_mesh_folder(tmp_path)
    with pytest.raises(ShapoError, match="empty.obj: empty file"):
        load_cad_mesh(empty)
    with pytest.raises(ShapoError, match="junk.ply: (cannot load mesh|no triangles)"):
        load_cad_mesh(junk)
    with pytest.raises(ShapoError, match="novertex.obj: no triangles"):
        load_cad_mesh(novertex)
    with pytest.raises(ShapoError, match="no meshes found"):
        scan_mesh_folder(tmp_path / "bowl")
    with pytest.raises(ShapoError, match="not a folder"):
        scan_mesh_folder(tmp_path / "missing")
