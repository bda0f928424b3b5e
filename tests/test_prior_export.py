"""Surface extraction and `shapo export`/`fit-prior`: watertight meshes whose colours survive a reload."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from prior_shapes import box, cylinder, tiny_prior
from typer.testing import CliRunner

from shapo_cli.errors import ShapoError
from shapo_cli.extract.export import read_colored_mesh, write_colored_mesh
from shapo_cli.extract.marching import sparse_marching_cubes
from shapo_cli.prior.database import load_prior, save_prior
from shapo_cli.prior.decode import decode_mesh
from shapo_cli.prior.pipeline import export_codes


def test_sparse_marching_cubes_of_an_analytic_sphere():
    surf = sparse_marching_cubes(lambda p: np.linalg.norm(p, axis=1) - 0.3, resolution=128, coarse=16)
    mesh = trimesh.Trimesh(surf.vertices, surf.faces)
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(4 / 3 * np.pi * 0.3**3, rel=2e-3)  # outward winding: positive volume
    assert np.abs(np.linalg.norm(surf.vertices, axis=1) - 0.3).max() < 1e-3
    assert surf.evaluated_points < 0.2 * surf.dense_points


def test_marching_cubes_closes_a_shape_cut_by_the_box_and_refuses_an_empty_field():
    surf = sparse_marching_cubes(lambda p: np.abs(p[:, 1]) - 0.1, resolution=32, coarse=8)  # an infinite slab
    assert trimesh.Trimesh(surf.vertices, surf.faces).is_watertight
    with pytest.raises(ShapoError, match="no zero crossing"):
        sparse_marching_cubes(lambda p: np.ones(len(p)), resolution=32, coarse=8)
    with pytest.raises(ShapoError, match="power of two"):
        sparse_marching_cubes(lambda p: np.ones(len(p)), resolution=48, coarse=32)


@pytest.mark.parametrize("suffix", [".ply", ".glb", ".obj"])
def test_exported_mesh_is_watertight_and_keeps_its_colours(tmp_path, suffix):
    prior = tiny_prior()
    z_sdf, z_tex = prior.instance_codes("cyl_0")
    mesh = decode_mesh(prior, z_sdf, z_tex, resolution=64)
    path = write_colored_mesh(tmp_path / f"cyl{suffix}", mesh.vertices, mesh.faces, mesh.colors)
    v, f, c = read_colored_mesh(path)
    tm = trimesh.Trimesh(v, f, process=True)  # merge duplicated vertices the GLB/OBJ writers may keep
    assert tm.is_watertight
    assert len(v) == len(mesh.vertices)
    assert np.abs(c.astype(int) - mesh.colors.astype(int)).max() <= 1
    assert np.allclose(v, mesh.vertices, atol=1e-5)


def test_export_by_category_with_turntable_and_latent_plot(tmp_path):
    prior = tiny_prior()
    out = tmp_path / "can.ply"
    res = export_codes(
        prior, out, category="can", resolution=32, turntable=2, latent_png=tmp_path / "latent.png"
    )
    names = sorted(p.name for p in res.files)
    assert names == [
        "can.ply",
        "can_turntable.png",
        "can_turntable_00.png",
        "can_turntable_01.png",
        "latent.png",
    ]
    assert res.watertight
    from shapo_cli.io.images import read_color

    img = read_color(tmp_path / "can_turntable_00.png")
    assert img.shape == (256, 256, 3) and (img < 250).any()  # something was drawn on the white background


def test_export_errors_name_the_bad_value(tmp_path):
    prior = tiny_prior()
    with pytest.raises(ShapoError, match="unknown category 'mug'"):
        export_codes(prior, tmp_path / "m.ply", category="mug")
    with pytest.raises(ShapoError, match="'tea'"):
        export_codes(prior, tmp_path / "m.ply", category="tea")
    with pytest.raises(ShapoError, match="instance 'nope'"):
        export_codes(prior, tmp_path / "m.ply", instance="nope")
    with pytest.raises(ShapoError, match=r"\.stl"):
        export_codes(prior, tmp_path / "m.stl", category="can")
    bad = tmp_path / "codes.json"
    bad.write_text(json.dumps({"z_sdf": [0.0] * 10}))
    with pytest.raises(ShapoError, match=r"codes\.json: z_sdf: expected 64 values, got 10"):
        export_codes(prior, tmp_path / "m.ply", codes=bad)
    assert not list(tmp_path.glob("m.*"))


def test_cli_export_and_fit_prior_on_a_mesh_folder(tmp_path):
    pytest.importorskip("shapo_cli.io.meshes")
    from shapo_cli.cli import app

    runner = CliRunner()
    prior_path = save_prior(tiny_prior(), tmp_path / "tiny.pt")
    codes = tmp_path / "codes.json"
    z_sdf, z_tex = tiny_prior().instance_codes("box_1")
    codes.write_text(json.dumps({"z_sdf": z_sdf.tolist(), "z_tex": z_tex.tolist()}))
    r = runner.invoke(
        app,
        [
            "export",
            "--prior",
            str(prior_path),
            "--codes",
            str(codes),
            "--out",
            str(tmp_path / "b.glb"),
            "--resolution",
            "32",
        ],
    )
    assert r.exit_code == 0, r.output
    assert (tmp_path / "b.glb").stat().st_size > 1000

    root = tmp_path / "meshes"
    for cat, make in (("can", cylinder), ("camera", box)):
        (root / cat).mkdir(parents=True)
        for i, scale in enumerate((0.3, 0.4, 0.5)):
            m = make(name=f"{cat}{i}") if cat == "camera" else make(radius=scale, name=f"{cat}{i}")
            m.to_trimesh().export(root / cat / f"{cat}{i}.ply")
    out = tmp_path / "folder_prior.pt"
    args = ["fit-prior", "--meshes", str(root), "--out", str(out), "--preset", "tiny", "--held-out", "1"]
    args += ["--sdf-steps", "60", "--tex-steps", "30", "--cache", str(tmp_path / "cache"), "--workers", "1"]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    prior = load_prior(out)
    assert sorted(set(prior.categories)) == ["camera", "can"] and len(prior.names) == 4
    q = prior.meta["quality"]
    assert set(q["held_out"]) == {"camera", "can", "mean"}
    assert prior.meta["data"]["held_out_instances"] == ["camera2", "can2"]
    assert not (tmp_path / "folder_prior.pt.ckpt").exists()

    # --extend: the held-out instances join the prior with fitted codes; the trained ones are not fitted again
    ext = tmp_path / "extended.pt"
    args = [
        "fit-prior",
        "--extend",
        str(out),
        "--meshes",
        str(root),
        "--out",
        str(ext),
        "--fit-iterations",
        "20",
    ]
    r = runner.invoke(app, args + ["--cache", str(tmp_path / "cache"), "--workers", "1"])
    assert r.exit_code == 0, r.output
    assert "6 instances, 2 added" in r.output
    extended = load_prior(ext)
    assert extended.names == prior.names + ["camera2", "can2"]
    assert extended.meta["extensions"][0]["skipped_known"] == 4
    r = runner.invoke(app, ["fit-prior", "--extend", str(ext), "--out", str(tmp_path / "x.pt")])
    assert r.exit_code == 1 and "give exactly one of --synth N and --meshes DIR" in str(r.exception)


def test_turntable_views_are_upright_and_not_mirrored():
    from prior_shapes import sphere

    from shapo_cli.extract.render import render_turntable

    m = sphere(top=(255, 0, 0), bottom=(0, 0, 255))
    img = render_turntable(m.vertices, m.faces, m.vertex_colors, 1, 64)[0].astype(int)
    assert img[10:20, 28:36, 0].mean() > img[10:20, 28:36, 2].mean()  # red top at the top
    x_colors = np.where(m.vertices[:, :1] > 0, [255, 0, 0], [0, 0, 255]).astype(np.uint8)
    img = render_turntable(m.vertices, m.faces, x_colors, 1, 64, elevation_deg=0)[0].astype(int)
    assert img[28:36, 44:54, 0].mean() > img[28:36, 44:54, 2].mean()  # +x (red) on the right, seen from +z


def test_decoding_schedule_gives_the_dense_grid_surface():
    """The coarse-to-fine schedule of decode_mesh (DECODE_COARSE, DECODE_BAND) evaluates a fraction of the grid and
    still gives, vertex for vertex, the surface of the fully evaluated grid: a sphere, a thin plate, a thin ring."""
    from shapo_cli.prior.decode import DECODE_BAND, DECODE_COARSE

    def ring(p):  # a torus of tube radius 0.03: thinner than a coarse cell
        q = np.stack([np.hypot(p[:, 0], p[:, 2]) - 0.3, p[:, 1]], axis=1)
        return np.linalg.norm(q, axis=1) - 0.03

    fields = [lambda p: np.linalg.norm(p, axis=1) - 0.3, lambda p: np.abs(p[:, 1] - 0.05) - 0.015, ring]
    for f in fields:
        dense = sparse_marching_cubes(f, resolution=64, coarse=64)
        fast = sparse_marching_cubes(f, resolution=64, coarse=DECODE_COARSE, band=DECODE_BAND)
        assert fast.evaluated_points < 0.4 * dense.evaluated_points
        np.testing.assert_array_equal(fast.faces, dense.faces)
        np.testing.assert_array_equal(fast.vertices, dense.vertices)
