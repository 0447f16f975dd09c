"""The Go2 MJCF against the published facts it was written from; loads in MuJoCo and MJX."""

from __future__ import annotations

import itertools

import jax
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from rtnav.envs.go2 import mjcf
from rtnav.envs.go2.mjcf import FOOT_GEOMS, JOINT_NAMES, LEGS, Go2Spec

SPEC = Go2Spec()
FACT_RANGES = {
    "hip": (-1.0472, 1.0472),
    "front_thigh": (-1.5708, 3.4907),
    "rear_thigh": (-0.5236, 4.5379),
    "calf": (-2.7227, -0.83776),
}


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(mjcf.training_mjcf(SPEC))


def _id(m, kind, name):
    i = mujoco.mj_name2id(m, kind, name)
    assert i >= 0, name
    return i


def test_sizes_and_masses(model):
    assert (model.nq, model.nv, model.nu) == (19, 18, 12)
    body = mujoco.mjtObj.mjOBJ_BODY
    np.testing.assert_allclose(model.body_mass[_id(model, body, "trunk")], 6.921)
    for leg in LEGS:
        np.testing.assert_allclose(model.body_mass[_id(model, body, f"{leg}_hip")], 0.678)
        np.testing.assert_allclose(model.body_mass[_id(model, body, f"{leg}_thigh")], 1.152)
        np.testing.assert_allclose(model.body_mass[_id(model, body, f"{leg}_calf")], 0.241)
    total = 6.921 + 4 * (0.678 + 1.152 + 0.241)
    np.testing.assert_allclose(model.body_subtreemass[_id(model, body, "trunk")], total)


def test_link_offsets(model):
    body = mujoco.mjtObj.mjOBJ_BODY
    signs = {"FR": (1, -1), "FL": (1, 1), "RR": (-1, -1), "RL": (-1, 1)}
    for leg, (sx, sy) in signs.items():
        np.testing.assert_allclose(
            model.body_pos[_id(model, body, f"{leg}_hip")], [sx * 0.1934, sy * 0.0465, 0]
        )
        np.testing.assert_allclose(
            model.body_pos[_id(model, body, f"{leg}_thigh")], [0, sy * 0.0955, 0]
        )
        np.testing.assert_allclose(model.body_pos[_id(model, body, f"{leg}_calf")], [0, 0, -0.213])
        foot = _id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{leg}_foot")
        assert model.geom_type[foot] == mujoco.mjtGeom.mjGEOM_SPHERE
        np.testing.assert_allclose(model.geom_pos[foot], [0, 0, -0.213])
        np.testing.assert_allclose(model.geom_size[foot, 0], 0.022)


def test_joint_ranges_match_the_facts(model):
    for name in JOINT_NAMES:
        leg, j = name.split("_")
        key = j if j != "thigh" else ("front_thigh" if leg.startswith("F") else "rear_thigh")
        jid = _id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert model.jnt_limited[jid]
        np.testing.assert_allclose(model.jnt_range[jid], FACT_RANGES[key])
        axis = [1, 0, 0] if j == "hip" else [0, 1, 0]
        np.testing.assert_allclose(model.jnt_axis[jid], axis)


def test_servos(model):
    for a, name in enumerate(JOINT_NAMES):
        j = name.split("_")[1]
        jid = model.actuator_trnid[a, 0]
        assert mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, jid) == name
        # Position servo: force = kp * (ctrl - q) - kd * qdot.
        np.testing.assert_allclose(model.actuator_gainprm[a, 0], 35.0)
        np.testing.assert_allclose(model.actuator_biasprm[a, :3], [0.0, -35.0, -0.5])
        limit = 45.43 if j == "calf" else 23.7
        np.testing.assert_allclose(model.actuator_forcerange[a], [-limit, limit])
        np.testing.assert_allclose(model.actuator_ctrlrange[a], model.jnt_range[jid])


def test_home_pose_puts_every_foot_on_the_floor(model):
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    np.testing.assert_allclose(d.qpos[7:], np.tile([0.0, 0.9, -1.8], 4))
    mujoco.mj_kinematics(model, d)
    feet = [_id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in FOOT_GEOMS]
    np.testing.assert_allclose(d.geom_xpos[feet, 2], 0.022, atol=1e-8)
    # Hand computation of the standing height: thigh and calf of 0.213 m at 0.9 and -0.9 rad
    # from vertical, plus the foot radius.
    expected = 0.213 * np.cos(0.9) + 0.213 * np.cos(0.9 - 1.8) + 0.022
    np.testing.assert_allclose(d.qpos[2], expected, atol=1e-8)
    assert 0.26 < expected < 0.30  # the trunk height of the facts, ~0.27 m


def test_holding_home_targets_stands_in_mujoco_c(model):
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    for _ in range(int(2.0 / model.opt.timestep)):
        mujoco.mj_step(model, d)
    up_z = d.xmat[_id(model, mujoco.mjtObj.mjOBJ_BODY, "trunk")][8]
    assert d.qpos[2] > 0.18 and up_z > 0.9
    assert np.all(np.isfinite(d.qpos))


def test_mjx_friendly_options(model):
    assert model.opt.timestep == 0.005
    assert model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    assert model.opt.iterations <= 4
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    collide = model.geom_contype | model.geom_conaffinity
    shapes = model.geom_type[collide > 0]
    assert set(shapes.tolist()) <= {mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_PLANE}


def _can_collide(m, a, b) -> bool:
    return bool(
        (m.geom_contype[a] & m.geom_conaffinity[b]) or (m.geom_contype[b] & m.geom_conaffinity[a])
    )


def test_only_feet_meet_the_floor_and_only_trunk_spheres_meet_walls():
    from rtnav.envs.scenes.scene_mjcf import scene_mjcf
    from tests.envs.scene_fixtures import box_room_scene

    body, option, tail = mjcf.world_parts(SPEC)
    m = mujoco.MjModel.from_xml_string(scene_mjcf(box_room_scene(0, 2), 8, body, option, tail))
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(m.ngeom)]
    pairs = set()
    for a, b in itertools.combinations(range(m.ngeom), 2):
        if _can_collide(m, a, b):
            pairs.add(tuple(sorted((names[a], names[b]))))
    boxes = {n for n in names if n.startswith("box")}
    expected = {tuple(sorted(("floor", f))) for f in FOOT_GEOMS}
    expected |= {tuple(sorted((s, bx))) for s in ("trunk_sphere0", "trunk_sphere1") for bx in boxes}
    assert pairs == expected


def test_loads_in_mjx_with_the_same_kinematics(model):
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    d.qpos[7:] += np.linspace(-0.2, 0.2, 12)
    d.qpos[3:7] = [np.cos(0.3), 0.0, 0.0, np.sin(0.3)]
    mujoco.mj_kinematics(model, d)
    mx = mjx.put_model(model)
    dx = mjx.make_data(mx).replace(qpos=jax.numpy.asarray(d.qpos, jax.numpy.float32))
    dx = jax.jit(mjx.kinematics)(mx, dx)
    np.testing.assert_allclose(np.asarray(dx.geom_xpos), d.geom_xpos, atol=1e-5)
