"""Paper defaults of the batched 2-D ICP (docs/method.md, "Registration and route state")."""

from __future__ import annotations

from dataclasses import dataclass

NN_METHODS = ("auto", "stream", "dense", "pallas")


def resolve_nn_method(method: str) -> str:
    """The formulation "auto" stands for on the current default backend."""
    if method != "auto":
        return method
    import jax

    return "pallas" if jax.default_backend() == "gpu" else "stream"


@dataclass(frozen=True)
class ICPConfig:
    """Point-to-point SE(2) ICP, anchor (source) onto the current scan (target)."""

    max_iterations: int = 16
    """Cap on closed-form pose updates per seed (paper: 16)."""
    max_correspondence: float = 0.45
    """Correspondence radius in metres (paper: 0.45 m); also the residual scale of the score."""
    min_correspondences: int = 3
    """A seed stops (not converged) when fewer inliers than this remain to solve a pose."""
    tol_translation: float = 1e-6
    """Converged when an update moves the pose by at most this (metres) ..."""
    tol_rotation: float = 1e-6
    """... and at most this (radians)."""
    basin_translation: float = 0.35
    """Seeds whose final poses lie within this (metres) ..."""
    basin_rotation_deg: float = 20.0
    """... and within this yaw (degrees) of a basin's leader join that basin (paper)."""
    multimodal_ratio: float = 0.85
    """High-confidence multimodal: second/best basin score >= this ..."""
    multimodal_translation: float = 0.75
    """... and the two basins differ by >= this (metres) ..."""
    multimodal_rotation_deg: float = 45.0
    """... or by >= this yaw (degrees)."""
    confidence_gain: float = 1.5
    """Confidence = min(1, overlap * max(0, 1 - median/radius) * gain) (paper: 1.5)."""
    top_basins: int = 4
    """Basins whose statistics are reported per candidate (paper: top 4)."""
    nn_method: str = "auto"
    """Exact nearest-neighbour formulation: "stream" or "dense" (`nearest.py`, XLA), "pallas"
    (`nearest_pallas.py`, one kernel; the GPU formulation, interpreted elsewhere), or "auto":
    "pallas" when the default backend is a GPU, else "stream" (the fastest measured on each)."""
    nn_block: int = 32
    """Targets per unrolled step of the "stream" search (speed only, results identical)."""
    nn_chunk: int = 16
    """Anchor points per step of the "stream" search over the valid prefix (speed only)."""
    nn_query_block: int = 64
    """Anchor points per program of the "pallas" search (speed only; the GPU sweep is in
    benchmarks/results/icp_gpu_tiles.json)."""
    nn_target_tile: int = 32
    """Scan points per inner tile of the "pallas" search (speed only)."""
    nn_warps: int = 4
    """GPU warps per program of the "pallas" search (speed only)."""
    max_queries_per_chunk: int = 1 << 21
    """Bound on B*C*S*P query points processed at once; larger batches run in row chunks."""

    def __post_init__(self) -> None:
        if self.max_iterations < 0:
            raise ValueError(f"max_iterations must be >= 0, got {self.max_iterations}")
        if not self.max_correspondence > 0:
            raise ValueError(f"max_correspondence must be > 0, got {self.max_correspondence}")
        if self.min_correspondences < 2:
            raise ValueError(f"min_correspondences must be >= 2, got {self.min_correspondences}")
        if self.top_basins < 2:
            raise ValueError(f"top_basins must be >= 2, got {self.top_basins}")
        if self.nn_method not in NN_METHODS:
            raise ValueError(f"nn_method must be one of {NN_METHODS}, got {self.nn_method!r}")
        if self.nn_block < 1:
            raise ValueError(f"nn_block must be >= 1, got {self.nn_block}")
        if self.nn_chunk < 1:
            raise ValueError(f"nn_chunk must be >= 1, got {self.nn_chunk}")
        for name in ("nn_query_block", "nn_target_tile", "nn_warps"):
            v = getattr(self, name)
            if v < 1 or v & (v - 1):
                raise ValueError(f"{name} must be a power of two, got {v}")
        if self.max_queries_per_chunk < 1:
            n = self.max_queries_per_chunk
            raise ValueError(f"max_queries_per_chunk must be >= 1, got {n}")
