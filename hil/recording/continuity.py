"""Cycle continuity of the state stream: per run, which cycle indices arrived and which did not.

The controller numbers its cycles ``k = 0, 1, 2, …`` within each run (the state sample's
``cycle``), through the approach, the trajectory and the hold phase alike. A gap is a jump in ``k``; the
cycles it skips are *missing*. Only counters are kept, so memory does not grow with the
length of a recording (one small record per run).

Pure: no Zenoh, no files. The recorder and the reader use the same class, so they count the
same way.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from hil.telemetry.state import PHASE_APPROACH, PHASE_HOLD


@dataclass
class RunContinuity:
    """Counters of one run's state samples.

    Attributes
    ----------
    run
        The run number.
    first_cycle, last_cycle
        The first cycle index seen and the highest one.
    samples
        Samples seen (repeats included).
    trajectory_samples, hold_samples, approach_samples
        Of those, in the trajectory phase, in the hold phase after it and in the approach to
        its first point before it.
    gaps
        Jumps forward in the cycle index.
    missing
        Cycles skipped by those jumps (cycles before ``first_cycle`` are not counted: see
        :attr:`started_late`).
    out_of_order
        Samples whose cycle index was not above every earlier one (repeats, reordering).
    """

    run: int
    first_cycle: int
    last_cycle: int
    samples: int = 0
    trajectory_samples: int = 0
    hold_samples: int = 0
    approach_samples: int = 0
    gaps: int = 0
    missing: int = 0
    out_of_order: int = 0

    @property
    def started_late(self) -> bool:
        """Whether the first sample seen was not cycle 0 (the recording began during the run)."""
        return self.first_cycle > 0

    @property
    def expected(self) -> int:
        """Samples that a loss-free stream would have had from cycle 0 to :attr:`last_cycle`."""
        return self.last_cycle + 1

    def as_dict(self) -> dict[str, Any]:
        """The counters and :attr:`expected`, as JSON-ready values."""
        return {**asdict(self), "expected": self.expected, "started_late": self.started_late}


class Continuity:
    """The continuity counters of every run seen in a stream of state samples."""

    def __init__(self) -> None:
        self.runs: dict[int, RunContinuity] = {}

    def add(self, run: int, cycle: int, phase: int) -> None:
        """Count one state sample of ``run`` at cycle ``cycle`` in ``phase``."""
        track = self.runs.get(run)
        if track is None:
            track = self.runs[run] = RunContinuity(run, cycle, cycle)
        elif cycle > track.last_cycle:
            if cycle > track.last_cycle + 1:
                track.gaps += 1
                track.missing += cycle - track.last_cycle - 1
            track.last_cycle = cycle
        else:
            track.out_of_order += 1
        track.samples += 1
        if phase == PHASE_HOLD:
            track.hold_samples += 1
        elif phase == PHASE_APPROACH:
            track.approach_samples += 1
        else:
            track.trajectory_samples += 1

    @property
    def samples(self) -> int:
        """State samples seen, over all runs."""
        return sum(t.samples for t in self.runs.values())

    @property
    def gaps(self) -> int:
        """Gaps, over all runs."""
        return sum(t.gaps for t in self.runs.values())

    @property
    def missing(self) -> int:
        """Missing cycles, over all runs."""
        return sum(t.missing for t in self.runs.values())

    def summary(self) -> list[dict[str, Any]]:
        """One dict per run (:meth:`RunContinuity.as_dict`), by run number."""
        return [self.runs[run].as_dict() for run in sorted(self.runs)]
