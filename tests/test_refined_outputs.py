"""`shapo optimize`'s output folder, written by infer.outputs.write_refined_outputs (hand-built meshes)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from shapo_cli.errors import ShapoError
from shapo_cli.extract.export import read_colored_mesh
from shapo_cli.geometry.rotations import axis_angle_to_matrix
from shapo_cli.infer.outputs import (
    MESHES_DIR,
    POSES_NAME,
    REFINE_CONFIG_NAME,
    mesh_stem,
    write_refined_outputs,
)
from shapo_cli.io.poses import read_poses
from shapo_cli.prior.decode import DecodedMesh
from shapo_cli.types import FramePoses, Intrinsics, ObjectPose

K = Intrinsics(200.0, 200.0, 79.5, 59.5, 160, 120)
TETRA = DecodedMesh(
    np.array([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.3], [-0.1, -0.1, -0.1]]),
    np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2], [2, 3, 0]]),
    np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255], [9, 9, 9]], np.uint8),
)


def _poses() -> FramePoses:
    T = np.eye(4)
    T[:3, :3] = axis_angle_to_matrix(np.array([0.3, -0.2, 0.5]))
    T[:3, 3] = [0.05, -0.02, 0.7]
    return FramePoses(
        K,
        (
            ObjectPose(1, "camera", T, np.full(3, 0.1), 0.2, 0.9),
            ObjectPose(12, "mug", np.eye(4), np.full(3, 0.1), 0.15, 0.8),
        ),
        frame_id="scene/0000",
    )


@pytest.mark.parametrize("frame", ["camera", "canonical"])
def test_meshes_config_then_poses_under_the_shared_names(tmp_path, frame):
    poses = _poses()
    path = write_refined_outputs(
        tmp_path / "out", poses, {"mode": "fast", "iterations": 3}, [TETRA, None], frame
    )
    out = tmp_path / "out"
    assert path == out / POSES_NAME
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()) == sorted(
        [POSES_NAME, REFINE_CONFIG_NAME, f"{MESHES_DIR}/{mesh_stem(poses.objects[0])}.ply"]
    )
    assert mesh_stem(poses.objects[1]) == "012_mug"  # no mesh: no file, but the pose record stays
    assert yaml.safe_load((out / REFINE_CONFIG_NAME).read_text()) == {"mode": "fast", "iterations": 3}
    assert [o.instance_id for o in read_poses(path).objects] == [1, 12]
    v, f, c = read_colored_mesh(out / MESHES_DIR / "001_camera.ply")
    T = poses.objects[0].camera_T_object
    want = TETRA.vertices if frame == "canonical" else (0.2 * TETRA.vertices) @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(v, want, atol=1e-12)
    np.testing.assert_array_equal(f, TETRA.faces)
    np.testing.assert_array_equal(c, TETRA.colors)
    # poses.json is written last: a folder with it is complete
    assert (out / POSES_NAME).stat().st_mtime_ns >= (out / MESHES_DIR / "001_camera.ply").stat().st_mtime_ns


def test_without_meshes_and_a_bad_mesh_frame_written_nowhere(tmp_path):
    write_refined_outputs(tmp_path / "a", _poses(), {})
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == [POSES_NAME, REFINE_CONFIG_NAME]
    with pytest.raises(ShapoError, match="mesh frame 'object'"):
        write_refined_outputs(tmp_path / "b", _poses(), {}, [TETRA, None], "object")
    assert not (tmp_path / "b").exists()
    from shapo_cli.refine.run import optimize_files

    # refused before anything is read or refined
    with pytest.raises(ShapoError, match="mesh frame 'object'"):
        optimize_files(
            tmp_path / "no-frame", tmp_path / "no-init.json", tmp_path / "c", meshes=True, mesh_frame="object"
        )
    assert not (tmp_path / "c").exists()
