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
    from the episode's start (the default sensor on the kinematic body, cast on the floor plan
    in NumPy: the simulator's geometry, no compilation)."""
    from rtnav.envs.bodies.kinematic import KinematicConfig
    from rtnav.envs.episodes import scene_episodes
    from rtnav.envs.lidar import LidarConfig
    from rtnav.envs.scenes import make_scene
    from rtnav.viz.plan_scan import plan_scan
    from rtnav.viz.scene_view import draw_scene

    scene = make_scene(family, seed)
    episode = scene_episodes(scene, 1, episode_seed)[0]
    lidar = LidarConfig()
    if lidar.channels != 1:
        raise ValueError("scene show draws a single-ring LiDAR only")
    world_pts = plan_scan(
        scene,
        episode.start,
        num_beams=lidar.num_beams,
        fov_deg=lidar.fov_deg,
        min_range=lidar.min_range,
        max_range=lidar.max_range,
        mount=lidar.mount,
        base_height=KinematicConfig().base_height,
        range_noise=lidar.range_noise,
        dropout=lidar.dropout,
        beam_endpoint=lidar.beam_endpoint,
        seed=episode_seed,
    )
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
