"""Training, the database file and latent fitting, on boxes and cylinders that train in seconds."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from prior_shapes import cylinder, tiny_prior, tiny_samples

from shapo_cli.errors import ShapoError
from shapo_cli.prior.config import config_from_dict, config_to_dict, preset
from shapo_cli.prior.database import FORMAT_VERSION, load_prior, save_prior
from shapo_cli.prior.decode import reconstruction_quality
from shapo_cli.prior.latent import fit_latent
from shapo_cli.prior.sampling import sample_mesh
from shapo_cli.prior.train import train_prior


def test_config_round_trip():
    for name in ("default", "paper", "tiny"):
        cfg = preset(name)
        assert config_from_dict(config_to_dict(cfg)) == cfg
    with pytest.raises(ShapoError, match="unknown prior preset 'huge'"):
        preset("huge")


def test_training_lowers_the_loss_and_reconstructs_the_training_shapes():
    prior = tiny_prior()
    sdf_hist = [h for h in prior.meta["history"] if h["phase"] == "sdf"]
    tex_hist = [h for h in prior.meta["history"] if h["phase"] == "texture"]
    assert sdf_hist[-1]["sdf"] < 0.6 * sdf_hist[0]["sdf"]
    assert tex_hist[-1]["rgb"] < 0.5 * tex_hist[0]["rgb"]
    for i, s in enumerate(tiny_samples()[:4]):  # a box and a cylinder, twice
        q = reconstruction_quality(prior, prior.z_sdf[i], prior.z_tex[i], s.surface_points, s.surface_colors)
        assert q["cd"] < 0.01, (s.name, q)  # 1.0 x 10^-2: the tiny preset's 300 steps
        assert q["psnr"] > 20, (s.name, q)


def test_categories_separate_in_the_latent_space():
    prior = tiny_prior()
    z = torch.nn.functional.normalize(prior.z_sdf, dim=-1)
    cats = np.array(prior.categories)
    sim = (z @ z.T).numpy()
    same = cats[:, None] == cats[None, :]
    off = ~np.eye(len(cats), dtype=bool)
    assert sim[same & off].mean() > sim[~same].mean() + 0.3


def test_save_load_gives_identical_outputs(tmp_path):
    prior = tiny_prior()
    path = save_prior(prior, tmp_path / "p.pt")
    again = load_prior(path)
    assert again.names == prior.names and again.categories == prior.categories
    assert again.config == prior.config
    pts = torch.rand(2, 100, 3) - 0.5
    zs, zt = prior.z_sdf[:2], prior.z_tex[:2]
    assert torch.equal(prior.sdf(pts, zs), again.sdf(pts, zs))
    assert torch.equal(prior.texture(pts, zs, zt), again.texture(pts, zs, zt))
    for c in prior.category_mean_sdf:
        assert torch.equal(prior.category_mean_sdf[c], again.category_mean_sdf[c])
    assert not list(tmp_path.glob(".*tmp*"))


def test_bad_databases_get_clear_errors(tmp_path):
    prior = tiny_prior()
    path = save_prior(prior, tmp_path / "p.pt")
    blob = torch.load(path, weights_only=True)
    blob["format_version"] = FORMAT_VERSION + 1
    torch.save(blob, tmp_path / "future.pt")
    with pytest.raises(ShapoError, match=r"future\.pt.*format version"):
        load_prior(tmp_path / "future.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(ShapoError, match=r"junk\.pt"):
        load_prior(tmp_path / "junk.pt")
    with pytest.raises(ShapoError, match="not found"):
        load_prior(tmp_path / "missing.pt")
    with pytest.raises(ShapoError, match="unknown category 'mug'"):
        prior.category_codes("mug")
    with pytest.raises(ShapoError, match="z_sdf: expected 64 values, got 10"):
        prior.check_code("z_sdf", torch.zeros(10))


def test_latent_fitting_of_a_held_out_instance_beats_the_category_mean():
    prior = tiny_prior()
    held = sample_mesh(cylinder(0.15, 1.2, name="held_cyl"), preset("tiny").sampling)  # thinner than the mean
    mean = reconstruction_quality(
        prior, *prior.category_codes("can"), held.surface_points, held.surface_colors
    )
    fit = fit_latent(prior, held.surface_points, held.surface_colors, "can")
    fitted = reconstruction_quality(prior, fit.z_sdf, fit.z_tex, held.surface_points, held.surface_colors)
    assert fit.final["shape"] < fit.initial["shape"]
    # the colours stay fitted (here they start near perfect: MSE ~5e-5; the moving shape code may jitter them)
    assert fit.final["texture"] <= max(fit.initial["texture"], 1e-4)
    assert fitted["cd"] < mean["cd"]
    with pytest.raises(ShapoError, match="points"):
        fit_latent(prior, np.zeros((10, 2)), None, "can")


def test_interrupted_training_resumes_from_its_checkpoint(tmp_path):
    cfg = preset("tiny")
    cfg = replace(cfg, train=replace(cfg.train, sdf_steps=120, tex_steps=60, checkpoint_every=50))
    samples = list(tiny_samples())[:4]
    ckpt = tmp_path / "run.ckpt"

    class Stop(Exception):
        pass

    def stop_at_100(phase, step, total, losses):
        if phase == "sdf" and step >= 100:
            raise Stop

    with pytest.raises(Stop):
        train_prior(samples, cfg, checkpoint=ckpt, progress=stop_at_100)
    assert ckpt.exists()
    steps = []
    prior = train_prior(
        samples, cfg, checkpoint=ckpt, progress=lambda ph, s, t, losses: steps.append((ph, s))
    )
    assert steps[0] == ("sdf", 75)  # resumed after step 50, not from 0
    assert steps[-1] == ("texture", 60)
    assert prior.z_sdf.shape == (4, 64)
    other = replace(cfg, train=replace(cfg.train, seed=1))
    with pytest.raises(ShapoError, match="checkpoint of another"):
        train_prior(samples, other, checkpoint=ckpt)


def test_checkpoint_by_time_between_step_checkpoints(tmp_path):
    """Steps far slower than checkpoint_every assumes: ``checkpoint_seconds`` saves anyway (here every step, the
    interval being tiny), and the run resumes across a change of the checkpoint settings."""
    import torch

    cfg = preset("tiny")
    timed = replace(cfg, train=replace(cfg.train, sdf_steps=60, tex_steps=20, checkpoint_every=10_000))
    timed = replace(timed, train=replace(timed.train, checkpoint_seconds=1e-9))
    samples = list(tiny_samples())[:4]

    class Stop(Exception):
        pass

    def stop_at_50(phase, step, total, losses):
        if phase == "sdf" and step >= 50:
            raise Stop

    untimed = replace(timed, train=replace(timed.train, checkpoint_seconds=0.0))
    with pytest.raises(Stop):
        train_prior(samples, untimed, checkpoint=tmp_path / "steps.ckpt", progress=stop_at_50)
    assert not (tmp_path / "steps.ckpt").exists()  # by steps only: nothing saved before step 10000
    ckpt = tmp_path / "run.ckpt"
    with pytest.raises(Stop):
        train_prior(samples, timed, checkpoint=ckpt, progress=stop_at_50)
    st = torch.load(ckpt, map_location="cpu", weights_only=True)
    assert st["phase"] == "sdf" and st["step"] == 49  # the step before the one that was interrupted
    steps = []
    train_prior(samples, untimed, checkpoint=ckpt, progress=lambda ph, s, t, losses: steps.append((ph, s)))
    assert steps[0] == ("sdf", 50) and steps[-1] == ("texture", 20)  # resumed after step 49, not from 0


def test_extend_adds_fitted_codes_and_keeps_the_networks(tmp_path):
    import trimesh

    from shapo_cli.prior.pipeline import extend_prior

    prior = tiny_prior()
    base = save_prior(prior, tmp_path / "base.pt")
    held = cylinder(0.15, 1.2, name="held_cyl")
    (tmp_path / "cad" / "can").mkdir(parents=True)
    trimesh.Trimesh(held.vertices, held.faces, vertex_colors=held.vertex_colors, process=False).export(
        tmp_path / "cad" / "can" / "held_cyl.ply"
    )
    res = extend_prior(
        base,
        tmp_path / "ext.pt",
        meshes=tmp_path / "cad",
        categories=("can",),
        cache_dir=tmp_path / "c",
        workers=1,
    )
    ext = load_prior(tmp_path / "ext.pt")
    assert ext.names == prior.names + ["can_held_cyl"]
    assert ext.categories[-1] == "can"
    assert torch.equal(ext.z_sdf[: len(prior.names)], prior.z_sdf)
    for (
        k
    ) in prior.category_mean_sdf:  # the means (the refinement's start and regulariser) are the trained ones
        assert torch.equal(ext.category_mean_sdf[k], prior.category_mean_sdf[k])
    pts = torch.rand(1, 50, 3) - 0.5
    assert torch.equal(ext.sdf(pts, prior.z_sdf[:1]), prior.sdf(pts, prior.z_sdf[:1]))
    s = sample_mesh(held, preset("tiny").sampling)
    mean = reconstruction_quality(prior, *prior.category_codes("can"), s.surface_points, s.surface_colors)
    assert res.report["extended"]["can"]["cd"] < mean["cd"]  # the fitted code, not the category mean
    assert ext.meta["extensions"][-1]["instances"] == ["can_held_cyl"]
    with pytest.raises(ShapoError, match="already has every one"):
        extend_prior(
            tmp_path / "ext.pt", tmp_path / "x.pt", meshes=tmp_path / "cad", cache_dir=tmp_path / "c"
        )
    with pytest.raises(ShapoError, match="has no codes of bottle"):
        extend_prior(
            base, tmp_path / "x.pt", synth_per_category=1, categories=("bottle",), cache_dir=tmp_path / "c"
        )
    assert not (tmp_path / "x.pt").exists()
