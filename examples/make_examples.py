"""Regenerate ``examples/captures/``: small RGB-D captures rendered by ``shapo synth`` with three cameras.

Each capture folder holds what a user's camera gives: ``color.jpg`` (8-bit RGB, JPEG quality 92),
``depth.png`` (uint16 millimetres, Kinect-like noise and holes), ``intrinsics.yaml`` and, for checking,
``gt_poses.json`` (the exact ground truth in the project's pose format, its ``frame_id`` the folder's name: the
id ``shapo infer`` gives the capture, so ``shapo evaluate OUT CAPTURE/gt_poses.json`` pairs them). Objects come
from the synth *test* split: instances the shipped detector and prior never saw.

    .venv/bin/python examples/make_examples.py            # writes examples/captures/ (about 1 MB)
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import cv2

from shapo_cli.io.nocs import list_frames, read_nocs_frame
from shapo_cli.io.poses import write_poses
from shapo_cli.io.rgbd import write_intrinsics
from shapo_cli.types import REAL275_INTRINSICS, Intrinsics

HERE = Path(__file__).resolve().parent
#: name -> (camera, synth seed, objects per scene)
CAPTURES: dict[str, tuple[Intrinsics, int, str]] = {
    "real275_640x480": (REAL275_INTRINSICS, 101, "5"),
    "d435_848x480": (Intrinsics(608.0, 608.0, 423.5, 239.5, 848, 480), 102, "4"),
    "phone_640x360": (Intrinsics(470.0, 470.0, 319.5, 179.5, 640, 360), 103, "3"),
}


def main() -> None:
    shapo = Path(sys.executable).parent / "shapo"
    out_root = HERE / "captures"
    with tempfile.TemporaryDirectory() as tmp:
        for name, (K, seed, objects) in CAPTURES.items():
            k_file = Path(tmp) / f"{name}.yaml"
            write_intrinsics(k_file, K)
            data = Path(tmp) / name
            subprocess.run(
                [
                    str(shapo),
                    "synth",
                    "--out",
                    str(data),
                    "--split",
                    "test",
                    "--frames",
                    "1",
                    "--seed",
                    str(seed),
                    "--objects",
                    objects,
                    "--intrinsics",
                    str(k_file),
                    "--depth-noise",
                    "kinect",
                    "--no-contact-sheet",
                ],
                check=True,
            )
            frame = read_nocs_frame(list_frames(data)[0])
            dst = out_root / name
            if dst.exists():
                shutil.rmtree(dst)
            dst.mkdir(parents=True)
            cv2.imwrite(str(dst / "color.jpg"), frame.color[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 92])
            shutil.copyfile(str(list_frames(data)[0]) + "_depth.png", dst / "depth.png")
            write_intrinsics(dst / "intrinsics.yaml", K)
            write_poses(dst / "gt_poses.json", replace(frame.poses, frame_id=name))
            print(f"{dst}: {len(frame.poses.objects)} objects, {K.width}x{K.height}, fx {K.fx}")


if __name__ == "__main__":
    main()
