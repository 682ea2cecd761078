"""SwingPlan.save/load under damage: a broken, mismatched or foreign plan is a ValueError naming the file."""

from __future__ import annotations

import json
import os
import stat
from dataclasses import replace

import numpy as np
import pytest

from brach_drake import plan_io
from brach_drake.params import PAPER_ROBOT
from brach_drake.planning import SwingPlan, plan_swing


@pytest.fixture(scope="module")
def plans():
    """Two small plans (N = 60) to different bars: quick to solve, and a source of mismatched pairs."""
    return (
        plan_swing(PAPER_ROBOT, 0.4, num_steps=60),
        plan_swing(PAPER_ROBOT, 0.3, num_steps=60),
    )


@pytest.fixture
def saved(plans, tmp_path):
    plans[0].save(tmp_path / "a")
    return tmp_path / "a"


def _expect_bad(path, fragment: str):
    with pytest.raises(ValueError, match="SwingPlan.load") as exc:
        SwingPlan.load(path)
    assert str(path.with_suffix("")) in str(exc.value) or path.name in str(exc.value)
    assert fragment in str(exc.value), str(exc.value)


def test_round_trip_is_exact(plans, saved):
    loaded = SwingPlan.load(saved)
    for name in plan_io.ARRAYS:
        np.testing.assert_array_equal(getattr(loaded, name), getattr(plans[0], name))
    assert loaded.params == plans[0].params and loaded.options == plans[0].options


@pytest.mark.parametrize(
    "damage, fragment",
    [
        (lambda b: b[: len(b) // 2], "not a readable .npz"),  # truncated: BadZipFile / EOFError before
        (lambda b: b"", "not a readable .npz"),
        (lambda b: bytes(x ^ 0xFF for x in b[:64]) + b[64:], "not a readable .npz"),
        (lambda b: os.urandom(2000), "not a readable .npz"),
    ],
)
def test_damaged_npz(saved, damage, fragment):
    npz = saved.with_suffix(".npz")
    npz.write_bytes(damage(npz.read_bytes()))
    _expect_bad(saved, fragment)


@pytest.mark.parametrize(
    "edit, fragment",
    [
        (lambda m: m.pop("spacing_m"), "'spacing_m' must be a finite number"),  # KeyError before
        (lambda m: m.update(iterations="7"), "'iterations' must be an integer"),
        (lambda m: m.update(converged="yes"), "'converged' must be true or false"),
        (lambda m: m["params"].update(arm_mass_kg=-1.0), "'params' is invalid"),
        (lambda m: m["params"].update(wing_span_m=1.0), "unknown keys ['wing_span_m']"),  # TypeError before
        (lambda m: m.update(options=[1, 2]), "'options' must be an object"),  # AttributeError before
        (lambda m: m.update(previous_bar=[0.1]), "'previous_bar' must be a list of 2"),
        (lambda m: m.update(format="brach_drake.SwingPlan/9"), "format"),
    ],
)
def test_damaged_json(saved, edit, fragment):
    js = saved.with_suffix(".json")
    meta = json.loads(js.read_text())
    edit(meta)
    js.write_text(json.dumps(meta))
    _expect_bad(saved, fragment)


def test_json_that_is_not_an_object(saved):
    saved.with_suffix(".json").write_text("[1, 2, 3]")
    _expect_bad(saved, "not a plan's metadata object")


def test_mismatched_pair_is_refused(plans, tmp_path, saved):
    plans[1].save(tmp_path / "b")
    (tmp_path / "b.npz").replace(saved.with_suffix(".npz"))  # a.json with b's arrays: same shapes
    _expect_bad(saved, "do not belong together")


def _rewrite_arrays(saved, **changes):
    npz = saved.with_suffix(".npz")
    with np.load(npz) as data:
        arrays = {k: np.array(data[k]) for k in data.files}
    arrays.update(changes)
    np.savez(npz, **arrays)
    js = saved.with_suffix(".json")
    meta = json.loads(js.read_text())
    meta["arrays_sha256"] = plan_io.arrays_sha256(arrays)  # a consistent pair: the checks below still bite
    js.write_text(json.dumps(meta))


def test_nan_state_is_refused(plans, saved):
    x = plans[0].x.copy()
    x[10, 2] = np.nan
    _rewrite_arrays(saved, x=x)
    _expect_bad(saved, "array 'x' has 1 non-finite value(s)")


@pytest.mark.parametrize(
    "name, bad", [("x", np.zeros((61, 4))), ("K", np.zeros((60, 2, 5))), ("t", np.zeros(3))]
)
def test_wrong_shapes_are_refused(saved, name, bad):
    _rewrite_arrays(saved, **{name: bad})
    _expect_bad(saved, f"array '{name}' has shape {bad.shape}")


def test_time_grid_must_increase(plans, saved):
    t = plans[0].t.copy()
    t[5] = t[4]
    _rewrite_arrays(saved, t=t)
    _expect_bad(saved, "increase strictly")


def test_object_arrays_are_not_unpickled(saved):
    npz = saved.with_suffix(".npz")
    with np.load(npz) as data:
        arrays = {k: np.array(data[k]) for k in data.files}
    arrays["u"] = np.array([{"evil": 1}], dtype=object)
    np.savez(npz, **arrays)
    _expect_bad(saved, "not a readable .npz")


def test_missing_array(saved):
    npz = saved.with_suffix(".npz")
    with np.load(npz) as data:
        arrays = {k: np.array(data[k]) for k in data.files if k != "K"}
    np.savez(npz, **arrays)
    _expect_bad(saved, "misses the array(s) ['K']")


def test_a_plan_for_another_robot_is_refused_unless_allowed(plans, saved):
    other = replace(PAPER_ROBOT, arm_length_m=0.36)
    with pytest.raises(ValueError, match=r"planned for another robot \(arm_length_m: 0.3098 vs 0.36\)"):
        SwingPlan.load(saved, params=other)
    assert SwingPlan.load(saved, params=other, allow_robot_mismatch=True).params == PAPER_ROBOT
    assert SwingPlan.load(saved, params=PAPER_ROBOT).params == PAPER_ROBOT


def test_files_get_the_umask_mode_like_the_figures(plans, tmp_path):
    old = os.umask(0o022)
    try:
        npz, js = plans[0].save(tmp_path / "m")
        plain = tmp_path / "plain.png"
        plain.write_bytes(b"x")
    finally:
        os.umask(old)
    for f in (npz, js):
        assert stat.S_IMODE(f.stat().st_mode) == stat.S_IMODE(plain.stat().st_mode) == 0o644
    assert not list(tmp_path.glob("*.tmp")) and not list(tmp_path.glob(".*.tmp"))


def test_legacy_format_still_loads(plans, saved, caplog):
    js = saved.with_suffix(".json")
    meta = json.loads(js.read_text())
    meta["format"] = plan_io.LEGACY_FORMAT
    del meta["arrays_sha256"]
    js.write_text(json.dumps(meta))
    assert SwingPlan.load(saved).spacing_m == plans[0].spacing_m
    assert "legacy plan format" in caplog.text


def test_reaches_bar_uses_the_capture_radius(plans):
    p = plans[0]
    assert p.reaches_bar == (p.final_hand_error_m <= PAPER_ROBOT.capture_radius_m)
    short = plan_swing(PAPER_ROBOT, 0.4, num_steps=60, duration_s=1e-3)
    assert not short.reaches_bar and short.final_hand_error_m > 0.5
