"""hil: hardware-in-the-loop service for trajectory-tracking controllers of robot arms."""

import os
from pathlib import Path

__version__ = "0.1.0"

#: The ``configs/`` directory (robots, controllers, fuzzy maps, trajectories) that names such as
#: ``--robot scara`` resolve in: ``$HIL_CONFIG_DIR`` if set, else the repository's (the package
#: is installed editable from its checkout, as the README's quick start does).
CONFIG_DIR = Path(os.environ.get("HIL_CONFIG_DIR") or Path(__file__).resolve().parent.parent / "configs")
