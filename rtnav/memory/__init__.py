"""The route memory of the Outbound leg: anchors recorded along the path actually walked, and
the dead reckoning that places them.

  route_memory   RouteMemory (anchors [B, K, P, 2], poses, cumulative distance), record, queries
  odometry       SE(2) dead reckoning of the commanded actions, in an episode's odometry frame
"""

from rtnav._exports import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "route_memory": (
            "DEFAULT_MEMORY",
            "MemoryConfig",
            "RouteMemory",
            "finalize",
            "gather",
            "init_memory",
            "record",
        ),
        "odometry": (
            "DEFAULT_ODOMETRY",
            "Odometry",
            "OdometryConfig",
            "init_odometry",
            "integrate",
            "to_world",
        ),
    },
)
