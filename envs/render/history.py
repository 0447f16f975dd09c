"""FrameHistory: the camera frames each row's VLA decisions see (NaVILA's 8-frame input).

Frames are captured every `interval_s` of sim time on a grid anchored at a row's first
capture since its last clear (t0, t0 + 0.5, t0 + 1.0, ...; a late push captures once and the
grid carries on). A decision shows `n_frames` frames, oldest first, the current one last:

  sampling "uniform" (default, NaVILA's own): 7 frames evenly spaced over every capture since
      the clear, indices floor(i (L - 1) / 7) for i = 0..6 of the L frames, then the current
      one; as NaVILA-Bench does, a history shorter than 8 is black-padded in front first (so
      all its frames are shown). The method's input (docs/method.md, "Protocol"): seven history
      frames, evenly spaced over captures every 0.5 s, plus the current one.
  sampling "recent": the last 8 captures (7 at 0.5 s spacing before the current one).

The history is cleared at the phase change (after the Outbound STOP, as NaVILA-Bench's
round-trip driver clears it) and at every episode reset: `clear(rows)`.

Memory: "uniform" must keep most of a leg's captures (frame k >= 1 can be dropped once
k < floor((L - 1) / 7), which never shows again), about 6/7 of them: a 100 s Return at 0.5 s
is ~170 frames, 130 MB a row at 512 x 512. "recent" keeps 8.

Typical use by a host loop at sim time t (seconds since the episode start):

    due = history.due(rows, t)                      # [b] bool
    frames = renderer.render(scene_ids[rows[due]], poses[rows[due]])
    history.push(rows[due], frames, t)
    ...
    images = history.stack(decision_rows)           # uint8 [d, H, 8, W, 3]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SAMPLINGS = ("uniform", "recent")


@dataclass(frozen=True)
class HistoryConfig:
    """How frames are captured and which of them a decision shows."""

    n_frames: int = 8  # frames per decision, history + current (docs/method.md)
    interval_s: float = 0.5  # capture period, sim seconds
    sampling: str = "uniform"  # "uniform" (NaVILA) or "recent"; see the module docstring
    tolerance_s: float = 1e-6  # a capture at t counts as due within this of its grid time

    def __post_init__(self):
        if self.n_frames < 1:
            raise ValueError(f"HistoryConfig.n_frames must be >= 1, got {self.n_frames}")
        if not self.interval_s > 0:
            raise ValueError(f"HistoryConfig.interval_s must be > 0, got {self.interval_s}")
        if self.sampling not in SAMPLINGS:
            raise ValueError(
                f"HistoryConfig.sampling must be one of {SAMPLINGS}, got {self.sampling!r}"
            )
        if not 0 <= self.tolerance_s < self.interval_s / 2:
            raise ValueError("HistoryConfig.tolerance_s must be in [0, interval_s / 2)")


def sample_indices(length: int, n_frames: int, sampling: str = "uniform") -> list[int]:
    """Indices (oldest first, ending with length - 1) of the frames shown out of `length`
    frames whose last is the current one; all of them when length <= n_frames."""
    if length <= n_frames:
        return list(range(length))
    if sampling == "recent":
        return list(range(length - n_frames, length))
    if sampling != "uniform":
        raise ValueError(f"sampling must be one of {SAMPLINGS}, got {sampling!r}")
    k = n_frames - 1
    return [(i * (length - 1)) // k for i in range(k)] + [length - 1]


class FrameHistory:
    """Per-row captured frames of a batch of `batch` rows. Frames are uint8 [H, W, 3]."""

    def __init__(self, batch: int, config: HistoryConfig = HistoryConfig()):
        if batch < 1:
            raise ValueError(f"FrameHistory needs batch >= 1, got {batch}")
        self.batch = batch
        self.config = config
        self.frame_shape: tuple[int, int, int] | None = None
        self._frames: list[dict[int, np.ndarray]] = [{} for _ in range(batch)]
        self._count = np.zeros(batch, np.int64)  # captures since the last clear
        self._dropped = np.ones(batch, np.int64)  # uniform: indices [1, this) are gone
        self._anchor = np.zeros(batch)  # time of the first capture since the clear
        self._next = np.full(batch, -np.inf)  # grid time of the next capture
        self._last = np.full(batch, -np.inf)  # time of the last capture

    def _rows(self, rows) -> np.ndarray:
        r = np.asarray(rows, dtype=np.int64).reshape(-1)
        if r.size and (r.min() < 0 or r.max() >= self.batch):
            raise ValueError(f"rows out of range [0, {self.batch}): {r.tolist()}")
        if len(np.unique(r)) != len(r):
            raise ValueError(f"rows repeat: {r.tolist()}")
        return r

    def _times(self, t_seconds, n: int) -> np.ndarray:
        t = np.broadcast_to(np.asarray(t_seconds, dtype=np.float64), (n,))
        if not np.all(np.isfinite(t)):
            raise ValueError("t_seconds: non-finite times")
        return t

    def due(self, rows, t_seconds) -> np.ndarray:
        """[b] bool: rows whose next capture falls due at sim time t_seconds (scalar or [b])."""
        r = self._rows(rows)
        t = self._times(t_seconds, len(r))
        return t >= self._next[r] - self.config.tolerance_s

    def count(self, rows) -> np.ndarray:
        """[b] int: captures of each row since its last clear."""
        return self._count[self._rows(rows)].copy()

    def held(self, rows) -> np.ndarray:
        """[b] int: frames each row keeps in memory (captures that may still be shown)."""
        return np.array([len(self._frames[int(r)]) for r in self._rows(rows)], np.int64)

    def push(self, rows, frames: np.ndarray, t_seconds) -> np.ndarray:
        """Offer each row's frame at sim time t_seconds (scalar or [b]); rows whose capture is
        due keep a copy of it, the others ignore it. frames: uint8 [b, H, W, 3].
        Returns [b] bool, the rows that captured."""
        r = self._rows(rows)
        frames = np.asarray(frames)
        if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
            raise ValueError(
                f"frames: expected uint8 [b, H, W, 3], got {frames.dtype} {frames.shape}"
            )
        if len(frames) != len(r):
            raise ValueError(f"{len(frames)} frames for {len(r)} rows")
        if len(r) and self.frame_shape is not None and frames.shape[1:] != self.frame_shape:
            raise ValueError(
                f"frames of shape {frames.shape[1:]}, the history holds {self.frame_shape}"
            )
        t = self._times(t_seconds, len(r))
        back = t < self._last[r]
        if np.any(back):
            i = int(np.flatnonzero(back)[0])
            raise ValueError(
                f"row {r[i]}: t={t[i]} s is before its last capture at {self._last[r[i]]} s; "
                "clear(rows) at an episode reset or phase change"
            )
        take = self.due(r, t)
        if len(r):
            self.frame_shape = tuple(frames.shape[1:])
        cfg = self.config
        for j in np.flatnonzero(take):
            row = int(r[j])
            if self._count[row] == 0:
                self._anchor[row] = t[j]
            n = int(self._count[row])
            self._frames[row][n] = frames[j].copy()
            self._count[row] = n + 1
            self._last[row] = t[j]
            steps = math.floor((t[j] - self._anchor[row] + cfg.tolerance_s) / cfg.interval_s)
            self._next[row] = self._anchor[row] + (steps + 1) * cfg.interval_s
            self._forget(row)
        return take

    def _forget(self, row: int) -> None:
        """Drop frames no later decision can show."""
        n, f, held = int(self._count[row]), self.config.n_frames, self._frames[row]
        if self.config.sampling == "recent":
            held.pop(n - 1 - f, None)
            return
        if f < 2:
            held.pop(n - 2, None)
            return
        # Later sequences are longer (L' >= n), and for i >= 1 floor(i (L' - 1) / (f - 1))
        # >= floor((n - 1) / (f - 1)): frames 1 .. that - 1 never show again (frame 0 does).
        keep_from = (n - 1) // (f - 1)
        for k in range(int(self._dropped[row]), keep_from):
            held.pop(k, None)
        self._dropped[row] = max(int(self._dropped[row]), keep_from)

    def clear(self, rows=None) -> None:
        """Forget the rows' frames (all rows when None); their next push captures at once."""
        r = np.arange(self.batch) if rows is None else self._rows(rows)
        for row in r:
            self._frames[int(row)] = {}
        self._count[r] = 0
        self._dropped[r] = 1
        self._next[r] = -np.inf
        self._last[r] = -np.inf

    def _shown(self, rows, current: np.ndarray | None) -> list[list[np.ndarray]]:
        """Each row's shown frames (references, not copies), oldest first."""
        r = self._rows(rows)
        if current is not None:
            current = np.asarray(current)
            if current.dtype != np.uint8 or current.shape[:1] != (len(r),) or current.ndim != 4:
                raise ValueError(
                    f"current: expected uint8 [{len(r)}, H, W, 3], "
                    f"got {current.dtype} {current.shape}"
                )
            if self.frame_shape is not None and current.shape[1:] != self.frame_shape:
                raise ValueError(
                    f"current frames of shape {current.shape[1:]}, "
                    f"the history holds {self.frame_shape}"
                )
        out = []
        for j, row in enumerate(r):
            n = int(self._count[row])
            length = n + (current is not None)
            if length == 0:
                raise ValueError(f"row {row} has no frames: push one (or pass current) first")
            out.append(
                [
                    self._frames[row][i] if i < n else current[j]
                    for i in sample_indices(length, self.config.n_frames, self.config.sampling)
                ]
            )
        return out

    def frames(self, rows, current: np.ndarray | None = None) -> list[np.ndarray]:
        """Each row's shown frames, unpadded: a list of b uint8 [F_r, H, W, 3], oldest first,
        F_r = min(n_frames, frames held). current: optional uint8 [b, H, W, 3] frames taken at
        the decision, shown last (and sampled over) without being stored; by default the
        last capture is the current frame."""
        return [np.stack(shown) for shown in self._shown(rows, current)]

    def stack(self, rows, current: np.ndarray | None = None) -> np.ndarray:
        """uint8 [b, H, n_frames, W, 3]: the shown frames side by side, oldest first, black
        frames in front of short histories (NaVILA-Bench's padding), the layout
        RemotePolicy.act_host takes as `images`. current: as in frames()."""
        per_row = self._shown(rows, current)
        f = self.config.n_frames
        h, w, _ = per_row[0][0].shape if per_row else (self.frame_shape or (0, 0, 3))
        out = np.empty((len(per_row), h, f, w, 3), np.uint8)
        for j, shown in enumerate(per_row):
            pad = f - len(shown)
            out[j, :, :pad] = 0
            for k, frame in enumerate(shown):
                out[j, :, pad + k] = frame
        return out
