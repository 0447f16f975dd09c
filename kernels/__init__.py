"""Pure JAX kernels on 2-D point sets (voxel grid, ICP, Scan Context, localizability, features).

Nothing of rtnav is imported here: this layer stands alone.
"""
