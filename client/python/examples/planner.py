"""A planner's loop: every pose of an hde instance, in order (client/README.md)."""
import sys
import hde_client

poses = hde_client.PoseSubscriber(prefix=sys.argv[1], iceoryx2_prefix=sys.argv[2] if len(sys.argv) > 2 else "")
print("waiting for poses", flush=True)
while True:
    p = poses.wait_each(1.0)  # the next pose in order; None after 1 s without one
    if p is None:
        if poses.received and poses.health().state == "pipeline_down":
            break  # the daemon stopped
    elif p.valid:
        print(f"{p.seq} x {p.x:.2f} y {p.y:.2f} heading {p.theta_world:.2f} rad age {p.age_s * 1e3:.1f} ms", flush=True)
    else:
        print(f"{p.seq} no pose: {' '.join(p.flags)}", flush=True)
