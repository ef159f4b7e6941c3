#!/usr/bin/env python3
"""Writes the committed seed corpora of the fuzz targets (fuzz/corpus/TARGET/).

Run from anywhere: `python3 fuzz/make-seeds.py` (needs pymavlink, which the interop
test installs). The seeds are small, real inputs that reach deep states quickly:
an arm-takeoff-guided sequence, a mission upload and read-back, parameter traffic,
valid framed messages, a valid RF front-end stream, a small SigMF recording and the
shipped TOML files. The fuzzers mutate from there.
"""
import json
import os
import struct
import zlib

from pymavlink.dialects.v20 import ardupilotmega as mav

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
CORPUS = os.path.join(HERE, "corpus")

# The order of NAMES in fuzz/src/lib.rs.
NAMES = [
    "HEARTBEAT", "SET_MODE", "COMMAND_LONG", "COMMAND_INT", "COMMAND_ACK", "PARAM_SET",
    "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "PARAM_VALUE", "MISSION_COUNT",
    "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT",
    "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT",
    "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT",
    "REQUEST_DATA_STREAM", "FILE_TRANSFER_PROTOCOL", "FOLLOW_TARGET",
    "GLOBAL_POSITION_INT", "ATTITUDE", "GPS_RAW_INT", "SYSTEM_TIME", "TIMESYNC",
    "HOME_POSITION", "STATUSTEXT", "SETUP_SIGNING", "EXTENDED_SYS_STATE",
    "POSITION_TARGET_GLOBAL_INT", "MISSION_CURRENT",
]
GCS = 0x80


def frame(msg, sysid=255, compid=190):
    link = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return bytes(msg.pack(link))


def record(msg, sender):
    """[selector, sender, len, payload] of fuzz/src/lib.rs."""
    f = frame(msg)
    n = f[1]
    payload = f[10:10 + n]
    return bytes([NAMES.index(msg.get_type()), sender, n]) + payload


def write(target, name, data):
    d = os.path.join(CORPUS, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


def cmd(command, *p, target=1, comp=1):
    p = list(p) + [0.0] * (7 - len(p))
    return mav.MAVLink_command_long_message(target, comp, command, 0, *p)


GUIDED = 4
flight = [
    mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3),
    cmd(mav.MAV_CMD_DO_SET_MODE, 1, GUIDED),
    cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1),
    cmd(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10),
    mav.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 0b0000_1001_1100_0111,
        0, 0, 0, 1.0, 0.5, 0, 0, 0, 0, 0, 0),
    mav.MAVLink_set_position_target_global_int_message(
        0, 1, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b0000_1111_1111_1000,
        -353632610, 1491652300, 10, 0, 0, 0, 0, 0, 0, 0, 0),
    cmd(mav.MAV_CMD_NAV_LAND),
]
mission = [mav.MAVLink_mission_count_message(1, 1, 3, 0)]
for seq in range(3):
    mission.append(mav.MAVLink_mission_item_int_message(
        1, 1, seq, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mav.MAV_CMD_NAV_TAKEOFF if seq == 1 else mav.MAV_CMD_NAV_WAYPOINT,
        0, 1, 0, 0, 0, 0, -353632610 + 100 * seq, 1491652300, 10, 0))
mission += [
    mav.MAVLink_mission_request_list_message(1, 1, 0),
    mav.MAVLink_mission_request_int_message(1, 1, 1, 0),
    mav.MAVLink_mission_ack_message(1, 1, 0, 0),
    mav.MAVLink_mission_set_current_message(1, 1, 2),
    cmd(mav.MAV_CMD_DO_SET_MODE, 1, 3),
    mav.MAVLink_mission_clear_all_message(1, 1, 0),
]
params = [
    mav.MAVLink_param_request_list_message(1, 1),
    mav.MAVLink_param_request_read_message(1, 1, b"WPNAV_SPEED", -1),
    mav.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED", 700.0, 9),
    mav.MAVLink_request_data_stream_message(1, 1, 0, 10, 1),
    mav.MAVLink_set_mode_message(1, 1, GUIDED),
]

for name, seq in [("flight", flight), ("mission", mission), ("params", params)]:
    body = b"".join(record(m, GCS) for m in seq)
    steps = bytes([len(seq)] + [40] * len(seq))
    write("autopilot", name, steps + body)

# The companion (sysid 2, component 191): its autopilot's telemetry, parameter
# traffic for it, and an ATCC from the swarm leader.
companion = [
    (mav.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3), 2),
    (mav.MAVLink_global_position_int_message(1000, -353632610, 1491652300, 594000, 10000, 100, 0, 0, 9000), 2),
    (mav.MAVLink_attitude_message(1000, 0.01, 0.02, 1.5, 0, 0, 0), 2),
    (mav.MAVLink_param_request_list_message(2, 191), GCS),
    (mav.MAVLink_param_set_message(2, 191, b"IFC_TG", 302.0, 6), GCS),
    (mav.MAVLink_param_set_message(2, 191, b"FOLL_OFS_X", -3.0, 9), GCS),
    (mav.MAVLink_param_request_read_message(2, 191, b"", 3), GCS),
    (mav.MAVLink_command_ack_message(400, 0), 2),
    (mav.MAVLink_follow_target_message(
        1000, 7, -353632610, 1491652300, 594.0, [1.0, 0.0, 0.0], [0.0] * 3,
        [1.0, 0.0, 0.0, 0.0], [0.0] * 3, [0.0] * 3, 100), 1),
]
for flags in (0, 1, 3, 5):
    write("companion_msgs", f"session-{flags}",
          bytes([flags]) + b"".join(record(m, s) for m, s in companion))

# Framers: a first byte (chunk size − 1), then real frames, MAVLink 2 and 1.
frames = b"".join(frame(m) for m in flight + mission[:3])
link1 = mav.MAVLink(None, srcSystem=1, srcComponent=1)
link1.WIRE_PROTOCOL_VERSION = "1.0"
v1 = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(link1, force_mavlink1=True)
for target in ("mavlink_companion", "mavlink_bridge"):
    write(target, "frames", bytes([255]) + frames + bytes(v1))
    write(target, "frames-split", bytes([6]) + b"\x00garbage\xfd" + frames)

# RF front-end: an array frame (2 elements × 3 snapshots), a beacon setting, an ack.
def rf(kind, payload):
    head = b"SWRF" + bytes([1, kind, 0, 0]) + struct.pack("<I", len(payload)) + payload
    return head + struct.pack("<I", zlib.crc32(head) & 0xFFFFFFFF)


samples = b"".join(struct.pack("<ff", 0.5 * i, -0.25 * i) for i in range(6))
array = struct.pack("<IQddHIBII", 7, 1_000_000, 2e6, 2.4e9, 2, 3, 0, 5, 6) + samples
stream = rf(1, array) + rf(2, bytes([2, 1, 1, 0]) + struct.pack("<f", 10.0)) + \
    rf(3, struct.pack("<III", 7, 5, 6))
write("rf_frontend", "stream", bytes([255]) + stream)
write("rf_frontend", "stream-split", bytes([4]) + stream)

# SigMF: 2 channels × 4 snapshots with geometry and one annotation.
meta = {
    "global": {
        "core:datatype": "cf32_le", "core:version": "1.2.0", "core:sample_rate": 2e6,
        "core:num_channels": 2, "spatial:num_elements": 2, "spatial:channel_index": 0,
        "rfmodel:ifc_chip_rate": 1e6,
    },
    "captures": [{
        "core:sample_start": 0, "core:frequency": 2.4e9,
        "spatial:element_geometry": [{"point": [0.0, 0.0, 0.0]}, {"point": [0.06, 0.0, 0.0]}],
    }],
    "annotations": [{
        "core:sample_start": 0, "core:sample_count": 4,
        "spatial:signal_bearing": {"azimuth": 45.0, "elevation": 5.0, "range": 30.0},
        "rfmodel:waveform": "ifc", "rfmodel:ifc": "2.1", "rfmodel:power_dbm": 10.0,
    }],
}
text = json.dumps(meta).encode()
data = b"".join(struct.pack("<ff", 0.1 * i, 0.2) for i in range(8))
write("sigmf", "recording", struct.pack("<H", len(text)) + text + data)

for target, src in [
    ("airframe_toml", "config/airframes/default.toml"),
    ("airframe_toml", "config/airframes/paper-table1.toml"),
    ("scenario_toml", "config/scenarios/arrow.toml"),
    ("scenario_toml", "config/scenarios/role-change.toml"),
    ("companion_toml", "config/scenarios/straight-follow.companion.toml"),
]:
    with open(os.path.join(ROOT, src), "rb") as f:
        write(target, os.path.basename(src), f.read())
