"""Loading settings: a wrong value names its key, a TOML string is never read as a bool or a
number, the runner's sizes are checked, the file and the command line are merged before
anything is validated, and result JSON is strict (no bare NaN)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from rtnav import settings
from rtnav.evaluation.results import write_json


def _load(tmp_path, text, overrides=None):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return settings.load(path, overrides)


@pytest.mark.parametrize(
    "text, message",
    [
        ('[runner]\nbatch_episodes = "4"\n', "runner.batch_episodes must be int"),
        ("[runner]\nbatch_episodes = 0\n", "runner.batch_episodes must be an integer >= 1"),
        ("[runner]\nblock_chunks = -3\n", "runner.block_chunks must be an integer >= 1"),
        ("[interfaces.verifier]\nmax_defers = 2.5\n", "interfaces.verifier.max_defers must be int"),
        ('[lidar]\nrange_noise = "0.1"\n', "lidar.range_noise must be float"),
        ('[go2]\nlevel_sensor = "false"\n', "go2.level_sensor must be bool"),
        ("episodes = true\n", "episodes must be int"),
        ("configurations = 3\n", "configurations must be a list"),
        ('configurations = [true, "online"]\n', r"configurations\[0\] must be str, got True"),
        ('[remote]\nservers = ["a:1", 7]\n', r"remote.servers\[1\] must be str, got 7"),
        ("[go2]\npolicy_dir = 5\n", "go2.policy_dir must be str, got 5"),
        ("[go2.spec]\ntrunk_size = [0.3, 0.1]\n", "go2.spec.trunk_size must be a list of 3"),
        ('[go2.spec]\ntrunk_spheres = [[0.1, "r"]]\n', r"trunk_spheres\[0\]\[1\] must be float"),
    ],
)
def test_a_wrong_value_names_its_key(tmp_path, text, message):
    with pytest.raises(ValueError, match=message):
        _load(tmp_path, text)


def test_file_and_command_line_are_merged_before_validation(tmp_path):
    # The file asks for the remote policy, the command line gives its servers.
    s = _load(tmp_path, 'policy = "remote"\n', {"remote": {"servers": ["localhost:9"]}})
    assert s.policy == "remote" and s.remote.servers == ("localhost:9",)
    s = _load(tmp_path, "episodes = 64\n[runner]\nbatch_episodes = 8\n", {"episodes": 4})
    assert s.episodes == 4 and s.runner.batch_episodes == 8
    assert _load(tmp_path, "[protocol]\nreturn_budget_s = 120\n").protocol.return_budget_s == 120.0


def test_a_missing_settings_file_is_a_one_line_error(tmp_path):
    with pytest.raises(ValueError, match="cannot read the settings file"):
        settings.load(tmp_path / "nope.toml")


def test_list_elements_are_typed_as_annotated(tmp_path):
    s = _load(tmp_path, "[go2.spec]\ntrunk_spheres = [[0.1, 2]]\ntrunk_size = [1, 2, 3]\n")
    assert s.go2.spec.trunk_spheres == ((0.1, 2.0),) and s.go2.spec.trunk_size == (1.0, 2.0, 3.0)
    assert all(type(x) is float for x in s.go2.spec.trunk_size)
    assert _load(tmp_path, 'configurations = ["online"]\n').configurations == ("online",)


def test_a_file_that_is_not_utf8_is_named(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes('family = "caf\u00e9"\n'.encode("latin-1"))
    with pytest.raises(ValueError, match="not a UTF-8 text file") as err:
        settings.load(path)
    assert str(err.value).startswith(str(path)) and "\n" not in str(err.value)


def test_result_json_is_strict(tmp_path):
    path = tmp_path / "summary.json"
    write_json(
        path, {"sr": float("nan"), "rows": [1.0, math.inf, np.float32(0.5)], "n": np.int64(3)}
    )

    def refuse(token):
        raise AssertionError(f"non-standard JSON token {token}")

    back = json.loads(path.read_text(), parse_constant=refuse)
    assert back == {"sr": None, "rows": [1.0, None, 0.5], "n": 3}


def test_resolved_settings_load_back_unchanged():
    """A run's resolved settings (to_dict, what config.json and a Ray worker's spec hold) load
    back to the same settings, optional settings left unset (None) included."""
    from rtnav import settings as settings_mod

    s = settings_mod.EvalSettings()
    assert s.lidar.first_beam_deg is None  # an optional setting the dict holds as None
    assert settings_mod.load(None, s.to_dict()) == s


def test_the_study_ablation_settings_load_and_scale_the_fitted_noise():
    """examples/ablations/*.toml are valid settings files; the drift ablation is three times
    the kinematic body's fitted noise, the STOP ablations zero and twice the surrogate's
    fitted STOP errors (docs/study_plan.md)."""
    from pathlib import Path

    from rtnav import settings as settings_mod

    folder = Path(__file__).resolve().parents[2] / "examples" / "ablations"
    files = sorted(folder.glob("*.toml"))
    assert files
    for path in files:
        settings_mod.load(path)
    drift = settings_mod.load(folder / "kinematic_drift_x3.toml").kinematic
    fitted = settings_mod.EvalSettings().kinematic
    for key in ("gain_noise", "lin_noise", "yaw_noise"):
        assert getattr(drift, key) == pytest.approx(3 * getattr(fitted, key), rel=1e-9)
    from rtnav.policies.surrogate_params import SurrogateParams

    shipped = SurrogateParams.load()
    double = settings_mod.load(folder / "surrogate_stop_errors_x2.toml").surrogate
    none = settings_mod.load(folder / "surrogate_no_stop_errors.toml").surrogate
    for key in ("premature_stop_hazard", "missed_stop_prob"):
        assert getattr(double, key) == pytest.approx(2 * getattr(shipped, key), rel=1e-12)
        assert getattr(none, key) == 0.0
    turn = settings_mod.load(folder / "confirm_turn_180.toml").protocol.confirm_turn_deg
    assert turn == 180.0 != settings_mod.EvalSettings().protocol.confirm_turn_deg
