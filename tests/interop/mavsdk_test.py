#!/usr/bin/env python3
"""Interop test: stock MAVSDK (the mavsdk-grpc Python package with the
mavsdk_server it ships) against a running sitl-bridge vehicle, as a MAVSDK user
connects to ArduCopter SITL.

  mavsdk_test.py --port PORT

Connects with System().connect(system_address="tcpout://127.0.0.1:PORT"), waits
for a position and home, uploads a 3-item mission (after home, by the
mission_raw plugin) and downloads it back, arms,
takes off to 5 m and checks the peak of the relative altitude (at most 5.2 m)
and that it settles within 0.2 m, sets FOLL_ENABLE = 1 and FOLLOW (mode 23,
through a COMMAND_LONG DO_SET_MODE sent with the mavlink_direct plugin: MAVSDK
has no call for ArduPilot's custom modes) and reads it back as MAVSDK's
FOLLOW_ME, then lands and waits for the disarm. Prints one line per check and
`N passed, N failed`; exits non-zero on a failure. Every wait has a timeout; the
mavsdk_server it starts is stopped at the end.
"""

import argparse
import asyncio
import json
import sys

from mavsdk_grpc import System
from mavsdk_grpc.mavlink_direct import MavlinkMessage
from mavsdk_grpc.mission_raw import MissionItem as RawItem
from mavsdk_grpc.telemetry import FlightMode

results = []


def check(name, ok, detail=""):
    results.append(bool(ok))
    print(("PASS " if ok else "FAIL ") + name + (": " + detail if detail else ""), flush=True)
    return ok


async def first(stream, pred, timeout_s):
    """The first item of an async stream that satisfies pred, or None on timeout."""

    async def scan():
        async for x in stream:
            if pred(x):
                return x
        return None

    try:
        return await asyncio.wait_for(scan(), timeout_s)
    except asyncio.TimeoutError:
        return None


def raw_item(seq, frame, command, x, y, z):
    return RawItem(seq, frame, command, 1 if seq == 0 else 0, 1, 0.0, 0.0, 0.0, 0.0, x, y, z, 0)


async def run(port, grpc_port):
    drone = System(port=grpc_port)
    try:
        await asyncio.wait_for(
            drone.connect(system_address=f"tcpout://127.0.0.1:{port}"), 30
        )
        state = await first(drone.core.connection_state(), lambda s: s.is_connected, 30)
        if not check("connect over tcpout://", state is not None):
            return
        health = await first(
            drone.telemetry.health(),
            lambda h: h.is_global_position_ok and h.is_home_position_ok,
            60,
        )
        if not check("global position and home", health is not None):
            return
        home = await first(drone.telemetry.home(), lambda _: True, 10)

        # Mission round trip through mission_raw, as ArduPilot users of MAVSDK
        # upload (item 0 is home): home, takeoff to 10 m, two waypoints.
        lat0 = round(home.latitude_deg * 1e7)
        lon0 = round(home.longitude_deg * 1e7)
        rel = 6  # MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        sent = [
            raw_item(0, 0, 16, lat0, lon0, home.absolute_altitude_m),
            raw_item(1, rel, 22, 0, 0, 10.0),
            raw_item(2, rel, 16, lat0 + 2000, lon0, 10.0),
            raw_item(3, rel, 16, lat0 + 2000, lon0 + 3000, 12.0),
        ]
        await asyncio.wait_for(drone.mission_raw.upload_mission(sent), 30)
        got = await asyncio.wait_for(drone.mission_raw.download_mission(), 30)
        same = len(got) == len(sent) and all(
            (a.command, a.frame, a.x, a.y) == (b.command, b.frame, b.x, b.y)
            and abs(a.z - b.z) < 0.01
            for a, b in zip(sent[1:], got[1:])
        )
        check(
            "mission upload and download (3 items after home)",
            same,
            f"{len(got)} items: "
            + ", ".join(f"({i.command} {i.frame} {i.x} {i.y} {i.z:.1f})" for i in got),
        )

        # Takeoff to 5 m: the peak of the relative altitude and where it settles.
        await drone.action.set_takeoff_altitude(5.0)
        await asyncio.wait_for(drone.action.arm(), 20)
        await asyncio.wait_for(drone.action.takeoff(), 20)
        peak, last = 0.0, 0.0

        async def watch():
            nonlocal peak, last
            async for p in drone.telemetry.position():
                last = p.relative_altitude_m
                peak = max(peak, last)

        try:
            # The bridge runs at 5× real time: 6 s is 30 s simulated.
            await asyncio.wait_for(watch(), 6)
        except asyncio.TimeoutError:
            pass
        check("takeoff to 5 m: peak ≤ 5.2 m", peak <= 5.2 and peak > 4.5, f"peak {peak:.2f} m")
        check("takeoff to 5 m: settled within 0.2 m", abs(last - 5.0) <= 0.2, f"at {last:.2f} m")

        # FOLLOW: FOLL_ENABLE, then mode 23 by MAV_CMD_DO_SET_MODE.
        await asyncio.wait_for(drone.param.set_param_int("FOLL_ENABLE", 1), 10)
        fields = {
            "target_system": 1,
            "target_component": 1,
            "command": 176,
            "confirmation": 0,
            "param1": 1.0,
            "param2": 23.0,
            "param3": 0.0,
            "param4": 0.0,
            "param5": 0.0,
            "param6": 0.0,
            "param7": 0.0,
        }
        await drone.mavlink_direct.send_message(
            MavlinkMessage("COMMAND_LONG", 245, 190, 1, 1, json.dumps(fields))
        )
        mode = await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.FOLLOW_ME, 10)
        check("FOLLOW (mode 23) reported as FOLLOW_ME", mode is not None)

        await asyncio.wait_for(drone.action.land(), 20)
        landed = await first(drone.telemetry.armed(), lambda a: not a, 60)
        check("land and disarm", landed is not None)
    except Exception as e:  # noqa: BLE001 - any failure is a failed check
        detail = getattr(e, "_result", None)
        check("no MAVSDK error", False, f"{e!r} {detail}")
    finally:
        drone._stop_mavsdk_server()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--port", type=int, required=True, help="the vehicle's GCS TCP port")
    ap.add_argument("--grpc-port", type=int, default=50051, help="mavsdk_server's gRPC port")
    args = ap.parse_args()
    asyncio.run(run(args.port, args.grpc_port))
    passed = sum(results)
    failed = len(results) - passed
    print(f"{passed} passed, {failed} failed", flush=True)
    sys.exit(1 if failed or not results else 0)


if __name__ == "__main__":
    main()
