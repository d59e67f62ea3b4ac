/*
 * test_status.c (C99): every status code of the C API, from C.
 *
 *   test_status MODEL.safetensors
 *
 * Reaches 0..10 through the API, checks the NULL checks of every function, dead handles
 * (failed re-init, release), any arena alignment, that rejected calls change nothing, and
 * every status text. KPBEV_PANIC (11) and KPBEV_INTERNAL (12) cannot be reached through the
 * API (no input makes the library panic or break an internal invariant; the Rust test suite
 * drives the panic boundary and the error mapping directly): only their texts are checked here. Prints "test_status: N passed, M failed" and exits non-zero on a failure.
 */
#define _POSIX_C_SOURCE 200809L

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "example_util.h"
#include "kpbev.h"

static int passed, failed;

#define CHECK(cond)                                                                                                    \
    do {                                                                                                               \
        if (cond) {                                                                                                    \
            passed++;                                                                                                  \
        } else {                                                                                                       \
            failed++;                                                                                                  \
            fprintf(stderr, "%s:%d: check failed: %s\n", __FILE__, __LINE__, #cond);                                   \
        }                                                                                                              \
    } while (0)

#define EXPECT(call, want)                                                                                             \
    do {                                                                                                               \
        kpbev_status got_ = (call);                                                                                    \
        if (got_ == (want)) {                                                                                          \
            passed++;                                                                                                  \
        } else {                                                                                                       \
            failed++;                                                                                                  \
            fprintf(stderr, "%s:%d: %s gave %s (%d), expected %s\n", __FILE__, __LINE__, #call,                        \
                    kpbev_status_str((uint32_t)got_), (int)got_, #want);                                               \
        }                                                                                                              \
    } while (0)

#define N_POINTS 200u
#define MAX_DET 50u

static kpbev_radar_point points[N_POINTS];
static kpbev_detection boxes[MAX_DET + 1];
static unsigned ticks;

static uint64_t tick_clock(void *ctx) {
    unsigned *t = (unsigned *)ctx;
    *t += 1;
    return (uint64_t)*t * 1000u;
}

static void make_points(void) {
    unsigned i;
    for (i = 0; i < N_POINTS; i++) {
        points[i].x = 5.0f + fmodf((float)i * 0.37f, 30.0f);
        points[i].y = -10.0f + fmodf((float)i * 0.71f, 20.0f);
        points[i].v_r = 0.1f * (float)i;
        points[i].rcs = 40.0f;
    }
}

/* A copy of the model with its format version patched from "1" to "9": well-formed, but not
 * a version this build runs. */
static uint8_t *unsupported_copy(const uint8_t *model, size_t len) {
    static const char key[] = "\"kpbev.format_version\":\"1\"";
    size_t k = sizeof key - 1, i;
    uint8_t *m;
    for (i = 0; i + k <= len; i++) {
        if (memcmp(model + i, key, k) == 0) {
            m = (uint8_t *)malloc(len);
            if (m == NULL) {
                return NULL;
            }
            memcpy(m, model, len);
            m[i + k - 2] = '9';
            return m;
        }
    }
    return NULL;
}

/* Runs one frame and returns the box count (or (size_t)-1 on failure). */
static size_t one_frame(kpbev_detector *det, uint64_t t) {
    kpbev_pose id = example_identity();
    size_t n = 0;
    if (kpbev_push_sweep(det, 0, t, &id, &id, points, N_POINTS) != KPBEV_OK) {
        return (size_t)-1;
    }
    if (kpbev_detect(det, t, &id, boxes, MAX_DET, &n) != KPBEV_OK) {
        return (size_t)-1;
    }
    return n;
}

int main(int argc, char **argv) {
    uint8_t *model, *unsupported;
    size_t len = 0, need = 0, n = 0, base_n, off;
    unsigned char *buf;
    void *arena;
    kpbev_detector *det = NULL, *det2 = NULL;
    kpbev_capacities caps = {2, 2, 1000, MAX_DET}, bad_caps;
    kpbev_pose id = example_identity(), bad_pose = example_identity();
    struct kpbev_frame_stats stats;
    struct kpbev_model_info info;
    struct kpbev_stage_times times;
    const char *name = NULL;
    kpbev_detection base[MAX_DET];
    static const uint8_t junk[32] = {1, 2, 3};
    uint32_t code;

    if (argc < 2) {
        fprintf(stderr, "usage: %s MODEL.safetensors\n", argv[0]);
        return 2;
    }
    model = example_read_file(argv[1], &len);
    if (model == NULL) {
        return 1;
    }
    make_points();

    /* Texts and version. */
    for (code = 0; code <= 12; code++) {
        const char *s = kpbev_status_str(code);
        CHECK(s != NULL && strcmp(s, "unknown status") != 0);
    }
    CHECK(strcmp(kpbev_status_str(KPBEV_OK), "ok") == 0);
    CHECK(strcmp(kpbev_status_str(KPBEV_PANIC), "panic") == 0);
    CHECK(strcmp(kpbev_status_str(KPBEV_INTERNAL), "internal error") == 0);
    CHECK(strcmp(kpbev_status_str(13), "unknown status") == 0);
    CHECK(strcmp(kpbev_status_str(UINT32_MAX), "unknown status") == 0);
    CHECK(kpbev_version() ==
          (((uint32_t)KPBEV_VERSION_MAJOR << 16) | ((uint32_t)KPBEV_VERSION_MINOR << 8) | KPBEV_VERSION_PATCH));

    /* KPBEV_OK and sizes. */
    EXPECT(kpbev_arena_size(model, len, &caps, &need), KPBEV_OK);
    CHECK(need > 0);
    buf = (unsigned char *)malloc(need + 64);
    if (buf == NULL) {
        return 1;
    }
    arena = buf + 3; /* deliberately misaligned: any alignment works */
    EXPECT(kpbev_init(model, len, &caps, arena, need, &det), KPBEV_OK);
    CHECK(det != NULL);

    /* KPBEV_NULL_ARGUMENT: every pointer of every function. */
    EXPECT(kpbev_arena_size(NULL, len, &caps, &n), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_arena_size(model, len, NULL, &n), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_arena_size(model, len, &caps, NULL), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_init(NULL, len, &caps, arena, need, &det2), KPBEV_NULL_ARGUMENT);
    CHECK(det2 == NULL);
    EXPECT(kpbev_init(model, len, NULL, arena, need, &det2), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_init(model, len, &caps, NULL, need, &det2), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_init(model, len, &caps, arena, need, NULL), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_init_wgpu(NULL, len, &caps, arena, need, &det2), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_init_wgpu(model, len, &caps, arena, need, NULL), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_push_sweep(NULL, 0, 0, &id, &id, points, N_POINTS), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_push_sweep(det, 0, 0, NULL, &id, points, N_POINTS), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_push_sweep(det, 0, 0, &id, NULL, points, N_POINTS), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_push_sweep(det, 0, 0, &id, &id, NULL, N_POINTS), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_detect(NULL, 0, &id, boxes, MAX_DET, &n), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_detect(det, 0, NULL, boxes, MAX_DET, &n), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_detect(det, 0, &id, NULL, MAX_DET, &n), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_detect(det, 0, &id, boxes, MAX_DET, NULL), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_reset(NULL), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_class_name(NULL, 0, &name), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_class_name(det, 0, NULL), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_frame_stats(NULL, &stats), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_frame_stats(det, NULL), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_model_info(NULL, &info), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_model_info(det, NULL), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_stage_times(NULL, &times), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_stage_times(det, NULL), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_set_clock(NULL, tick_clock, &ticks), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_set_clock(det, NULL, &ticks), KPBEV_NULL_ARGUMENT);
    EXPECT(kpbev_release(NULL), KPBEV_NULL_ARGUMENT);
    /* An empty sweep may pass NULL points. */
    EXPECT(kpbev_push_sweep(det, 0, 0, &id, &id, NULL, 0), KPBEV_OK);

    /* A baseline frame, then every rejection of push_sweep and detect, then the same frame. */
    EXPECT(kpbev_reset(det), KPBEV_OK);
    base_n = one_frame(det, 1000);
    CHECK(base_n != (size_t)-1 && base_n > 0);
    if (base_n != (size_t)-1) {
        memcpy(base, boxes, base_n * sizeof *boxes);
    }
    bad_pose.rotation[1] = 1.0; /* norm sqrt(2): not a unit quaternion */
    EXPECT(kpbev_push_sweep(det, 2, 2000, &id, &id, points, N_POINTS), KPBEV_UNKNOWN_SENSOR);
    EXPECT(kpbev_push_sweep(det, 0, 999, &id, &id, points, N_POINTS), KPBEV_OUT_OF_ORDER);
    EXPECT(kpbev_push_sweep(det, 0, 2000, &bad_pose, &id, points, N_POINTS), KPBEV_INVALID_INPUT);
    bad_pose = id;
    bad_pose.translation[0] = NAN;
    EXPECT(kpbev_push_sweep(det, 0, 2000, &id, &bad_pose, points, N_POINTS), KPBEV_INVALID_INPUT);
    EXPECT(kpbev_push_sweep(det, 0, 2000, &id, &id, (const kpbev_radar_point *)((const char *)points + 2), 10),
           KPBEV_INVALID_INPUT);
    {
        kpbev_radar_point *many = (kpbev_radar_point *)calloc(caps.max_points_per_sweep + 1, sizeof *many);
        CHECK(many != NULL);
        if (many != NULL) {
            EXPECT(kpbev_push_sweep(det, 0, 2000, &id, &id, many, caps.max_points_per_sweep + 1),
                   KPBEV_CAPACITY_EXCEEDED);
            free(many);
        }
    }
    n = 77;
    EXPECT(kpbev_detect(det, 1000, &id, boxes, MAX_DET - 1, &n), KPBEV_OUTPUT_TOO_SMALL);
    CHECK(n == 0);
    EXPECT(kpbev_detect(det, 1000, &bad_pose, boxes, MAX_DET, &n), KPBEV_INVALID_INPUT);
    EXPECT(kpbev_detect(det, 1000, &id, boxes, MAX_DET + 1, &n), KPBEV_OK);
    CHECK(n == base_n && memcmp(base, boxes, n * sizeof *boxes) == 0);
    EXPECT(kpbev_frame_stats(det, &stats), KPBEV_OK);
    CHECK(stats.points_in == N_POINTS && stats.boxes_after_nms == n);

    /* Names, model info, clock. */
    EXPECT(kpbev_class_name(det, 0, &name), KPBEV_OK);
    CHECK(name != NULL && strcmp(name, "car") == 0);
    EXPECT(kpbev_class_name(det, 1, &name), KPBEV_INVALID_INPUT);
    CHECK(name == NULL);
    EXPECT(kpbev_model_info(det, &info), KPBEV_OK);
    /* The test model is tests/fixtures/model-v1.safetensors: kppillarsbev-ms, f16. */
    CHECK(strcmp(info.preset, "kppillarsbev-ms") == 0 && strcmp(info.renderer, "kpbev") == 0);
    CHECK(info.scales == 4 && info.num_classes == 1 && info.weight_bits == 16);
    CHECK(info.capacities.max_detections == MAX_DET && info.capacities.max_sensors == 2);
    EXPECT(kpbev_stage_times(det, &times), KPBEV_OK);
    CHECK(times.total_ns == 0); /* no clock yet */
    EXPECT(kpbev_set_clock(det, tick_clock, &ticks), KPBEV_OK);
    EXPECT(kpbev_reset(det), KPBEV_OK);
    CHECK(one_frame(det, 5000) == base_n);
    EXPECT(kpbev_stage_times(det, &times), KPBEV_OK);
    CHECK(times.total_ns > 0 && times.backbone_ns > 0 && times.rendering_ns[3] > 0 && ticks > 0);

    /* KPBEV_INVALID_MODEL, KPBEV_UNSUPPORTED_MODEL. */
    EXPECT(kpbev_arena_size(junk, sizeof junk, &caps, &n), KPBEV_INVALID_MODEL);
    CHECK(n == 0);
    EXPECT(kpbev_arena_size(model, len / 2, &caps, &n), KPBEV_INVALID_MODEL);
    unsupported = unsupported_copy(model, len);
    CHECK(unsupported != NULL);
    if (unsupported != NULL) {
        EXPECT(kpbev_arena_size(unsupported, len, &caps, &n), KPBEV_UNSUPPORTED_MODEL);
        free(unsupported);
    }

    /* KPBEV_CAPACITY_EXCEEDED at init. */
    bad_caps = caps;
    bad_caps.max_detections = 0;
    EXPECT(kpbev_arena_size(model, len, &bad_caps, &n), KPBEV_CAPACITY_EXCEEDED);
    bad_caps.max_detections = KPBEV_MAX_DETECTIONS + 1;
    EXPECT(kpbev_arena_size(model, len, &bad_caps, &n), KPBEV_CAPACITY_EXCEEDED);
    bad_caps = caps;
    bad_caps.max_sensors = 0;
    EXPECT(kpbev_arena_size(model, len, &bad_caps, &n), KPBEV_CAPACITY_EXCEEDED);

    /* KPBEV_BACKEND_UNAVAILABLE: no usable adapter; the arena is not touched. run-tests.sh
     * sets WGPU_BACKEND=gl, a backend this build does not compile, so that no adapter exists
     * (the GPU path itself is tested by ffi/tests/api.rs and detect_wgpu). */
    if (getenv("WGPU_BACKEND") != NULL && strcmp(getenv("WGPU_BACKEND"), "gl") == 0) {
        det2 = det;
        EXPECT(kpbev_init_wgpu(model, len, &caps, arena, need, &det2), KPBEV_BACKEND_UNAVAILABLE);
        CHECK(det2 == NULL);
        EXPECT(kpbev_model_info(det, &info), KPBEV_OK); /* still alive */
    } else {
        printf("test_status: WGPU_BACKEND is not gl: skipping the KPBEV_BACKEND_UNAVAILABLE check\n");
    }

    /* KPBEV_ARENA_TOO_SMALL, which also ends the detector that was in the arena. */
    EXPECT(kpbev_init(model, len, &caps, arena, 100, &det2), KPBEV_ARENA_TOO_SMALL);
    CHECK(det2 == NULL);
    EXPECT(kpbev_reset(det), KPBEV_INVALID_INPUT);
    EXPECT(kpbev_detect(det, 0, &id, boxes, MAX_DET, &n), KPBEV_INVALID_INPUT);
    /* Re-initialising gives the same handle back, working again. */
    EXPECT(kpbev_init(model, len, &caps, arena, need, &det2), KPBEV_OK);
    CHECK(det2 == det);
    CHECK(one_frame(det, 1000) == base_n);
    /* Release ends it; a second release says so. */
    EXPECT(kpbev_release(det), KPBEV_OK);
    EXPECT(kpbev_release(det), KPBEV_INVALID_INPUT);
    EXPECT(kpbev_class_name(det, 0, &name), KPBEV_INVALID_INPUT);

    /* Any alignment: the exact size works at every offset (and gives the same boxes: checked
     * at two offsets here, at many in the Rust tests; a frame costs a few tenths of a second). */
    for (off = 0; off < 64; off += 9) {
        kpbev_detector *d = NULL;
        EXPECT(kpbev_init(model, len, &caps, buf + off, need, &d), KPBEV_OK);
        if (d != NULL && (off == 9 || off == 63)) {
            CHECK(one_frame(d, 1000) == base_n && memcmp(base, boxes, base_n * sizeof *boxes) == 0);
        }
    }

    free(buf);
    free(model);
    printf("test_status: %d passed, %d failed\n", passed, failed);
    return failed == 0 ? 0 : 1;
}
