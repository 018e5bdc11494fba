"""Writes the bad-input corpus (files + manifest.json) of tests/test_errors.py: python tests/data/bad_inputs/make_corpus.py"""
import json
import os

D = os.path.dirname(os.path.abspath(__file__))
cases = []
def w(name, text):
    with open(os.path.join(D, name), "w") as f: f.write(text)
def case(id, kind, error, match, **kw):
    cases.append({"id": id, "kind": kind, "error": error, "match": match, **kw})

# ---- valid helpers (not cases)
ok_scene = {"format": "jaxplan.scene", "version": 1, "primitives": {"sphere": {"center": [[0.6, 0.0, 0.3]], "radius": [0.05]}, "ground": {"z": [-0.5]}}}
w("ok_scene.json", json.dumps(ok_scene, indent=1))
def urdf(joints_extra="", link2_coll='<collision><geometry><sphere radius="0.05"/></geometry></collision>',
         j1='<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" velocity="2" effort="10"/></joint>',
         root="robot"):
    return f'''<?xml version="1.0"?>
<{root} name="bad">
  <link name="base"><collision><geometry><sphere radius="0.05"/></geometry></collision></link>
  <link name="l1"><collision><geometry><sphere radius="0.05"/></geometry></collision></link>
  <link name="l2">{link2_coll}</link>
  {j1}
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" velocity="2" effort="10"/></joint>
  {joints_extra}
</{root}>
'''
w("ok_arm.urdf", urdf())
ok_mbm_scene = """name: ok
fixed_frame_transforms:
  - child_frame_id: world
    transform:
      rotation: [0, 0, 0, 1]
      translation: [0, 0, 0]
world:
  collision_objects:
    - id: Box1
      primitives:
        - type: box
          dimensions: [0.2, 0.3, 0.4]
      primitive_poses:
        - position: [0.6, 0.0, 0.3]
          orientation: [0, 0, 0, 1]
"""
JN = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]
def req(start=(0, -1.57, 0, -1.57, 0, 0), goal=(0.5, -1.2, 0.3, -1.57, 0, 0), names=JN, gnames=JN):
    s = f"""start_state:
  joint_state:
    name: [{', '.join(names)}]
    position: [{', '.join(map(str, start))}]
group_name: manipulator
goal_constraints:
  - joint_constraints:
"""
    for n, v in zip(gnames, goal):
        s += f"      - joint_name: {n}\n        position: {v}\n"
    return s
w("ok_mbm_scene.yaml", ok_mbm_scene)
w("ok_mbm_request.yaml", req())

# ---- scene JSON (API: jp.scenes.load; CLI: jaxplan plan --scene)
def bad_scene(name, d, error, match, raw=None):
    w(name, raw if raw is not None else json.dumps(d, indent=1))
    case(name.rsplit(".", 1)[0], "scene", error, match, file=name)
import copy


def mod(f):
    d = copy.deepcopy(ok_scene); f(d); return d
bad_scene("scene_not_json.json", None, "SceneError", "not valid JSON", raw='{"format": "jaxplan.scene", "version": 1, "primitives": {')
bad_scene("scene_empty_file.json", None, "SceneError", "not valid JSON", raw="")
bad_scene("scene_top_level_list.json", [1, 2], "SceneError", "not a jaxplan scene")
bad_scene("scene_wrong_format.json", mod(lambda d: d.__setitem__("format", "moveit.scene")), "SceneError", "not a jaxplan scene")
bad_scene("scene_wrong_version.json", mod(lambda d: d.__setitem__("version", 2)), "SceneError", "version 2 is not supported")
bad_scene("scene_version_string.json", mod(lambda d: d.__setitem__("version", "1")), "SceneError", "version '1' is not supported")
bad_scene("scene_unknown_field.json", mod(lambda d: d.__setitem__("obstacles", [])), "SceneError", r"unknown scene field\(s\) \['obstacles'\]")
bad_scene("scene_unknown_kind.json", mod(lambda d: d["primitives"].__setitem__("torus", {"center": [[0, 0, 0]]})), "SceneError", "unknown primitive kind 'torus'")
bad_scene("scene_unknown_prim_field.json", mod(lambda d: d["primitives"]["sphere"].__setitem__("color", ["red"])), "SceneError", r"unknown field\(s\) \['color'\] for sphere")
bad_scene("scene_missing_radius.json", mod(lambda d: d["primitives"]["sphere"].pop("radius")), "SceneError", r"sphere lacks field\(s\) \['radius'\]")
bad_scene("scene_negative_radius.json", mod(lambda d: d["primitives"]["sphere"].__setitem__("radius", [-0.1])), "SceneError", "radii must be > 0, got -0.1")
bad_scene("scene_zero_radius.json", mod(lambda d: d["primitives"]["sphere"].__setitem__("radius", [0.0])), "SceneError", "radii must be > 0, got 0.0")
bad_scene("scene_absurd_radius.json", mod(lambda d: d["primitives"]["sphere"].__setitem__("radius", [1.0e6])), "SceneError", "absurd size")
bad_scene("scene_nan_center.json", None, "SceneError", "must be finite, got nan",
          raw='{"format": "jaxplan.scene", "version": 1, "primitives": {"sphere": {"center": [[NaN, 0, 0.3]], "radius": [0.05]}}}')
bad_scene("scene_inf_radius.json", None, "SceneError", "must be finite, got inf",
          raw='{"format": "jaxplan.scene", "version": 1, "primitives": {"sphere": {"center": [[0.5, 0, 0.3]], "radius": [Infinity]}}}')
bad_scene("scene_center_wrong_shape.json", mod(lambda d: d["primitives"]["sphere"].__setitem__("center", [[0.6, 0.0]])), "SceneError", r"shape \[\.\.\., 3\], got \(1, 2\)")
bad_scene("scene_length_mismatch.json", mod(lambda d: d["primitives"]["sphere"].__setitem__("radius", [0.05, 0.06])), "SceneError", "must have 1 entries")
bad_scene("scene_string_radius.json", mod(lambda d: d["primitives"]["sphere"].__setitem__("radius", ["big"])), "SceneError", "must be numeric")
bad_scene("scene_field_not_array.json", mod(lambda d: d["primitives"]["ground"].__setitem__("z", "low")), "SceneError", "must be a JSON array")
bad_scene("scene_bad_rotation.json", mod(lambda d: d["primitives"].__setitem__("box", {"center": [[0.5, 0.5, 0.2]], "rot": [[[1, 0, 0], [0, 2, 0], [0, 0, 1]]], "half": [[0.1, 0.1, 0.1]]})), "SceneError", "proper rotation")
bad_scene("scene_negative_box_half.json", mod(lambda d: d["primitives"].__setitem__("box", {"center": [[0.5, 0.5, 0.2]], "half": [[0.1, -0.1, 0.1]]})), "SceneError", "half_extents must be > 0, got -0.1")
bad_scene("scene_zero_cylinder_length.json", mod(lambda d: d["primitives"].__setitem__("cylinder", {"center": [[0.5, 0.5, 0.2]], "radius": [0.05], "half_length": [0.0]})), "SceneError", "half_lengths must be > 0")
# ---- MJCF (API: jp.scenes.load; CLI: jaxplan plan --scene)
def bad_mjcf(name, xml, error, match):
    w(name, xml); case(name.rsplit(".", 1)[0], "scene", error, match, file=name)
bad_mjcf("mjcf_malformed.xml", "<mujoco><worldbody><geom type='sphere' size='0.1'></worldbody>", "SceneError", "does not load in MuJoCo")
bad_mjcf("mjcf_mesh_geom.xml", '<mujoco><asset><mesh name="m" vertex="0 0 0 1 0 0 0 1 0 0 0 1"/></asset><worldbody><geom name="rock" type="mesh" mesh="m"/></worldbody></mujoco>', "SceneError", "'rock' has type mjGEOM_MESH")
bad_mjcf("mjcf_negative_size.xml", '<mujoco><worldbody><geom name="s" type="sphere" size="-0.1"/></worldbody></mujoco>', "SceneError", "must be positive")
bad_mjcf("mjcf_absurd_size.xml", '<mujoco><worldbody><geom name="s" type="sphere" size="1e6"/></worldbody></mujoco>', "SceneError", "absurd size")
bad_mjcf("mjcf_tilted_plane.xml", '<mujoco><worldbody><geom name="floor" type="plane" size="1 1 1" zaxis="1 0 0"/></worldbody></mujoco>', "SceneError", "'floor' is not horizontal")
bad_mjcf("mjcf_urdf_root.xml", urdf(), "SceneError", "<mujoco> root element, got <robot>")
bad_mjcf("mjcf_unknown_attribute.xml", '<mujoco><worldbody><geom type="sphere" size="0.1" colour="red"/></worldbody></mujoco>', "SceneError", "colour")
# ---- URDF (API: jp.arms.from_urdf)
def bad_urdf(name, text, error, match):
    w(name, text); case(name.rsplit(".", 1)[0], "urdf", error, match, file=name)
bad_urdf("urdf_malformed.urdf", urdf()[:-40], "RobotModelError", "not well-formed XML")
bad_urdf("urdf_wrong_root.urdf", urdf(root="mujoco"), "RobotModelError", "root element must be <robot>")
bad_urdf("urdf_unknown_joint_type.urdf", urdf(j1='<joint name="j1" type="ball"><parent link="base"/><child link="l1"/></joint>'), "RobotModelError", "'j1' has unknown type 'ball'")
bad_urdf("urdf_missing_link.urdf", urdf(j1='<joint name="j1" type="revolute"><parent link="base"/><child link="ghost"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1"/></joint>'), "RobotModelError", "missing child link 'ghost'")
bad_urdf("urdf_zero_sphere_radius.urdf", urdf(link2_coll='<collision><geometry><sphere radius="0"/></geometry></collision>'), "RobotModelError", "radius must be > 0")
bad_urdf("urdf_box_collision.urdf", urdf(link2_coll='<collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision>'), "RobotModelError", "box")
bad_urdf("urdf_inverted_limits.urdf", urdf(j1='<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/><limit lower="2" upper="-2" velocity="1"/></joint>'), "RobotModelError", "lower limit 2.0 must be < upper limit -2.0")
bad_urdf("urdf_nan_origin.urdf", urdf(j1='<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 nan 0.1"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1"/></joint>'), "RobotModelError", "finite")
bad_urdf("urdf_zero_axis.urdf", urdf(j1='<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 0"/><limit lower="-1" upper="1" velocity="1"/></joint>'), "RobotModelError", "axis must be non-zero")
bad_urdf("urdf_no_limits.urdf", urdf(j1='<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/></joint>'), "RobotModelError", "needs <limit lower=")
# ---- MBM YAML (API: jp.scenes.load_mbm(scene, request))
def bad_mbm(name, text, part, error, match):
    w(name, text)
    files = {"scene": "ok_mbm_scene.yaml", "request": "ok_mbm_request.yaml"}; files[part] = name
    case(name.rsplit(".", 1)[0], "mbm", error, match, files=files)
bad_mbm("mbm_scene_bad_yaml.yaml", "world: {collision_objects: [\n", "scene", "SceneError", "not valid YAML")
bad_mbm("mbm_scene_no_world.yaml", "name: x\n", "scene", "SceneError", "no 'world' mapping")
bad_mbm("mbm_scene_mesh.yaml", ok_mbm_scene + "      meshes:\n        - vertices: [[0, 0, 0]]\n", "scene", "SceneError", "meshes and planes are not supported")
bad_mbm("mbm_scene_cone.yaml", ok_mbm_scene.replace("type: box", "type: cone"), "scene", "SceneError", "unknown primitive type 'cone'")
bad_mbm("mbm_scene_negative_dimension.yaml", ok_mbm_scene.replace("[0.2, 0.3, 0.4]", "[0.2, -0.3, 0.4]"), "scene", "SceneError", "must be > 0")
bad_mbm("mbm_scene_short_dimensions.yaml", ok_mbm_scene.replace("[0.2, 0.3, 0.4]", "[0.2, 0.3]"), "scene", "SceneError", "expected 3 finite numbers, got \\[0.2, 0.3\\]")
bad_mbm("mbm_scene_zero_quaternion.yaml", ok_mbm_scene.replace("orientation: [0, 0, 0, 1]", "orientation: [0, 0, 0, 0]"), "scene", "SceneError", "quaternion must be non-zero")
bad_mbm("mbm_scene_unknown_frame.yaml", ok_mbm_scene.replace("    - id: Box1\n", "    - id: Box1\n      header: {frame_id: table}\n"), "scene", "SceneError", "frame_id 'table' is unknown")
bad_mbm("mbm_request_missing_joint.yaml", req(names=JN[:5], start=(0, 0, 0, 0, 0)), "request", "SceneError", r"missing joint\(s\) \['wrist_3_joint'\]")
bad_mbm("mbm_request_no_goal.yaml", req().split("goal_constraints")[0], "request", "SceneError", "no goal_constraints")
bad_mbm("mbm_request_nan_position.yaml", req(start=(0, ".nan", 0, 0, 0, 0)), "request", "SceneError", "finite")
# ---- API calls (specs run by tests/test_errors.py::_run_api)
READY = [0.0, -2.3, 2.3, -1.6, -1.57, 0.0]
FREE_SCENE = {"spheres": [[[0.6, 0.0, 0.3]], [0.05]], "ground_z": -0.5}
def api(id, call, args, error, match):
    case(id, "api", error, match, call=call, args=args)
api("plan_batch_nan_start", "plan_batch", {"scene": FREE_SCENE, "q_starts": [[float("nan")] + READY[1:]], "q_goals": [READY], "key": 0}, "InputError", "q_starts must be finite, got nan")
api("plan_batch_inf_goal", "plan_batch", {"scene": FREE_SCENE, "q_starts": [READY], "q_goals": [READY[:5] + [float("inf")]], "key": 0}, "InputError", "q_goals must be finite, got inf")
api("plan_batch_wrong_width", "plan_batch", {"scene": FREE_SCENE, "q_starts": [READY[:5]], "q_goals": [READY[:5]], "key": 0}, "InputError", r"shape \[\.\.\., 6\], got \(1, 5\)")
api("plan_batch_three_dims", "plan_batch", {"scene": FREE_SCENE, "q_starts": [[READY]], "q_goals": [[READY]], "key": 0}, "InputError", "both be")
api("plan_batch_mismatched_batch", "plan_batch", {"scene": FREE_SCENE, "q_starts": [READY, READY], "q_goals": [READY], "key": 0}, "InputError", r"same B")
api("plan_batch_empty_batch", "plan_batch", {"scene": FREE_SCENE, "q_starts": [], "q_goals": [], "key": 0}, "InputError", "shape")
api("plan_batch_string_angles", "plan_batch", {"scene": FREE_SCENE, "q_starts": [["a"] * 6], "q_goals": [READY], "key": 0}, "InputError", "must be numeric")
api("plan_batch_complex_angles", "plan_batch", {"scene": FREE_SCENE, "q_starts": {"complex": [READY]}, "q_goals": [READY], "key": 0}, "InputError", "must be real")
api("plan_batch_start_outside_limits", "plan_batch", {"scene": FREE_SCENE, "q_starts": [[0.0, -2.3, 4.0, -1.6, -1.57, 0.0]], "q_goals": [READY], "key": 0}, "InputError", r"start joint elbow = 4\.0000 rad is outside its limits \[-3\.1416, 3\.1416\]")
api("plan_batch_goal_outside_limits", "plan_batch", {"scene": FREE_SCENE, "q_starts": [READY], "q_goals": [[0.0, -2.3, 2.3, -1.6, -1.57, -7.0]], "key": 0}, "InputError", r"goal joint wrist_3 = -7\.0000 rad is outside its limits \[-3\.1416, 3\.1416\]")
api("plan_batch_start_in_collision", "plan_batch", {"scene": {"spheres": [{"tool_of": READY}, [0.05]]}, "q_starts": [READY], "q_goals": [[0.5, -1.2, 1.0, -1.5, -1.57, 0.0]], "key": 0}, "CollisionError", r"start configuration .* is in collision \(\w+ touches sphere_0\)")
api("plan_batch_goal_in_collision", "plan_batch", {"scene": {"spheres": [{"tool_of": [0.5, -1.2, 1.0, -1.5, -1.57, 0.0]}, [0.05]]}, "q_starts": [READY], "q_goals": [[0.5, -1.2, 1.0, -1.5, -1.57, 0.0]], "key": 0}, "CollisionError", r"goal configuration .* is in collision \(\w+ touches sphere_0\)")
api("plan_batch_no_key", "plan_batch", {"scene": FREE_SCENE, "q_starts": [READY], "q_goals": [READY], "key": None}, "InputError", "key is required")
api("plan_batch_float_key", "plan_batch", {"scene": FREE_SCENE, "q_starts": [READY], "q_goals": [READY], "key_raw": 1.5}, "InputError", "key must be a jax.random.PRNGKey")
api("plan_batch_negative_margin", "plan_batch", {"scene": FREE_SCENE, "q_starts": [READY], "q_goals": [READY], "key": 0, "margin": -0.01}, "InputError", "margin must be a scalar clearance in \\[0, 1\\] m, got -0.01")
api("plan_batch_nan_margin", "plan_batch", {"scene": FREE_SCENE, "q_starts": [READY], "q_goals": [READY], "key": 0, "margin": float("nan")}, "InputError", "margin must be finite")
api("plan_batch_bad_on_invalid", "plan_batch", {"scene": FREE_SCENE, "q_starts": [READY], "q_goals": [READY], "key": 0, "on_invalid": "ignore"}, "ConfigError", "on_invalid must be 'raise' or 'status', got 'ignore'")
api("plan_batch_scene_not_scene", "plan_batch", {"scene_raw": {"spheres": []}, "q_starts": [READY], "q_goals": [READY], "key": 0}, "InputError", "scene must be a jaxplan Scene .*got dict")
api("plan_batch_arm_not_arm", "plan_batch", {"arm_raw": "ur5", "scene": FREE_SCENE, "q_starts": [READY], "q_goals": [READY], "key": 0}, "InputError", "arm must be a jaxplan Arm.*got str")
api("plan_batch_too_large_for_memory", "plan_batch", {"scene": {"orchard": {"seed": 0}}, "q_starts": {"tile": READY, "n": 65536}, "q_goals": {"tile": READY, "n": 65536}, "key": 0}, "BatchTooLargeError", r"a batch of 65536 problems .* at most \d+ problems fit per call")
api("plan_batch_negative_resolution", "plan_batch", {"scene": FREE_SCENE, "q_starts": [READY], "q_goals": [READY], "key": 0, "config": {"resolution": -0.02}}, "ConfigError", "config.resolution must be a joint step in \\(0, 1\\] rad, got -0.02")
api("plan_single_nan_goal", "plan", {"scene": FREE_SCENE, "q_start": READY, "q_goal": [float("nan")] * 6, "key": 0}, "InputError", "q_goal must be finite")
api("planner_config_unknown_method", "PlannerConfig", {"method": "prm"}, "ConfigError", "method must be one of .* got 'prm'")
api("planner_config_bad_validate", "PlannerConfig", {"validate": "pybullet"}, "ConfigError", "validate must be")
api("apf_config_zero_steps", "APFConfig", {"max_steps": 0}, "ConfigError", "max_steps must be >= 1, got 0")
api("apf_config_bad_neighbourhood", "APFConfig", {"neighbourhood": "paper99"}, "ConfigError", "neighbourhood must be one of")
api("apf_config_bad_broad_phase", "APFConfig", {"broad_phase": "bvh"}, "ConfigError", "broad_phase must be one of .*got 'bvh'")
api("rrt_config_tiny_capacity", "RRTConfig", {"capacity": 1}, "ConfigError", "capacity must be an int >= 2, got 1")
api("from_primitives_zero_radius", "from_primitives", {"spheres": [[[0.5, 0, 0.3]], [0.0]]}, "InputError", "radii must be > 0, got 0.0")
api("from_primitives_capsule_nan", "from_primitives", {"capsules": [[[0, 0, 0]], [[0, 0, float("nan")]], [0.1]]}, "InputError", "must be finite, got nan")
api("orchard_ratio_too_high", "orchard", {"obstacle_ratio": 0.9}, "ConfigError", "obstacle_ratio must be finite and in \\[0.0, 0.6\\], got 0.9")
api("orchard_unknown_fruit", "orchard", {"fruit": "mango"}, "ConfigError", "unknown fruit 'mango'")
api("orchard_problems_no_targets", "orchard_problems", {"scene": FREE_SCENE, "n": 4, "key": 0}, "InputError", "no pick targets")
api("orchard_problems_unreachable_targets", "orchard_problems", {"scene": {**FREE_SCENE, "targets": [[[5.0, 5.0, 1.0]], [0.04]]}, "n": 4, "key": 0}, "UnreachableError", r"all 1 pick targets are out of reach: the nearest is \d+\.\d\d m from the shoulder, the arm reaches \d\.\d\d m")
api("stack_no_scenes", "stack", {"scenes": []}, "SceneError", "at least one scene")
api("fk_wrong_width", "fk", {"q": [0.0] * 5}, "InputError", r"q must be \[\.\.\., 6\] rad")
api("clearance_wrong_width", "clearance", {"scene": FREE_SCENE, "q": [0.0] * 7}, "InputError", r"q must be \[\.\.\., 6\] rad")
api("ik_nan_fruit", "ik", {"scene": FREE_SCENE, "fruit_xyz": [[float("nan"), 0.5, 0.5]], "key": 0}, "InputError", "fruit_xyz must be finite")
api("validate_unknown_backend", "validate", {"scene": FREE_SCENE, "path": [[READY, READY]], "q_start": READY, "q_goal": READY, "backend": "bullet"}, "InputError", "backend must be 'mjx' or 'native', got 'bullet'")
api("from_dh_unknown_convention", "from_dh", {"table": [[0, 0, 0.1, 0]] * 6, "convention": "craig"}, "ConfigError", "convention must be one of")
api("rowlog_meta_changed", "RowLog", {"header_meta": {"seed": 0}, "meta": {"seed": 1}}, "ConfigError", "seed: 0 on disk != 1 given")
api("plan_single_batch_of_starts", "plan", {"scene": FREE_SCENE, "q_start": [READY, READY], "q_goal": READY, "key": 0}, "InputError", r"plan takes one problem: q_start must be \[6\] rad, got shape \(2, 6\) \(plan_batch takes \[B, 6\]\)")
api("planner_config_float_capacity", "PlannerConfig", {"capacity": 2.5}, "ConfigError", "capacity must be an int >= 2, got 2.5")
api("planner_config_string_smooth", "PlannerConfig", {"smooth": "no"}, "ConfigError", "smooth must be True or False, got 'no'")
api("rrt_config_zero_extensions", "RRTConfig", {"extensions": 0}, "ConfigError", "extensions must be an int >= 1, got 0")
api("potential_wrong_width", "potential", {"scene": FREE_SCENE, "q": [0.0] * 5, "q_goal": READY}, "InputError", r"q must be \[\.\.\., 6\] rad .*got shape \(5,\)")
api("potential_goal_wrong_width", "potential", {"scene": FREE_SCENE, "q": READY, "q_goal": [0.0] * 7}, "InputError", r"q_goal must be \[\.\.\., 6\] rad .*got shape \(7,\)")
api("potential_batches_disagree", "potential", {"scene": FREE_SCENE, "q": [READY] * 3, "q_goal": [READY] * 2}, "InputError", r"q \(3, 6\) and q_goal \(2, 6\) must broadcast")
api("potential_params_none", "potential", {"scene": FREE_SCENE, "q": READY, "q_goal": READY, "params_raw": None}, "InputError", "params must be a jaxplan APFParams .*got NoneType")
api("apf_params_string_gain", "APFParams", {"k_r": "abc"}, "InputError", "APFParams.k_r must be a number or an array, got 'abc'")
api("is_free_negative_margin", "is_free", {"scene": FREE_SCENE, "q": READY, "margin": -1.0}, "InputError", r"margin must be a clearance >= 0 m, got -1\.0")
api("rowlog_torn_line", "RowLog", {"text": '{"jaxplan_rowlog": 1, "meta": {}}\n{"id": 1, "x"', "meta": {}}, "InputError", ":2: malformed JSON line")
# ---- CLI argument lists ({dir} = this folder, {tmp} = a temporary folder)
def cli(id, argv, error, match):
    case(id, "cli", error, match, argv=argv)
R = ",".join(map(str, READY))
cli("cli_missing_scene", ["plan", "--scene", "{dir}/no_such_scene.json", "--start", R, "--goal", R, "--out", "{tmp}/p.json"], "SceneError", "does not exist")
cli("cli_start_wrong_count", ["plan", "--scene", "{dir}/ok_scene.json", "--start", "0,1", "--goal", R, "--out", "{tmp}/p.json"], "InputError", "--start must be 6 finite comma-separated numbers, got '0,1'")
cli("cli_start_not_numbers", ["plan", "--scene", "{dir}/ok_scene.json", "--start", "a,b,c,d,e,f", "--goal", R, "--out", "{tmp}/p.json"], "InputError", "--start must be 6 comma-separated numbers")
cli("cli_goal_nan", ["plan", "--scene", "{dir}/ok_scene.json", "--start", R, "--goal", "nan,0,0,0,0,0", "--out", "{tmp}/p.json"], "InputError", "--goal must be 6 finite")
cli("cli_no_goal", ["plan", "--scene", "{dir}/ok_scene.json", "--start", R, "--out", "{tmp}/p.json"], "InputError", "give --start and --goal")
cli("cli_start_outside_limits", ["plan", "--scene", "{dir}/ok_scene.json", "--start", "0,-2.3,4,-1.6,-1.57,0", "--goal", R, "--out", "{tmp}/p.json"], "InputError", "outside its limits")
cli("cli_unreachable_fruit", ["plan", "--scene", "{dir}/ok_scene.json", "--fruit", "10,10,10", "--out", "{tmp}/p.json"], "UnreachableError", "out of reach")
cli("cli_demo_zero_problems", ["demo", "--n", "0", "--out", "{tmp}/demo"], "InputError", "--n must be >= 1, got 0")
cli("cli_demo_bad_ratio", ["demo", "--n", "4", "--ratio", "0.95", "--out", "{tmp}/demo"], "ConfigError", "obstacle_ratio")
cli("cli_demo_unknown_fruit", ["demo", "--n", "4", "--fruit", "mango", "--out", "{tmp}/demo"], "ConfigError", "unknown fruit 'mango'")
cli("cli_sweep_grid_not_numbers", ["sweep", "--grid", "k_r=abc", "--out", "{tmp}/sw"], "InputError", "--grid k_r must be comma-separated numbers, got 'abc'")
cli("cli_unknown_command", ["fly"], "usage", "invalid choice: 'fly'")
cli("cli_demo_n_not_int", ["demo", "--n", "many"], "usage", "invalid int value: 'many'")
for c in cases:
    if c["kind"] == "scene":
        c["cli"] = True  # also run through `jaxplan plan --scene FILE`
with open(os.path.join(D, "manifest.json"), "w") as f:
    json.dump({"about": "Bad inputs and the JaxplanError subclass each must raise (tests/test_errors.py). "
               "kind: scene (jp.scenes.load; cli: jaxplan plan --scene), urdf (jp.arms.from_urdf), mbm (jp.scenes.load_mbm), "
               "api (a call spec), cli (jaxplan.cli.main argv; error 'usage' = argparse exit 2). "
               "match: a regex the message must contain (the bad value and what is allowed). ok_* files are valid helpers.",
               "cases": cases}, f, indent=1)
print(len(cases), {k: sum(c["kind"] == k for c in cases) for k in ("scene", "urdf", "mbm", "api", "cli")})
