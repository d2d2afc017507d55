"""The encoder faults every emulated drive applies: overlapping freezes hold the first reading
until the last is released, a shift adds counts, and the flag says whether either is active."""

from __future__ import annotations

import pytest

from drivers.encoder_faults import EncoderFaults


def test_overlapping_freezes_hold_the_first_reading_until_the_last_release():
    faults: EncoderFaults[int] = EncoderFaults("drive node 3")
    assert not faults.active and faults.hold(10) == 10
    faults.freeze()
    faults.freeze()
    assert faults.active and faults.hold(11) == 11 and faults.hold(12) == 11
    faults.release()
    assert faults.active and faults.hold(13) == 11
    faults.release()
    assert not faults.active and faults.hold(14) == 14
    faults.freeze()
    assert faults.hold(15) == 15 and faults.hold(16) == 15  # a new freeze sticks anew


def test_a_shift_is_active_until_undone_and_a_release_needs_a_freeze():
    faults: EncoderFaults[int] = EncoderFaults("drive node 3")
    faults.shift(500)
    assert faults.active and faults.offset_counts == 500
    faults.shift(-500)
    assert not faults.active
    with pytest.raises(RuntimeError, match=r"^drive node 3: encoder released without a freeze$"):
        faults.release()
