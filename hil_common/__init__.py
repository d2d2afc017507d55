"""What the controller side (``hil``), the emulator (``plant_emulator``) and the drive buses
(``drivers``) share, and nothing else: the validated config tables (:mod:`hil_common.config`),
the robot files and arm models (:mod:`hil_common.robots`, :mod:`hil_common.models`) and the
fault specifications (:mod:`hil_common.fault_spec`). It imports none of the three packages above
it (an import-linter contract in ``pyproject.toml``, checked by ``tests/test_layers.py``).
"""

import os
from pathlib import Path

#: The ``configs/`` directory (robots, controllers, fuzzy maps, trajectories) that names such as
#: ``--robot scara`` resolve in: ``$HIL_CONFIG_DIR`` if set, else the repository's (the package
#: is installed editable from its checkout, as the README's quick start does).
CONFIG_DIR = Path(os.environ.get("HIL_CONFIG_DIR") or Path(__file__).resolve().parent.parent / "configs")
