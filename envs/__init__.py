"""MJX worlds: procedural indoor scenes, episodes, bodies, LiDAR, readers of real logs.

scenes     seeded floor plans (families office, aliased, degenerate, cluttered), MJCF
episodes   start/goal, A* reference paths, instructions, reverse episodes;  vlnce: VLN-CE
world      one mjx.Model for a batch of scenes;  lidar: mjx.ray scans
bodies     the Body protocol, the kinematic body, the MJX Go2 body
go2        the Go2 model, its joystick task, PPO training, the trained policy
logs       readers of real 2-D LiDAR logs (CARMEN), revisits, drift;  render: RGB frames
"""

from rtnav.envs._quiet_mjx import import_mjx_quietly

import_mjx_quietly()
