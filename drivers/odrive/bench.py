"""The ODrive codec's cases for ``hil bench codec`` (the shape of :func:`hil.benchmarks.codec.codec_cases`).

Each case is one call on a fixed, valid frame of what a torque-controlled run sends and takes:
the per-cycle frames (Get_Encoder_Estimates, Set_Input_Torque) and the others (Heartbeat,
Get_Version, Get_Error, Set_Axis_State, Set_Controller_Mode, Clear_Errors).
"""

from __future__ import annotations

from typing import Any, Callable

from drivers.odrive import codec
from drivers.odrive.codec import AxisError, AxisState, ControlMode, InputMode, ProcedureResult, Version

__all__ = ["codec_cases"]


def codec_cases(node: int = 1) -> dict[tuple[str, str], tuple[Callable[..., Any], tuple[Any, ...]]]:
    """(frame, ``encode`` | ``decode``) → (function, arguments) for every frame the protocol uses.

    ``node`` is accepted for the shape of :func:`hil.benchmarks.codec.codec_cases`: CANSimple payloads
    do not depend on the node (only the identifier does, :func:`codec.arbitration_id`), so it
    only names the identifier each case's frame would go under.
    """
    codec.arbitration_id(node, 0)  # refuses a node ODrive cannot have
    heartbeat = (int(AxisError.WATCHDOG_TIMER_EXPIRED), AxisState.IDLE, ProcedureResult.DISARMED, False)
    version = Version(2, 4, 4, 58, 0, 6, 10, 0)
    errors = (int(AxisError.WATCHDOG_TIMER_EXPIRED), int(AxisError.WATCHDOG_TIMER_EXPIRED))
    modes = (ControlMode.TORQUE_CONTROL, InputMode.PASSTHROUGH)
    return {
        ("Get_Encoder_Estimates", "encode"): (codec.encode_encoder_estimates, (12.345678, -3.25)),
        ("Get_Encoder_Estimates", "decode"): (
            codec.decode_encoder_estimates,
            (codec.encode_encoder_estimates(12.345678, -3.25),),
        ),
        ("Set_Input_Torque", "encode"): (codec.encode_set_input_torque, (-0.4217,)),
        ("Set_Input_Torque", "decode"): (codec.decode_set_input_torque, (codec.encode_set_input_torque(-0.4217),)),
        ("Heartbeat", "encode"): (codec.encode_heartbeat, heartbeat),
        ("Heartbeat", "decode"): (codec.decode_heartbeat, (codec.encode_heartbeat(*heartbeat),)),
        ("Get_Version", "encode"): (codec.encode_version, (version,)),
        ("Get_Version", "decode"): (codec.decode_version, (codec.encode_version(version),)),
        ("Get_Error", "encode"): (codec.encode_error, errors),
        ("Get_Error", "decode"): (codec.decode_error, (codec.encode_error(*errors),)),
        ("Set_Axis_State", "encode"): (codec.encode_set_axis_state, (AxisState.CLOSED_LOOP_CONTROL,)),
        ("Set_Axis_State", "decode"): (
            codec.decode_set_axis_state,
            (codec.encode_set_axis_state(AxisState.CLOSED_LOOP_CONTROL),),
        ),
        ("Set_Controller_Mode", "encode"): (codec.encode_set_controller_mode, modes),
        ("Set_Controller_Mode", "decode"): (
            codec.decode_set_controller_mode,
            (codec.encode_set_controller_mode(*modes),),
        ),
        ("Clear_Errors", "encode"): (codec.encode_clear_errors, (False,)),
        ("Clear_Errors", "decode"): (codec.decode_clear_errors, (codec.encode_clear_errors(False),)),
    }
