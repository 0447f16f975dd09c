"""Real 2-D LiDAR logs: the CARMEN reader and writer, the log's sensor model, revisits and
the odometry prior of a replay (see `rtnav.logs.replay` for the replay itself)."""
