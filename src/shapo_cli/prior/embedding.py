"""A 2-D picture of the shape space (ShAPO Fig. 4): every z_sdf of a prior embedded in the plane, by category.

The embedding is PCA onto the first two principal axes (deterministic, no extra dependency); the paper uses
t-SNE, which separates clusters more but distorts distances.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from shapo_cli.io.atomic import atomic_path
from shapo_cli.prior.database import Prior


def pca_2d(codes: np.ndarray) -> np.ndarray:
    """codes (I, D) -> (I, 2) coordinates on the two leading principal axes (sign fixed: largest |entry| > 0)."""
    x = np.asarray(codes, dtype=np.float64)
    x = x - x.mean(0)
    _, _, vt = np.linalg.svd(x, full_matrices=False)
    axes = vt[:2]
    axes *= np.sign(axes[np.arange(len(axes)), np.abs(axes).argmax(1)])[:, None]
    return x @ axes.T


def separation_ratio(codes: np.ndarray, categories: list[str]) -> float:
    """Mean distance between category means over mean within-category spread (higher: better separated)."""
    x = np.asarray(codes, dtype=np.float64)
    cats = sorted(set(categories))
    if len(cats) < 2:
        return float("nan")
    labels = np.array(categories)
    means = np.stack([x[labels == c].mean(0) for c in cats])
    within = np.mean([np.linalg.norm(x[labels == c] - means[i], axis=1).mean() for i, c in enumerate(cats)])
    between = np.mean(
        [np.linalg.norm(means[i] - means[j]) for i in range(len(cats)) for j in range(i + 1, len(cats))]
    )
    return float(between / max(within, 1e-12))


def plot_latent_space(prior: Prior, path: str | os.PathLike, title: str | None = None) -> Path:
    """Write a PNG scatter of the prior's shape codes (PCA 2-D), coloured by category, with category means."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    codes = prior.z_sdf.numpy()
    xy = pca_2d(codes)
    fig, ax = plt.subplots(figsize=(6, 5), dpi=120)
    for k, cat in enumerate(prior.category_mean_sdf):
        m = np.array([c == cat for c in prior.categories])
        ax.scatter(xy[m, 0], xy[m, 1], s=14, color=f"C{k}", label=f"{cat} ({m.sum()})", alpha=0.8)
        ax.scatter(*xy[m].mean(0), s=120, color=f"C{k}", marker="*", edgecolors="k")
    ratio = separation_ratio(codes, prior.categories)
    ax.set_title(title or f"shape codes z_sdf (PCA), between/within = {ratio:.1f}")
    ax.set_xlabel("PC 1")
    ax.set_ylabel("PC 2")
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path


__all__ = ["pca_2d", "plot_latent_space", "separation_ratio"]
