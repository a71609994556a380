"""Tests of the bounded law's threshold study (coavoid.studies.bounded, ``coavoid
robustness --bounded``)."""

from __future__ import annotations

import json

import pytest

from coavoid.studies.bounded import CONTROLLERS, LIMITS, reproduce_bounded


def test_quick_study_predicts_measures_and_reports(tmp_path) -> None:
    report = reproduce_bounded(tmp_path, quick=True, progress=False)
    summary = json.loads((tmp_path / "summary.json").read_text())
    rows = summary["rows"]
    assert len(rows) == 2 * len(CONTROLLERS)
    assert {r["torque_limit"] for r in rows} == {LIMITS[0], LIMITS[-1]}
    bounded = {r["torque_limit"]: r for r in rows if r["controller"] == "bounded"}
    # 1000 N m leaves the theorem room; 5 N m is below the paper arms' gravity
    assert bounded[LIMITS[0]]["predicted_guaranteed"] is True
    assert bounded[LIMITS[-1]]["predicted_guaranteed"] is False
    covered = bounded[LIMITS[0]]
    assert covered["safe"] and covered["limits_guaranteed"] is True
    assert covered["max_torque_ratio"] <= 1.0 and covered["plant_contacts"] == 0
    assert all(r["predicted_guaranteed"] is None for r in rows if r["controller"] != "bounded")
    assert summary["thresholds"]["predicted"] == LIMITS[0]
    perturbed = summary["perturbed"]
    assert [(r["scenario"], r["perturbation"]) for r in perturbed] == [
        (name, label) for name in ("paper-dual-2dof", "two-pandas-limits")
        for label in ("nominal", "delay 1 period")]
    assert all(r["safe"] and r["max_torque_ratio"] <= 1.0 for r in perturbed)
    text = report.read_text()
    assert "predicted and measured" in text and "paper, saturated" in text
    assert "under the plant's imperfections" in text


def test_randomized_swaps_count_every_run_and_bound_the_collisions(tmp_path) -> None:
    from coavoid.campaign.limits import _limit, reproduce_bounded_campaign
    from coavoid.campaign.stats import upper_bound

    report = reproduce_bounded_campaign(tmp_path, 2, processes=1, progress=False,
                                        duration=0.5)
    data = json.loads((tmp_path / "runs.json").read_text())
    rows, summary = data["rows"], data["summary"]
    assert len(rows) == 2 * len(CONTROLLERS)
    assert {r["torque_limit"] for r in rows} == {_limit(0), _limit(1)}
    assert all(10.0 <= r["torque_limit"] <= 300.0 for r in rows)
    for c in CONTROLLERS:
        e = summary["controllers"][c]
        assert e["runs"] == 2 and sum(e["statuses"].values()) == 2
        assert e["collision_upper_95"] == upper_bound(e["collisions"], 2)
    assert "Clopper" in report.read_text()


def test_randomized_swaps_resume_from_their_progress_log(tmp_path) -> None:
    from coavoid.campaign.limits import reproduce_bounded_campaign
    from coavoid.errors import InputError

    log = tmp_path / "progress.jsonl"
    reproduce_bounded_campaign(tmp_path / "a", 1, processes=1, progress=False,
                               duration=0.2, log=log)
    first = log.read_text().splitlines()
    assert len(first) == 2 and json.loads(first[1])["index"] == 0
    with log.open("a") as fh:  # an interrupted write: a last line cut short
        fh.write('{"index": 1, "ro')
    reproduce_bounded_campaign(tmp_path / "b", 2, processes=1, progress=False,
                               duration=0.2, log=log)
    data = json.loads((tmp_path / "b" / "runs.json").read_text())
    assert data["summary"]["resumed_swaps"] == 1  # swap 0 came from the log
    assert data["rows"][:len(CONTROLLERS)] == json.loads(first[1])["rows"]
    assert {r["index"] for r in data["rows"]} == {0, 1}
    assert [json.loads(x)["index"] for x in log.read_text().splitlines()[1:]] == [0, 1]
    with pytest.raises(InputError, match="other settings"):
        reproduce_bounded_campaign(tmp_path / "c", 2, processes=1, progress=False,
                                   duration=0.3, log=log)
