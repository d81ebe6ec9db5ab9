"""The paper's experiment: Talos takes a can out of a fridge (tasks e0-e10).

The scene and mission are described in ``docs/fridge.md``.
"""

from __future__ import annotations

from pathlib import Path

MISSION_FILE = "mission.yaml"


def fridge_mission_path() -> Path:
    """Path of the packaged fridge mission file (``sotseq/scenes/fridge/mission.yaml``)."""
    return Path(__file__).resolve().parent / MISSION_FILE
