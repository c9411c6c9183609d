"""A simulated autopilot for tests/mavlink.rs: flies a camera path over MAVLink.

It sends what a flight controller and its gimbal send to a companion
computer -- HEARTBEAT, ATTITUDE_QUATERNION (100 Hz), LOCAL_POSITION_NED
(50 Hz) and, from the gimbal's component, GIMBAL_DEVICE_ATTITUDE_STATUS
(50 Hz, vehicle frame) -- stamped with its own boot clock, and answers
TIMESYNC requests with that clock.

The path is a CSV the test writes, one row per frame of the synthetic
scene: the vehicle's NED position and velocity, its attitude quaternion
(w, x, y, z) and body rates, the gimbal's quaternion and angular velocity.
The flight starts when a line "epoch NS" arrives on stdin (the capture's
CLOCK_MONOTONIC epoch: frame i is at NS + i / fps); the message sent at
autopilot time t carries the path at that instant (rows interpolated).
After --quiet-after-s of flight everything stops and "quiet NS" is printed
(CLOCK_MONOTONIC of the last message); it exits when stdin closes.
"""

import argparse
import csv
import math
import os
import select
import sys
import time

os.environ["MAVLINK20"] = "1"  # MAVLink 2: the gimbal message is a v2 one
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

mavutil.set_dialect("common")

GIMBAL = 154  # MAV_COMP_ID_GIMBAL
BOOT_AGO_NS = 12_345_678_901  # the autopilot booted this long before us


def now_ns():
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def load(path):
    with open(path, newline="") as f:
        return [[float(v) for v in row] for row in csv.reader(f)]


def lerp(a, b, s):
    return [x + (y - x) * s for x, y in zip(a, b)]


def nlerp(a, b, s):
    if sum(x * y for x, y in zip(a, b)) < 0:
        b = [-y for y in b]
    q = lerp(a, b, s)
    n = math.sqrt(sum(x * x for x in q))
    return [x / n for x in q]


def state(rows, f):
    """The path at fractional frame f: position, velocity, body q, rates, gimbal q, rates."""
    f = min(max(f, 0.0), len(rows) - 1.0)
    i = min(int(f), len(rows) - 2)
    s = f - i
    a, b = rows[i], rows[i + 1]
    return {
        "pos": lerp(a[1:4], b[1:4], s),
        "vel": a[4:7],
        "q": nlerp(a[7:11], b[7:11], s),
        "rates": a[11:14],
        "gq": nlerp(a[14:18], b[14:18], s),
        "grates": a[18:21],
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", required=True, help="e.g. udpout:127.0.0.1:14550")
    ap.add_argument("--path", required=True)
    ap.add_argument("--fps", type=float, required=True)
    ap.add_argument("--quiet-after-s", type=float, required=True)
    args = ap.parse_args()
    rows = load(args.path)
    conn = mavutil.mavlink_connection(args.url, source_system=1, source_component=1)
    m = conn.mav
    boot = now_ns() - BOOT_AGO_NS
    epoch = None
    next_beat = next_att = next_pos = 0
    quiet = False
    while True:
        t = now_ns()
        r, _, _ = select.select([sys.stdin], [], [], 0)
        if r:
            line = sys.stdin.readline()
            if not line:
                return
            if line.startswith("epoch "):
                epoch = int(line.split()[1])
        while not quiet:
            msg = conn.recv_match(type="TIMESYNC", blocking=False)
            if msg is None:
                break
            if msg.tc1 == 0:
                m.timesync_send(now_ns() - boot, msg.ts1)
        if quiet:
            time.sleep(0.01)
            continue
        if t >= next_beat:
            next_beat = t + 1_000_000_000
            m.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, 0, mav.MAV_STATE_ACTIVE)
        if epoch is not None and t >= next_att:
            boot_ms = (t - boot) // 1_000_000
            at = boot + boot_ms * 1_000_000  # the instant the stamp names
            f = (at - epoch) * args.fps / 1e9
            if f / args.fps >= args.quiet_after_s:
                quiet = True
                print(f"quiet {t}", flush=True)
                continue
            s = state(rows, f)
            q, w = s["q"], s["rates"]
            m.attitude_quaternion_send(boot_ms, q[0], q[1], q[2], q[3], w[0], w[1], w[2])
            if t >= next_pos:
                next_pos = t + 20_000_000
                p, v = s["pos"], s["vel"]
                m.local_position_ned_send(boot_ms, p[0], p[1], p[2], v[0], v[1], v[2])
                g, gw = s["gq"], s["grates"]
                m.srcComponent = GIMBAL
                m.gimbal_device_attitude_status_send(
                    0, 0, boot_ms, mav.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME,
                    g, gw[0], gw[1], gw[2], 0)
                m.srcComponent = 1
            next_att = t + 10_000_000
        time.sleep(0.001)


if __name__ == "__main__":
    sys.exit(main())
