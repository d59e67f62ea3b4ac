/*
 * bench.c (C99 + POSIX clock_gettime): per-stage latency of a model over a sequence of real
 * Astyx HiRes2019 frames, through kpbev_set_clock and kpbev_stage_times. Prints p50, p99 and
 * max per stage in milliseconds.
 *
 *   bench MODEL.safetensors ASTYX_RADAR_DIR [COUNT [FIRST]]
 *
 * The frames are fed as one sequence, 100 ms apart, one sensor keeping 3 sweeps (so each
 * frame aggregates the last 3). Two warm-up frames are not counted. When ASTYX_RADAR_DIR is
 * absent the program prints why and exits 0.
 */
#define _POSIX_C_SOURCE 200809L

#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "example_util.h"
#include "kpbev.h"

#define MAX_POINTS 10000u
#define MAX_DETECTIONS 100u
#define WARMUP 2u
#define STAGES 10

static uint64_t monotonic_ns(void *ctx) {
    struct timespec ts;
    (void)ctx;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

static int cmp_u64(const void *a, const void *b) {
    uint64_t x = *(const uint64_t *)a, y = *(const uint64_t *)b;
    return (x > y) - (x < y);
}

/* Nearest-rank percentile of sorted values. */
static uint64_t percentile(const uint64_t *sorted, size_t n, double p) {
    size_t rank = (size_t)(p * (double)n + 0.999999);
    if (rank < 1) {
        rank = 1;
    }
    if (rank > n) {
        rank = n;
    }
    return sorted[rank - 1];
}

int main(int argc, char **argv) {
    static const char *names[STAGES] = {"aggregation", "preprocessing", "rendering s0", "rendering s1",
                                        "rendering s2", "rendering s3",  "backbone+fpn", "heads",
                                        "decode+nms",   "total"};
    const char *dir;
    unsigned count = 50, first = 0, i;
    uint8_t *model = NULL;
    size_t model_len = 0, arena_len = 0, n_out = 0, st;
    void *arena = NULL;
    kpbev_detector *det = NULL;
    kpbev_capacities caps;
    kpbev_radar_point *points = NULL;
    kpbev_detection boxes[MAX_DETECTIONS];
    kpbev_pose identity = example_identity();
    struct kpbev_model_info info;
    uint64_t *samples[STAGES] = {NULL};
    size_t kept = 0, total_boxes = 0;
    kpbev_status s;
    int rc = 1;

    if (argc < 3) {
        fprintf(stderr, "usage: %s MODEL.safetensors ASTYX_RADAR_DIR [COUNT [FIRST]]\n", argv[0]);
        return 2;
    }
    dir = argv[2];
    if (argc > 3) {
        count = (unsigned)strtoul(argv[3], NULL, 10);
    }
    if (argc > 4) {
        first = (unsigned)strtoul(argv[4], NULL, 10);
    }
    if (count == 0) {
        fprintf(stderr, "bench: COUNT must be at least 1\n");
        return 2;
    }
    if (!example_is_dir(dir)) {
        printf("bench: skipping: %s is absent (no Astyx frames to run on)\n", dir);
        return 0;
    }
    model = example_read_file(argv[1], &model_len);
    if (model == NULL) {
        return 1;
    }
    caps.max_sensors = 1;
    caps.sweeps_per_sensor = 3;
    caps.max_points_per_sweep = MAX_POINTS;
    caps.max_detections = MAX_DETECTIONS;
    if ((s = kpbev_arena_size(model, model_len, &caps, &arena_len)) != KPBEV_OK) {
        fprintf(stderr, "bench: kpbev_arena_size: %s\n", kpbev_status_str((uint32_t)s));
        goto done;
    }
    arena = malloc(arena_len);
    points = (kpbev_radar_point *)malloc(MAX_POINTS * sizeof *points);
    for (st = 0; st < STAGES; st++) {
        samples[st] = (uint64_t *)calloc(count, sizeof(uint64_t));
        if (samples[st] == NULL) {
            goto done;
        }
    }
    if (arena == NULL || points == NULL) {
        fprintf(stderr, "bench: out of memory\n");
        goto done;
    }
    if ((s = kpbev_init(model, model_len, &caps, arena, arena_len, &det)) != KPBEV_OK ||
        (s = kpbev_set_clock(det, monotonic_ns, NULL)) != KPBEV_OK || (s = kpbev_model_info(det, &info)) != KPBEV_OK) {
        fprintf(stderr, "bench: init: %s\n", kpbev_status_str((uint32_t)s));
        goto done;
    }

    for (i = 0; i < count + WARMUP; i++) {
        unsigned id = first + i;
        uint64_t t = (uint64_t)(i + 1) * 100000u;
        long n = example_read_astyx(dir, id, points, MAX_POINTS);
        struct kpbev_stage_times tm;
        if (n < 0) {
            goto done;
        }
        if ((s = kpbev_push_sweep(det, 0, t, &identity, &identity, points, (size_t)n)) != KPBEV_OK ||
            (s = kpbev_detect(det, t, &identity, boxes, MAX_DETECTIONS, &n_out)) != KPBEV_OK ||
            (s = kpbev_stage_times(det, &tm)) != KPBEV_OK) {
            fprintf(stderr, "bench: frame %06u: %s\n", id, kpbev_status_str((uint32_t)s));
            goto done;
        }
        if (i < WARMUP) {
            continue;
        }
        samples[0][kept] = tm.aggregation_ns;
        samples[1][kept] = tm.preprocessing_ns;
        for (st = 0; st < KPBEV_MAX_SCALES; st++) {
            samples[2 + st][kept] = tm.rendering_ns[st];
        }
        samples[6][kept] = tm.backbone_ns;
        samples[7][kept] = tm.heads_ns;
        samples[8][kept] = tm.nms_ns;
        samples[9][kept] = tm.total_ns;
        total_boxes += n_out;
        kept++;
    }

    printf("bench: %s (%s renderer, %u scales) over %lu Astyx frames %06u..%06u (after %u warm-up), "
           "%.1f boxes/frame\n",
           info.preset, info.renderer, info.scales, (unsigned long)kept, first + WARMUP, first + WARMUP + count - 1,
           WARMUP, (double)total_boxes / (double)kept);
    printf("%-14s %10s %10s %10s\n", "stage", "p50 ms", "p99 ms", "max ms");
    for (st = 0; st < STAGES; st++) {
        qsort(samples[st], kept, sizeof(uint64_t), cmp_u64);
        if (st >= 2 && st < 2 + KPBEV_MAX_SCALES && st - 2 >= info.scales) {
            continue; /* scale not rendered by this model */
        }
        printf("%-14s %10.3f %10.3f %10.3f\n", names[st], (double)percentile(samples[st], kept, 0.50) * 1e-6,
               (double)percentile(samples[st], kept, 0.99) * 1e-6, (double)samples[st][kept - 1] * 1e-6);
    }
    rc = 0;

done:
    for (st = 0; st < STAGES; st++) {
        free(samples[st]);
    }
    free(points);
    free(arena);
    free(model);
    return rc;
}
