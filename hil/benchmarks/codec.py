"""``hil bench codec``: nanoseconds per encode and per decode of each frame of each drive protocol.

Each case is one call of a protocol codec's function on a fixed, valid frame (hil-drive: a
:class:`drivers.protocol.NodeCodec` method or ``encode_sync`` / ``decode_sync``; cia402 and
odrive: their codecs' ``codec_cases``), timed in batches with :func:`time.perf_counter_ns`;
the statistics are over the per-call means of the batches, loop overhead included (it is
reported alongside). The target is a median of at most 2 µs per encode and per decode, so that
a 1 kHz cycle of two joints spends well under 1 % of its period in the codec.
"""

from __future__ import annotations

import itertools
import statistics
import time
from typing import Any, Callable

from drivers.protocol import ControlCommand, DriveState, EncoderStatus, FaultCode, NodeCodec, decode_sync, encode_sync

__all__ = ["TARGET_NS", "benchmark_codec", "codec_cases", "format_codec", "time_ns"]

#: The target: median time per encode and per decode [ns].
TARGET_NS = 2000.0


def time_ns(fn: Callable[..., Any], args: tuple[Any, ...], batches: int, calls: int) -> dict[str, float]:
    """Time ``fn(*args)`` in ``batches`` batches of ``calls`` calls.

    Returns
    -------
    dict
        ``median_ns``, ``p99_ns``, ``min_ns`` [ns per call, over the batch means, loop overhead
        included] and ``loop_overhead_ns`` (the median of an empty loop of the same shape, per
        iteration).
    """
    per_call: list[float] = []
    overhead: list[float] = []
    repeat = itertools.repeat
    for _ in range(batches):
        start = time.perf_counter_ns()
        for _ in repeat(None, calls):
            fn(*args)
        per_call.append((time.perf_counter_ns() - start) / calls)
        start = time.perf_counter_ns()
        for _ in repeat(None, calls):
            pass
        overhead.append((time.perf_counter_ns() - start) / calls)
    ordered = sorted(per_call)
    return {
        "median_ns": statistics.median(per_call),
        "p99_ns": ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))],
        "min_ns": ordered[0],
        "loop_overhead_ns": statistics.median(overhead),
    }


def codec_cases(node: int = 1) -> dict[tuple[str, str], tuple[Callable[..., Any], tuple[Any, ...]]]:
    """(frame, ``encode`` | ``decode``) → (function, arguments) for every frame of the protocol."""
    codec = NodeCodec(node)
    status_bits = int(EncoderStatus.ENABLED | EncoderStatus.CURRENT_LIMITED)
    status_args = (DriveState.ENABLED, FaultCode.NONE, 1.234, 0xBEEF, 3)
    return {
        ("SYNC", "encode"): (encode_sync, (200,)),
        ("SYNC", "decode"): (decode_sync, (encode_sync(200),)),
        ("CURRENT_CMD", "encode"): (codec.encode_current_cmd, (-3.217, 11)),
        ("CURRENT_CMD", "decode"): (codec.decode_current_cmd, (codec.encode_current_cmd(-3.217, 11),)),
        ("ENCODER", "encode"): (codec.encode_encoder, (0x123456, 200, status_bits)),
        ("ENCODER", "decode"): (codec.decode_encoder, (codec.encode_encoder(0x123456, 200, status_bits),)),
        ("STATUS", "encode"): (codec.encode_status, status_args),
        ("STATUS", "decode"): (codec.decode_status, (codec.encode_status(*status_args),)),
        ("DRIVE_CONTROL", "encode"): (codec.encode_drive_control, (ControlCommand.ENABLE,)),
        ("DRIVE_CONTROL", "decode"): (codec.decode_drive_control, (codec.encode_drive_control(ControlCommand.ENABLE),)),
        ("VELOCITY", "encode"): (codec.encode_velocity, (-1.234567, 42)),
        ("VELOCITY", "decode"): (codec.decode_velocity, (codec.encode_velocity(-1.234567, 42),)),
    }


def _cia402_cases() -> dict[tuple[str, str], tuple[Callable[..., Any], tuple[Any, ...]]]:
    from drivers.cia402.codec import codec_cases as cia402_cases
    from drivers.rig import load_rig

    return cia402_cases(load_rig("scara-cia402"))  # the SCARA's PDO map


def _odrive_cases() -> dict[tuple[str, str], tuple[Callable[..., Any], tuple[Any, ...]]]:
    from drivers.odrive.bench import codec_cases as odrive_cases

    return odrive_cases()


#: Per drive protocol, its cases (each protocol's codec lists its own frames).
PROTOCOL_CASES: dict[str, Callable[[], dict[tuple[str, str], tuple[Callable[..., Any], tuple[Any, ...]]]]] = {
    "hil-drive": codec_cases,
    "cia402": _cia402_cases,
    "odrive": _odrive_cases,
}


def benchmark_codec(batches: int = 300, calls: int = 1000, target_ns: float = TARGET_NS) -> dict[str, Any]:
    """Time every case of every protocol's codec (:data:`PROTOCOL_CASES`).

    Parameters
    ----------
    batches
        Timed batches per case.
    calls
        Calls per batch.
    target_ns
        The median each case must not exceed [ns].

    Returns
    -------
    dict
        ``target_ns``, ``batches``, ``calls_per_batch`` and ``cases``: a list of one dict per case
        with ``protocol``, ``frame``, ``operation``, the :func:`time_ns` statistics and
        ``meets_target``.
    """
    cases = []
    for protocol, protocol_cases in PROTOCOL_CASES.items():
        for (frame, operation), (fn, args) in protocol_cases().items():
            timing = time_ns(fn, args, batches, calls)
            cases.append(
                {
                    "protocol": protocol,
                    "frame": frame,
                    "operation": operation,
                    **timing,
                    "meets_target": timing["median_ns"] <= target_ns,
                }
            )
    return {"target_ns": target_ns, "batches": batches, "calls_per_batch": calls, "cases": cases}


def format_codec(results: dict[str, Any]) -> str:
    """A Markdown table of :func:`benchmark_codec` results, one row per case with pass/fail."""
    target = results["target_ns"]
    lines = [
        f"| protocol | frame | operation | median ns | p99 ns | min ns | empty-loop ns | ≤ {target:g} ns |",
        "|---|---|---|---:|---:|---:|---:|---|",
    ]
    for case in results["cases"]:
        verdict = "pass" if case["meets_target"] else "FAIL"
        lines.append(
            f"| {case['protocol']} | {case['frame']} | {case['operation']} | {case['median_ns']:.0f} | {case['p99_ns']:.0f} | "
            f"{case['min_ns']:.0f} | {case['loop_overhead_ns']:.0f} | {verdict} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    print(format_codec(benchmark_codec()))
