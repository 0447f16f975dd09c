"""Bodies that carry the LiDAR through a batched world (kinematic base; Go2 later)."""
