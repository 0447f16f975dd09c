"""`rtnav scene ...`: look at procedural scenes."""

from __future__ import annotations

from pathlib import Path

import typer

from rtnav.cli.errors import user_errors

app = typer.Typer(help="Procedural indoor scenes.", no_args_is_help=True)


@app.command("show")
@user_errors
def show(
    family: str = typer.Option(
        "office", help="scene family: office, aliased, degenerate, cluttered"
    ),
    seed: int = typer.Option(0, help="scene seed (same seed, same scene)"),
    episode_seed: int = typer.Option(0, help="seed of the episode drawn in the scene"),
    out: Path = typer.Option(Path("scene.png"), help="PNG to write"),
) -> None:
    """Draw a scene's plan, one episode's reference path and instruction, and a LiDAR scan
    from the episode's start."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from rtnav.envs.bodies.kinematic import KinematicBody
    from rtnav.envs.episodes import scene_episodes
    from rtnav.envs.lidar import LidarConfig, scan
    from rtnav.envs.scenes import make_scene
    from rtnav.envs.world import build_world
    from rtnav.viz.scene_view import draw_scene

    scene = make_scene(family, seed)
    episode = scene_episodes(scene, 1, episode_seed)[0]
    body = KinematicBody()
    world, _ = build_world([scene], body)
    key = jax.random.PRNGKey(episode_seed)
    state = body.init(world, jnp.asarray(episode.start[None]), key)
    s = scan(world, body, state, key, LidarConfig())
    pts = np.asarray(s.points[0])[np.asarray(s.mask[0])]
    x, y, yaw = (float(v) for v in episode.start)
    c, sn = np.cos(yaw), np.sin(yaw)
    world_pts = pts @ np.array([[c, sn], [-sn, c]]) + np.array([x, y])
    path = draw_scene(
        scene,
        out,
        path=episode.path,
        instruction=episode.instruction,
        scan_points=world_pts,
        pose=episode.start,
        title=f"{family} scene, seed {seed}: {episode.geodesic_distance:.1f} m episode",
    )
    typer.echo(f"wrote {path}")
