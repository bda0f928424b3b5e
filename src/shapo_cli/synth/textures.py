"""Background and support-plane textures: the photographs scikit-image ships, plus procedural materials.

The photographs play the role of CAMERA25's real backgrounds (its "mixed reality" frames); procedural wood,
noise, tiles and tinted stone textures cover table tops. Everything is drawn from a NumPy generator so a scene
seed fixes the texture exactly.
"""

from __future__ import annotations

from functools import cache

import numpy as np
from scipy import ndimage

#: scikit-image sample photographs used as background walls (all bundled with the package, no download).
PHOTO_NAMES: tuple[str, ...] = (
    "astronaut",
    "coffee",
    "chelsea",
    "rocket",
    "hubble_deep_field",
    "immunohistochemistry",
    "camera",
    "coins",
    "moon",
    "page",
    "text",
    "clock",
    "colorwheel",
)
#: Grey scikit-image textures, tinted at random, used for table tops.
SURFACE_NAMES: tuple[str, ...] = ("brick", "grass", "gravel")


@cache
def _skimage_image(name: str) -> np.ndarray:
    import skimage.data

    img = np.asarray(getattr(skimage.data, name)())
    if img.dtype == bool:
        img = img.astype(np.uint8) * 255
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    img = img[..., :3].astype(np.uint8)
    img.setflags(write=False)
    return img


def photo(rng: np.random.Generator) -> np.ndarray:
    """A random scikit-image photograph (H, W, 3) uint8, randomly flipped and colour-jittered."""
    img = _skimage_image(PHOTO_NAMES[rng.integers(len(PHOTO_NAMES))]).astype(np.float32)
    if rng.random() < 0.5:
        img = img[:, ::-1]
    gain = rng.uniform(0.6, 1.2, size=3).astype(np.float32)
    return np.clip(img * gain + rng.uniform(-20, 20), 0, 255).astype(np.uint8)


def _tint(gray: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    base = rng.uniform(0.3, 1.0, size=3)
    rgb = gray[..., None].astype(np.float32) / 255.0 * base * 255.0
    return np.clip(rgb, 0, 255).astype(np.uint8)


def _smooth_noise(rng: np.random.Generator, size: int, sigma: float) -> np.ndarray:
    noise = ndimage.gaussian_filter(rng.normal(size=(size, size)), sigma, mode="wrap")
    return (noise - noise.min()) / max(float(np.ptp(noise)), 1e-9)


def wood(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Procedural wood grain (size, size, 3) uint8: sinusoidal rings warped by smooth noise."""
    y, x = np.mgrid[0:size, 0:size] / size
    warp = _smooth_noise(rng, size, size / 16)
    rings = np.sin((x * rng.uniform(8, 20) + warp * rng.uniform(2, 5)) * 2 * np.pi) * 0.5 + 0.5
    fine = _smooth_noise(rng, size, 1.5)
    t = 0.65 * rings + 0.35 * fine
    light = np.array(rng.uniform([150, 95, 50], [225, 170, 120]))
    dark = light * rng.uniform(0.45, 0.7)
    img = dark + (light - dark) * t[..., None]
    del y
    return np.clip(img, 0, 255).astype(np.uint8)


def tiles(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Checker/tile pattern with grout lines (size, size, 3) uint8."""
    n = int(rng.integers(2, 8))
    y, x = np.mgrid[0:size, 0:size] * n // size
    a, b = rng.uniform(40, 230, size=3), rng.uniform(40, 230, size=3)
    img = np.where(((x + y) % 2 == 0)[..., None], a, b)
    grout = (np.mgrid[0:size, 0:size] % (size // n) < 2).any(axis=0)
    img[grout] = rng.uniform(60, 200)
    return img.astype(np.uint8)


def noise_surface(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Smooth coloured noise (size, size, 3) uint8, like a worn table or fabric."""
    base = rng.uniform(40, 220, size=3)
    t = _smooth_noise(rng, size, rng.uniform(1, 8))[..., None]
    return np.clip(base * (0.7 + 0.6 * t), 0, 255).astype(np.uint8)


def surface(rng: np.random.Generator) -> np.ndarray:
    """A random table-top texture (H, W, 3) uint8."""
    kind = rng.integers(5)
    if kind == 0:
        return wood(rng)
    if kind == 1:
        return tiles(rng)
    if kind == 2:
        return noise_surface(rng)
    if kind == 3:
        return _tint(_skimage_image(SURFACE_NAMES[rng.integers(len(SURFACE_NAMES))])[..., 0], rng)
    return photo(rng)
