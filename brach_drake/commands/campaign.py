"""``brach-drake campaign``: the robustness campaign (:mod:`brach_drake.campaign.robustness`), its results
stream by default under ``out/campaign/`` of the working directory."""

from __future__ import annotations

from ..campaign.robustness import main

__all__ = ["main"]
