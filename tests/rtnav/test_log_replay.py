"""End to end: a short CARMEN log made from a simulated scene (boxes, the independent NumPy
ray caster of the env tests, the log beam convention) replayed as a route, against the
trajectory the log was written from; the reliability-model hook; the CLI."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from rtnav.cli.logs_cmd import LOG_MODEL
from rtnav.cli.main import app
from rtnav.envs.lidar_logs.carmen_write import write_carmen
from rtnav.envs.lidar_logs.drift import DriftConfig
from rtnav.envs.lidar_logs.revisits import OBLIQUE, REVERSE, SAME
from rtnav.kernels import pose2d
from rtnav.logs.replay import DEFAULT_REPLAY, candidate_window, feature_names, replay_log
from rtnav.logs.summary import summarise
from rtnav.reliability import calibration_metrics as cm
from rtnav.reliability.guard import HeuristicReliability, column
from rtnav.tracking.tracker_config import DEFAULT_TRACKER
from rtnav.tracking.tracker_features import decision_names
from tests.envs.ray_reference import ray_boxes

STEP = 0.5  # m between scans
DT = 2.5  # s between scans: a 24 m lap takes 120 s, so a lap later is >= 60 s later
CORNERS = np.array([[3.0, 3.0], [11.0, 3.0], [11.0, 7.0], [3.0, 7.0]])
NO_RETURN = 81.83


def _boxes() -> np.ndarray:
    """[G, 6] (cx, cy, hx, hy, yaw, h): a 14 x 10 m room, clutter inside and outside the loop
    (>= 0.6 m from it), no symmetry."""
    t, h = 0.1, 2.0
    walls = [[0, 5, t, 5, 0, h], [14, 5, t, 5, 0, h], [7, 0, 7, t, 0, h], [7, 10, 7, t, 0, h]]
    clutter = [
        [6.0, 5.0, 1.2, 0.4, 0.3, h], [9.6, 4.4, 0.3, 0.3, 0.0, h], [4.3, 5.8, 0.4, 0.2, 1.0, h],
        [1.2, 4.0, 0.4, 0.9, 0.0, h], [7.5, 1.2, 1.4, 0.3, 0.0, h], [12.9, 5.5, 0.3, 0.7, 0.5, h],
        [9.0, 8.9, 0.7, 0.4, 0.2, h], [4.0, 9.0, 0.3, 0.3, 0.0, h], [1.0, 1.0, 0.3, 0.3, 0.7, h],
        [12.8, 1.3, 0.5, 0.2, -0.4, h], [1.3, 8.6, 0.2, 0.6, 0.0, h],
    ]  # fmt: skip
    return np.asarray(walls + clutter, np.float64)


def _lap(reverse: bool) -> np.ndarray:
    """[48, 3] poses every 0.5 m around the rectangle (heading along the segment)."""
    c = CORNERS[::-1] if reverse else CORNERS
    out = []
    for a, b in zip(c, np.roll(c, -1, axis=0), strict=True):
        n = int(round(np.hypot(*(b - a)) / STEP))
        yaw = np.arctan2(*(b - a)[::-1])
        for k in range(n):
            out.append([*(a + (b - a) * k / n), yaw])
    return np.asarray(out)


def trajectory(laps=("fwd", "fwd", "rev")) -> tuple[np.ndarray, np.ndarray]:
    """Poses [N, 3] of the laps in order and the lap of each scan [N]."""
    parts = [_lap(lap == "rev") for lap in laps]
    return np.concatenate(parts), np.concatenate([np.full(len(p), i) for i, p in enumerate(parts)])


def cast(pose: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """[N, 180] ranges at -90 + i deg (CCW) from each pose, 1 cm noise, rounded to 1 cm."""
    a = np.deg2rad(-90.0 + np.arange(180))
    out = np.empty((len(pose), 180))
    for i, (x, y, yaw) in enumerate(pose):
        d = np.stack([np.cos(yaw + a), np.sin(yaw + a), np.zeros_like(a)], axis=-1)
        r = ray_boxes(np.tile([x, y, 0.3], (180, 1)), d, _boxes())
        r = np.where(r > 0, r + rng.normal(0, 0.01, 180), NO_RETURN)
        out[i] = np.where(r > 20.0, NO_RETURN, np.round(r, 2))
    return out


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory):
    pose, lap = trajectory()
    path = tmp_path_factory.mktemp("logs") / "sim-corrected.log.gz"
    ranges = cast(pose, np.random.default_rng(0))
    write_carmen(path, ranges, pose, timestamp=DT * np.arange(len(pose)))
    return path, pose, lap


EXACT = replace(DEFAULT_REPLAY, drift=DriftConfig(scale=0.0), window="sequence")


@pytest.fixture(scope="module")
def exact(sim_log):
    return replay_log(sim_log[0], EXACT)


def test_anchors_and_revisits_follow_the_written_trajectory(exact, sim_log):
    _, pose, lap = sim_log
    # Scans 0.5 m apart: an anchor every second scan (1.0 m of path).
    np.testing.assert_array_equal(exact.anchor_scan, np.arange(0, len(pose), 2))
    assert exact.clock == "timestamps" and exact.odometry_source == "random_walk"
    rev = exact.revisits
    d = dict(zip(rev.scan.tolist(), rev.direction.tolist(), strict=True))
    # In lap 1 only its last scans, back within 1 m of the start >= 60 s later, are revisits.
    near_start = np.hypot(*(pose[:, :2] - pose[0, :2]).T) <= 1.0 + 1e-9
    first = set(np.nonzero(lap == 0)[0])
    assert first & set(d) == first & set(
        np.nonzero(near_start & (DT * np.arange(len(pose)) >= 60))[0]
    )
    assert set(np.nonzero(lap >= 1)[0]) <= set(d)  # every later scan revisits lap 1
    lap2 = [d[s] for s in np.nonzero(lap == 1)[0]]
    # Same direction, but for a scan halfway between the start anchor and the one before it.
    assert REVERSE not in lap2 and lap2.count(SAME) >= len(lap2) - 1
    lap3 = [d[s] for s in np.nonzero(lap == 2)[0]]
    assert SAME not in lap3 and lap3.count(REVERSE) >= 0.85 * len(lap3)
    assert set(lap3) <= {REVERSE, OBLIQUE}  # turns at corners make a few oblique


def test_same_direction_revisits_relocalise_to_the_truth(exact, sim_log):
    _, pose, _ = sim_log
    same = exact.revisits.direction == SAME
    assert exact.success[same].all()
    assert exact.error_t[same].max() < 0.1 and np.rad2deg(exact.error_r[same].max()) < 1.0
    # The reported error is the robot pose in the chosen anchor's frame against the written
    # poses, recomputed here with the JAX pose helpers.
    anchor_pose = pose[exact.anchor_scan[exact.chosen]]
    truth = np.asarray(pose2d.compose(pose2d.invert(pose[exact.revisits.scan]), anchor_pose))
    np.testing.assert_allclose(exact.truth, truth, atol=1e-5)
    est_robot = np.asarray(pose2d.invert(exact.estimate))
    true_robot = np.asarray(pose2d.invert(truth))
    np.testing.assert_allclose(
        exact.error_t, np.hypot(*(est_robot[:, :2] - true_robot[:, :2]).T), atol=1e-4
    )
    # An exact prior: the window always holds an anchor of the revisit; the prior is the truth.
    assert exact.window_hit.all() and exact.ref_prior_error_t.max() < 1e-4
    assert (exact.success == (exact.relocalised & exact.correct)).all()
    # Correct relocalisations give good labels where the target's bearing is defined (the
    # target is 1 m further along the chosen anchor; a scan standing on the target anchor
    # itself, its chosen anchor the one before, has a bearing of a zero vector).
    defined = np.hypot(*exact.target_truth[:, :2].T) > 0.2
    assert defined[exact.success].mean() > 0.9
    assert exact.labels[exact.success & defined].all()


def test_drift_moves_the_prior_not_the_revisits(exact, sim_log):
    drifted = replay_log(sim_log[0], replace(EXACT, drift=DriftConfig(scale=2.0)))
    np.testing.assert_array_equal(drifted.revisits.scan, exact.revisits.scan)
    assert np.median(drifted.ref_prior_error_t) > 0.05
    # The prior is the odometry's relative pose: its error against the truth, recomputed.
    _, pose, _ = sim_log
    scan, ref = drifted.revisits.scan, drifted.anchor_scan[drifted.revisits.anchor]
    odo = drifted.odometry
    prior = np.asarray(pose2d.compose(pose2d.invert(odo[scan]), odo[ref]))
    truth = np.asarray(pose2d.compose(pose2d.invert(pose[scan]), pose[ref]))
    err = np.hypot(*(np.asarray(pose2d.invert(prior))[:, :2]
                     - np.asarray(pose2d.invert(truth))[:, :2]).T)  # fmt: skip
    np.testing.assert_allclose(drifted.ref_prior_error_t, err, atol=1e-4)


class ConfidenceModel:
    """Returns the relocalisation confidence as all three reliabilities."""

    name = "confidence"

    def score(self, features, names):
        c = column(features, names, "reloc_confidence")
        return np.stack([c, c, c], axis=-1)


def test_summary_and_model_hook(exact):
    names = feature_names(DEFAULT_TRACKER)
    assert names[: len(decision_names(DEFAULT_TRACKER))] == decision_names(DEFAULT_TRACKER)
    np.testing.assert_allclose(exact.features[:, names.index("reloc_confidence")], exact.confidence)
    s = summarise(exact, {"conf": ConfidenceModel(), "heuristic": HeuristicReliability()})
    json.dumps(s, allow_nan=False)  # strict JSON
    same = s["directions"]["same"]
    assert same["revisits"] == int(np.sum(exact.revisits.direction == SAME))
    assert same["success_rate"] == 1.0
    allr = s["directions"]["all"]
    expect = cm.auroc(exact.confidence, exact.labels[:, 1])
    got = allr["models"]["conf"]["bearing"]["raw"]["auroc"]
    assert (got is None and np.isnan(expect)) or got == pytest.approx(expect)
    assert allr["confidence"]["raw"]["brier"] == pytest.approx(
        cm.brier(exact.confidence, exact.correct)
    )
    for head in ("pose", "bearing", "distance"):
        assert allr["models"]["heuristic"][head]["raw"]["n"] == len(exact.revisits)
    assert s["model_names"] == {"conf": "confidence", "heuristic": "heuristic_standin"}


def test_cli_replay_and_info(tmp_path, sim_log, exact):
    log = sim_log[0]
    runner = CliRunner()
    out = tmp_path / "out"
    res = runner.invoke(
        app, ["logs", "replay", str(log), "--out", str(out), "--drift-scale", "0",
              "--window", "sequence", "--no-log-model", "--no-progress"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "same" in res.output and "success 100.0%" in res.output
    name = "sim-corrected"
    for f in ("_summary.json", "_config.json", "_revisits.parquet", ".png"):
        assert (out / f"{name}{f}").is_file()
    summary = json.loads((out / f"{name}_summary.json").read_text())
    assert summary == summarise(exact, {"heuristic_standin": HeuristicReliability()}) | {
        "seconds": summary["seconds"]
    }
    assert json.loads((out / f"{name}_config.json").read_text())["drift"]["scale"] == 0.0
    # By default the bundled simulated-log model is scored beside the stand-in.
    res = runner.invoke(
        app, ["logs", "replay", str(log), "--out", str(tmp_path / "with_model"), "--drift-scale",
              "0", "--window", "sequence", "--no-progress"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    names = json.loads((tmp_path / "with_model" / f"{name}_summary.json").read_text())
    assert names["model_names"] == {
        "heuristic_standin": "heuristic_standin",
        LOG_MODEL: "learned_trees",
    }
    res = runner.invoke(app, ["logs", "info", str(log)])
    assert res.exit_code == 0 and f"{len(sim_log[1])} scans x 180 readings" in res.output
    bad = tmp_path / "bad.log"
    bad.write_text("FLASER 2 1 2 0 0 0 0 0 0 1 h 1\nFLASER 2 1 0 0 0 0 0 0 1 h 1\n")
    res = runner.invoke(app, ["logs", "replay", str(bad), "--out", str(out)])
    assert res.exit_code == 2 and f"{bad}:2:" in res.output


def test_load_model_specs():
    from rtnav.logs.outputs import load_model

    assert isinstance(load_model("heuristic"), HeuristicReliability)
    assert isinstance(
        load_model("rtnav.reliability.guard:HeuristicReliability"), HeuristicReliability
    )
    assert load_model("tests.rtnav.test_log_replay:ConfidenceModel").name == "confidence"
    with pytest.raises(ValueError, match="module:attribute"):
        load_model("no_colon")


def test_nearest_window_is_the_closest_eligible_anchors():
    rng = np.random.default_rng(4)
    n, k = 60, 20
    odometry = np.concatenate([rng.uniform(0, 6, (n, 2)), np.zeros((n, 1))], axis=1)
    clock = np.arange(n) * 10.0
    anchor_scan = np.sort(rng.choice(n, k, replace=False))
    scans = np.array([n - 1, n - 3, anchor_scan[3] + 6])
    cfg = replace(DEFAULT_REPLAY, window="nearest", nearest=5)
    win = candidate_window(odometry, clock, anchor_scan, scans, cfg)
    assert win.shape == (3, 5)
    for r, s in enumerate(scans):  # brute force: eligible anchors by distance
        ok = [a for a in range(k) if clock[anchor_scan[a]] <= clock[s] - cfg.revisits.min_gap_s]
        d = [np.hypot(*(odometry[s, :2] - odometry[anchor_scan[a], :2])) for a in ok]
        want = [ok[i] for i in np.argsort(d, kind="stable")[:5]]
        want += [-1] * (5 - len(want))
        assert win[r].tolist() == want
    assert (win[2] == -1).sum() == 5 - sum(clock[anchor_scan] <= clock[scans[2]] - 60.0)
    with pytest.raises(ValueError, match="window"):
        replace(DEFAULT_REPLAY, window="spiral")
    with pytest.raises(ValueError, match="nearest"):
        replace(DEFAULT_REPLAY, nearest=0)


def test_nearest_window_replay_relocalises_and_targets_a_neighbour(exact, sim_log):
    prior_only = replace(EXACT.relocalisation, candidates="prior")  # the window alone
    near = replay_log(
        sim_log[0], replace(EXACT, window="nearest", nearest=5, relocalisation=prior_only)
    )
    assert near.window.shape[1] == 5 and near.window_hit.all()
    same = near.revisits.direction == SAME
    assert near.success[same].mean() >= exact.success[same].mean() - 0.05
    # The target is the chosen anchor's predecessor or successor in recording order (or the
    # chosen one at the route's ends), as in the sequence window.
    step = near.target - near.chosen
    assert np.isin(step, [-1, 0, 1]).all()
    ends = (near.chosen == 0) | (near.chosen == len(near.anchor_scan) - 1)
    assert (step[~ends] != 0).all()


def test_history_columns_are_exactly_the_undefined_ones(exact):
    """history_columns() names the decision columns a replayed attempt leaves NaN, and only
    those (so a model trained without them sees fully defined inputs on a log)."""
    from rtnav.logs.replay import history_columns

    names = list(exact.feature_names)
    hist = set(history_columns())
    nan_cols = {n for i, n in enumerate(names) if np.isnan(exact.features[:, i]).all()}
    assert nan_cols == hist
    defined = [i for i, n in enumerate(names) if n not in hist]
    assert np.isfinite(exact.features[:, defined]).all()
