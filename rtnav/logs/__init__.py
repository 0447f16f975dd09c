"""Real 2-D LiDAR logs replayed as routes: anchors, revisits, batched relocalisation, the
summary and picture of a replay.

  replay   replay_log: a log as a route memory and its revisits, relocalised in batches
  outputs  what `rtnav logs replay` writes;  summary: per-direction success and errors
  picture  the replay drawn (matplotlib)
"""

from rtnav._exports import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "replay": ("DEFAULT_REPLAY", "ReplayConfig", "ReplayResult", "replay_log"),
        "outputs": ("load_model", "replay_to_dir"),
        "summary": ("summarise",),
        "picture": ("anchor_map", "draw_replay"),
    },
)
