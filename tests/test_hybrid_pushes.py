"""The hybrid push campaign's summary: a run with a link-bar contact fails and is counted, and the leap's
release shift is measured from the plan's."""

from __future__ import annotations

import pytest

from benchmarks import hybrid_pushes


def _record(seed: int, completed: bool, contact=None, release=None) -> dict:
    return {"seed": seed, "completed": completed, "completed_without_fallback": completed, "fallbacks": 0,
            "catches": [{"bar": 2, "hand": 1, "time_s": 0.6, "caught": completed, "gap_m": 0.002}],
            "replans": 3, "rejected_replans": 1, "solve_times_s": [0.01, 0.03], "contact": contact,
            "min_bar_clearance_m": -0.001 if contact else 0.2, "plan_min_bar_clearance_m": 0.2,
            "release_s": release, "planned_release_s": None if release is None else 0.5}


def test_summary_counts_contacts_as_failures():
    hit = {"time_s": 0.47, "link": "right_arm", "bar": 1, "gap_m": -0.001}
    records = [_record(0, True, release=0.52), _record(1, False, hit, release=0.48), _record(2, True,
                                                                                            release=0.5)]
    out = hybrid_pushes.summarize(records, latency_s=0.02)
    assert out["num_runs"] == 3 and out["success_rate"] == pytest.approx(2 / 3)
    assert out["contacts"] == 1 and out["contact_seeds"] == [1] and out["failed_seeds"] == [1]
    assert out["min_bar_clearance_m"] == pytest.approx(-0.001)
    assert out["release_shift_s"]["min"] == pytest.approx(-0.02)
    assert out["release_shift_s"]["max"] == pytest.approx(0.02)
    assert out["solve_time_s"]["fraction_over_latency"] == pytest.approx(0.5)

