"""hil: hardware-in-the-loop service for trajectory-tracking controllers of robot arms."""

from pathlib import Path

__version__ = "0.1.0"

#: The repository's ``configs/`` directory (robots, controllers, fuzzy maps, trajectories).
CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
