"""``python -m plant_emulator``: the plant-emulator process, i.e. ``hil emulate``."""

from __future__ import annotations

import sys

from hil.cli.emulate import main

if __name__ == "__main__":
    sys.exit(main())
