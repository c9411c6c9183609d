/* A planner's loop in C: every pose of an hde instance, in order, until the
 * daemon stops (client/README.md).
 *   cc planner.c -Iclient/c/include -Ltarget/release -lhde_client_c -o planner
 *   ./planner PREFIX [ICEORYX2_PREFIX]                                        */
#include <stdio.h>
#include "hde_client.h"

int main(int argc, char **argv) {
    HdeSubscriber *poses = hde_subscriber_new(argc > 1 ? argv[1] : "hde", argc > 2 ? argv[2] : "");
    if (poses == NULL) {
        fprintf(stderr, "hde: %s\n", hde_last_error());
        return 1;
    }
    printf("waiting for poses\n");
    fflush(stdout);
    HdeActorPose p;
    for (;;) {
        int got = hde_subscriber_wait_each(poses, 1.0, &p); /* 1 pose, 0 none for 1 s, -1 error */
        if (got < 0) {
            fprintf(stderr, "hde: %s\n", hde_last_error());
            break;
        }
        if (got == 0) {
            if (hde_subscriber_received(poses) > 0 &&
                hde_subscriber_health(poses).state == HDE_HEALTH_STATE_PIPELINE_DOWN)
                break; /* the daemon stopped */
        } else if (p.status & HDE_VALID) {
            printf("%llu x %.2f y %.2f heading %.2f rad age %.1f ms\n", (unsigned long long)p.meta.seq,
                   p.x, p.y, p.theta_world, hde_pose_age_s(&p) * 1e3);
        } else {
            printf("%llu no pose: status 0x%x\n", (unsigned long long)p.meta.seq, p.status);
        }
        fflush(stdout);
    }
    hde_subscriber_free(poses);
    return 0;
}
