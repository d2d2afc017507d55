"""An emulated drive's encoder faults, as the fault schedule injects them: a stuck sensor
(freezes, which may overlap: the reading sticks until the last is released) and a slipped one
(an offset in counts). Every protocol's emulated drive keeps one :class:`EncoderFaults` and
applies it to its own reading (a count, or ODrive's position and velocity estimates)."""

from __future__ import annotations

from typing import Generic, TypeVar

__all__ = ["EncoderFaults"]

R = TypeVar("R")


class EncoderFaults(Generic[R]):
    """One drive's active encoder faults.

    Parameters
    ----------
    drive
        The drive as messages name it (``drive node 3``).

    Attributes
    ----------
    freezes
        Active freezes; while any is, the reading is the one taken at the first (:meth:`hold`).
    offset_counts
        Counts added to every reading by the active shifts [counts].
    active
        A freeze or a non-zero offset is in force: a plain flag, so a fault-free reading path
        costs one test.
    """

    def __init__(self, drive: str) -> None:
        self.drive = drive
        self.freezes = 0
        self.offset_counts = 0
        self.active = False
        self._stuck: R | None = None  # the reading a frozen encoder repeats; None: not taken yet

    def freeze(self) -> None:
        """A stuck sensor: from the next reading on, that reading is repeated."""
        self.freezes += 1
        self.active = True

    def release(self) -> None:
        """End one :meth:`freeze`; after the last, the reading follows the joint again.

        Raises
        ------
        RuntimeError
            Without a freeze to end.
        """
        if self.freezes == 0:
            raise RuntimeError(f"{self.drive}: encoder released without a freeze")
        self.freezes -= 1
        if self.freezes == 0:
            self._stuck = None
        self.active = self.freezes > 0 or self.offset_counts != 0

    def shift(self, counts: int) -> None:
        """Add ``counts`` [counts] to every reading (a slipped encoder); the negative amount
        undoes it. A frozen encoder keeps its stuck reading."""
        self.offset_counts += counts
        self.active = self.freezes > 0 or self.offset_counts != 0

    def hold(self, reading: R) -> R:
        """``reading``, or while frozen the first reading given since the freeze."""
        if self.freezes:
            if self._stuck is None:
                self._stuck = reading
            return self._stuck
        return reading
