"""Write a reliability checkpoint (orbax); `rtnav.reliability.checkpoint.load_reliability` reads it.

Layout (one orbax composite checkpoint directory):
  state/   the array tree: trees (feature, threshold, nan_right, leaf, base) or MLP
           parameters and normaliser (mean, scale, missing); Platt (slope, intercept)
  meta/    JSON: format and its version, feature schema (names, version, fingerprint), model
           kind and shape, SHA-256 digest of the arrays, and `extra` (the training run's
           resolved config)
"""

from __future__ import annotations

import shutil
from pathlib import Path

from rtnav.reliability.checkpoint import checkpoint_meta, checkpoint_tree
from rtnav.reliability.learned import LearnedReliability


def save_checkpoint(
    path: str | Path, model: LearnedReliability, extra: dict | None = None, overwrite: bool = False
) -> Path:
    """Save model at path (a directory orbax creates atomically). ValueError if it exists and
    not overwrite."""
    import orbax.checkpoint as ocp

    path = Path(path).absolute()
    if path.exists():
        if not overwrite:
            raise ValueError(f"checkpoint {str(path)!r} already exists")
        shutil.rmtree(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tree = checkpoint_tree(model)
    meta = checkpoint_meta(model, extra)
    with ocp.Checkpointer(ocp.CompositeCheckpointHandler()) as ckptr:
        ckptr.save(
            path,
            args=ocp.args.Composite(
                state=ocp.args.StandardSave(tree), meta=ocp.args.JsonSave(meta)
            ),
        )
    return path


__all__ = ["save_checkpoint"]
