"""groundstation.param_client: list with gaps, get, verified set, encodings, QGC parameter files."""

import contextlib
import time
import uuid

import pytest

from protocol import mavlink_vamex as mv

from groundstation.connection import Connection
from groundstation.errors import BadFile, NoAnswer, Rejected
from gcs_mock_vehicle import DEFAULT_PARAMS, Faults, MockVehicle
from groundstation.param_client import (
    ENCODE_BYTEWISE,
    ENCODE_C_CAST,
    Param,
    ParamClient,
    decode_value,
    encode_value,
    load_param_file,
    param_file_text,
    save_param_file,
)


@contextlib.contextmanager
def vehicle_and_gcs(faults=None, timeout_s=5.0):
    name = f"loopback:param-{uuid.uuid4().hex}"
    veh = MockVehicle(name, 1, faults=faults, speed=1.0)
    conn = Connection(name, 1, timeout_s=timeout_s, statustext_out=None)
    veh.start()
    try:
        conn.wait_vehicle()
        yield veh, conn
    finally:
        conn.close()
        veh.stop()


def test_list_fills_gaps_by_index():
    with vehicle_and_gcs(Faults(drop_out={"PARAM_VALUE": 3})) as (veh, conn):
        pc = ParamClient(conn, timeout_s=0.3)
        params = pc.list()
        assert sorted(params) == sorted(n for n, *_ in DEFAULT_PARAMS)
        assert params["SYS_AUTOSTART"].value == 4001 and params["SYS_AUTOSTART"].type == mv.MAV_PARAM_TYPE_INT32
        assert params["MPC_KV_X"].value == pytest.approx(0.5)
        by_index = [m.param_index for m in veh.received if m.get_type() == "PARAM_REQUEST_READ"]
        assert sorted(by_index) == [0, 1, 2]  # the three lost ones, one by one


def test_get_and_verified_set():
    with vehicle_and_gcs() as (veh, conn):
        pc = ParamClient(conn)
        assert pc.get("MPC_KV_X").value == pytest.approx(0.5)
        p = pc.set("MPC_KV_X", 0.7)
        assert p.value == pytest.approx(0.7) and veh.params["MPC_KV_X"][0] == pytest.approx(0.7)
        p = pc.set("AUG_MODE", 2)  # INT32, byte-wise as PX4
        assert p.value == 2 and veh.params["AUG_MODE"][0] == 2
        assert pc.encoding == ENCODE_BYTEWISE


def test_refused_value_is_an_error():
    with vehicle_and_gcs() as (veh, conn):
        pc = ParamClient(conn)
        with pytest.raises(Rejected, match=r"kept AUG_MODE = 0 \(asked for 7\): the value was refused"):
            pc.set("AUG_MODE", 7)  # out of the vehicle's range
        with pytest.raises(Rejected, match="integer parameter"):
            pc.set("AUG_MODE", 1.5)
        veh.faults.param_reject.add("MPC_KV_Y")
        with pytest.raises(Rejected, match="kept MPC_KV_Y = 0.5"):
            pc.set("MPC_KV_Y", 1.0)


def test_unknown_parameter_times_out_with_a_hint():
    with vehicle_and_gcs() as (veh, conn):
        t0 = time.monotonic()
        with pytest.raises(NoAnswer, match=r"no PARAM_VALUE for NO_SUCH_PARAM from vehicle 1 after 2 resends \(does it exist\?"):
            ParamClient(conn, timeout_s=0.2, retries=2).get("NO_SUCH_PARAM")
        assert time.monotonic() - t0 < 1.2
        sent = [m for m in veh.received if m.get_type() == "PARAM_REQUEST_READ"]
        assert len(sent) == 3


@pytest.mark.parametrize("ptype,value", [(mv.MAV_PARAM_TYPE_INT32, -123456), (mv.MAV_PARAM_TYPE_UINT8, 200),
                                         (mv.MAV_PARAM_TYPE_INT16, -3), (mv.MAV_PARAM_TYPE_UINT32, 4000000000),
                                         (mv.MAV_PARAM_TYPE_REAL32, 0.25)])
@pytest.mark.parametrize("encoding", [ENCODE_BYTEWISE, ENCODE_C_CAST])
def test_encodings_round_trip(ptype, value, encoding):
    if encoding == ENCODE_C_CAST and ptype == mv.MAV_PARAM_TYPE_UINT32:
        value = 4000000  # a float32 carries integers up to 2^24 exactly in a C cast
    wire = encode_value(value, ptype, encoding)
    assert decode_value(wire, ptype, encoding) == value
    if encoding == ENCODE_BYTEWISE and ptype == mv.MAV_PARAM_TYPE_INT32:
        import struct

        assert struct.pack("<f", wire) == struct.pack("<i", value)
    with pytest.raises(ValueError):
        encode_value(2**40, mv.MAV_PARAM_TYPE_INT32, encoding)


def test_param_file_is_qgc_format_and_round_trips(tmp_path):
    params = [Param("MPC_KV_X", 0.30000001192092896, mv.MAV_PARAM_TYPE_REAL32, 0, 2, 1),
              Param("AUG_MODE", 2, mv.MAV_PARAM_TYPE_INT32, 1, 2, 1)]
    path = tmp_path / "v.params"
    save_param_file(path, params, 1)
    text = path.read_text()
    assert text.startswith("# Onboard parameters for Vehicle 1\n")
    assert "# Vehicle-Id Component-Id Name Value Type\n" in text
    assert "1\t1\tMPC_KV_X\t0.300000011920928955\t9\n" in text
    assert "1\t1\tAUG_MODE\t2\t6\n" in text
    back = load_param_file(path)
    assert [(p.name, p.value, p.type, p.vehicle_id, p.component_id) for p in back] == \
        [("MPC_KV_X", 0.30000001192092896, 9, 1, 1), ("AUG_MODE", 2, 6, 1, 1)]
    assert param_file_text(params, 1) == text


@pytest.mark.parametrize("body,fault", [
    ("1\t1\tMPC_KV_X\t0.5\n", r"line 2: has 4 fields, expected 5"),
    ("1\t1\tMPC_KV_X\tabc\t9\n", r"line 2: MPC_KV_X: value 'abc' is not a number"),
    ("1\t1\tMPC_KV_X\tnan\t9\n", r"line 2: MPC_KV_X: value 'nan' is not finite"),
    ("1\t1\tAUG_MODE\t1.5\t6\n", r"line 2: AUG_MODE: value '1.5' is not an integer"),
    ("1\t1\tAUG_MODE\t1\t11\n", r"line 2: AUG_MODE: unsupported type 11"),
    ("1\t1\tA_NAME_LONGER_THAN_16\t1\t9\n", r"line 2: parameter name .* 1..16 characters"),
    ("1\t1\tX\t1\t9\n1\t1\tX\t2\t9\n", r"line 3: X appears twice \(first on line 2\)"),
    ("", r"no parameters in the file"),
])
def test_bad_param_files_name_the_line_and_fault(tmp_path, body, fault):
    path = tmp_path / "bad.params"
    path.write_text("# header\n" + body)
    with pytest.raises(BadFile, match=fault) as err:
        load_param_file(path)
    assert str(path) in str(err.value)
