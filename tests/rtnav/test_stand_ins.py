"""Every stand-in named where results are read (issue 29): the Go2 body never swaps in the trot
controller unasked, the online rows never fall back to the heuristic reliability stand-in, and
Table I, summary.json, config.json and REPORT.md name the policy, body, controller and
reliability model that ran and mark the values that were fitted, not predicted."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from rtnav import build, settings
from rtnav.envs.bodies.go2_body import Go2Body, Go2Config
from rtnav.evaluation import table1
from rtnav.reliability import checkpoint
from rtnav.reliability.checkpoint import CheckpointError
from rtnav.reliability.guard import HeuristicReliability


def _cells(line: str) -> list[str]:
    """The cells of one Markdown table line (an escaped `\\|` stays inside its cell)."""
    assert line.startswith("|") and line.endswith("|"), line
    return re.split(r"(?<!\\)\|", line)[1:-1]


def assert_tables_render(text: str) -> int:
    """Every Markdown table in text has as many cells in every row as in its header, and a
    rule line under the header; returns the number of tables."""
    tables, block = [], []
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            block.append(line)
        elif block:
            tables.append(block)
            block = []
    for t in tables:
        width = len(_cells(t[0]))
        assert re.fullmatch(r"\|(---\|)+", t[1]) and len(_cells(t[1])) == width, t[:2]
        for line in t[2:]:
            assert len(_cells(line)) == width, (t[0], line)
    return len(tables)


def _eval_cli(args: list[str], timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rtnav.cli.main", "eval", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _one_error_line(proc: subprocess.CompletedProcess) -> str:
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("rtnav: error:")]
    assert len(lines) == 1, proc.stderr
    return lines[0]


# ---------------------------------------------------------------- the Go2 body's controller


def test_go2_body_walks_its_trained_policy_unless_the_gait_is_named(tmp_path):
    assert Go2Config().controller == "policy"
    with pytest.raises(ValueError, match="controller"):
        Go2Body(Go2Config(controller="auto"))  # no longer a choice: no silent fallback
    none = str(tmp_path / "none")
    with pytest.raises(FileNotFoundError, match="rtnav locomotion train"):
        Go2Body(Go2Config(policy_dir=none))
    s = settings.load(None, {"body": "go2", "go2": {"policy_dir": none}})
    with pytest.raises(FileNotFoundError, match='controller = "gait"'):
        build.make_body(s)
    # Named, the trot controller runs (without any policy) and says so.
    s = settings.load(None, {"body": "go2", "go2": {"policy_dir": none, "controller": "gait"}})
    body = build.make_body(s)
    assert isinstance(body, Go2Body) and body.controller == "gait" and body.policy is None
    ran = build.stand_ins(
        s, build.describe_policy(build.make_policy("oracle_expert")), body, HeuristicReliability()
    )
    assert ran["body"] == {
        "name": "go2", "controller": "gait", "description": body.description,
    }  # fmt: skip
    assert "trot controller" in body.description and "stand-in" in body.description
    assert "controller: gait" in table1.format_table([], ran)


def test_eval_go2_without_a_policy_exits_2_with_one_line(tmp_path):
    config = tmp_path / "go2.toml"
    config.write_text(f'body = "go2"\n[go2]\npolicy_dir = "{tmp_path / "none"}"\n')
    out = tmp_path / "run"
    line = _one_error_line(_eval_cli(["--config", str(config), "--out", str(out)]))
    assert "trained locomotion policy" in line and 'controller = "gait"' in line
    assert not out.exists()


# ---------------------------------------------------------------- the reliability model


def test_the_default_reliability_never_falls_back_to_the_heuristic(monkeypatch, tmp_path):
    s = settings.EvalSettings()
    monkeypatch.setattr(checkpoint, "DEFAULT_CHECKPOINT", tmp_path / "absent")
    with pytest.raises(CheckpointError, match="no trained reliability model is bundled") as err:
        build.reliability_model(s)
    assert "--reliability heuristic" in str(err.value) and "--reliability PATH" in str(err.value)
    unreadable = tmp_path / "unreadable"
    unreadable.mkdir()
    monkeypatch.setattr(checkpoint, "DEFAULT_CHECKPOINT", unreadable)
    with pytest.raises(CheckpointError, match="cannot be read.*--reliability heuristic"):
        build.reliability_model(s)
    for path in (unreadable, tmp_path / "missing"):
        with pytest.raises(CheckpointError):
            build.reliability_model(settings.load(None, {"reliability": str(path)}))
    # Only naming it runs the heuristic stand-in, and the record says so.
    named = settings.load(None, {"reliability": "heuristic"})
    model = build.reliability_model(named)
    assert isinstance(model, HeuristicReliability)
    assert "heuristic stand-in" in build.reliability_source(named)


def test_eval_with_an_unreadable_checkpoint_exits_2_with_one_line(tmp_path):
    out = tmp_path / "run"
    missing = tmp_path / "missing"
    line = _one_error_line(_eval_cli(["--reliability", str(missing), "--out", str(out)]))
    assert "does not exist" in line and str(missing) in line
    assert not out.exists()


# ---------------------------------------------------------------- Table I and summary.json


def _episodes(names: list[str], n: int = 20) -> dict:
    rng = np.random.default_rng(1)
    out = rng.random(n) < 0.9
    keys = ("configuration", "episode_id", "outbound_success", "return_success",
            "return_arrival", "return_distance", "infrastructure_failure")  # fmt: skip
    cols = {k: [] for k in keys}
    for k, name in enumerate(names):
        succ = out & (rng.random(n) < 0.2 + 0.3 * k)
        infra = np.zeros(n, bool)
        infra[0] = k == 1  # one left-out row: the infrastructure column shows too
        for col, v in (("configuration", [name] * n), ("episode_id", np.arange(n)),
                       ("outbound_success", out), ("return_success", succ),
                       ("return_arrival", succ), ("return_distance", np.ones(n)),
                       ("infrastructure_failure", infra)):  # fmt: skip
            cols[col].append(np.asarray(v))
    return {k: np.concatenate(v) for k, v in cols.items()}


def _stand_ins(policy: str, reliability: str = "heuristic") -> dict:
    s = settings.load(None, {"policy": policy, "reliability": reliability})
    described = build.describe_policy(build.make_policy(policy))
    return build.stand_ins(s, described, build.make_body(s), build.reliability_model(s))


def test_table_one_names_the_stand_ins_and_marks_the_fitted_values(tmp_path):
    names = ["language_only", "oracle_hint", "full_oracle"]
    rows = table1.table_one(_episodes(names), names)
    ran = _stand_ins("surrogate")
    assert ran["fitted"]["configuration"] == "language_only"
    text = table1.format_table(rows, ran)
    head, table = text.split("\n\n")
    assert (
        "- Policy: behavioural surrogate, fitted to the paper's language-only Return rate, "
        "standalone one-way rate and Outbound range" in head
    )
    assert "- Body: kinematic stand-in" in head
    assert "- Reliability model (online rows): heuristic_standin, the hand-written" in head
    assert "Fitted, not predicted" in head and "surrogate_params.json" in head
    assert assert_tables_render(text) == 1
    lines = table.splitlines()
    header = [c.strip() for c in _cells(lines[0])]
    assert header[-2:] == ["infra. failures (left out)", "fitted"]
    assert header[2] == "AR_ret\\|out (%)"  # the `|` of the quantity's name is escaped
    fitted = {_cells(ln)[0].strip(): _cells(ln)[-1].strip() for ln in lines[2:]}
    assert fitted == {"language_only": "Outbound, AR, SR", "oracle_hint": "Outbound",
                      "full_oracle": "Outbound"}  # fmt: skip

    record = table1.summary(rows, ran)
    assert record["fitted"]["cells"] == {
        "language_only": ["outbound", "ar", "sr"], "oracle_hint": ["outbound"],
        "full_oracle": ["outbound"],
    }  # fmt: skip
    assert [r["fitted"] for r in record["table1"]] == [["outbound", "ar", "sr"], ["outbound"],
                                                       ["outbound"]]  # fmt: skip
    assert record["stand_ins"]["policy"]["name"] == "surrogate"
    assert record["stand_ins"]["body"]["name"] == "kinematic"
    assert record["stand_ins"]["reliability_model"]["name"] == "heuristic_standin"
    from rtnav.evaluation.results import write_json

    write_json(tmp_path / "summary.json", record)  # plain JSON
    assert json.loads((tmp_path / "summary.json").read_text())["fitted"]["targets"]


def test_with_another_policy_nothing_is_fitted_and_cells_are_escaped():
    names = ["language_only", "full_oracle"]
    rows = table1.table_one(_episodes(names), names)
    rows[1] = dict(rows[1], configuration="odd|name")
    ran = _stand_ins("oracle_expert", reliability="default")
    assert ran["fitted"] is None
    assert ran["reliability_model"]["name"] == "learned_trees"
    text = table1.format_table(rows, ran)
    assert "- Policy: oracle expert" in text and "Fitted values: none" in text
    assert "| odd\\|name |" in text and "fitted |" not in text
    assert assert_tables_render(text) == 1
    assert table1.summary(rows, ran)["fitted"] is None
    assert all(r["fitted"] == [] for r in table1.summary(rows, ran)["table1"])
    assert assert_tables_render(table1.format_table(rows)) == 1  # without stand-ins too


# ---------------------------------------------------------------- REPORT.md


def test_report_names_the_stand_ins_and_marks_the_fitted_values(tmp_path):
    from rtnav.reproduce.report import build_report
    from tests.rtnav.reproduce.synthetic_study import write_study

    write_study(tmp_path, policy="surrogate")
    build_report(tmp_path)
    md = (tmp_path / "REPORT.md").read_text()
    assert "What ran (kinematic body): policy: behavioural surrogate, fitted to the paper's" in md
    assert "body: kinematic stand-in" in md
    assert "reliability model of the online rows: synthetic" in md
    assert 'Fitted, not predicted: the values marked "fitted" in the tables below' in md
    assert assert_tables_render(md) > 5
    lines = md.splitlines()
    tables_with_fitted = [i for i, ln in enumerate(lines) if ln.startswith("| configuration |")
                          and _cells(ln)[-1].strip() == "fitted"]  # fmt: skip
    assert len(tables_with_fitted) == 2  # Table I and its side-by-side with the paper
    for i in tables_with_fitted:
        rows = {}
        for ln in lines[i + 2 :]:
            if not ln.startswith("|"):
                break
            rows[_cells(ln)[0].strip()] = _cells(ln)[-1].strip()
        assert rows["language_only"] == "Outbound, AR, SR" and rows["online"] == "Outbound"
    assert re.search(r"Standalone one-way runs \(language_only\) of the \d+ reverse routes: SR "
                     r"[\d.]+% \(fitted\)", md)  # fmt: skip
    assert "[fitted, not a prediction: the policy's parameters were fitted" in md  # the reading
    assert "[SR and AR fitted, not a prediction" in md
    study = json.loads((tmp_path / "study.json").read_text())
    assert study["runs"]["kinematic"]["stand_ins"]["fitted"]["configuration"] == "language_only"


# ---------------------------------------------------------------- whole runs (slow)

TINY = """\
[runner]
batch_episodes = 3
block_chunks = 20
[protocol]
outbound_budget_s = 20.0
return_budget_s = 20.0
[lidar]
num_beams = 120
"""


@pytest.mark.slow
def test_eval_writes_the_stand_ins_and_fitted_values(tmp_path):
    config = tmp_path / "tiny.toml"
    config.write_text(TINY)
    out = tmp_path / "run"
    args = ["--configs", "language_only,full_oracle", "--episodes", "3", "--cohort", "all",
            "--config", str(config), "--out", str(out)]  # fmt: skip
    proc = _eval_cli(args, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-3000:]
    md = (out / "table1.md").read_text()
    assert md.strip() in proc.stdout  # the printed table is the file's
    assert "fitted to the paper's language-only Return rate" in md and "stand-in" in md
    assert assert_tables_render(md) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fitted"]["cells"]["language_only"] == ["outbound", "ar", "sr"]
    assert summary["fitted"]["cells"]["full_oracle"] == ["outbound"]
    assert summary["stand_ins"]["reliability_model"]["name"] == "learned_trees"
    recorded = json.loads((out / "config.json").read_text())
    assert recorded["stand_ins"]["body"]["name"] == "kinematic"
    assert recorded["stand_ins"]["policy"]["name"] == "surrogate"
    assert recorded["reliability_model"] == "learned_trees"


@pytest.mark.slow
def test_eval_with_the_named_gait_records_the_controller_that_ran(tmp_path):
    config = tmp_path / "gait.toml"
    config.write_text(
        TINY.replace("batch_episodes = 3", "batch_episodes = 1")
        + f'[go2]\ncontroller = "gait"\npolicy_dir = "{tmp_path / "none"}"\n'
    )
    out = tmp_path / "run"
    args = ["--body", "go2", "--configs", "language_only", "--policy", "oracle_expert",
            "--episodes", "1", "--cohort", "all", "--config", str(config),
            "--out", str(out)]  # fmt: skip
    proc = _eval_cli(args, timeout=3600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    recorded = json.loads((out / "config.json").read_text())
    body = recorded["stand_ins"]["body"]
    assert body["name"] == "go2" and body["controller"] == "gait"
    assert recorded["go2"]["controller"] == "gait"
    md = (out / "table1.md").read_text()
    assert "trot controller" in md and "controller: gait" in md
    assert "Fitted values: none" in md
