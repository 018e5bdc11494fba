"""The figures' tool points: one compiled FK call over paths of different lengths."""

import numpy as np

import jaxplan as jp
from jaxplan import plots
from jaxplan.kinematics import tool_pose


def test_tool_points_equal_fk_of_each_path():
    arm = jp.arms.ur5()
    rng = np.random.default_rng(0)
    paths = [rng.uniform(-2, 2, (k, arm.n_joints)).astype(np.float32) for k in (1, 7, 3, 12)]
    got = plots.tool_points(arm, paths)
    assert [x.shape for x in got] == [(k, 3) for k in (1, 7, 3, 12)]
    for q, x in zip(paths, got):
        np.testing.assert_allclose(x, np.asarray(tool_pose(arm, q)[..., :3, 3]), atol=1e-6)
    assert plots.tool_points(arm, []) == []


def test_demo_figures_write_their_files(tmp_path):
    arm = jp.arms.ur5()
    scene = jp.scene.from_primitives(spheres=([[0.5, 0.0, 0.4]], [0.1]))
    rng = np.random.default_rng(1)

    class Result:
        path = rng.uniform(-1, 1, (3, 16, arm.n_joints)).astype(np.float32)
        n_waypoints = np.array([4, 16, 9])
        success = np.array([True, False, True])

    files = plots.demo_figures(arm, scene, Result, str(tmp_path))
    assert [f.rsplit("/", 1)[1] for f in files] == ["paths_3d.png", "joint_angles.png"]
    for f in files:
        with open(f, "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
