"""The cia402 cyclic codec, the 402 state-machine tables and EMCY names: golden bytes, the EDS's
types, canopen's own PDO encoding of the same maps byte for byte, and arbitrary bytes into
every decoder."""

from __future__ import annotations

import struct

import canopen
import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.cia402 import codec as c
from drivers.cia402.emcy import EMCY_DLC, Emcy, decode_emcy, encode_emcy, error_name, register_bits, register_for
from drivers.cia402.objects import GENERIC_SERVO_EDS, REQUIRED_OBJECTS, abort_text, load_eds, object_name
from drivers.cia402.states import (
    ENABLE_PATH,
    NEXT_STATE,
    STATUSWORD_STATES,
    TRANSITIONS,
    State,
    command_of,
    next_state,
    state_of,
    statusword,
)

# -- golden bytes ----------------------------------------------------------------------------


def test_sync_heartbeat_nmt_golden_bytes():
    assert c.encode_sync() == b""
    assert c.encode_sync(17) == b"\x11"
    assert c.decode_sync(b"") is None and c.decode_sync(b"\xf0") == 240
    assert c.encode_heartbeat(0x05) == b"\x05"
    assert c.decode_heartbeat(b"\x7f") == 0x7F
    assert c.encode_nmt(0x81, 3) == b"\x81\x03"
    assert c.decode_nmt(b"\x01\x00") == (1, 0)


@pytest.mark.parametrize(
    "data, kind",
    [
        (b"\x00", "value"),
        (b"\xf1", "value"),
        (b"\x01\x02", "dlc"),
    ],
)
def test_bad_sync_refused(data, kind):
    with pytest.raises(c.FrameError) as error:
        c.decode_sync(data)
    assert error.value.kind == kind


def test_pdo_golden_bytes():
    mapping = c.cyclic_mapping(2, velocity=True, torque_actual=True)
    rpdo, (tpdo1, tpdo2) = mapping.rpdos[0], mapping.tpdos
    assert (rpdo.cob_id, tpdo1.cob_id, tpdo2.cob_id) == (0x202, 0x182, 0x282)
    assert (rpdo.dlc, tpdo1.dlc, tpdo2.dlc) == (4, 8, 4)
    assert c.PdoCodec(rpdo).encode(0x000F, -1234) == bytes([0x0F, 0x00, 0x2E, 0xFB])
    assert c.PdoCodec(tpdo1).encode(0x1237, -123456789, 321) == bytes.fromhex("3712eb32a4f84101")
    assert c.PdoCodec(tpdo2).decode(bytes.fromhex("cd810100")) == (98765,)
    assert [o.entry for o in tpdo1.objects] == [0x60410010, 0x60640020, 0x60770010]


def test_pdo_wrong_length_and_range_refused():
    codec = c.PdoCodec(c.cyclic_mapping(1, False, False).tpdos[0])
    with pytest.raises(c.FrameError) as error:
        codec.decode(b"\x00" * 5)
    assert error.value.kind == "dlc" and "TPDO1 of 5 bytes" in str(error.value)
    rpdo = c.PdoCodec(c.cyclic_mapping(1, False, False).rpdos[0])
    with pytest.raises(c.FrameError) as error:
        rpdo.encode(0x0F, 40000)
    assert error.value.kind == "value"


def test_wrap_int32():
    assert c.wrap_int32(2**31) == -(2**31)
    assert c.wrap_int32(-(2**31) - 1) == 2**31 - 1
    assert c.wrap_int32(5) == 5


# -- the EDS ---------------------------------------------------------------------------------


def test_eds_has_every_object_with_the_codecs_types():
    od = load_eds(GENERIC_SERVO_EDS, 1)
    for obj in REQUIRED_OBJECTS:
        assert int(obj) in od, object_name(obj)
    assert od[0x1000].default & 0xFFFF == 402
    assert od[0x6502].default & (1 << 9)
    for mapped in (c.CONTROLWORD, c.TARGET_TORQUE, c.STATUSWORD, c.POSITION_ACTUAL, c.VELOCITY_ACTUAL, c.TORQUE_ACTUAL):
        var = od.get_variable(mapped.index, mapped.subindex)
        assert var.pdo_mappable and len(var) == mapped.bits
        assert (var.data_type in canopen.objectdictionary.datatypes.SIGNED_TYPES) == mapped.signed
    assert od[0x6041].access_type == "ro" and od[0x6040].access_type == "rw"
    assert (od[0x6007].min, od[0x6007].max) == (0, 3)
    assert od[0x1800][1].default == 0x181 and od[0x1801][1].default == 0x80000281


def test_an_eds_missing_an_object_is_named(tmp_path):
    text = GENERIC_SERVO_EDS.read_text()
    start = text.index("[6071]")
    end = text.index("[6072]")
    broken = tmp_path / "broken.eds"
    broken.write_text(text[:start] + text[end:])
    with pytest.raises(ValueError, match=r"lacks 0x6071 \(target torque\)"):
        load_eds(broken, 1)


# -- canopen's own PDO encoding, byte for byte ----------------------------------------------


@pytest.mark.parametrize("velocity, torque_actual", [(False, False), (True, False), (False, True), (True, True)])
def test_codec_matches_canopen_pdo_maps(velocity, torque_actual):
    mapping = c.cyclic_mapping(1, velocity, torque_actual)
    node = canopen.RemoteNode(1, load_eds(GENERIC_SERVO_EDS, 1))
    samples = [(0x000F, -1234, 0x1237, -123456789, 98765, 321), (0, 32767, 0x0240, 2**31 - 1, -(2**31), -32768)]
    for layouts, maps in ((mapping.rpdos, node.rpdo), (mapping.tpdos, node.tpdo)):
        for number, layout in enumerate(layouts, 1):
            pdo = maps[number]
            pdo.clear()
            for mapped in layout.objects:
                pdo.add_variable(mapped.index, mapped.subindex, mapped.bits)
            codec = c.PdoCodec(layout)
            for sample in samples:
                values = {
                    0x6040: sample[0],
                    0x6071: sample[1],
                    0x6041: sample[2],
                    0x6064: sample[3],
                    0x606C: sample[4],
                    0x6077: sample[5],
                }
                ours = codec.encode(*(values[o.index] for o in layout.objects))
                for mapped in layout.objects:
                    pdo[mapped.index].raw = values[mapped.index]
                assert ours == bytes(pdo.data), layout.name
                assert codec.decode(ours) == tuple(values[o.index] for o in layout.objects)


# -- state machine tables -------------------------------------------------------------------


def test_statusword_table_matches_canopen():
    from canopen.profiles.p402 import State402

    ours = {state.name.replace("_", " "): (mask, value) for mask, value, state in STATUSWORD_STATES}
    assert ours == State402.SW_MASK


def test_transitions_are_canopens_and_each_leads_where_it_says():
    from canopen.profiles.p402 import State402

    for (start, end), word in TRANSITIONS.items():
        key = (start.name.replace("_", " "), end.name.replace("_", " "))
        assert State402.TRANSITIONTABLE[key] == word, key
        previous = 0 if word & 0x80 else 0x0F
        assert next_state(start, previous, word) is end, key


def test_every_state_reports_itself():
    for state in State:
        assert state_of(statusword(state)) is state


def test_enable_path_and_fault_reset_edge():
    for start, end in zip(ENABLE_PATH, ENABLE_PATH[1:]):
        assert next_state(start, 0, TRANSITIONS[start, end]) is end
    assert next_state(State.FAULT, 0x80, 0x80) is State.FAULT  # no rising edge
    assert next_state(State.FAULT, 0x00, 0x0F) is State.FAULT
    assert next_state(State.SWITCH_ON_DISABLED, 0, 0x0F) is State.SWITCH_ON_DISABLED  # no shortcut
    assert next_state(State.READY_TO_SWITCH_ON, 0, 0x0F) is State.OPERATION_ENABLED  # 3 + 4
    words = {"shutdown": 0x06, "switch on": 0x07, "enable operation": 0x0F, "disable voltage": 0x00, "quick stop": 0x02}
    assert {command.value for _, command in NEXT_STATE} == set(words)
    assert all(command_of(word).value == name for name, word in words.items())


@given(st.integers(0, 0xFFFF))
def test_state_of_any_word_is_a_state_or_none(word):
    state = state_of(word)
    assert state is None or isinstance(state, State)


# -- EMCY ------------------------------------------------------------------------------------


def test_emcy_golden_bytes_and_names():
    data = encode_emcy(0x8130, register_for(0x8130))
    assert data == bytes([0x30, 0x81, 0x11, 0, 0, 0, 0, 0])
    emcy = decode_emcy(data)
    assert emcy == Emcy(0x8130, 0x11, b"\x00" * 5)
    assert emcy.describe() == "EMCY 0x8130 life guard error or heartbeat error, error register generic, communication"
    assert error_name(0x2311) == "continuous over current (0x2311)"
    assert error_name(0x7121) == "power (0x7121)"
    assert error_name(0xA000) == "unknown error 0xA000"
    assert register_bits(0x81) == ["generic", "manufacturer"]
    assert decode_emcy(encode_emcy(0, 0)).is_reset


def test_abort_and_object_text():
    assert abort_text(0x06020000) == "0x06020000 (object does not exist in the object dictionary)"
    assert object_name(0x6071) == "0x6071 (target torque)"
    assert object_name(0x1018, 2) == "0x1018:02 (identity)"


# -- arbitrary bytes into every decoder ------------------------------------------------------

DECODERS = {
    "sync": c.decode_sync,
    "heartbeat": c.decode_heartbeat,
    "nmt": c.decode_nmt,
    "emcy": decode_emcy,
    **{
        layout.name: c.PdoCodec(layout).decode
        for layout in c.cyclic_mapping(1, True, True).rpdos + c.cyclic_mapping(1, True, True).tpdos
    },
}


@pytest.mark.parametrize("name", sorted(DECODERS))
def test_decoders_take_any_bytes(name, property_settings):
    decode = DECODERS[name]

    @property_settings
    @given(data=st.binary(max_size=8))
    def check(data):
        try:
            decode(data)
        except c.FrameError as error:
            assert error.kind in c.FRAME_ERROR_KINDS
        else:
            assert name != "emcy" or len(data) == EMCY_DLC, "an EMCY of the wrong length was decoded"

    check()


def test_codec_cases_run_and_meet_the_target():
    from hil.benchmarks.codec import TARGET_NS, time_ns

    cases = c.codec_cases(c.cyclic_mapping(1, True, True))
    assert {frame for frame, _ in cases} >= {"SYNC", "RPDO1", "TPDO1", "TPDO2", "EMCY", "HEARTBEAT"}
    for (frame, operation), (fn, args) in cases.items():
        fn(*args)
        timing = time_ns(fn, args, batches=20, calls=200)
        assert timing["median_ns"] < 5 * TARGET_NS, (frame, operation, timing)  # loose: shared CI hosts
    assert struct.calcsize("<Hi") == 6
