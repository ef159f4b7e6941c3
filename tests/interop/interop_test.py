#!/usr/bin/env python3
"""Interop test: stock pymavlink flies a sitl-bridge vehicle with its own helpers,
then pymavlink's mavlogdump.py reads the .tlog the bridge wrote.

  interop_test.py flight --port PORT     (the bridge is running)
  interop_test.py tlog --tlog FILE       (after the bridge stopped)

Each prints one line per check and a closing `N passed, N failed`, and exits
non-zero if any check failed. Every wait has a timeout.
"""

import argparse
import re
import subprocess
import sys
import time

from pymavlink import mavutil, mavwp

COPTER_GUIDED = 4
results = []


def check(name, ok, detail=""):
    results.append(bool(ok))
    print(("PASS " if ok else "FAIL ") + name + (": " + detail if detail else ""), flush=True)
    return ok


def finish():
    passed = sum(results)
    failed = len(results) - passed
    print(f"{passed} passed, {failed} failed", flush=True)
    sys.exit(0 if failed == 0 and passed > 0 else 1)


def wait_for(master, pred, types, timeout):
    """First message of `types` for which pred(msg) holds, within timeout seconds."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        m = master.recv_match(type=types, blocking=True, timeout=0.5)
        if m is not None and m.get_srcComponent() == 1 and pred(m):
            return m
    return None


def ack_of(master, command, timeout=10):
    m = wait_for(master, lambda m: m.command == command, "COMMAND_ACK", timeout)
    return None if m is None else m.result


def upload_mission(master, lat0, lon0):
    """Upload with MAVWPLoader as MAVProxy's wp module does; returns the ack type."""
    loader = mavwp.MAVWPLoader()
    frame_rel = mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [
        (mavutil.mavlink.MAV_CMD_NAV_WAYPOINT, mavutil.mavlink.MAV_FRAME_GLOBAL_INT, 0.0, 0.0, 0.0),
        (mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, frame_rel, 0.0, 0.0, 10.0),
        (mavutil.mavlink.MAV_CMD_NAV_WAYPOINT, frame_rel, 0.0001, 0.0, 10.0),
        (mavutil.mavlink.MAV_CMD_NAV_WAYPOINT, frame_rel, 0.0001, 0.0001, 10.0),
    ]
    for seq, (cmd, frame, dlat, dlon, alt) in enumerate(items):
        loader.add(mavutil.mavlink.MAVLink_mission_item_int_message(
            master.target_system, master.target_component, seq, frame, cmd,
            0, 1, 0, 0, 0, 0,
            int((lat0 + dlat) * 1e7), int((lon0 + dlon) * 1e7), alt))
    master.waypoint_clear_all_send()
    wait_for(master, lambda m: True, "MISSION_ACK", 5)
    master.waypoint_count_send(loader.count())
    deadline = time.time() + 20
    while time.time() < deadline:
        m = master.recv_match(type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"],
                              blocking=True, timeout=0.5)
        if m is None:
            continue
        if m.get_type() == "MISSION_ACK":
            return loader, m.type
        master.mav.send(loader.wp(m.seq))
    return loader, None


def flight(port):
    master = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255,
                                        source_component=190, autoreconnect=False)
    hb = master.wait_heartbeat(timeout=20)
    if not check("wait_heartbeat", hb is not None):
        finish()
    check("heartbeat says QUADROTOR / ARDUPILOTMEGA",
          hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
          and hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
          f"type {hb.type} autopilot {hb.autopilot}")
    check("pymavlink sees mode STABILIZE", master.flightmode == "STABILIZE", master.flightmode)
    master.mav.request_data_stream_send(master.target_system, master.target_component,
                                        mavutil.mavlink.MAV_DATA_STREAM_ALL, 10, 1)

    master.set_mode("GUIDED")
    check("set_mode('GUIDED') acknowledged",
          ack_of(master, mavutil.mavlink.MAV_CMD_DO_SET_MODE) == mavutil.mavlink.MAV_RESULT_ACCEPTED)
    hb = wait_for(master, lambda m: m.custom_mode == COPTER_GUIDED, "HEARTBEAT", 10)
    check("heartbeat shows GUIDED", hb is not None and master.flightmode == "GUIDED",
          master.flightmode)

    # As on ArduCopter, no position (and no arming in GUIDED) until the EKF has
    # set its origin from GPS, 7.5 s after boot: ask for GPS_GLOBAL_ORIGIN until
    # it comes.
    origin = None
    deadline = time.time() + 30
    while origin is None and time.time() < deadline:
        master.mav.command_long_send(master.target_system, master.target_component,
                                     mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                     49, 0, 0, 0, 0, 0, 0)
        origin = wait_for(master, lambda m: True, "GPS_GLOBAL_ORIGIN", 1)
    check("GPS_GLOBAL_ORIGIN once the EKF has its origin", origin is not None)

    master.arducopter_arm()
    check("arducopter_arm() acknowledged",
          ack_of(master, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
          == mavutil.mavlink.MAV_RESULT_ACCEPTED)
    master.motors_armed_wait()  # pymavlink's own helper; run.sh bounds the whole test
    check("motors_armed_wait() returns armed", master.motors_armed())

    master.mav.command_long_send(master.target_system, master.target_component,
                                 mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 10)
    check("takeoff by COMMAND_LONG acknowledged",
          ack_of(master, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF) == mavutil.mavlink.MAV_RESULT_ACCEPTED)
    up = wait_for(master, lambda m: m.relative_alt > 9500, "GLOBAL_POSITION_INT", 60)
    check("GLOBAL_POSITION_INT climbs past 9.5 m", up is not None,
          "" if up is None else f"relative_alt {up.relative_alt} mm")

    gpi = wait_for(master, lambda m: True, "GLOBAL_POSITION_INT", 5)
    home = wait_for(master, lambda m: True, "HOME_POSITION", 5)
    lat0 = (home.latitude if home else gpi.lat) / 1e7
    lon0 = (home.longitude if home else gpi.lon) / 1e7
    loader, ack = upload_mission(master, lat0, lon0)
    check("mission upload with MAVWPLoader accepted",
          ack == mavutil.mavlink.MAV_MISSION_ACCEPTED, f"ack {ack}")

    master.waypoint_request_list_send()
    count = wait_for(master, lambda m: True, "MISSION_COUNT", 10)
    check("mission count read back", count is not None and count.count == loader.count(),
          "" if count is None else f"{count.count} of {loader.count()}")

    # The SET_MODE message (as older GCSs send it) is acknowledged as ArduCopter
    # does: COMMAND_ACK with command 11, the message's id.
    master.mav.set_mode_send(master.target_system,
                             mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3)
    check("SET_MODE AUTO acknowledged as command 11",
          ack_of(master, mavutil.mavlink.MAVLINK_MSG_ID_SET_MODE)
          == mavutil.mavlink.MAV_RESULT_ACCEPTED)
    hb = wait_for(master, lambda m: m.custom_mode == 3, "HEARTBEAT", 10)
    check("set_mode('AUTO')", hb is not None and master.flightmode == "AUTO", master.flightmode)
    reached = wait_for(master, lambda m: m.seq == 3, "MISSION_ITEM_REACHED", 90)
    check("AUTO reaches the last waypoint", reached is not None)

    master.set_mode("LAND")
    down = wait_for(master, lambda m: m.relative_alt < 300, "GLOBAL_POSITION_INT", 90)
    check("LAND comes down", down is not None)
    deadline = time.time() + 30
    while time.time() < deadline and master.motors_armed():
        master.wait_heartbeat(timeout=1)
    check("disarmed after landing", not master.motors_armed())
    master.close()
    finish()


def tlog(path):
    out = subprocess.run(["mavlogdump.py", path], capture_output=True, text=True, timeout=120)
    check("mavlogdump.py exits 0", out.returncode == 0, out.stderr.strip()[-300:])
    # Lines read "YYYY-MM-DD hh:mm:ss.ss: NAME {field : value, ...}".
    line_re = re.compile(r"^(\d{4})-\d\d-\d\d [\d:.]+: (\w+) \{")
    types = {}
    years = set()
    for line in out.stdout.splitlines():
        m = line_re.match(line)
        if m:
            years.add(int(m.group(1)))
            types[m.group(2)] = types.get(m.group(2), 0) + 1
    this_year = time.gmtime().tm_year
    check("mavlogdump.py prints this year's dates", years and years <= {this_year - 1, this_year},
          f"years {sorted(years)}")
    for name in ["HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "SYS_STATUS",
                 "COMMAND_LONG", "COMMAND_ACK", "MISSION_ITEM_INT", "MISSION_ACK"]:
        check(f"tlog lists {name}", types.get(name, 0) > 0, f"{types.get(name, 0)} messages")
    # Timestamps: pymavlink reads them from the 8-byte prefix; they must be now-ish
    # and never go backwards.
    mlog = mavutil.mavlink_connection(path)
    stamps = []
    while True:
        m = mlog.recv_match()
        if m is None:
            break
        stamps.append(m._timestamp)
    now = time.time()
    check("tlog timestamps are recent Unix times",
          stamps and abs(stamps[0] - now) < 3600 * 24, f"first {stamps[:1]}")
    check("tlog timestamps never decrease",
          all(b >= a for a, b in zip(stamps, stamps[1:])), f"{len(stamps)} records")
    # pymavlink's mavloss.py counts sequence gaps per sender: each message is in
    # the log once per vehicle, so there are none (the GCS and companion ports'
    # copies under one sender used to read as 92-94 % loss).
    out = subprocess.run(["mavloss.py", path], capture_output=True, text=True, timeout=120)
    total = re.search(r"Total: (\d+) packets, (\d+) lost ([\d.]+)%", out.stdout)
    check("mavloss.py reads the tlog", out.returncode == 0 and total is not None,
          out.stdout[-200:] + out.stderr[-200:])
    if total:
        check("mavloss.py reports no loss", int(total.group(2)) == 0,
              f"{total.group(2)} of {total.group(1)} lost ({total.group(3)} %)")
    finish()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("flight")
    f.add_argument("--port", type=int, required=True)
    t = sub.add_parser("tlog")
    t.add_argument("--tlog", required=True)
    a = ap.parse_args()
    if a.cmd == "flight":
        flight(a.port)
    else:
        tlog(a.tlog)


if __name__ == "__main__":
    main()
