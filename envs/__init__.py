"""MJX worlds: procedural indoor scenes, episodes, bodies, LiDAR, readers of real logs."""
