"""Scene construction, padding, JSON and MJCF round trips, and validation."""

import json

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import jaxplan as jp
from jaxplan.scene import KINDS


def _all_kinds_scene():
    rot = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    return jp.scenes.from_primitives(
        spheres=([[0.5, 0, 0.5], [0.4, 0.2, 0.1]], [0.1, 0.05]),
        boxes=([[0, 0.5, 0.3]], [rot], [[0.1, 0.2, 0.05]]),
        capsules=([[0, 0, 1]], [[0.2, 0, 1]], [0.05]),
        cylinders=([[0.3, 0.3, 0.3]], None, [0.05], [0.2]),
        ellipsoids=([[0.3, -0.3, 0.3]], [rot], [[0.1, 0.05, 0.2]]),
        ground_z=-0.3,
        targets=([[0.4, 0.2, 0.3]], [0.035]),
    )


def _assert_scene_equal(a, b, atol=1e-6):
    pa, pb = jp.scene.as_primitives(a), jp.scene.as_primitives(b)
    assert pa.keys() == pb.keys()
    for kind in pa:
        for field in pa[kind]:
            np.testing.assert_allclose(pa[kind][field], pb[kind][field], atol=atol, err_msg=f"{kind}.{field}")


def test_json_round_trip(tmp_path):
    s = _all_kinds_scene()
    p = tmp_path / "s.json"
    jp.scenes.save(s, p)
    _assert_scene_equal(s, jp.scenes.load(p))


def test_mjcf_round_trip_and_loads(tmp_path, ur5):
    s = _all_kinds_scene()
    xml = jp.scenes.to_mjcf(s, ur5)
    m = mujoco.MjModel.from_xml_string(xml)
    assert m.nq == 6 and m.npair == ur5.self_pair.shape[0]
    _assert_scene_equal(s, jp.scenes.from_mjcf(xml), atol=1e-5)
    p = tmp_path / "s.xml"
    jp.scenes.save(s, p)
    _assert_scene_equal(s, jp.scenes.load(p), atol=1e-5)


def test_padding_and_stack_keep_distances(ur5, rng):
    s1 = _all_kinds_scene()
    s2 = jp.scenes.from_primitives(spheres=([[0.3, 0.0, 0.4]], [0.1]))
    batch = jp.scenes.stack([s1, s2])
    assert batch.sphere_center.shape == (2, 2, 3)
    q = jnp.asarray(rng.uniform(-3, 3, (16, 6)), jnp.float32)
    for i, s in enumerate([s1, s2]):
        si = jp.Scene(**{f: getattr(batch, f)[i] for f in jp.scene._DATA_FIELDS})
        np.testing.assert_allclose(jp.clearance(ur5, si, q), jp.clearance(ur5, s, q), atol=1e-6)


def test_empty_scene_is_free(ur5):
    s = jp.scenes.from_primitives()
    for kind in KINDS:
        assert s.count(kind) == 0
    q = jnp.array([0.0, -1.2, 1.0, -1.0, -1.5, 0.0])
    assert float(jp.clearance(ur5, s, q)) > 0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(spheres=([[0, 0, 0]], [-0.1])), "spheres radii must be > 0"),
        (dict(spheres=([[0, 0, 0]], [0.0])), "spheres radii must be > 0"),
        (dict(spheres=([[0, 0, 0]], [1e4])), "absurd"),
        (dict(spheres=([[0, np.nan, 0]], [0.1])), "finite"),
        (dict(spheres=([[0, 0]], [0.1])), r"\[\.\.\., 3\]"),
        (dict(spheres=([[0, 0, 0], [1, 1, 1]], [0.1])), "2 entries"),
        (dict(boxes=([[0, 0, 0]], [np.eye(3) * 2], [[0.1, 0.1, 0.1]])), "rotation"),
        (dict(cylinders=([[0, 0, 0]], None, [0.1], [-1.0])), "half_lengths"),
        (dict(ground_z=[0.0, 1.0]), "scalar"),
        (dict(capacity={"sphere": 0}), "at least one obstacle slot"),
    ],
)
def test_bad_primitives_raise(kwargs, match):
    with pytest.raises(jp.InputError, match=match):
        jp.scenes.from_primitives(**kwargs)


@pytest.mark.parametrize(
    "content, match",
    [
        ("{not json", "not valid JSON"),
        (json.dumps({"format": "jaxplan.scene", "version": 99, "primitives": {}}), "version 99"),
        (json.dumps({"format": "other"}), "not a jaxplan scene"),
        (json.dumps({"format": "jaxplan.scene", "version": 1, "primitives": {"mesh": {}}}), "unknown primitive kind 'mesh'"),
        (json.dumps({"format": "jaxplan.scene", "version": 1, "primitives": {"sphere": {"colour": [1]}}}), "unknown field"),
        (json.dumps({"format": "jaxplan.scene", "version": 1, "extra": 1, "primitives": {}}), "unknown scene field"),
        (
            json.dumps({"format": "jaxplan.scene", "version": 1, "primitives": {"sphere": {"center": [[0, 0, 0]], "radius": [-1]}}}),
            "radii must be > 0",
        ),
    ],
)
def test_bad_scene_files_raise(tmp_path, content, match):
    p = tmp_path / "bad.json"
    p.write_text(content)
    with pytest.raises(jp.SceneError if "radii" not in match else jp.InputError, match=match):
        jp.scenes.load(p)


def test_bad_mjcf_raises(tmp_path):
    with pytest.raises(jp.SceneError, match="does not load"):
        jp.scenes.from_mjcf("<mujoco><worldbody><geom type='sphere'></worldbody>")
    mesh = """<mujoco><asset><mesh name="m" vertex="0 0 0 1 0 0 0 1 0 0 0 1"/></asset>
      <worldbody><geom name="leaf" type="mesh" mesh="m"/></worldbody></mujoco>"""
    with pytest.raises(jp.SceneError, match="leaf.*MESH"):
        jp.scenes.from_mjcf(mesh)
    with pytest.raises(jp.SceneError, match="does not exist"):
        jp.scenes.load(tmp_path / "missing.json")
