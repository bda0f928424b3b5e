"""Active-stereo depth: a speckle projector, a rectified pair of IR cameras, semi-global matching, z = f B / d.

What an Intel RealSense D4xx-like sensor does, simulated so that the depth has its holes, edge fattening and
quantisation instead of a noise model's. Frames (all OpenCV, the same orientation, offsets along camera x):

- the *left* IR camera is the colour camera of the frame (the depth it gives is registered to the colour image);
- the *right* IR camera sits ``baseline`` metres to its right (+x), so a point at depth z seen at left pixel u
  is at right pixel ``u - fx B / z`` (disparity ``d = fx B / z`` pixels);
- the *projector* sits ``projector_x`` metres along +x (between the cameras) and casts a fixed, seeded pattern
  of dots. Since every frame shares one orientation, a point has the same z in all three.

The IR intensity of a surface point is its projector pattern value (zero where the projector's ray is blocked:
the projector's shadow) falling off as 1/z^2, plus ambient IR, plus sensor noise; both cameras see the same
value at the same point, so matching can succeed wherever the pattern is lit and seen by both. OpenCV's
``StereoSGBM`` matches left against right with 1/16-pixel disparities, so depth comes in steps of
``z^2 / (16 fx B)`` metres; its sub-pixel fit also pulls disparities towards whole pixels (by up to
0.3 px between levels: terraces on slanted surfaces). Matching cannot succeed where the right camera does not see the point (occlusions,
the left border whose matches fall off the right image), and aggregation windows straddling depth edges drag
the foreground's disparity over the background (edge fattening), as on a real sensor.

The pure functions are ``speckle_pattern``, ``render_ir_pair`` (depth maps -> IR images) and ``stereo_depth``
(IR images -> depth); ``simulate_active_stereo`` wires them to the renderer for `shapo synth --depth-noise
stereo`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache

import cv2
import numpy as np

from shapo_cli.errors import ShapoError
from shapo_cli.synth.render import Backdrop, Renderer, RenderObject

#: The dot pattern's seed: the projector's diffractive element is fixed, so its pattern is the same every frame.
PATTERN_SEED = 20221021
#: SGBM's disparities are fixed-point with this many levels per pixel.
DISPARITY_LEVELS = 16
#: ``StereoSensor.mode`` -> OpenCV's SGBM mode.
MODES = {
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
    "sgbm_3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    "hh": cv2.STEREO_SGBM_MODE_HH,
}


@dataclass(frozen=True)
class StereoSensor:
    """An active-stereo depth sensor; defaults close to an Intel RealSense D435 (50 mm baseline).

    The IR cameras have the frame's intrinsics. Intensities are in 8-bit levels of the IR images.
    """

    baseline: float = 0.05  # metres from the left to the right IR camera (+x)
    projector_x: float = 0.025  # metres from the left IR camera to the projector along +x (between them)
    dot_density: float = 0.08  # dots per pattern pixel (the pattern has the camera's angular resolution)
    dot_sigma: float = 0.8  # dot radius (Gaussian std), in pattern pixels
    pattern_margin: float = 0.25  # the pattern's field of view exceeds the camera's by this fraction per side
    dot_peak: float = 200.0  # brightness of a dot's centre on a white surface at ``reference_depth``
    reference_depth: float = 0.5  # metres
    ambient: float = 24.0  # IR from the room, same on every surface
    noise: float = 2.0  # std of per-pixel sensor noise
    num_disparities: int = 128  # search range, pixels; a multiple of 16: nearest depth fx B / this
    block_size: int = 5  # SGBM matching window (odd)
    uniqueness_ratio: int = 10  # percent margin by which the best match must beat the second
    speckle_window: int = 100  # connected disparity blobs smaller than this (pixels) are removed ...
    speckle_range: int = 2  # ... where disparities vary within the blob by at most this (pixels)
    lr_max_diff: int = 1  # left-right consistency: largest disagreement (pixels) kept; < 0 disables
    mode: str = "sgbm_3way"  # SGBM's cost aggregation: "sgbm" (5 paths), "sgbm_3way" (3, faster), "hh" (8)

    def __post_init__(self) -> None:
        if not self.baseline > 0:
            raise ShapoError(f"stereo baseline {self.baseline!r}: expected a positive distance in metres")
        if self.num_disparities < 16 or self.num_disparities % 16:
            raise ShapoError(f"stereo num_disparities {self.num_disparities}: expected a multiple of 16")
        if self.block_size < 1 or self.block_size % 2 == 0:
            raise ShapoError(f"stereo block_size {self.block_size}: expected an odd number >= 1")
        if self.mode not in MODES:
            raise ShapoError(f"stereo mode {self.mode!r}: expected one of {', '.join(MODES)}")
        if not 0 < self.dot_density <= 1 or self.dot_sigma <= 0:
            raise ShapoError("stereo dot_density must be in (0, 1] and dot_sigma > 0")


@lru_cache(maxsize=4)
def speckle_pattern(
    width: int, height: int, density: float, sigma: float, seed: int = PATTERN_SEED
) -> np.ndarray:
    """The projector's dot pattern: (height, width) float32 in [0, 1], read-only; fixed by ``seed``.

    Dots sit at random sub-pixel positions (a 4x finer grid), with random brightness in [0.5, 1], blurred to
    Gaussians of std ``sigma`` pattern pixels; the image is then box-averaged back to pattern resolution and
    scaled so the brightest value is 1.
    """
    fine = 4
    rng = np.random.default_rng(seed)
    n = int(round(density * width * height))
    grid = np.zeros((height * fine, width * fine), np.float32)
    rows = rng.integers(0, height * fine, n)
    cols = rng.integers(0, width * fine, n)
    np.add.at(grid, (rows, cols), rng.uniform(0.5, 1.0, n).astype(np.float32))
    grid = cv2.GaussianBlur(grid, (0, 0), sigma * fine, borderType=cv2.BORDER_CONSTANT)
    pattern = cv2.resize(grid, (width, height), interpolation=cv2.INTER_AREA)
    pattern /= max(float(pattern.max()), 1e-12)
    pattern.setflags(write=False)
    return pattern


def _projector_lookup(width: int, height: int, fx: float, fy: float, sensor: StereoSensor):
    """(pattern (Hp, Wp), fxp, fyp, cxp, cyp): the pattern and the projector's pinhole at its resolution."""
    m = sensor.pattern_margin
    wp, hp = int(np.ceil(width * (1 + 2 * m))), int(np.ceil(height * (1 + 2 * m)))
    pattern = speckle_pattern(wp, hp, float(sensor.dot_density), float(sensor.dot_sigma))
    return pattern, fx, fy, (wp - 1) / 2.0, (hp - 1) / 2.0


def _ir_image(
    depth: np.ndarray,
    K: np.ndarray,
    camera_x: float,
    sensor: StereoSensor,
    projector_depth: np.ndarray | None,
    rng: np.random.Generator | None,
) -> np.ndarray:
    """IR image (H, W) uint8 of the camera at ``camera_x`` metres along +x from the left IR camera."""
    H, W = depth.shape
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    pattern, fxp, fyp, cxp, cyp = _projector_lookup(W, H, fx, fy, sensor)
    valid = depth > 0
    z = np.where(valid, depth, np.float32(1.0)).astype(np.float32)
    # The camera's pixel (u, v) at depth z, moved into the projector's frame (x only) and projected.
    x_cam = (np.arange(W, dtype=np.float32) - np.float32(cx)) / np.float32(fx)
    y_cam = (np.arange(H, dtype=np.float32) - np.float32(cy)) / np.float32(fy)
    shift = np.float32(camera_x - sensor.projector_x)
    up = (x_cam[None, :] + shift / z) * np.float32(fxp) + np.float32(cxp)
    vp = np.broadcast_to(y_cam[:, None] * np.float32(fyp) + np.float32(cyp), (H, W)).astype(np.float32)
    lit = cv2.remap(pattern, up, vp, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    if projector_depth is not None:
        # The projector's shadow: the point is lit only if it is the projector's nearest surface along its ray.
        # Its pixel in the projector's depth map (same intrinsics as the cameras, the same z).
        us = np.rint((x_cam[None, :] + shift / z) * np.float32(fx) + np.float32(cx)).astype(np.int32)
        vs = np.broadcast_to(np.arange(H, dtype=np.int32)[:, None], (H, W))
        inside = (us >= 0) & (us < W)
        seen = projector_depth[vs, np.clip(us, 0, W - 1)]
        blocked = inside & (seen > 0) & (seen < z * np.float32(0.99) - np.float32(0.003))
        lit = np.where(blocked, np.float32(0.0), lit)
    falloff = np.float32(sensor.reference_depth**2) / (z * z)
    intensity = np.float32(sensor.ambient) + np.float32(sensor.dot_peak) * lit * falloff
    intensity = np.where(valid, intensity, np.float32(sensor.ambient))
    if rng is not None and sensor.noise > 0:
        intensity = intensity + np.float32(sensor.noise) * rng.standard_normal((H, W), dtype=np.float32)
    return np.clip(np.rint(intensity), 0, 255).astype(np.uint8)


def render_ir_pair(
    left_depth: np.ndarray,
    right_depth: np.ndarray,
    K: np.ndarray,
    sensor: StereoSensor = StereoSensor(),
    projector_depth: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The left and right IR images (H, W) uint8 of a scene given as depth maps.

    ``left_depth``, ``right_depth``: (H, W) float32 z-depth in metres (0 = no surface) seen by the left camera
    and by the right one (``sensor.baseline`` along +x), both with intrinsics ``K`` (3, 3). ``projector_depth``:
    the same seen from the projector (``sensor.projector_x``), which casts its shadow; None: nothing is
    shadowed. ``rng``: draws the sensor noise (None: noise-free images). Pixels without a surface see only the
    ambient level.
    """
    left_depth = np.asarray(left_depth, dtype=np.float32)
    right_depth = np.asarray(right_depth, dtype=np.float32)
    if left_depth.ndim != 2 or left_depth.shape != right_depth.shape:
        raise ValueError(
            f"expected two (H, W) depth maps of one shape, got {left_depth.shape} and {right_depth.shape}"
        )
    if projector_depth is not None and np.shape(projector_depth) != left_depth.shape:
        raise ValueError(f"projector depth {np.shape(projector_depth)} != camera depth {left_depth.shape}")
    K = np.asarray(K, dtype=np.float64)
    left = _ir_image(left_depth, K, 0.0, sensor, projector_depth, rng)
    right = _ir_image(right_depth, K, sensor.baseline, sensor, projector_depth, rng)
    return left, right


def stereo_depth(
    left_ir: np.ndarray,
    right_ir: np.ndarray,
    fx: float,
    baseline: float,
    sensor: StereoSensor = StereoSensor(),
) -> np.ndarray:
    """Depth (H, W) float32 metres of the left IR camera from a rectified pair, 0 where matching failed.

    ``left_ir``, ``right_ir``: (H, W) uint8, the right camera ``baseline`` metres along +x; ``fx`` in pixels.
    Semi-global block matching (``cv2.StereoSGBM``, Hirschmueller 2008) gives disparities ``d`` in 1/16 pixel;
    ``z = fx * baseline / d``. The images are padded on the left by the search range before matching, so a left
    pixel fails only where its match would fall off the right image (a band ``fx B / z`` wide, as on a real
    sensor), not over the whole search range as OpenCV alone would leave it.
    """
    left_ir, right_ir = np.asarray(left_ir), np.asarray(right_ir)
    if left_ir.ndim != 2 or left_ir.shape != right_ir.shape or left_ir.dtype != np.uint8:
        raise ValueError(
            f"expected two (H, W) uint8 IR images of one shape, got {left_ir.shape} {left_ir.dtype} "
            f"and {right_ir.shape} {right_ir.dtype}"
        )
    if not fx > 0 or not baseline > 0:
        raise ValueError(f"expected fx > 0 and baseline > 0, got {fx} and {baseline}")
    n, bs = sensor.num_disparities, sensor.block_size
    matcher = cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=n,
        blockSize=bs,
        P1=8 * bs * bs,
        P2=32 * bs * bs,
        disp12MaxDiff=sensor.lr_max_diff,
        uniquenessRatio=sensor.uniqueness_ratio,
        speckleWindowSize=sensor.speckle_window,
        speckleRange=sensor.speckle_range,
        mode=MODES[sensor.mode],
    )
    pad = ((0, 0), (n, 0))
    disparity = matcher.compute(np.pad(left_ir, pad), np.pad(right_ir, pad))[:, n:]
    d = disparity.astype(np.float32) / np.float32(DISPARITY_LEVELS)
    # A match in the padding is no match: the right camera does not see that point.
    on_right_image = np.arange(left_ir.shape[1], dtype=np.float32)[None, :] - d >= np.float32(-0.5)
    with np.errstate(divide="ignore"):
        depth = np.float32(fx * baseline) / d
    return np.where((disparity > 0) & on_right_image, depth, np.float32(0.0)).astype(np.float32)


def depth_step(z: float | np.ndarray, fx: float, baseline: float) -> float | np.ndarray:
    """The depth quantum (metres) at depth ``z``: one 1/16-pixel disparity level, ``z^2 / (16 fx B)``."""
    return np.asarray(z) ** 2 / (DISPARITY_LEVELS * fx * baseline)


def _moved(objects: list[RenderObject], backdrops: list[Backdrop], x: float):
    """Objects and backdrops in the frame of a camera ``x`` metres along +x (same orientation)."""
    shift = np.eye(4)
    shift[0, 3] = -x
    objs = [replace(o, camera_T_object=shift @ o.camera_T_object) for o in objects]
    drops = [replace(b, origin=b.origin - np.array([x, 0.0, 0.0])) for b in backdrops]
    return objs, drops


def simulate_active_stereo(
    renderer: Renderer,
    objects: list[RenderObject],
    backdrops: list[Backdrop],
    left_depth: np.ndarray,
    rng: np.random.Generator,
    sensor: StereoSensor = StereoSensor(),
) -> np.ndarray:
    """The depth (H, W) float32 metres an active-stereo sensor measures of a rendered scene.

    ``left_depth`` is the frame's exact depth (the colour camera = left IR camera); the right camera's and the
    projector's views are cast by ``renderer`` (two depth-only passes), then ``render_ir_pair`` and
    ``stereo_depth``. ``rng`` draws the IR noise.
    """
    right_depth = renderer.depth(*_moved(objects, backdrops, sensor.baseline))
    projector_depth = renderer.depth(*_moved(objects, backdrops, sensor.projector_x))
    K = renderer.intrinsics.K
    left, right = render_ir_pair(left_depth, right_depth, K, sensor, projector_depth, rng)
    return stereo_depth(left, right, float(K[0, 0]), sensor.baseline, sensor)
