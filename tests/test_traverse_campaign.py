"""The traverse campaign (brach_drake.campaign.traverse): its summary counts and its flag checks."""

from __future__ import annotations

import pytest

from brach_drake.campaign import traverse


def _swing(index, caught, attempts, early=0):
    return {"index": index, "caught": caught, "attempts": attempts, "early_misses": early,
            "hand_error_m": 0.003 if caught else 0.2, "push_n": 4.0, "push_start_s": 0.1}


def test_summary_counts_traverses_swings_and_attempts():
    records = [
        {"controller": "mpc", "seed": 0, "completed": True, "wall_time_s": 5.0, "sim_time_s": 7.0,
         "swings": [_swing(0, True, 1), _swing(1, True, 2, 1), _swing(2, True, 3, 2)]},
        {"controller": "mpc", "seed": 1, "completed": False, "wall_time_s": 3.0, "sim_time_s": 4.0,
         "swings": [_swing(0, True, 1), _swing(1, False, 3, 1)]},
        {"controller": "pid", "seed": 0, "key": "k", "error": "boom"},
    ]
    s = traverse.summarize(records, ("mpc", "pid"))
    mpc = s["controllers"]["mpc"]
    assert "pid" not in s["controllers"] and s["worker_errors"] == 1
    assert mpc["num_traverses"] == 2 and mpc["completed_rate"] == 0.5
    assert (mpc["num_swings_begun"], mpc["swings_caught_first_attempt"], mpc["swings_caught_with_retries"],
            mpc["swings_missed"]) == (5, 2, 2, 1)
    assert mpc["caught_on_attempt"] == {"1": 2, "2": 1, "3": 1}
    assert mpc["early_miss_reports"] == 4
    assert [(f["seed"], f["swing"]) for f in mpc["failures"]] == [(1, 1)]
    assert mpc["wall_per_sim_s"] == pytest.approx(8.0 / 11.0)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--seeds", "5:2"], "argument --seeds"),
        (["--controllers", "mpc,nope"], "unknown: nope"),
        (["--force", "6", "2"], "argument --force: LO = 6.0 must be <= HI = 2.0"),
        (["--swings", "0"], "argument --swings"),
        (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "not allowed with argument"),
        (["--robot", "no/such.json"], "argument --robot: 'no/such.json' does not exist"),
    ],
)
def test_bad_flags_exit_2_naming_the_flag(tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as e:
        traverse.main([*args, "--out", str(tmp_path / "r.jsonl")])
    err = capsys.readouterr().err
    assert e.value.code == 2 and message in err, err
    assert not (tmp_path / "r.jsonl").exists()


def test_tasks_carry_the_robots_only_when_given(tmp_path):
    """A default run's task keys are those of the runs before --robot existed (they resume); a robot file
    becomes the controllers' model and, without --plant, the plant's nominal robot too."""
    from brach_drake.campaign.robots import controller_robot, plant_robot
    from brach_drake.identify import save_robot
    from brach_drake.params import PAPER_ROBOT

    default = traverse.campaign_tasks(traverse.campaign_args(["--seeds", "0:1", "--controllers", "pid"]))
    assert sorted(default[0]) == ["controller", "force_n", "mismatch", "seed", "sensing", "spacing_m",
                                  "swings"]
    heavy = PAPER_ROBOT.replace(body_mass_kg=1.5 * PAPER_ROBOT.body_mass_kg)
    path = save_robot(tmp_path / "heavy.json", heavy)
    (task,) = traverse.campaign_tasks(traverse.campaign_args(["--seeds", "0:1", "--controllers", "pid",
                                                              "--robot", str(path)]))
    assert controller_robot(task) == heavy == plant_robot(task) != PAPER_ROBOT
    (task,) = traverse.campaign_tasks(traverse.campaign_args(["--seeds", "0:1", "--controllers", "pid",
                                                              "--plant", str(path)]))
    assert controller_robot(task) == PAPER_ROBOT and plant_robot(task) == heavy
