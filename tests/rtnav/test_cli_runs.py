"""`rtnav eval`, `rtnav report` and `rtnav list` on a real run directory, as a script sees
them: exit codes, one-line errors, --out / --resume / --overwrite, a damaged batch rerun on
resume (bit for bit the first run's), tables re-rendered byte for byte. One two-episode run
(one episode per batch) per module, through `python -m rtnav`; the resume test runs one batch
again."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import jax
import numpy as np
import pytest
from typer.testing import CliRunner

from rtnav.cli import eval_cmd, list_cmd
from rtnav.cli.errors import EXIT_CODES, EXIT_INCOMPLETE, USAGE_EXIT
from rtnav.cli.main import app
from rtnav.evaluation.results import RunDir

TINY = """\
[runner]
batch_episodes = 1
block_chunks = 20
[protocol]
outbound_budget_s = 50.0
return_budget_s = 50.0
[lidar]
num_beams = 120
"""
ARGS = ["--configs", "language_only,full_oracle", "--episodes", "2", "--cohort", "all",
        "--policy", "oracle_expert"]  # fmt: skip


def _rtnav(*args: str, timeout: float = 1800) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rtnav", *args], capture_output=True, text=True, timeout=timeout
    )


def _errors(proc) -> list[str]:
    return [ln for ln in proc.stderr.splitlines() if ln.startswith("rtnav: error:")]


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    path = tmp_path_factory.mktemp("settings") / "tiny.toml"
    path.write_text(TINY)
    return path


@pytest.fixture(scope="module")
def finished(tmp_path_factory, config):
    out = tmp_path_factory.mktemp("eval") / "run"
    proc = _rtnav("eval", *ARGS, "--config", str(config), "--out", str(out))
    return out, proc


def _eval_args(config, out, *extra):
    return ["eval", *ARGS, "--config", str(config), "--out", str(out), *extra]


def _copy(run, tmp_path):
    dest = tmp_path / "copy"
    shutil.copytree(run, dest)
    return dest


def test_a_clean_run_exits_0_and_report_rerenders_its_tables(finished, tmp_path):
    run, proc = finished
    assert proc.returncode == 0, proc.stderr[-3000:]
    copy = _copy(run, tmp_path)
    written = {n: (run / n).read_bytes() for n in ("table1.md", "table2.txt", "summary.json")}
    for name in written:
        (copy / name).unlink()
    rep = _rtnav("report", str(copy))
    assert rep.returncode == 0, rep.stderr[-3000:]
    for name, data in written.items():
        assert (copy / name).read_bytes() == data, name
    assert (run / "table1.md").read_text().strip() in rep.stdout
    pngs = sorted(p.name for p in (copy / "figures").glob("*.png"))
    assert "kinematic_arrival_success.png" in pngs and "kinematic_failure_distance.png" in pngs
    assert all((copy / "figures" / p).stat().st_size > 1000 for p in pngs)
    # No online row: the reliability figure is said not drawn, not left out silently.
    assert "figure reliability: not drawn" in rep.stderr


def test_an_existing_run_is_reused_only_on_purpose(finished, config, tmp_path):
    run, _ = finished
    manifest = (run / "manifest.json").read_bytes()
    runner = CliRunner()
    plain = runner.invoke(app, _eval_args(config, run))
    assert plain.exit_code == USAGE_EXIT
    assert "pass --resume to continue it or --overwrite to replace it" in plain.output
    both = runner.invoke(app, _eval_args(config, run, "--resume", "--overwrite"))
    assert both.exit_code == USAGE_EXIT and "pass one" in both.output
    # Bad settings with --overwrite fail before anything is removed.
    bad = runner.invoke(app, _eval_args(config, run, "--overwrite", "--batch-episodes", "0"))
    assert bad.exit_code == USAGE_EXIT and "batch_episodes" in bad.output
    other = runner.invoke(app, _eval_args(config, run, "--resume", "--seed", "4"))
    assert other.exit_code == USAGE_EXIT
    line = [ln for ln in other.output.splitlines() if "rtnav: error:" in ln]
    assert len(line) == 1 and "seed: 0 -> 4" in line[0] and "another configuration" in line[0]
    assert (run / "manifest.json").read_bytes() == manifest
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep")
    refused = runner.invoke(app, _eval_args(config, foreign, "--overwrite"))
    assert refused.exit_code == USAGE_EXIT and "not an rtnav run directory" in refused.output
    assert (foreign / "notes.txt").read_text() == "keep"


def test_overwrite_replaces_the_run_and_resume_of_nothing_starts_one(finished, tmp_path, capsys):
    run, _ = finished
    copy = _copy(run, tmp_path)
    config = json.loads((copy / "config.json").read_text())
    fresh = eval_cmd.open_run(copy, config, resume=False, overwrite=True, n_batches=2)
    assert fresh.finished() == set() and not list((copy / "episodes").iterdir())
    assert not (copy / "table1.md").exists()
    assert "removed the earlier run" in capsys.readouterr().err
    new = eval_cmd.open_run(tmp_path / "new", config, resume=True, overwrite=False, n_batches=2)
    assert new.finished() == set() and "nothing to resume" in capsys.readouterr().err


def test_resume_reruns_a_damaged_batch_and_says_so(finished, config, tmp_path):
    run, _ = finished
    copy = _copy(run, tmp_path)
    entry = json.loads((copy / "manifest.json").read_text())["batches"]["1"]
    assert entry["episodes"] >= 1 and entry["seconds"] > 0  # the batch's wall time is kept
    assert entry["device"] == jax.devices()[0].device_kind  # and where it ran
    damaged = copy / "steps" / entry["file"]
    damaged.write_bytes(damaged.read_bytes()[:-16])
    rep = _rtnav("report", str(copy))
    assert rep.returncode == USAGE_EXIT and len(_errors(rep)) == 1
    assert "batch 1 is damaged" in _errors(rep)[0] and "--resume" in _errors(rep)[0]
    proc = _rtnav(*_eval_args(config, copy, "--resume"))
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "resume: keeping 1 batch(es) whose files are intact: 0" in proc.stderr
    assert f"resume: rerunning batch 1: steps/{entry['file']} has" in proc.stderr
    again, first = RunDir.open(copy), RunDir.open(run)
    assert again.manifest["batches"]["1"]["attempt"] == 1 and again.clean() == {0, 1}
    assert again.manifest["batches"]["0"] == first.manifest["batches"]["0"]
    for got, want in ((again.episode_table(), first.episode_table()),
                      (again.step_table(), first.step_table())):  # fmt: skip
        assert got.keys() == want.keys()
        for k in want:
            np.testing.assert_array_equal(got[k], want[k], err_msg=k)
    assert (copy / "table1.md").read_text() == (run / "table1.md").read_text()


def test_infrastructure_failures_make_report_exit_3(finished, tmp_path):
    run, _ = finished
    copy = _copy(run, tmp_path)
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["batches"]["1"]["infrastructure_failures"] = 2
    (copy / "manifest.json").write_text(json.dumps(manifest))
    rep = _rtnav("report", str(copy), "--no-figures")
    assert rep.returncode == EXIT_INCOMPLETE
    assert "2 episode x configuration row(s) ended as infrastructure failures" in rep.stderr
    del manifest["batches"]["1"]
    (copy / "manifest.json").write_text(json.dumps(manifest))
    rep = _rtnav("report", str(copy), "--no-figures")
    assert rep.returncode == EXIT_INCOMPLETE and "1 of 2 batch(es) are not saved (1)" in rep.stderr
    assert "| language_only | 0/1 |" in rep.stdout or "| language_only | 1/1 |" in rep.stdout


@pytest.mark.slow
def test_eval_exits_3_when_no_policy_server_answers(config, tmp_path):
    """Every row an infrastructure failure (a remote policy at a closed port): the tables and
    a strict summary.json are still written, and the exit code says the run is incomplete."""
    dead = tmp_path / "dead.toml"
    dead.write_text(TINY + "[remote]\nrequest_timeout_s = 1.0\nmax_attempts = 1\n")
    out = tmp_path / "run"
    proc = _rtnav("eval", "--configs", "language_only", "--episodes", "1", "--cohort", "all",
                  "--policy", "remote", "--servers", "127.0.0.1:9", "--no-rgb", "--config",
                  str(dead), "--out", str(out))  # fmt: skip
    assert proc.returncode == EXIT_INCOMPLETE, proc.stderr[-3000:]
    assert "1 episode x configuration row(s) ended as infrastructure failures" in proc.stderr

    def no_constants(name):
        raise AssertionError(f"non-standard JSON constant {name}")

    summary = json.loads((out / "summary.json").read_text(), parse_constant=no_constants)
    assert summary["table1"][0]["infrastructure_failures"] == 1
    assert "nan" not in (out / "table1.md").read_text().lower()


def test_report_of_a_folder_that_is_no_run_is_one_line(tmp_path):
    res = CliRunner().invoke(app, ["report", str(tmp_path)])
    assert res.exit_code == USAGE_EXIT
    assert res.output.strip().splitlines() == [
        f"rtnav: error: {tmp_path} is not an rtnav run directory (no manifest.json and config.json)"
    ]


def test_exit_codes_are_documented_in_help_and_readme():
    from pathlib import Path

    help_text = CliRunner().invoke(app, ["eval", "--help"], env={"COLUMNS": "200"}).output
    flat = " ".join(help_text.split())
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    for code, meaning in EXIT_CODES:
        assert f"{code} {meaning}" in flat, code
        assert f"| {code} | {meaning} |" in readme, code


def test_list_reads_the_registries():
    from rtnav import settings
    from rtnav.envs.scenes import FAMILIES
    from rtnav.evaluation import configurations as C

    assert set(list_cmd.POLICY_CLASSES) == set(settings.POLICIES)
    assert set(list_cmd.BODY_CLASSES) == set(settings.BODIES)
    listed = dict(list_cmd.configurations())
    assert list(listed) == list(C.BUILTIN)
    assert listed["full_oracle"].endswith("estimate=oracle, hint, arbiter, verifier")
    assert listed["online"].startswith("the paper's row")
    assert "gate=none" in listed["no_gate"] and "the paper's row" not in listed["no_gate"]
    # Every field listed is one NAME:key=value accepts, with every value it lists.
    words = {"on": True, "off": False, **{w: v for v, w in enumerate(("none", "oracle",
             "online"))}}  # fmt: skip
    for key, _ in list_cmd.configuration_fields():
        name, values = key.split("=")
        if values == "text":
            continue
        for value in values.split("|") if values != "number" else ["0.5"]:
            base = "language_only" if (name, value) == ("estimate", "none") else "online"
            row = C.resolve(f"{base}:{name}={value}")[0]
            want = 0.5 if values == "number" else words.get(value)
            if name == "gate":
                want = getattr(C, f"GATE_{value.upper()}")
            assert getattr(row, name) == want, key
    fields = {k.split("=")[0] for k, _ in list_cmd.configuration_fields()}
    assert fields == {f for f in C.BUILTIN["online"].to_dict() if f != "name"}
    assert [n for n, _ in list_cmd.families()] == list(FAMILIES)
    sections = (list_cmd.families, list_cmd.policies, list_cmd.bodies, list_cmd.reliability_models)
    assert all(text for section in sections for _, text in section())
    res = CliRunner().invoke(app, ["list", "families"])
    assert res.exit_code == 0 and res.output.splitlines()[0] == "scene families (--family):"
    assert CliRunner().invoke(app, ["list", "bogus"]).exit_code == USAGE_EXIT


def test_python_dash_m_rtnav_is_the_rtnav_command():
    proc = _rtnav("--version", timeout=300)
    assert proc.returncode == 0 and proc.stdout.startswith("rtnav ")
    assert _rtnav("list", "policies", timeout=300).stdout.splitlines()[1].split()[0] == "surrogate"
