"""RgbFrames: the runner's frame provider (Engine.frames) for host policies that need RGB.

It follows the provider protocol of rtnav.evaluation.runner: `start_leg(scene_ids, scenes, leg)` at
the start of every leg, `capture(rows, pose, t_seconds)` each chunk for active rows that do not
decide, and `frames(rows, pose, t_seconds, phase_changed_rows) -> images` (the object itself
is callable as that) for the deciding rows. Times are sim seconds since the leg's start.

Each leg starts a fresh FrameHistory (so the history is cleared at the phase change, the
Return's start, as NaVILA-Bench clears it after the Outbound STOP); rows in
phase_changed_rows are cleared again before their frame. A row is rendered only when its
capture is due (every 0.5 s of sim time) or when it decides off that grid (then the frame
shown as current is drawn but not stored). Render contexts are built for a leg's scenes at
its start, and those of scenes no longer used are freed.

    engine.frames = RgbFrames(CameraConfig(), HistoryConfig())
    images = engine.frames(rows, pose, t, changed)  # uint8 [b, H, 8, W, 3], RemotePolicy's
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from rtnav.envs.render.camera import CameraConfig
from rtnav.envs.render.history import FrameHistory, HistoryConfig
from rtnav.envs.render.renderer import FrameRenderer
from rtnav.envs.scenes.scene import Scene


class RgbFrames:
    """Renders each row's view and keeps its frame history across a leg."""

    def __init__(self, camera: CameraConfig | None = None, history: HistoryConfig | None = None):
        self.camera = CameraConfig() if camera is None else camera
        self.history_config = HistoryConfig() if history is None else history
        self.renderer: FrameRenderer | None = None
        self.history: FrameHistory | None = None
        self._scene_ids: np.ndarray | None = None

    def start_leg(self, scene_ids, scenes: Mapping[int, Scene], leg: int) -> None:
        """A new leg of B rows (row i in scene scene_ids[i]): fresh histories for all rows."""
        ids = np.asarray(scene_ids, dtype=np.int64).reshape(-1)
        needed = {int(s) for s in np.unique(ids)}
        missing = needed - set(int(k) for k in scenes)
        if missing:
            raise ValueError(f"start_leg: no scene given for scene ids {sorted(missing)}")
        if self.renderer is None:
            self.renderer = FrameRenderer({s: scenes[s] for s in needed}, self.camera)
        else:
            for s in set(self.renderer.scene_ids) - needed:
                self.renderer.remove_scene(s)
            for s in needed - set(self.renderer.scene_ids):
                self.renderer.add_scene(s, scenes[s])
        self._scene_ids = ids
        self.history = FrameHistory(len(ids), self.history_config)

    def _check(self):
        if self.history is None:
            raise RuntimeError("RgbFrames: call start_leg(scene_ids, scenes, leg) first")

    def _capture(self, rows: np.ndarray, pose: np.ndarray, t_seconds) -> np.ndarray:
        """Render and store the rows whose capture is due; returns the [b] due mask."""
        due = self.history.due(rows, t_seconds)
        if due.any():
            t = np.broadcast_to(np.asarray(t_seconds, np.float64), rows.shape)[due]
            frames = self.renderer.render(self._scene_ids[rows[due]], pose[due])
            self.history.push(rows[due], frames, t)
        return due

    def capture(self, rows, pose, t_seconds) -> None:
        """Keep the frames of rows that do not decide now (pose [b, 3] true x, y, yaw)."""
        self._check()
        rows = np.asarray(rows, dtype=np.int64).reshape(-1)
        self._capture(rows, np.asarray(pose, np.float64).reshape(len(rows), 3), t_seconds)

    def __call__(self, rows, pose, t_seconds, phase_changed_rows=()) -> np.ndarray:
        """uint8 [b, H, n_frames, W, 3] of the deciding rows: their history, oldest first,
        the current frame last, black in front of short histories."""
        self._check()
        rows = np.asarray(rows, dtype=np.int64).reshape(-1)
        pose = np.asarray(pose, np.float64).reshape(len(rows), 3)
        changed = np.asarray(phase_changed_rows, dtype=np.int64).reshape(-1)
        if changed.size:
            self.history.clear(changed)
        due = self._capture(rows, pose, t_seconds)
        cfg = self.camera
        out = np.empty(
            (len(rows), cfg.height, self.history_config.n_frames, cfg.width, 3), np.uint8
        )
        if due.any():
            out[due] = self.history.stack(rows[due])
        if not due.all():  # deciding off the capture grid: draw the current frame only
            current = self.renderer.render(self._scene_ids[rows[~due]], pose[~due])
            out[~due] = self.history.stack(rows[~due], current=current)
        return out

    frames = __call__

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None
        self.history = None
