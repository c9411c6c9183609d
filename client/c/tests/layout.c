/* Prints the C compiler's view of the header's payloads as JSON
 * ({"Type": {"size":..,"align":..,"fields":{"name":offset,..}}}), which
 * tests/c_api.rs compares with `hde contract --json`. */
#include <stdalign.h>
#include <stddef.h>
#include <stdio.h>
#include "hde_client.h"

#define F(T, f) printf("%s\"%s\":%zu", first ? "" : ",", #f, offsetof(T, f)), first = 0
#define BEGIN(T, name) printf("%s\"%s\":{\"size\":%zu,\"align\":%zu,\"fields\":{", sep, name, sizeof(T), alignof(T)), first = 1, sep = ","
#define END() printf("}}")

int main(void) {
    const char *sep = "";
    int first;
    printf("{");
    BEGIN(HdeFrameMeta, "FrameMeta");
    F(HdeFrameMeta, seq); F(HdeFrameMeta, capture_ns); F(HdeFrameMeta, source_id);
    F(HdeFrameMeta, _reserved); F(HdeFrameMeta, done_ns);
    END();
    BEGIN(HdePixelBox, "PixelBox");
    F(HdePixelBox, x0); F(HdePixelBox, y0); F(HdePixelBox, x1); F(HdePixelBox, y1);
    END();
    BEGIN(HdeActorPose, "ActorPose");
    F(HdeActorPose, meta); F(HdeActorPose, x); F(HdeActorPose, y); F(HdeActorPose, theta_world);
    F(HdeActorPose, covariance); F(HdeActorPose, velocity); F(HdeActorPose, range_m);
    F(HdeActorPose, theta_image); F(HdeActorPose, confidence); F(HdeActorPose, source_box);
    F(HdeActorPose, class_); F(HdeActorPose, status); F(HdeActorPose, track_id);
    END();
    printf("}\n");
    return 0;
}
