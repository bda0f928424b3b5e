"""The README's pictures: ``shapo infer`` on the example capture, its overlay, and a render of its scene.

    .venv/bin/python examples/readme_images.py      # writes docs/overlay.png and docs/scene.png

The scene render is ``scene.glb``'s content (meshes placed by their poses, observed points) seen from a viewpoint
turned 25 degrees about the objects' centre, so the reconstructed 3-D shapes show beside the observed surface.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from shapo_cli.extract.render import render_view
from shapo_cli.geometry.rotations import rotation_about_y
from shapo_cli.infer.batch import Capture, EngineSpec, InferOptions, load_capture, run_batch
from shapo_cli.infer.outputs import observed_points
from shapo_cli.io.images import write_color
from shapo_cli.io.poses import read_poses

ROOT = Path(__file__).resolve().parents[1]
CAPTURE = ROOT / "examples" / "captures" / "real275_640x480"


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--detector", help="Detector weights (default: the shipped ones).")
    args = ap.parse_args()
    cap = Capture(
        "real275_640x480", CAPTURE / "color.jpg", CAPTURE / "depth.png", CAPTURE / "intrinsics.yaml"
    )
    out = ROOT / "out" / "readme"
    summary = run_batch(
        [cap],
        out,
        EngineSpec(detector=args.detector),
        InferOptions(formats=("json", "glb", "overlay", "mask")),
    )
    assert not summary.failed, summary.failed
    docs = ROOT / "docs"
    docs.mkdir(exist_ok=True)
    shutil.copyfile(out / cap.frame_id / "overlay.png", docs / "overlay.png")
    poses = read_poses(out / cap.frame_id / "poses.json")
    import trimesh

    meshes = []
    for obj in poses.objects:
        files = obj.extras.get("meshes", {})
        if "glb" not in files:
            continue
        m = trimesh.load(out / cap.frame_id / files["glb"], force="mesh")
        T = obj.camera_T_object
        v = np.asarray(m.vertices) @ T[:3, :3].T + T[:3, 3]
        meshes.append((v, np.asarray(m.faces), np.asarray(m.visual.vertex_colors)[:, :3]))
    frame = load_capture(cap)
    pts, cols = observed_points(frame, step=2)
    centre = (
        np.mean([o.translation for o in poses.objects], axis=0) if poses.objects else np.array([0, 0, 0.7])
    )
    R = rotation_about_y(np.radians(25.0))
    view = np.eye(4)
    view[:3, :3] = R
    view[:3, 3] = centre - R @ centre
    grey = (0.55 * cols + 0.45 * 200).astype(np.uint8)  # observed points paler than the reconstructions
    img = render_view(meshes, frame.intrinsics.K, frame.width, frame.height, view, pts, grey)
    write_color(docs / "scene.png", img)
    print(docs / "overlay.png", docs / "scene.png")


if __name__ == "__main__":
    main()
