"""The traverse's Meshcat animation is readable: a side view of the x-z plane that frames the whole ladder,
checked on a screenshot of the exported standalone HTML in headless Chromium."""

from __future__ import annotations

import shutil
import subprocess
import warnings

import numpy as np
import pytest
from PIL import Image
from pydrake.geometry import Meshcat

from brach_drake.params import PAPER_ROBOT, Ladder
from brach_drake.traverse import TraverseSimulator, plan_ladder

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
WINDOW = (960, 600)
# the SDF's colours (brach_drake/sdf.py): left arm orange, right arm blue
ARM_COLOURS = {"left": (0.85, 0.45, 0.1), "right": (0.1, 0.45, 0.85)}
BAR_COLOUR = (0.55, 0.35, 0.2)


def _screenshot(html_path, png_path, profile_dir) -> None:
    assert shutil.which(CHROMIUM), "headless Chromium is needed: `make browser` (apt-get install chromium)"
    cmd = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        f"--user-data-dir={profile_dir}",
        f"--window-size={WINDOW[0]},{WINDOW[1]}",
        "--virtual-time-budget=5000",
        f"--screenshot={png_path}",
        html_path.as_uri(),
    ]
    subprocess.run(cmd, check=True, capture_output=True, timeout=180)


def _mask(img: np.ndarray, rgb, brightness, tol: float = 0.1) -> np.ndarray:
    """Pixels within ``tol`` of ``rgb``'s colour direction and with |rgb| in ``brightness`` (shading)."""
    c = np.asarray(rgb) / np.linalg.norm(rgb)
    n = np.linalg.norm(img, axis=2) + 1e-9
    lo, hi = brightness
    return (np.einsum("ijk,k->ij", img, c) / n > 1 - tol**2 / 2) & (n > lo) & (n < hi)


ARM_BRIGHTNESS = (0.6, 2.0)  # the arms are lit bright; the bars, of a similar hue, are darker
BAR_BRIGHTNESS = (0.15, 0.6)


@pytest.fixture(scope="module")
def screenshot(tmp_path_factory):
    ladder = Ladder((0.3, 0.3, 0.3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        plans = plan_ladder(PAPER_ROBOT, ladder)
    meshcat = Meshcat()
    traverse = TraverseSimulator(PAPER_ROBOT, ladder, plans, meshcat=meshcat)
    traverse.advance_to(0.05)  # the robot hangs at the start, between bars 0 and 1
    out = tmp_path_factory.mktemp("animation")
    html = out / "traverse.html"
    html.write_text(meshcat.StaticHtml())
    png = out / "traverse.png"
    _screenshot(html, png, out / "profile")
    return np.asarray(Image.open(png).convert("RGB"), float) / 255.0, ladder


def test_static_html_embeds_its_assets(screenshot, tmp_path):
    """The exported page needs no server: no script or style is fetched from the network."""
    meshcat = Meshcat()
    page = meshcat.StaticHtml()
    assert "<script src=\"http" not in page and "<link rel=\"stylesheet\" href=\"http" not in page
    assert "MeshCat.Viewer" in page and len(page) > 500_000  # the viewer's code is inline


def test_robot_is_in_a_side_view_framing_the_ladder(screenshot):
    img, ladder = screenshot
    h, w, _ = img.shape
    assert (w, h) == WINDOW
    boxes = {}
    for side, rgb in ARM_COLOURS.items():
        ys, xs = np.nonzero(_mask(img, rgb, ARM_BRIGHTNESS))
        assert xs.size > 200, f"the {side} arm is not in the frame ({xs.size} pixels)"
        boxes[side] = (xs.min(), xs.max(), ys.min(), ys.max())
        # well inside the frame, not cut by its edges
        assert 5 < xs.min() and xs.max() < w - 5 and 5 < ys.min() and ys.max() < h - 5
    # side view: both arms hang from bars 0 and 1 at the start, the left arm (on bar 1) right of the other
    left, right = boxes["left"], boxes["right"]
    assert left[0] > right[0]
    # the whole ladder is framed: the robot, at its first two bars, is in the left part of the picture,
    # the last bar in the right part, inside the frame
    assert max(left[1], right[1]) < 0.6 * w
    ys, xs = np.nonzero(_mask(img, BAR_COLOUR, BAR_BRIGHTNESS, tol=0.25))
    assert xs.size > 50 and 0.6 * w < xs.max() < w - 5
    # no floor grid: the background has no thin dark lines (grid) crossing the picture
    row = img[int(0.1 * h), :, :]
    assert np.ptp(row.mean(axis=1)) < 0.1
