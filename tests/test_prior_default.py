"""The shipped default prior: present, small, loadable by default; its quality on held-out instances (slow)."""

from __future__ import annotations

import numpy as np
import pytest

from shapo_cli.categories import CATEGORIES
from shapo_cli.prior.database import default_prior_path, load_prior


def test_the_shipped_prior_loads_by_default_and_is_small():
    path = default_prior_path()
    assert path.is_file()
    assert path.stat().st_size <= 10 * 1024 * 1024
    prior = load_prior()
    assert list(prior.category_mean_sdf) == list(CATEGORIES)
    assert prior.z_sdf.shape[1] == 64 and prior.z_tex.shape == prior.z_sdf.shape
    assert prior.meta["data"]["source"] == "synth"


@pytest.mark.slow
def test_the_shipped_prior_fits_held_out_instances(tmp_path):
    from shapo_cli.prior.decode import reconstruction_quality
    from shapo_cli.prior.latent import fit_latent
    from shapo_cli.prior.pipeline import synth_split_sources
    from shapo_cli.prior.sampling import load_or_sample

    prior = load_prior()
    samples = load_or_sample(synth_split_sources(1, "test"), prior.config.sampling, tmp_path, workers=2)
    cds, psnrs, better = [], [], 0  # timing is the benchmark's business: shared CPUs make it noisy
    for s in samples:
        fit = fit_latent(prior, s.surface_points, s.surface_colors, s.category)
        q = reconstruction_quality(prior, fit.z_sdf, fit.z_tex, s.surface_points, s.surface_colors)
        q0 = reconstruction_quality(
            prior, *prior.category_codes(s.category), s.surface_points, s.surface_colors
        )
        cds.append(q["cd"])
        psnrs.append(q["psnr"])
        better += q["cd"] <= q0["cd"] * 1.05
    assert np.mean(cds) < 0.004  # 0.4 x 10^-2; the benchmark's goal is 0.15 x 10^-2 over more instances
    assert np.mean(psnrs) > 17.0
    assert better >= 4
