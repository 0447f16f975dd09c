"""The kinematic body's lag and noise defaults come from the committed calibration file, which
holds a fit to the trained Go2; bad files are refused with one line; the calibrate command
writes the file only from the learned policy."""

from __future__ import annotations

import dataclasses
import json

import pytest

from rtnav.envs.bodies import kinematic_calibration as kc
from rtnav.envs.bodies.kinematic import KinematicConfig


def test_kinematic_defaults_are_the_fit_on_file():
    record = json.loads(kc.PATH.read_text())
    defaults = {f.name: f.default for f in dataclasses.fields(KinematicConfig)}
    for name in kc.FIELDS:
        assert defaults[name] == record["fit"][name]
    # A fit to the learned policy, with the command that wrote it.
    assert record["controller"] == "policy" and record["policy_step"] > 0
    assert record["command"].startswith("rtnav locomotion calibrate") and not record["warnings"]
    assert kc.FIT.policy_step == record["policy_step"]


def _record(**fit):
    base = {"lag": 0.05, "gain_noise": 0.04, "lin_noise": 0.03, "yaw_noise": 0.02}
    return {"fit": {**base, **fit}, "policy_step": 7}


@pytest.mark.parametrize(
    ("fit", "match"),
    [
        ({"lag": 0.0}, "fit.lag must be > 0"),
        ({"gain_noise": -0.1}, "fit.gain_noise must be >= 0"),
        ({"lin_noise": "0.1"}, "fit.lin_noise must be a finite number"),
        ({"yaw_noise": float("nan")}, "fit.yaw_noise must be a finite number"),
        ({"lag": None}, "fit.lag must be a finite number"),
    ],
)
def test_a_bad_fit_is_refused_naming_the_field(tmp_path, fit, match):
    path = tmp_path / "cal.json"
    path.write_text(json.dumps(_record(**fit)))
    with pytest.raises(ValueError, match=match):
        kc.load(path)


def test_missing_or_unreadable_files_are_one_line_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="--write-defaults"):
        kc.load(tmp_path / "absent.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="not a kinematic calibration file"):
        kc.load(tmp_path / "bad.json")


def test_write_keeps_the_old_file_when_the_new_fit_is_bad(tmp_path):
    path = tmp_path / "cal.json"
    kc.write(_record(), path)
    assert kc.load(path).lag == 0.05 and kc.load(path).policy_step == 7
    with pytest.raises(ValueError):
        kc.write(_record(lag=-1.0), path)
    assert kc.load(path).lag == 0.05
    assert [p.name for p in tmp_path.iterdir()] == ["cal.json"]


def test_record_of_keeps_the_fit_and_the_measurement():
    result = {
        "controller": "policy",
        "policy_step": 3,
        "warnings": [],
        "fitted_kinematic_config": {"lag": 0.1, "gain_noise": 0.2, "lin_noise": 0.3,
                                    "yaw_noise": 0.4},
        "rows": 2,
    }  # fmt: skip
    rec = kc.record_of(result, "rtnav locomotion calibrate --write-defaults", "p", {"x": 1})
    assert rec["fit"] == result["fitted_kinematic_config"] and rec["policy_step"] == 3
    assert rec["measurement"] == {k: v for k, v in result.items() if k != "fitted_kinematic_config"}
    assert rec["environment"] == {"x": 1}


def test_write_defaults_needs_the_learned_policy():
    from typer.testing import CliRunner

    from rtnav.cli.locomotion_cmd import app

    result = CliRunner().invoke(app, ["calibrate", "--controller", "gait", "--write-defaults"])
    assert result.exit_code == 2 and "learned policy" in result.output
