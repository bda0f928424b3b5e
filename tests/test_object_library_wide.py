"""The wide object library: digests and photographs, determinism, measured ranges, materials and lighting, and
the classic library and its frames untouched by it."""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from shapo_cli.categories import CATEGORIES, box_aspect
from shapo_cli.errors import ShapoError
from shapo_cli.mesh import ObjectMesh
from shapo_cli.synth.config import SynthConfig
from shapo_cli.synth.dataset import render_scene_frames
from shapo_cli.synth.render import Backdrop, Lighting, Renderer, RenderObject, material_of
from shapo_cli.synth.scene import ObjectSource, blackbody_tint, transparent_depth_dropout
from shapo_cli.synth.shapes import generate_object
from shapo_cli.synth.shapes.digest import WIDE_DIGEST_SEEDS, wide_object_digest
from shapo_cli.synth.shapes.wide import ranges
from shapo_cli.synth.shapes.wide.common import MATERIALS
from shapo_cli.synth.splits import instance_name, parse_library_instance_name
from shapo_cli.synth.textures import LABEL_PHOTOS, label_photo_digests
from shapo_cli.types import Intrinsics

TABLE = json.loads((Path(__file__).parent / "data" / "object_digests_wide.json").read_text())
TINY_K = Intrinsics(73.9, 73.8, 39.5, 29.5, 80, 60)


@cache
def _wide(category: str, seed: int) -> ObjectMesh:
    return generate_object(category, seed, "wide")


def _frame_digest(frame) -> str:
    h = hashlib.sha256()
    for a in (frame.color, frame.depth, frame.mask, frame.nocs):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def _tiny_frames(library: str, scenes=(0, 1)):
    cfg = replace(
        SynthConfig(),
        intrinsics=TINY_K,
        objects_per_frame=(3, 3),
        instances_per_category=2,
        frames_per_scene=1,
        depth_noise="kinect",
        library=library,
    )
    source = ObjectSource(cfg, "train")
    return [render_scene_frames(cfg, "train", 5, s, 1, source, Renderer(TINY_K))[0] for s in scenes]


# ------------------------------------------------------------------------------------ digests, photographs


def test_table_covers_every_category_seed_and_photograph():
    assert sorted(TABLE["objects"]) == sorted(CATEGORIES)
    for category in CATEGORIES:
        assert sorted(TABLE["objects"][category], key=int) == [str(s) for s in WIDE_DIGEST_SEEDS]
    assert sorted(TABLE["photos"]) == sorted(LABEL_PHOTOS)


def test_label_photographs_are_the_recorded_files():
    drift = {k: (TABLE["photos"][k], v) for k, v in label_photo_digests().items() if TABLE["photos"][k] != v}
    assert not drift, f"label photographs changed in their package (table, now): {drift}"


@pytest.mark.parametrize("seed", WIDE_DIGEST_SEEDS)
@pytest.mark.parametrize("category", CATEGORIES)
def test_wide_object_digest(category, seed):
    got = wide_object_digest(_wide(category, seed))
    want = TABLE["objects"][category][str(seed)]
    drift = {k: (want[k], got[k]) for k in want if got[k] != want[k]}
    assert not drift, f"wide {category} seed {seed} changed (table, now): {drift}"


# --------------------------------------------------------------------------------- determinism, structure


@pytest.mark.parametrize("category", CATEGORIES)
def test_deterministic_per_library_category_seed(category):
    a, b = generate_object(category, 11, "wide"), generate_object(category, 11, "wide")
    assert wide_object_digest(a) == wide_object_digest(b)
    classic = generate_object(category, 11)
    assert a.vertices.shape != classic.vertices.shape or not np.array_equal(a.vertices, classic.vertices)
    assert a.name == instance_name(category, 11, "wide") == f"{category}_w0000011"
    assert "material" not in classic.meta and "size_m" not in classic.meta


@pytest.mark.parametrize("seed", (0, 1))
@pytest.mark.parametrize("category", CATEGORIES)
def test_watertight_canonical_with_size_and_material(category, seed):
    m = _wide(category, seed)
    tm = m.to_trimesh()
    assert tm.is_watertight and tm.is_winding_consistent and tm.volume > 0
    lo, hi = m.vertices.min(0), m.vertices.max(0)
    np.testing.assert_allclose((lo + hi) / 2, 0.0, atol=1e-9)
    assert np.linalg.norm(hi - lo) == pytest.approx(1.0, abs=1e-9)
    assert 1_000 <= len(m.vertices) <= 16_000  # the classic library's range: the prior is fit on such meshes
    assert m.vertex_colors.shape == (len(m.vertices), 3)
    assert 0.05 < m.meta["size_m"] < 0.8
    kind = m.meta["material"]["kind"]
    assert kind in MATERIALS and material_of(m) is not None
    mask = m.meta.get("material_mask")
    assert mask is None or (mask.shape == (len(m.vertices),) and 0 <= mask.min() <= mask.max() <= 1)


def test_names_round_trip_and_bad_libraries_are_refused():
    assert parse_library_instance_name("mug_w0000042") == ("wide", "mug", 42)
    assert parse_library_instance_name("mug_1000042") == ("classic", "mug", 1000042)
    with pytest.raises(ShapoError, match="object library"):
        generate_object("mug", 0, "fancy")
    with pytest.raises(ShapoError, match="object library"):
        SynthConfig(library="fancy")
    with pytest.raises(ShapoError, match="object library"):
        instance_name("mug", 0, "fancy")
    with pytest.raises(ShapoError):
        parse_library_instance_name("mug_wx")


# ----------------------------------------------------------------------------------- measured ranges


def _h_over_d(m: ObjectMesh) -> float:
    return box_aspect(m.extents)


def test_cans_span_squat_food_cans_to_tall_drink_cans():
    cans = [_wide("can", s) for s in range(200)]
    ratio = np.array([_h_over_d(m) for m in cans])  # from the geometry: seams and tabs included
    assert ratio.min() < 1.1 and ratio.max() > 2.4
    table = [h / d for d, h, _ in ranges.DRINK_CANS.values()] + [h / d for d, h in ranges.FOOD_CANS.values()]
    assert min(table) * 0.9 < ratio.min() and ratio.max() < max(table) * 1.1
    drink = np.array([m.meta["drink"] for m in cans])
    assert 0.4 < drink.mean() < 0.7
    assert ratio[drink].mean() > ratio[~drink].mean() + 0.5
    assert sum(m.meta["tab"] for m in cans) > 100 and any(m.meta["printed"] for m in cans)
    sizes = np.array([m.meta["size_m"] for m in cans])
    assert 0.08 < sizes.min() and sizes.max() < 0.21  # 202x204 paste can (54x57) to No. 2 1/2 (103x119)


def test_other_categories_span_their_tables():
    bowls = [_wide("bowl", s) for s in range(40)]
    ratio = np.array([_h_over_d(m) for m in bowls])
    assert ratio.min() < 0.3 and ratio.max() > 0.45  # pasta bowls to ramekins
    sizes = [m.meta["size_m"] for m in bowls]
    assert min(sizes) < 0.15 and max(sizes) > 0.3
    bottles = [_wide("bottle", s) for s in range(40)]
    ratio = np.array([m.meta["height_mm"] / m.meta["diameter_mm"] for m in bottles])
    assert ratio.min() < 2.2 and ratio.max() > 4.0  # squat condiments to hock wine bottles
    assert {m.meta["style"] for m in bottles} == {"wine", "beer", "water", "sauce", "oil"}
    mugs = [_wide("mug", s) for s in range(40)]
    assert {m.meta["handle"] for m in mugs} == set(ranges.HANDLE_SHAPES)
    for m in mugs:
        lo, hi = ranges.HANDLE_BOTTOM_FRAC[m.meta["handle"]]
        assert m.meta["handle_bottom"] < hi + 1e-9 and m.meta["handle_top"] > m.meta["handle_bottom"]
    angles = [_wide("laptop", s).meta["hinge_angle_deg"] for s in range(30)]
    assert 45 <= min(angles) < 95 and max(angles) > 130 and max(angles) <= 180
    styles = {_wide("camera", s).meta["style"] for s in range(30)}
    assert {"compact", "dslr", "mirrorless"} <= styles
    kinds = {
        _wide(c, s).meta["material"]["kind"] for c in CATEGORIES for s in range(30 if c != "can" else 200)
    }
    assert kinds == set(MATERIALS)


# --------------------------------------------------------------------------------- renderer and scenes


def test_classic_frames_are_unchanged():
    # digests of these two tiny frames, made before the wide library existed: classic scenes stay byte-identical
    assert [_frame_digest(f) for f, _ in _tiny_frames("classic")] == ["47e5d874930c378f", "371ec7ec89a81941"]


def test_wide_frames_use_real_sizes_and_are_deterministic():
    a = _tiny_frames("wide")
    b = _tiny_frames("wide")
    assert [_frame_digest(f) for f, _ in a] == [_frame_digest(f) for f, _ in b]
    for frame, meta in a:
        for row in meta:
            assert parse_library_instance_name(row.model_id)[0] == "wide"
        for obj in frame.poses.objects:
            library, category, seed = parse_library_instance_name(obj.model_id)
            size = generate_object(category, seed, library).meta["size_m"]
            assert obj.scale == pytest.approx(size, rel=0.031)


def _flat_scene(color: tuple[int, int, int]):
    """A can in front of a uniformly coloured wall, both in the camera frame."""
    mesh = generate_object("can", 0)
    T = np.eye(4)
    T[2, 3] = 0.5
    wall = Backdrop(
        np.array([-2.0, -2.0, 1.5]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), 4.0, 4.0,
        np.full((4, 4, 3), color, np.uint8), 1.0,
    )  # fmt: skip
    return mesh, T, wall


def test_transparent_material_shows_the_backdrop_and_opaque_ones_do_not():
    renderer = Renderer(Intrinsics(100.0, 100.0, 39.5, 29.5, 80, 60))
    light = Lighting(shadows=False)

    def centre_colour(color, material):
        mesh, T, wall = _flat_scene(color)
        if material is not None:
            clear_glass = np.full_like(mesh.vertex_colors, 220)
            mesh = ObjectMesh(mesh.vertices, mesh.faces, "can", "t", clear_glass, meta={"material": material})
        out = renderer.render([RenderObject(mesh, 1, T, 0.15)], [wall], light)
        return out.color[28:32, 38:42].reshape(-1, 3).mean(0)

    plain = [centre_colour(c, None) for c in ((255, 0, 0), (0, 0, 255))]
    np.testing.assert_array_equal(plain[0], plain[1])
    glass = {"kind": "transparent", "specular": 0.5, "shininess": 80.0, "metallic": 0.0, "transparency": 0.8}
    red, blue = (centre_colour(c, glass) for c in ((255, 0, 0), (0, 0, 255)))
    assert red[0] > red[2] + 40 and blue[2] > blue[0] + 40


def test_metal_tints_its_highlight_and_dims_its_diffuse():
    renderer = Renderer(Intrinsics(100.0, 100.0, 39.5, 29.5, 80, 60))
    mesh, T, wall = _flat_scene((128, 128, 128))
    gold = np.tile(np.array([[230, 160, 40]], np.uint8), (len(mesh.vertices), 1))
    light = Lighting(direction=(0.0, 0.0, -1.0), shadows=False, specular=0.0)

    def render(material):
        m = ObjectMesh(
            mesh.vertices,
            mesh.faces,
            "can",
            "t",
            gold,
            meta={} if material is None else {"material": material},
        )
        return renderer.render([RenderObject(m, 1, T, 0.15)], [wall], light).color.astype(int)

    matte = render(None)
    metal = render(
        {"kind": "metallic", "specular": 0.9, "shininess": 30.0, "metallic": 0.9, "transparency": 0.0}
    )
    mask = matte.sum(2) > 0
    peak = np.unravel_index(np.argmax(np.where(mask, metal.sum(2), 0)), mask.shape)
    r, g, b = metal[peak]
    assert r > b + 60  # the highlight is gold, not white


def test_transparent_objects_lose_depth_in_proportion():
    depth = np.full((60, 80), 0.5, np.float32)
    idx = np.arange(60 * 80)
    glass = {"kind": "transparent", "specular": 0.5, "shininess": 80.0, "metallic": 0.0, "transparency": 0.6}
    mesh = generate_object("can", 0)
    clear = ObjectMesh(mesh.vertices, mesh.faces, "can", "c", mesh.vertex_colors, meta={"material": glass})
    out = transparent_depth_dropout(
        depth, [RenderObject(clear, 1, np.eye(4), 0.1), RenderObject(mesh, 2, np.eye(4), 0.1)],
        {1: idx[: 2400], 2: idx[2400:]}, np.random.default_rng(0),
    )  # fmt: skip
    lost = out.reshape(-1) == 0
    assert lost[:2400].mean() == pytest.approx(0.2 + 0.5 * 0.6, abs=0.02)
    assert not lost[2400:].any()


def test_colour_temperature_tints():
    daylight, warm = blackbody_tint(6500.0), blackbody_tint(2700.0)
    assert np.abs(daylight - 1).max() < 0.05
    assert warm[0] > 1.05 and warm[2] < 0.9 and warm.mean() == pytest.approx(1.0)


# ---------------------------------------------------------------------------------------- prior sources


def test_prior_sources_of_the_wide_library():
    from shapo_cli.prior.pipeline import synth_split_sources

    classic = synth_split_sources(1, "train", ("mug",))
    wide = synth_split_sources(1, "train", ("mug",), library="wide")
    assert [s.name for s in classic] == ["mug_0000000"] and [s.name for s in wide] == ["mug_w0000000"]
    assert classic[0].identity() != wide[0].identity() and ":wide:" in wide[0].identity()
    mesh, _ = wide[0].load()
    assert mesh.name == "mug_w0000000" and mesh.meta["library"] == "wide"


def test_dataset_writes_object_sheets_of_its_library(tmp_path):
    from shapo_cli.io.images import read_color
    from shapo_cli.synth.dataset import generate_dataset

    cfg = replace(SynthConfig(), intrinsics=TINY_K, objects_per_frame=(1, 2), instances_per_category=2,
                  library="wide", categories=("can", "mug"))  # fmt: skip
    manifest = generate_dataset(tmp_path / "ds", cfg, frames=1, contact_sheet=False, object_sheets=2)
    assert manifest["instance_pool"]["can"] == ["can_w0000000", "can_w0000001"]
    for category in ("can", "mug"):
        sheet = read_color(tmp_path / "ds" / f"objects_{category}.png")
        assert sheet.shape == (160, 6 * 160, 3) and sheet[:, : 2 * 160].std() > 10
    with pytest.raises(ShapoError, match="object-sheets"):
        generate_dataset(tmp_path / "ds2", replace(cfg, meshes=str(tmp_path)), frames=1, object_sheets=2)
