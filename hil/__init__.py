"""hil: hardware-in-the-loop service for trajectory-tracking controllers of robot arms."""

__version__ = "0.1.0"
