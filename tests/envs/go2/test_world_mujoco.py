"""The Go2's chunks on MuJoCo C in world scenes (rtnav.envs.go2.world_mujoco): its row models
hold the batched world's scene geometry, it stands, walks, counts scene contacts and freezes
fallen rows as the MJX body does; chunk_motion against hand-made poses; the tracking route's
physics choice."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtnav.envs.go2 import base_state as bs
from rtnav.envs.go2 import evaluate, gait, policy_io
from rtnav.envs.go2.mjcf import Go2Spec
from rtnav.envs.go2.world_mujoco import MuJoCoWorldWalk, row_models
from tests.envs.go2.go2_fixtures import ROOM, SKIP_NO_POLICY, empty_room, standing_policy


def test_row_models_hold_the_batched_worlds_scene_geoms():
    from benchmarks.bench_world import batch_inputs
    from rtnav.envs.bodies.go2_body import Go2Body
    from rtnav.envs.world import build_world

    scenes, _ = batch_inputs("office", 3, 64, 0)
    world, spec = build_world(scenes, Go2Body(policy=standing_policy()))
    models = row_models(scenes, Go2Spec())
    g = world.num_scene_geoms
    # The MJCF text carries 6 significant digits: scene coordinates up to ~20 m agree to 1e-4.
    for i, m in enumerate(models):
        assert m.ngeom == spec.mj_model.ngeom and m.nq == spec.mj_model.nq
        for field in ("pos", "quat", "size"):
            np.testing.assert_allclose(
                getattr(m, f"geom_{field}")[:g], np.asarray(getattr(world.geoms, field))[i, :g],
                atol=1e-4,
            )  # fmt: skip
        # The robot's part is the same model in every row.
        np.testing.assert_array_equal(m.body_mass, spec.mj_model.body_mass)
        assert m.opt.timestep == spec.mj_model.opt.timestep


def test_a_standing_row_stays_put_and_a_row_started_in_a_wall_touches_it():
    # Trunk spheres (r 0.16 m at x = +-0.12 m): at x = 0.32 the rear one reaches x = 0.04,
    # inside the wall whose inner face is at 0.1 m; the other row stands mid-room.
    room = empty_room()
    walk = MuJoCoWorldWalk([room, room], standing_policy(), threads=2)
    starts = np.array([[ROOM / 2, ROOM / 2, 0.3], [0.32, ROOM / 2, 0.0]])
    result = walk.walk(starts, np.zeros((2, 2, 3), np.float32))
    assert not result.fallen.any() and (result.fall_chunk == -1).all()
    assert result.contacts[0] == 0 and result.contacts[1] > 0
    # Holding the home targets, the soft servos let the trunk sag and shift a few cm (as in
    # the MJX body's test); it stays up and in place.
    moved = result.poses[-1, 0] - result.poses[0, 0]
    assert np.linalg.norm(moved[:2]) < 0.1 and abs(moved[2]) < 0.05
    # The wall pushed the second row out (+x).
    assert result.poses[-1, 1, 0] > 0.32


def test_a_row_that_falls_freezes_with_its_reason_and_chunk():
    # A minimum height above the standing trunk: every row "falls" at the first test.
    walk = MuJoCoWorldWalk(
        [empty_room()], standing_policy(), fall=bs.FallLimits(min_height=0.5), threads=1
    )
    result = walk.walk(np.array([[3.0, 3.0, 0.0]]), np.zeros((3, 1, 3), np.float32))
    assert result.fallen[0] and result.fall_reason[0] == bs.FALL_LOW
    assert result.fall_chunk[0] == 0
    np.testing.assert_array_equal(result.poses[1:], np.repeat(result.poses[:1], 3, axis=0))


def test_walk_refuses_a_schedule_of_another_batch():
    walk = MuJoCoWorldWalk([empty_room()], standing_policy(), threads=1)
    with pytest.raises(ValueError, match="schedule"):
        walk.walk(np.zeros((1, 3)), np.zeros((2, 3, 3), np.float32))


@pytest.mark.skipif(not policy_io.has_bundled_policy(), reason=SKIP_NO_POLICY)
def test_the_trained_policy_walks_and_turns_on_mujoco_c():
    policy = policy_io.load_policy(policy_io.bundled_policy_dir())
    room = empty_room()
    walk = MuJoCoWorldWalk([room, room], policy, threads=2)
    starts = np.array([[2.0, 3.0, 0.0], [3.0, 3.0, 0.0]])
    forward, left = [0.5, 0.0, 0.0], [0.0, 0.0, math.pi / 6]
    schedule = np.array([[forward, left], [forward, left]], np.float32)  # [T=2, B=2, 3]
    result = walk.walk(starts, schedule)
    assert not result.fallen.any()
    step = result.poses[-1] - result.poses[0]
    # 1 s at 0.5 m/s from rest, less the start-up lag; 1 s at pi/6 rad/s likewise.
    assert 0.35 < step[0, 0] < 0.55 and abs(step[0, 1]) < 0.05 and abs(step[0, 2]) < 0.1
    assert 0.35 < step[1, 2] < 0.55 and np.linalg.norm(step[1, :2]) < 0.1


def test_chunk_motion_reads_motion_in_each_chunks_starting_frame():
    # One row facing +y: chunk 0 forward 0.2 m (along +y), chunk 1 a left turn of 0.25 rad,
    # chunk 2 stop, chunk 3 forward again but after the row fell (left out).
    poses = np.array(
        [[[1.0, 1.0, math.pi / 2]], [[1.0, 1.2, math.pi / 2]], [[1.0, 1.2, math.pi / 2 + 0.25]],
         [[1.0, 1.2, math.pi / 2 + 0.25]], [[5.0, 5.0, 0.0]]]
    )  # fmt: skip
    table = np.asarray(evaluate.NAVILA_COMMANDS, np.float32)
    schedule = table[[0, 1, 3, 0]][:, None, :]
    out = evaluate.chunk_motion(poses, schedule, np.array([3]))
    assert out["forward"]["chunks"] == 1
    assert out["forward"]["forward_m"] == pytest.approx(0.2)
    assert out["forward"]["lateral_m"] == pytest.approx(0.0, abs=1e-12)
    assert out["turn_left"]["yaw_rad"] == pytest.approx(0.25)
    assert out["turn_left"]["commanded_yaw_rad"] == pytest.approx(math.pi / 12, rel=1e-6)
    assert out["stop"]["chunks"] == 1 and out["stop"]["forward_m"] == pytest.approx(0.0)
    assert out["turn_right"]["chunks"] == 0 and out["turn_right"]["yaw_rad"] is None


def test_tracking_physics_choice_is_checked():
    with pytest.raises(ValueError, match="physics must be one of"):
        evaluate.make_env(evaluate.quiet_config(), "bullet")
    with pytest.raises(ValueError, match="physics must be mjx"):
        evaluate.hold_commands(gait.GaitConfig(), np.zeros((1, 3)), 1, physics="mujoco")
