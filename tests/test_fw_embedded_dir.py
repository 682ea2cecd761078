"""The firmware sources are found through BD_EMBEDDED_DIR (default: the source checkout's embedded/), with a
clear error when they are not there, instead of a path computed from the module's location."""

from __future__ import annotations

from pathlib import Path

import pytest

from brach_drake.hardware import bridge

ROOT = Path(__file__).resolve().parents[1]


def test_default_is_the_source_checkouts_embedded_dir(monkeypatch):
    monkeypatch.delenv(bridge.EMBEDDED_DIR_ENV, raising=False)
    assert bridge.embedded_dir() == ROOT / "embedded"


def test_the_environment_variable_points_elsewhere(monkeypatch, tmp_path):
    fake = tmp_path / "emb"
    (fake / "firmware").mkdir(parents=True)
    (fake / "Makefile").write_text("sil:\n\t@true\n")
    monkeypatch.setenv(bridge.EMBEDDED_DIR_ENV, str(fake))
    assert bridge.embedded_dir() == fake
    assert bridge.build_sil_firmware() == fake / "build" / "host" / "brach_fw_sil"


def test_a_wrong_directory_says_what_to_set(monkeypatch, tmp_path):
    monkeypatch.setenv(bridge.EMBEDDED_DIR_ENV, str(tmp_path / "nowhere"))
    with pytest.raises(FileNotFoundError, match=r"BD_EMBEDDED_DIR.*embedded/ directory of a brach-drake"):
        bridge.build_sil_firmware()
