"""The Python API on one example capture: the same engine as ``shapo infer``.

.venv/bin/python examples/api_demo.py [CAPTURE_FOLDER]      # default: examples/captures/real275_640x480
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

from shapo_cli import Shapo
from shapo_cli.extract.export import write_colored_mesh
from shapo_cli.io.rgbd import read_intrinsics

folder = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent / "captures" / "real275_640x480")
rgb = cv2.imread(str(folder / "color.jpg"))[:, :, ::-1]  # (H, W, 3) uint8 RGB
depth_mm = cv2.imread(str(folder / "depth.png"), cv2.IMREAD_UNCHANGED)  # (H, W) uint16 millimetres
K = read_intrinsics(folder / "intrinsics.yaml").K  # (3, 3)

engine = Shapo.load()  # the shipped detector and prior; Shapo.load(detector=..., prior=..., refine="fast")
result = engine.infer(rgb, depth_mm.astype(np.float32) / 1000.0, K)  # depth in metres

print(f"{len(result.objects)} objects; " + ", ".join(f"{k} {v:.2f} s" for k, v in result.timings.items()))
out = Path("out/api_demo")
for obj in result.objects:
    t = obj.camera_T_object[:3, 3]
    print(
        f"{obj.instance_id}: {obj.category:<7} score {obj.score:.2f}  t = {np.round(t, 3)} m  "
        f"size = {np.round(obj.size, 3)} m"
    )
    if obj.mesh is not None:  # vertex-coloured mesh, here in the camera frame (metres)
        v, f, c = obj.mesh_arrays("camera")
        print("   ", write_colored_mesh(out / f"{obj.instance_id:03d}_{obj.category}.ply", v, f, c))
