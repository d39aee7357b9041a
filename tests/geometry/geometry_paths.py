"""Paths of the geometry tests."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
IIWA_YAML = ROOT / "configs" / "robots" / "iiwa14" / "robot.yaml"
IIWA_URDF = ROOT / "configs" / "robots" / "iiwa14" / "iiwa14.urdf"
PANDA_URDF = ROOT / "configs" / "robots" / "panda" / "panda.urdf"
