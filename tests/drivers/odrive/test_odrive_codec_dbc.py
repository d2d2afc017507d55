"""The ODrive codec agrees with ODrive's own DBC, ``odrive-cansimple-0.6.10.dbc`` (from the
``odrive-can`` package), checked by cantools byte for byte both ways.

The DBC declares axes 0..7 (nodes 0..7, ``AxisN_<message>``), so the cross-checks run on nodes
0, 1, 2 and 7; the identifiers of every node 0..63 are checked against the DBC's rule
``node << 5 | cmd`` separately. Set_Input_Torque is sent as its 4 signal bytes, the DBC's 8
truncated: cantools' 8 bytes must be ours followed by four zero bytes, and cantools must decode
ours padded back to 8.

The 0.5.6 DBC next to it differs where it matters to this codec; those differences are pinned
at the end, so that a move of the package to another firmware's DBC shows up here.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path
from typing import Any

import cantools
import pytest
from cantools.database.can import Database, Message
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.odrive import codec
from drivers.odrive.codec import AxisError, AxisState, CmdId, ControlMode, InputMode, ProcedureResult, Version

settings.register_profile("odrive-dbc", max_examples=300, deadline=None)

NODES = (0, 1, 2, 7)

FLOATS = st.floats(width=32, allow_nan=False, allow_infinity=False)
U8 = st.integers(0, 255)
U32 = st.integers(0, 0xFFFFFFFF)


def dbc_path(version: str) -> Path:
    """ODrive's DBC of firmware ``version`` inside the installed ``odrive_can`` package."""
    return Path(str(importlib.resources.files("odrive_can") / "dbc" / f"odrive-cansimple-{version}.dbc"))


@pytest.fixture(scope="module")
def db() -> Database:
    database = cantools.database.load_file(str(dbc_path(codec.DBC_VERSION)), strict=True)
    assert isinstance(database, Database)
    return database


@pytest.fixture(scope="module")
def db_056() -> Database:
    database = cantools.database.load_file(str(dbc_path("0.5.6")), strict=True)
    assert isinstance(database, Database)
    return database


def message(db: Database, node: int, cmd: CmdId) -> Message:
    found = db.get_message_by_name(f"Axis{node}_{cmd.frame_name}")
    assert isinstance(found, Message)
    return found


def test_the_dbc_is_the_one_the_codec_names(db: Database) -> None:
    assert db.version == codec.DBC_VERSION


@pytest.mark.parametrize("node", NODES)
def test_every_command_id_is_the_dbcs(db: Database, node: int) -> None:
    for cmd in CmdId:
        msg = message(db, node, cmd)
        assert msg.frame_id == codec.arbitration_id(node, cmd) == node << 5 | cmd
        assert not msg.is_extended_frame


def test_the_dbc_declares_no_command_the_enum_lacks(db: Database) -> None:
    names = {m.name.split("_", 1)[1] for m in db.messages if m.name.startswith("Axis0_")}
    assert names == {cmd.frame_name for cmd in CmdId}


def test_ids_of_every_node_split_and_join() -> None:
    for node in range(codec.NODE_ID_MAX + 1):
        for cmd in CmdId:
            assert codec.split_id(codec.arbitration_id(node, cmd)) == (node, cmd)
    with pytest.raises(ValueError, match="0..63"):
        codec.arbitration_id(64, CmdId.HEARTBEAT)


def test_enums_are_the_dbcs_choices(db: Database) -> None:
    def choices(msg: Message, signal: str) -> dict[int, str]:
        found = msg.get_signal_by_name(signal).choices
        assert found is not None
        return {int(value): str(name) for value, name in found.items()}

    heartbeat = message(db, 0, CmdId.HEARTBEAT)
    assert choices(heartbeat, "Axis_State") == {int(s): s.name for s in AxisState}
    assert choices(heartbeat, "Procedure_Result") == {int(r): r.name for r in ProcedureResult}
    assert choices(heartbeat, "Axis_Error") == {int(e): name for name, e in AxisError.__members__.items()}
    errors = message(db, 0, CmdId.GET_ERROR)
    assert (
        choices(errors, "Active_Errors")
        == choices(errors, "Disarm_Reason")
        == {int(e): name for name, e in AxisError.__members__.items()}
    )
    modes = message(db, 0, CmdId.SET_CONTROLLER_MODE)
    assert choices(modes, "Control_Mode") == {int(m): m.name for m in ControlMode}
    assert choices(modes, "Input_Mode") == {int(m): m.name for m in InputMode}


# -- byte for byte, both ways ------------------------------------------------------------------


def both_ways(msg: Message, signals: dict[str, Any], ours: bytes) -> dict[str, Any]:
    """cantools encodes ``signals`` to exactly ``ours`` and decodes ``ours`` back to them."""
    assert msg.encode(signals, strict=True) == ours
    decoded = msg.decode(ours, decode_choices=False, scaling=True)
    assert isinstance(decoded, dict)
    return decoded


@settings(settings.get_profile("odrive-dbc"))
@given(
    node=st.sampled_from(NODES),
    error=U32,
    state=st.sampled_from(AxisState),
    result=st.sampled_from(ProcedureResult),
    done=st.booleans(),
)
def test_heartbeat(db: Database, node: int, error: int, state: AxisState, result: ProcedureResult, done: bool) -> None:
    ours = codec.encode_heartbeat(error, state, result, done)
    signals = {
        "Axis_Error": error,
        "Axis_State": int(state),
        "Procedure_Result": int(result),
        "Trajectory_Done_Flag": int(done),
    }
    assert both_ways(message(db, node, CmdId.HEARTBEAT), signals, ours) == signals
    assert codec.decode_heartbeat(ours) == (error, state, result, done)


@settings(settings.get_profile("odrive-dbc"))
@given(node=st.sampled_from(NODES), pos=FLOATS, vel=FLOATS)
def test_encoder_estimates(db: Database, node: int, pos: float, vel: float) -> None:
    ours = codec.encode_encoder_estimates(pos, vel)
    decoded = both_ways(
        message(db, node, CmdId.GET_ENCODER_ESTIMATES), {"Pos_Estimate": pos, "Vel_Estimate": vel}, ours
    )
    assert (decoded["Pos_Estimate"], decoded["Vel_Estimate"]) == codec.decode_encoder_estimates(ours) == (pos, vel)


@settings(settings.get_profile("odrive-dbc"))
@given(node=st.sampled_from(NODES), torque=FLOATS)
def test_set_input_torque_is_the_dbcs_frame_truncated_to_its_signal(db: Database, node: int, torque: float) -> None:
    msg = message(db, node, CmdId.SET_INPUT_TORQUE)
    ours = codec.encode_set_input_torque(torque)
    assert len(ours) == codec.SET_INPUT_TORQUE_DLC == 4
    assert msg.encode({"Input_Torque": torque}, strict=True) == ours + bytes(4)
    assert msg.decode(ours + bytes(4))["Input_Torque"] == torque
    assert codec.decode_set_input_torque(ours) == codec.decode_set_input_torque(ours + bytes(4)) == torque


@pytest.mark.parametrize("node", NODES)
@pytest.mark.parametrize("state", list(AxisState))
def test_set_axis_state(db: Database, node: int, state: AxisState) -> None:
    ours = codec.encode_set_axis_state(state)
    assert both_ways(message(db, node, CmdId.SET_AXIS_STATE), {"Axis_Requested_State": int(state)}, ours) == {
        "Axis_Requested_State": int(state)
    }
    assert codec.decode_set_axis_state(ours) is state


@pytest.mark.parametrize("node", NODES)
@pytest.mark.parametrize("control", list(ControlMode))
@pytest.mark.parametrize("inputs", list(InputMode))
def test_set_controller_mode(db: Database, node: int, control: ControlMode, inputs: InputMode) -> None:
    ours = codec.encode_set_controller_mode(control, inputs)
    signals = {"Control_Mode": int(control), "Input_Mode": int(inputs)}
    assert both_ways(message(db, node, CmdId.SET_CONTROLLER_MODE), signals, ours) == signals
    assert codec.decode_set_controller_mode(ours) == (control, inputs)


@settings(settings.get_profile("odrive-dbc"))
@given(node=st.sampled_from(NODES), fields=st.tuples(U8, U8, U8, U8, U8, U8, U8, U8))
def test_get_version(db: Database, node: int, fields: tuple[int, ...]) -> None:
    version = Version(*fields)
    ours = codec.encode_version(version)
    signals = {
        "Protocol_Version": version.protocol_version,
        "Hw_Version_Major": version.hw_version_major,
        "Hw_Version_Minor": version.hw_version_minor,
        "Hw_Version_Variant": version.hw_version_variant,
        "Fw_Version_Major": version.fw_version_major,
        "Fw_Version_Minor": version.fw_version_minor,
        "Fw_Version_Revision": version.fw_version_revision,
        "Fw_Version_Unreleased": version.fw_version_unreleased,
    }
    assert both_ways(message(db, node, CmdId.GET_VERSION), signals, ours) == signals
    assert codec.decode_version(ours) == version


@settings(settings.get_profile("odrive-dbc"))
@given(node=st.sampled_from(NODES), active=U32, disarm=U32)
def test_get_error(db: Database, node: int, active: int, disarm: int) -> None:
    ours = codec.encode_error(active, disarm)
    signals = {"Active_Errors": active, "Disarm_Reason": disarm}
    assert both_ways(message(db, node, CmdId.GET_ERROR), signals, ours) == signals
    assert codec.decode_error(ours) == (active, disarm)


@pytest.mark.parametrize("node", NODES)
@pytest.mark.parametrize("identify", [False, True])
def test_clear_errors(db: Database, node: int, identify: bool) -> None:
    ours = codec.encode_clear_errors(identify)
    assert both_ways(message(db, node, CmdId.CLEAR_ERRORS), {"Identify": int(identify)}, ours) == {
        "Identify": int(identify)
    }
    assert codec.decode_clear_errors(ours) is identify


@settings(settings.get_profile("odrive-dbc"))
@given(node=st.sampled_from(NODES), first=FLOATS, second=FLOATS)
def test_get_iq_and_get_torques(db: Database, node: int, first: float, second: float) -> None:
    ours = codec.encode_two_floats(first, second)
    iq = both_ways(message(db, node, CmdId.GET_IQ), {"Iq_Setpoint": first, "Iq_Measured": second}, ours)
    torques = both_ways(message(db, node, CmdId.GET_TORQUES), {"Torque_Target": first, "Torque_Estimate": second}, ours)
    assert (iq["Iq_Setpoint"], iq["Iq_Measured"]) == (first, second)
    assert (torques["Torque_Target"], torques["Torque_Estimate"]) == (first, second)
    assert codec.decode_two_floats(ours, "Get_Iq") == (first, second)


@pytest.mark.parametrize("node", NODES)
def test_estop_and_the_requests_carry_no_data(db: Database, node: int) -> None:
    """Estop is a data frame of no bytes; the Get_* messages the bus requests by RTR are answered
    with their DBC length (8), which is what the RTR's DLC carries."""
    assert message(db, node, CmdId.ESTOP).length == 0
    for cmd in (CmdId.GET_ENCODER_ESTIMATES, CmdId.GET_VERSION, CmdId.GET_ERROR, CmdId.HEARTBEAT):
        assert message(db, node, cmd).length == 8


# -- what 0.5.6 does differently -----------------------------------------------------------------


def test_the_056_dbc_differs_where_it_matters(db: Database, db_056: Database) -> None:
    """Pinned: why this codec speaks 0.6 only. The per-cycle frames are the same in both
    (Get_Encoder_Estimates, Set_Input_Torque, Set_Axis_State, Set_Controller_Mode); the
    identity, the heartbeat's upper bytes, the error bits and command 0x003 are not."""
    names_056 = {m.name for m in db_056.messages}
    assert "Axis0_Get_Version" not in names_056  # no identity check on 0.5
    assert "Axis0_Get_Motor_Error" in names_056 and "Axis0_Get_Error" not in names_056  # 0x003
    heartbeat_056 = db_056.get_message_by_name("Axis0_Heartbeat")
    assert {s.name for s in heartbeat_056.signals} == {
        "Axis_Error",
        "Axis_State",
        "Motor_Error_Flag",
        "Encoder_Error_Flag",
        "Controller_Error_Flag",
        "Trajectory_Done_Flag",
    }
    watchdog_056 = {
        int(v)
        for v, n in (heartbeat_056.get_signal_by_name("Axis_Error").choices or {}).items()
        if str(n) == "WATCHDOG_TIMER_EXPIRED"
    }
    assert watchdog_056 == {0x800} != {int(AxisError.WATCHDOG_TIMER_EXPIRED)}
    assert db_056.get_message_by_name("Axis0_Clear_Errors").length == 0
    assert message(db, 0, CmdId.CLEAR_ERRORS).length == 1
    for name in ("Get_Encoder_Estimates", "Set_Input_Torque", "Set_Axis_State", "Set_Controller_Mode"):
        old, new = db_056.get_message_by_name(f"Axis0_{name}"), db.get_message_by_name(f"Axis0_{name}")
        assert old.frame_id == new.frame_id and old.length == new.length
        assert [(s.name, s.start, s.length, s.is_float) for s in old.signals] == [
            (s.name, s.start, s.length, s.is_float) for s in new.signals
        ]
