"""rtnav.reproduce.ablations against counts taken straight from the episode tables: the paired
Return SR of a row under a base study and under an ablation of the same episodes, and the
refusals (another cohort, no study, no shared row)."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from scipy.stats import binomtest
from typer.testing import CliRunner

from rtnav.cli.main import app
from rtnav.reproduce import ablations
from tests.rtnav.reproduce.synthetic_study import write_study


@pytest.fixture(scope="module")
def studies(tmp_path_factory):
    root = tmp_path_factory.mktemp("ablations")
    base, other = root / "repro", root / "ablate_turn"
    write_study(base, seed=0)
    write_study(other, seed=1)
    study = json.loads((other / "study.json").read_text())
    study["plan"]["settings"]["protocol"]["confirm_turn_deg"] = 180.0
    (other / "study.json").write_text(json.dumps(study))
    return base, other


def _rows(folder, name: str) -> dict[str, np.ndarray]:
    """One configuration's episode rows, by episode id."""
    t = pq.read_table(folder / "kinematic" / "main" / "episodes" / "batch-00000.parquet")
    cols = {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}
    sel = np.flatnonzero(cols["configuration"] == name)
    sel = sel[np.argsort(cols["episode_id"][sel])]
    return {c: v[sel] for c, v in cols.items()}


def test_a_row_under_the_ablation_is_paired_on_both_outbounds(studies):
    base, other = studies
    record = ablations.compare(base, [other], gap=("online", "no_gate"), resamples=200)
    (ab,) = record["ablations"]
    assert ab["label"] == "turn"
    assert ab["changed"] == ["protocol.confirm_turn_deg: 360.0 -> 180.0"]
    row = next(r for r in ab["rows"] if r["a"] == "online")
    a, b = _rows(base, "online"), _rows(other, "online")
    both = a["outbound_success"] & b["outbound_success"]
    ra, rb = a["return_success"][both], b["return_success"][both]
    assert row["pairs"] == both.sum()
    assert (row["only_a"], row["only_b"]) == ((ra & ~rb).sum(), (~ra & rb).sum())
    k, n = int((~ra & rb).sum()), int((ra ^ rb).sum())
    assert row["p"] == pytest.approx(binomtest(k, n, 0.5).pvalue if n else 1.0)
    out_a = a["outbound_success"]
    assert row["base"]["outbound"] == out_a.sum()
    assert row["base"]["successes"] == (a["return_success"] & out_a).sum()
    lo, hi = row["delta_ci"]
    assert lo <= rb.mean() - ra.mean() <= hi
    gap = ab["gaps"]["all"]
    assert [(g["a"], g["b"]) for g in gap] == [("online", "no_gate"),
                                               ("online [turn]", "no_gate [turn]")]  # fmt: skip


def test_the_comparison_is_written_and_refusals_are_one_line(studies, tmp_path):
    base, other = studies
    runner = CliRunner()
    res = runner.invoke(app, ["ablations", str(base), str(other), "--out", str(tmp_path),
                              "--gap", "online,no_gate"])  # fmt: skip
    assert res.exit_code == 0, res.output
    md = (tmp_path / "ABLATIONS.md").read_text()
    assert "protocol.confirm_turn_deg: 360.0 -> 180.0" in md and "online [turn]" not in md
    assert json.loads((tmp_path / "ablations.json").read_text())["ablations"]
    assert "What ran (stand-ins" in md
    cohorts = json.loads((other / "cohorts.json").read_text())
    moved = tmp_path / "moved"
    write_study(moved, seed=2)
    cohorts["cohort"] = cohorts["cohort"][1:]
    (moved / "cohorts.json").write_text(json.dumps(cohorts))
    for args in ([str(base), str(moved)], [str(base), str(tmp_path / "none")],
                 [str(base), str(other), "--gap", "online"]):  # fmt: skip
        res = runner.invoke(app, ["ablations", *args, "--out", str(tmp_path / "x")])
        assert res.exit_code == 2, res.output
        assert len(res.output.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()
    assert np.isfinite(
        ablations.compare(base, [other], resamples=50)["ablations"][0]["rows"][0]["p"]
    )


def test_two_eval_runs_of_the_same_episodes_compare_and_others_are_refused(tmp_path):
    from rtnav.evaluation.results import RunDir
    from tests.rtnav.reproduce.synthetic_study import _episodes

    ids = 2 * np.arange(10)
    folders = {}
    for name, seed, turn, these in (("off", 0, 360.0, ids), ("on", 1, 180.0, ids),
                                    ("other", 2, 180.0, ids + 1)):  # fmt: skip
        config = {"body": "kinematic", "protocol": {"confirm_turn_deg": turn},
                  "configurations": ["online"]}  # fmt: skip
        run = RunDir(tmp_path / name, config, resume=False)
        rng = np.random.default_rng(seed)
        run.commit_batch(0, _episodes(rng, ["online"], these), {}, {})
        folders[name] = tmp_path / name
    record = ablations.compare(folders["off"], [folders["on"]], resamples=50)
    (ab,) = record["ablations"]
    assert ab["changed"] == ["protocol.confirm_turn_deg: 360.0 -> 180.0"]
    assert record["cohorts_sha256"] is None and ab["rows"][0]["a"] == "online"
    with pytest.raises(ValueError, match="other episodes"):
        ablations.compare(folders["off"], [folders["other"]], resamples=50)
