#!/usr/bin/env python3
"""Interop test: stock MAVProxy, driven through its console with pexpect, against a
running sitl-bridge vehicle, as a user types it.

  mavproxy_test.py --port PORT --workdir DIR

Checks: MAVProxy gets the parameters by MAVLink FTP (@PARAM/param.pck) at
connect; no "fence breach" on connect; `wp load` of a QGC WPL mission file
succeeds (the bridge addresses MISSION_REQUEST_INT to MAVProxy, which answers
only requests addressed to it) and `wp list` reads the same items back; `fence
clear` and `fence list` (mission_type 1) leave the flight plan alone; `mode
ALT_HOLD` is taken and `mode FOLLOW` is refused until FOLL_ENABLE = 1. Prints
one line per check and `N passed, N failed`; exits non-zero on a failure.
Every wait has a timeout.
"""

import argparse
import os
import re
import sys
import time

import pexpect

results = []


def check(name, ok, detail=""):
    results.append(bool(ok))
    print(("PASS " if ok else "FAIL ") + name + (": " + detail if detail else ""), flush=True)
    return ok


# Home, takeoff to 10 m, two waypoints, land: QGC WPL 110 as MAVProxy saves it
# (seq, current, frame, command, p1-p4, lat, lon, alt, autocontinue).
MISSION = [
    (0, 1, 0, 16, 0, 0, 0, 0, -35.363261, 149.165230, 584.0, 1),
    (1, 0, 3, 22, 0, 0, 0, 0, 0.0, 0.0, 10.0, 1),
    (2, 0, 3, 16, 0, 0, 0, 0, -35.362800, 149.165230, 10.0, 1),
    (3, 0, 3, 16, 0, 0, 0, 0, -35.362800, 149.165800, 12.0, 1),
    (4, 0, 3, 21, 0, 0, 0, 0, 0.0, 0.0, 0.0, 1),
]


def write_mission(path):
    with open(path, "w") as f:
        f.write("QGC WPL 110\n")
        for row in MISSION:
            f.write("\t".join(str(v) for v in row) + "\n")


def read_mission(path):
    with open(path) as f:
        lines = f.read().split("\n")
    rows = []
    for line in lines[1:]:
        if line.strip():
            rows.append([float(v) for v in line.split("\t")])
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--workdir", required=True)
    args = ap.parse_args()
    work = args.workdir
    mission_in = os.path.join(work, "mission.txt")
    mission_out = os.path.join(work, "readback.txt")
    write_mission(mission_in)

    mp = pexpect.spawn(
        "mavproxy.py",
        [
            f"--master=tcp:127.0.0.1:{args.port}",
            f"--state-basedir={work}",
            f"--logfile={os.path.join(work, 'mavproxy.tlog')}",
            "--default-modules=link,signing,log,ftp,wp,rally,fence,param,cmdlong,mode,misc",
        ],
        encoding="utf-8",
        timeout=30,
        cwd=work,
    )
    transcript = open(os.path.join(work, "mavproxy.out"), "w")
    mp.logfile_read = transcript
    try:
        mp.expect("STABILIZE>", timeout=60)
        prompt_s = time.time()
        # MAVProxy fetches the parameters by MAVLink FTP (@PARAM/param.pck) about
        # a second after it connects (its own fetch period); unanswered, it fell
        # back to PARAM_REQUEST_LIST after 13 s.
        i = mp.expect([r"Received (\d+) parameters \(ftp\)", "fence breach", pexpect.TIMEOUT],
                      timeout=5)
        got_s = time.time() - prompt_s
        check("parameters by FTP within 3 s of connecting", i == 0 and got_s < 3.0,
              f"{mp.match.group(0) if i == 0 else 'no'} after {got_s:.2f} s")
        # A few seconds of telemetry: SYS_STATUS at 2 Hz.
        seen = mp.expect([pexpect.TIMEOUT, "fence breach"], timeout=3)
        check("no 'fence breach' on connect", seen == 0 and i != 1)
        mp.sendline("param show WPNAV_SPEED")
        i = mp.expect([r"WPNAV_SPEED\s+(\d+(\.\d*)?)", pexpect.TIMEOUT], timeout=5)
        check("param show WPNAV_SPEED after the FTP download", i == 0,
              mp.match.group(0) if i == 0 else "not shown")

        mp.sendline(f"wp load {mission_in}")
        i = mp.expect(["Loaded 5 waypoints in", "upload timeout", pexpect.TIMEOUT], timeout=20)
        check("wp load: MAVProxy sent all 5 items", i == 0, mp.after if i != 2 else "timeout")
        i = mp.expect([r"Flight plan received \(5 items\)", pexpect.TIMEOUT], timeout=10)
        check("wp load: the bridge accepted the flight plan", i == 0)

        def wp_list(label):
            if os.path.exists(mission_out):
                os.remove(mission_out)
            mp.sendline("wp list")
            i = mp.expect([r"Saved (\d+) waypoints to", pexpect.TIMEOUT], timeout=20)
            n = int(mp.match.group(1)) if i == 0 else None
            check(f"wp list {label}: 5 items read back", n == 5, f"got {n}")
            mp.sendline(f"wp save {mission_out}")
            mp.expect([r"Saved \d+ waypoints to .*readback", pexpect.TIMEOUT], timeout=10)
            if not os.path.exists(mission_out):
                check(f"wp save {label}", False, "no file")
                return
            back = read_mission(mission_out)
            same = len(back) == len(MISSION) and all(
                int(b[3]) == m[3] and int(b[2]) == m[2]
                and abs(b[8] - m[8]) < 1e-6 and abs(b[9] - m[9]) < 1e-6 and abs(b[10] - m[10]) < 1e-3
                for b, m in zip(back[1:], MISSION[1:])
            )
            check(f"wp list {label}: items 1-4 as loaded (command, frame, lat, lon, alt)", same,
                  "" if same else repr(back))

        wp_list("after load")

        # Fence (mission_type 1) is refused, and clearing it leaves the mission.
        for cmd, kind in [("fence clear", "FENCE"), ("fence list", "FENCE"), ("rally list", "RALLY")]:
            mp.sendline(cmd)
            i = mp.expect([f"MISSION_ACK: TYPE_{kind}: UNSUPPORTED", pexpect.TIMEOUT], timeout=5)
            check(f"{cmd}: refused as UNSUPPORTED for type {kind}", i == 0)
            if cmd == "fence clear":
                wp_list("after fence clear")
        mp.sendline("wp list")
        mp.expect([r"Saved (\d+) waypoints to", pexpect.TIMEOUT], timeout=20)
        check("wp list after fence and rally: still 5 items",
              isinstance(mp.match, re.Match) and mp.match.group(1) == "5")
        # A refused upload: the bridge says why in a 53-byte STATUSTEXT, sent in
        # two chunks (id/chunk_seq) that MAVProxy joins; the stored plan stays.
        bad = os.path.join(work, "bad.txt")
        with open(bad, "w") as f:
            f.write("QGC WPL 110\n")
            f.write("0\t1\t0\t16\t0\t0\t0\t0\t-35.363261\t149.165230\t584.0\t1\n")
            f.write("1\t0\t1\t16\t0\t0\t0\t0\t10.0\t0.0\t-10.0\t1\n")  # MAV_FRAME_LOCAL_NED
        mp.sendline(f"wp load {bad}")
        text = "Mission item 1 refused: MAV_MISSION_UNSUPPORTED_FRAME"
        i = mp.expect([re.escape("AP: " + text), r"AP: Mission item 1 refused: MAV_MISSION_UNSUPPO\S*",
                       pexpect.TIMEOUT], timeout=10)
        check("a STATUSTEXT over 50 bytes arrives whole", i == 0,
              mp.after if i == 1 else ("timeout" if i == 2 else ""))
        mp.sendline("wp list")
        i = mp.expect([r"Saved (\d+) waypoints to", pexpect.TIMEOUT], timeout=20)
        check("wp list after the refused upload: still 5 items",
              i == 0 and mp.match.group(1) == "5")

        # Flight modes by name, as MAVProxy maps them (ArduCopter's numbers):
        # ALT_HOLD (2) is taken; FOLLOW (23) is refused with ArduCopter's text
        # until FOLL_ENABLE = 1.
        mp.sendline("mode ALT_HOLD")
        i = mp.expect(["ALT_HOLD>", "Unsupported mode", pexpect.TIMEOUT], timeout=10)
        check("mode ALT_HOLD: the prompt shows ALT_HOLD", i == 0)
        mp.sendline("mode FOLLOW")
        i = mp.expect([r"AP: Set FOLL_ENABLE = 1", "FOLLOW>", pexpect.TIMEOUT], timeout=10)
        check("mode FOLLOW without FOLL_ENABLE: refused with 'Set FOLL_ENABLE = 1'", i == 0)
        mp.sendline("param set FOLL_ENABLE 1")
        mp.sendline("mode FOLLOW")
        i = mp.expect(["FOLLOW>", pexpect.TIMEOUT], timeout=10)
        check("mode FOLLOW after FOLL_ENABLE = 1: the prompt shows FOLLOW", i == 0)
        # Back to a fresh vehicle for the next test.
        mp.sendline("param set FOLL_ENABLE 0")
        mp.sendline("mode STABILIZE")
        i = mp.expect(["STABILIZE>", pexpect.TIMEOUT], timeout=10)
        check("mode STABILIZE", i == 0)
    except (pexpect.EOF, pexpect.TIMEOUT) as e:
        check("MAVProxy session", False, type(e).__name__)
    finally:
        mp.terminate(force=True)
        transcript.close()

    passed = sum(results)
    failed = len(results) - passed
    print(f"{passed} passed, {failed} failed", flush=True)
    if failed:
        print("MAVProxy transcript: " + os.path.join(work, "mavproxy.out"), flush=True)
    sys.exit(0 if failed == 0 and passed > 0 else 1)


if __name__ == "__main__":
    main()
