"""What a protocol detects of a corrupted sample answer: a census, without a bus.

A CAN controller's own CRC drops a frame damaged on the wire; what reaches the controller
corrupted was changed before the wire (a gateway, a faulty transceiver's buffer, the fault
proxy). hil-drive's frames carry a CRC over id and payload; CANopen's and ODrive's do not,
so a corrupted sample of the right length is either rejected by the protocol's own checks
(length, a statusword that is no CiA 402 state, a NaN), caught by the supervisor (a position
step beyond ``encoder_jump_rad`` in one period), or accepted as a reading.

:func:`census` takes ``frames`` samples of joint 1 at positions spread over the scenarios'
task, flips ``bits`` distinct random bits in each (as the proxy's ``corrupt`` does) and
classifies each by the protocol's own decoder (:class:`drivers.frame_roles.PositionField`)
and the rig's supervisor limit.
"""

from __future__ import annotations

import random
from typing import Any

from drivers.frame_roles import PositionField, frame_roles
from drivers.rig import JointDrive, Rig


def census(
    rig: str | Rig, bits: int = 1, frames: int = 10_000, seed: int = 1, q_range_rad: tuple[float, float] | None = None
) -> dict[str, Any]:
    """Corrupt ``frames`` sample answers of joint 1 with ``bits`` flipped bits each.

    Parameters
    ----------
    rig
        Rig name or loaded rig (its protocol, joint 1's scaling, the supervisor's limit).
    bits
        Bits flipped per frame.
    frames
        How many frames.
    seed
        Seed of the positions and the bits.
    q_range_rad
        Joint 1's angles the samples are taken at [rad] (default: the scenarios' fault-free
        run's range).

    Returns
    -------
    dict
        ``frames``; ``rejected`` (the protocol's decoder refused it); ``caught`` (decoded, but a
        step beyond the supervisor's ``encoder_jump_rad``: a safe stop); ``accepted`` (taken
        as a reading); of those ``accepted_moved`` (the position changed) and
        ``accepted_other`` (only other fields changed: statusword, velocity);
        ``accepted_max_rad`` (the largest position error accepted [rad]) and
        ``accepted_tip_max_m`` (what it moves the tip at most: that angle × the arm's reach
        [m]); ``jump_limit_rad``; ``position_bits`` and ``payload_bits``.
    """
    from hil.faults.scenarios import reference, scenario_rig

    loaded = rig if isinstance(rig, Rig) else scenario_rig(rig)
    roles = frame_roles(loaded)
    field = roles.position
    if field is None:
        raise ValueError(f"{roles.protocol} gives no way to read a sample's position")
    joint = loaded.joints[0]
    node = joint.node_id
    if q_range_rad is None:
        ref = reference(rig if isinstance(rig, str) else loaded.name)
        q_range_rad = (ref["q1_min"], ref["q1_max"])
    limit = loaded.safety.encoder_jump_rad[0] if loaded.safety is not None else float("inf")
    rng = random.Random(f"hil corruption census {seed} {bits}")
    template = field.template(node)
    counts = {"rejected": 0, "caught": 0, "accepted": 0, "accepted_moved": 0, "accepted_other": 0}
    worst = 0.0
    for _ in range(frames):
        data = _sample(field, joint, template, rng.uniform(*q_range_rad))
        error_rad = _position_error_rad(field, joint, roles.position_modulus, data, _flipped(data, bits, rng))
        if error_rad is None:
            counts["rejected"] += 1
        elif not error_rad <= limit:
            counts["caught"] += 1
        else:
            counts["accepted"] += 1
            if error_rad > 0.0:
                counts["accepted_moved"] += 1
                worst = max(worst, error_rad)
            else:  # only bits outside the position: a statusword, a velocity changed but valid
                counts["accepted_other"] += 1
    return {
        "protocol": roles.protocol,
        "frames": frames,
        "bits": bits,
        **counts,
        "accepted_max_rad": worst,
        "accepted_tip_max_m": worst * _reach_m(loaded.robot),
        "jump_limit_rad": limit,
        "position_bits": len(field.bits(node, template)),
        "payload_bits": 8 * len(template),
    }


def _sample(field: PositionField, joint: JointDrive, template: bytes, q_rad: float) -> bytes:
    """The sample answer of a drive at ``q_rad`` [rad]: ``template`` with the position field
    set to the whole encoder count there."""
    true_counts = float(int(joint.home_count + joint.counts_from_home(q_rad)))
    return field.write(joint.node_id, template, field.from_counts(joint.node_id, true_counts))


def _flipped(data: bytes, bits: int, rng: random.Random) -> bytes:
    """``data`` with ``bits`` distinct bits, drawn by ``rng``, inverted (the proxy's ``corrupt``)."""
    flipped = bytearray(data)
    for bit in rng.sample(range(8 * len(data)), min(bits, 8 * len(data))):
        flipped[bit // 8] ^= 1 << (bit % 8)
    return bytes(flipped)


def _position_error_rad(
    field: PositionField, joint: JointDrive, modulus: int | None, data: bytes, flipped: bytes
) -> float | None:
    """How far the position the protocol's decoder reads in ``flipped`` is from the one in
    ``data`` [rad, ≥ 0] (infinite for a NaN); None when the decoder refuses the frame."""
    node = joint.node_id
    true = field.read(node, data)
    try:
        read = field.read(node, flipped)
    except ValueError:
        return None
    delta = (read - true) / field.from_counts(node, 1.0)  # counts
    if modulus is not None:  # the controller unwraps: the shortest way round
        delta = (delta + modulus / 2) % modulus - modulus / 2
    return abs(delta) / joint.counts_per_rad if delta == delta else float("inf")


def _reach_m(robot_name: str) -> float:
    """The arm's reach [m] (sum of its link lengths): the most a joint-1 angle error of 1 rad
    moves the tip."""
    from hil_common.robots import load_robot

    return float(sum(load_robot(robot_name).arm.link_length_m))
