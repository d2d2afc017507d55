"""The DBC exported for a cia402 rig (``drivers/cia402/dbc.py``), read by cantools: a second,
independent view of the wire.

cantools parses the text this package writes by hand and decodes frames that the cia402 codec
encoded (byte for byte both ways), and every frame of an in-process closed loop, whose decoded
torques and positions must be the run's own. The same check over vcan0 between two processes,
from a candump, is ``tests/test_vcan_protocols.py``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import can
import cantools
import numpy as np
import pytest

from drivers.cia402.codec import PdoCodec, cyclic_mapping, encode_heartbeat, encode_nmt, encode_sync
from drivers.cia402.dbc import rig_dbc, rig_frames
from drivers.cia402.emcy import encode_emcy
from drivers.cia402.objects import NmtCommand, NmtState
from drivers.rig import Rig, load_rig
from hil.loop.session import plan_run, resolve_rig, run_in_process


def database(rig: Rig) -> cantools.database.can.Database:
    return cantools.database.load_string(rig_dbc(rig), "dbc", strict=True)


@pytest.fixture(scope="module")
def rig() -> Rig:
    return load_rig("scara-cia402")


def variant(rig: Rig, **settings: object) -> Rig:
    """``rig`` with other cia402 settings (and the drives' velocity with ``velocity_source``)."""
    velocity = settings.pop("velocity_source", rig.velocity_source)
    return replace(
        rig, velocity_source=velocity, drive=replace(rig.drive, settings=replace(rig.drive.settings, **settings))
    )


def test_every_frame_of_the_rig_is_declared_once_with_its_cob_id(rig):
    db = database(rig)
    ids = {m.name: m.frame_id for m in db.messages}
    assert ids == {
        "NMT": 0x000,
        "SYNC": 0x080,
        "EMCY_joint1": 0x081,
        "EMCY_joint2": 0x082,
        "TPDO1_joint1": 0x181,
        "TPDO1_joint2": 0x182,
        "RPDO1_joint1": 0x201,
        "RPDO1_joint2": 0x202,
        "SDO_TX_joint1": 0x581,
        "SDO_TX_joint2": 0x582,
        "SDO_RX_joint1": 0x601,
        "SDO_RX_joint2": 0x602,
        "HEARTBEAT_joint1": 0x701,
        "HEARTBEAT_joint2": 0x702,
        "HEARTBEAT_Controller": 0x764,
    }
    assert {m.name: m.length for m in db.messages if "PDO" in m.name or m.name == "SYNC"} == {
        "SYNC": 0,
        "TPDO1_joint1": 6,
        "TPDO1_joint2": 6,
        "RPDO1_joint1": 4,
        "RPDO1_joint2": 4,
    }
    assert db.get_message_by_name("TPDO1_joint1").senders == ["joint1"]
    assert db.get_message_by_name("RPDO1_joint2").signals[1].receivers == ["joint2"]


def test_the_text_pins_the_layout_and_the_joint_scaling(rig):
    text = rig_dbc(rig)
    # 4096 increments per motor rev, gear 100: 65 190 increments per joint rad; rated 0.5 N·m ×
    # gear 100: 0.05 N·m per ‰ at the joint, joint 2 mounted the other way round
    assert " SG_ position_actual : 16|32@1- (1.5339807878856413e-05,0) " in text
    assert ' SG_ target_torque : 16|16@1- (0.05,0) [-1638.4|1638.3500000000001] "Nm" joint1\n' in text
    assert " SG_ target_torque : 16|16@1- (-0.05,0) " in text
    assert "BO_ 1892 HEARTBEAT_Controller: 1 Controller\n" in text
    assert (
        'VAL_ 513 controlword 0 "disable_voltage" 2 "quick_stop" 6 "shutdown" 7 "switch_on" 15 "enable_operation" '
        '128 "fault_reset" ;' in text
    )


@pytest.mark.parametrize("node, word, permille", [(1, 0x000F, -1234), (2, 0x0006, 6660), (1, 0x0000, -32768)])
def test_an_rpdo_of_the_codec_decodes_to_its_permille_and_joint_torque(rig, node, word, permille):
    db = database(rig)
    codec = PdoCodec(cyclic_mapping(node, False, False).rpdos[0])
    data = codec.encode(word, permille)
    assert db.decode_message(0x200 + node, data, scaling=False, decode_choices=False) == {
        "controlword": word,
        "target_torque": permille,
    }
    joint = rig.joints[node - 1]
    assert db.decode_message(0x200 + node, data)["target_torque"] == pytest.approx(joint.direction * permille * 0.05)
    assert db.encode_message(0x200 + node, {"controlword": word, "target_torque": permille}, scaling=False) == data
    if word == 0x000F:
        assert db.decode_message(0x200 + node, data)["controlword"] == "enable_operation"


@pytest.mark.parametrize("node, counts", [(1, 45214), (2, -87709), (1, -(2**31)), (2, 2**31 - 1)])
def test_a_tpdo_of_the_codec_decodes_to_its_increments_and_the_joint_angle(rig, node, counts):
    db = database(rig)
    codec = PdoCodec(cyclic_mapping(node, False, False).tpdos[0])
    data = codec.encode(0x1237, counts)
    assert db.decode_message(0x180 + node, data, scaling=False, decode_choices=False) == {
        "statusword": 0x1237,
        "position_actual": counts,
    }
    joint = rig.joints[node - 1]
    q = db.decode_message(0x180 + node, data)["position_actual"]
    assert q == pytest.approx(joint.joint_rad(counts - joint.home_count), rel=1e-12, abs=1e-12)


def test_the_optional_objects_and_the_sync_counter_follow_the_settings(rig):
    other = variant(rig, sync_counter_overflow=16, torque_actual=True, velocity_source="drive")
    db = database(other)
    mapping = cyclic_mapping(2, True, True)
    tpdo1, tpdo2 = (PdoCodec(layout) for layout in mapping.tpdos)
    assert db.decode_message(0x182, tpdo1.encode(0x1237, -5, 321), scaling=False, decode_choices=False) == {
        "statusword": 0x1237,
        "position_actual": -5,
        "torque_actual": 321,
    }
    assert db.decode_message(0x182, tpdo1.encode(0x1237, -5, 321))["torque_actual"] == pytest.approx(-321 * 0.05)
    assert db.decode_message(0x282, tpdo2.encode(65190))["velocity_actual"] == pytest.approx(
        -65190 / other.joints[1].counts_per_rad
    )
    assert db.decode_message(0x080, encode_sync(7)) == {"counter": 7}
    assert database(rig).decode_message(0x080, encode_sync()) == {}


def test_emcy_heartbeat_and_nmt_decode_to_their_names(rig):
    db = database(rig)
    emcy = db.decode_message(0x082, encode_emcy(0x8130, 0x11, b"\x01\x02\x03\x04\x05"))
    assert str(emcy["error_code"]) == "life_guard_error_or_heartbeat_error" and emcy["manufacturer"] == 0x0504030201
    assert db.decode_message(0x082, encode_emcy(0x8130, 0x11), decode_choices=False)["error_code"] == 0x8130
    assert db.decode_message(0x082, encode_emcy(0x8130, 0x11))["error_register"] == 0x11
    assert db.decode_message(0x701, encode_heartbeat(NmtState.OPERATIONAL)) == {"nmt_state": "operational"}
    assert db.decode_message(0x764, encode_heartbeat(NmtState.BOOT_UP)) == {"nmt_state": "boot_up"}
    assert db.decode_message(0x000, encode_nmt(NmtCommand.START, 0)) == {"command": "start", "node": 0}


def test_a_rig_on_another_protocol_is_refused_by_name():
    with pytest.raises(ValueError, match=r"rig scara .*'hil-drive', not cia402"):
        rig_frames(load_rig("scara"))


def test_every_frame_of_a_closed_loop_decodes_to_the_runs_torques_and_positions(rig):
    """A tap on the in-process bus sees every frame of a 0.1-s SCARA run; decoded by cantools
    from the DBC, the RPDOs carry the run's torques in ‰ and the TPDOs the angles it measured."""
    plan = plan_run(resolve_rig("scara-cia402"), None, None, 0.1)
    tap = can.Bus(interface="virtual", channel="hil-in-process")  # run_in_process's channel
    try:
        result, outcome, emulator = run_in_process(plan)
        frames = []
        while (msg := tap.recv(0.0)) is not None:
            frames.append(msg)
    finally:
        tap.shutdown()
    assert result["stop_reason"] is None and result["cycles"] == 100
    db = database(rig)
    decoded = [
        (msg.arbitration_id, db.decode_message(msg.arbitration_id, msg.data, scaling=False, decode_choices=False))
        for msg in frames
    ]
    names = {db.get_message_by_frame_id(i).name for i, _ in decoded}
    assert {"NMT", "SYNC", "SDO_RX_joint1", "SDO_TX_joint2", "HEARTBEAT_Controller", "HEARTBEAT_joint1"} <= names
    syncs = sum(i == 0x080 for i, _ in decoded)
    for j, joint in enumerate(rig.joints):
        n = joint.node_id
        permille = [d["target_torque"] for i, d in decoded if i == 0x200 + n]
        per_nm = 1000.0 / (joint.gear_ratio * 0.5)
        expected = [round(joint.direction * tau * per_nm) for tau in outcome.run.torque_nm[:, j]]
        assert permille[:100] == expected and set(permille[100:]) == {0}  # then zero() at the end
        positions = [d["position_actual"] for i, d in decoded if i == 0x180 + n]
        assert len(positions) == syncs  # one TPDO1 per SYNC
        measured = [joint.joint_rad(c - joint.home_count) for c in positions[:100]]
        assert measured == list(outcome.run.q_rad[:, j])  # the angles the loop measured, exactly
        assert positions[-1] == int(joint.counts_from_home(emulator["q_rad"][j])) + joint.home_count
    scaled = [db.decode_message(0x201, m.data)["target_torque"] for m in frames if m.arbitration_id == 0x201][:100]
    assert np.allclose(scaled, outcome.run.torque_nm[:, 0], atol=0.5 * 0.05 + 1e-12)  # within half a ‰
    assert math.isclose(max(abs(v) for v in scaled), result["peak_torque_nm"][0], abs_tol=0.025)


def test_hil_drives_dbc_prints_the_rigs_dbc_and_refuses_a_protocol_without_one(capsys, tmp_path):
    from hil.cli.drives_dbc import main

    assert main(["--rig", "scara-cia402"]) == 0
    assert capsys.readouterr().out == rig_dbc(load_rig("scara-cia402"))
    assert main(["--rig", "scara-cia402", "--out", str(tmp_path / "bus.dbc")]) == 0
    assert "15 frames of rig scara-cia402 (cia402)" in capsys.readouterr().err
    assert cantools.database.load_file(str(tmp_path / "bus.dbc")).get_message_by_name("TPDO1_joint2").frame_id == 0x182
    assert main(["--rig", "scara-odrive"]) == 2
    assert capsys.readouterr().err.strip() == (
        "hil drives dbc: error: rig scara-odrive: protocol 'odrive' has no DBC to export (there is one for cia402, "
        "hil-drive; odrive's own CANSimple DBC ships with the odrive-can package)"
    )
