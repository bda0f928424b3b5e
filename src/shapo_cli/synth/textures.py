"""Background and support-plane textures: the photographs scikit-image ships, plus procedural materials.

The photographs play the role of CAMERA25's real backgrounds (its "mixed reality" frames); procedural wood,
noise, tiles and tinted stone textures cover table tops. Everything is drawn from a NumPy generator so a scene
seed fixes the texture exactly.

Colour jitter and tints are per-channel maps of 8-bit values, applied as lookup tables (``cv2.LUT``) rather
than float arithmetic over every texel. The wood-grain and smooth-noise *fields* (the costly Gaussian
filtering) come from a bank of ``FIELD_BANK_SIZE`` fields per kind, each generated from its own fixed seed
(``field_bank``: the same in every process and run), and a frame's generator picks the field and its colours;
so a frame is still fixed by its seed, independently of workers or of the order frames are made.
"""

from __future__ import annotations

from functools import cache, lru_cache

import cv2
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


def _apply_lut(img: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """Per-channel lookup: img (H, W, 3) uint8, lut (256, 3) float (clipped to 0..255, truncated) -> uint8."""
    table = np.clip(lut, 0, 255).astype(np.uint8).reshape(1, 256, 3)
    return cv2.LUT(np.ascontiguousarray(img), table)


_LEVELS = np.arange(256, dtype=np.float32)[:, None]  # (256, 1): every 8-bit value, as the texels are


def photo(rng: np.random.Generator) -> np.ndarray:
    """A random scikit-image photograph (H, W, 3) uint8, randomly flipped and colour-jittered."""
    img = _skimage_image(PHOTO_NAMES[rng.integers(len(PHOTO_NAMES))])
    if rng.random() < 0.5:
        img = cv2.flip(img, 1)
    gain = rng.uniform(0.6, 1.2, size=3).astype(np.float32)
    return _apply_lut(img, _LEVELS * gain + rng.uniform(-20, 20))


def _tint(gray: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A grey (H, W, 3) uint8 image (equal channels) times a random colour."""
    base = rng.uniform(0.3, 1.0, size=3)
    return _apply_lut(gray, _LEVELS / 255.0 * base * 255.0)


def _smooth_noise(rng: np.random.Generator, size: int, sigma: float) -> np.ndarray:
    noise = ndimage.gaussian_filter(rng.normal(size=(size, size)), sigma, mode="wrap")
    return (noise - noise.min()) / max(float(np.ptp(noise)), 1e-9)


#: Procedural fields per kind in ``field_bank`` (wood grain, smooth noise).
FIELD_BANK_SIZE = 64
_FIELD_KINDS = ("wood", "noise")


@lru_cache(maxsize=2 * FIELD_BANK_SIZE)
def field_bank(kind: str, index: int, size: int = 256) -> np.ndarray:
    """Field ``index`` of a kind: (size, size) uint8, 0..255 from dark to light; a pure function of its arguments.

    wood: sinusoidal rings (random frequency) warped by smooth noise, plus fine noise; noise: smooth noise of a
    random blur radius (1..8 texels), wrapping around at the edges.
    """
    rng = np.random.default_rng(np.random.SeedSequence([_FIELD_KINDS.index(kind), int(index), int(size)]))
    if kind == "wood":
        x = np.arange(size)[None, :] / size
        warp = _smooth_noise(rng, size, size / 16)
        rings = np.sin((x * rng.uniform(8, 20) + warp * rng.uniform(2, 5)) * 2 * np.pi) * 0.5 + 0.5
        t = 0.65 * rings + 0.35 * _smooth_noise(rng, size, 1.5)
    else:
        t = _smooth_noise(rng, size, rng.uniform(1, 8))
    field = np.rint(t * 255.0).astype(np.uint8)
    field = np.repeat(field[:, :, None], 3, axis=2)
    field.setflags(write=False)
    return field


def wood(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Procedural wood grain (size, size, 3) uint8: a grain field of the bank between random light/dark tones."""
    field = field_bank("wood", int(rng.integers(FIELD_BANK_SIZE)), size)
    light = np.array(rng.uniform([150, 95, 50], [225, 170, 120]))
    dark = light * rng.uniform(0.45, 0.7)
    return _apply_lut(field, dark + (light - dark) * (_LEVELS / 255.0))


def tiles(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Checker/tile pattern with grout lines (size, size, 3) uint8."""
    n = int(rng.integers(2, 8))
    cell = np.arange(size) * n // size
    a, b = rng.uniform(40, 230, size=3), rng.uniform(40, 230, size=3)
    img = np.where(((cell[:, None] + cell[None, :]) % 2 == 0)[..., None], a, b)
    line = np.arange(size) % (size // n) < 2
    img[line[:, None] | line[None, :]] = rng.uniform(60, 200)
    return img.astype(np.uint8)


def noise_surface(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Smooth coloured noise (size, size, 3) uint8, like a worn table or fabric."""
    field = field_bank("noise", int(rng.integers(FIELD_BANK_SIZE)), size)
    base = rng.uniform(40, 220, size=3)
    return _apply_lut(field, base * (0.7 + 0.6 * (_LEVELS / 255.0)))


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
        return _tint(_skimage_image(SURFACE_NAMES[rng.integers(len(SURFACE_NAMES))]), rng)
    return photo(rng)
