/*
 * bench.c (C99 + POSIX clock_gettime): per-stage latency of a model over a sequence of real
 * Astyx HiRes2019 frames, through kpbev_set_clock and kpbev_stage_times. Prints p50, p99 and
 * max per stage in milliseconds.
 *
 *   bench MODEL.safetensors ASTYX_RADAR_DIR [COUNT [FIRST]] [--worst-case]
 *
 * The frames are fed as one sequence, 100 ms apart, one sensor keeping 3 sweeps (so each
 * frame aggregates the last 3). Two warm-up frames are not counted. When ASTYX_RADAR_DIR is
 * absent the program prints why and exits 0. With --worst-case it then runs COUNT frames that
 * fill every capacity (3 sweeps of 10,000 points, kpbev_worst_case_sweep) in each layout, prints
 * their tables and the bound: the sum over stages of the larger of the two maxima.
 */
#define _POSIX_C_SOURCE 200809L

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "example_util.h"
#include "kpbev.h"

#define MAX_POINTS 10000u
#define MAX_DETECTIONS 100u
#define WARMUP 2u
#define STAGES EXAMPLE_STAGES

static uint64_t monotonic_ns(void *ctx) {
    struct timespec ts;
    (void)ctx;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

static const char *const names[STAGES] = {"aggregation", "preprocessing", "rendering s0", "rendering s1",
                                          "rendering s2", "rendering s3",  "backbone+fpn", "heads",
                                          "decode+nms",   "total"};

/* The stage times of one frame as sample k of each stage. */
static void record(uint64_t *const *samples, size_t k, const struct kpbev_stage_times *tm) {
    uint64_t v[EXAMPLE_STAGES];
    size_t st;
    example_stage_list(tm, v);
    for (st = 0; st < STAGES; st++) {
        samples[st][k] = v[st];
    }
}

/* Sorts each stage's n samples, prints p50 / p99 / max of the stages this model runs, and
 * writes each stage's maximum to max_out. */
static void report(uint64_t *const *samples, size_t n, uint32_t scales, uint64_t *max_out) {
    size_t st;
    printf("%-14s %10s %10s %10s\n", "stage", "p50 ms", "p99 ms", "max ms");
    for (st = 0; st < STAGES; st++) {
        qsort(samples[st], n, sizeof(uint64_t), example_cmp_u64);
        max_out[st] = samples[st][n - 1];
        if (st >= 2 && st < 2 + KPBEV_MAX_SCALES && st - 2 >= scales) {
            continue; /* scale not rendered by this model */
        }
        printf("%-14s %10.3f %10.3f %10.3f\n", names[st], (double)example_percentile(samples[st], n, 0.50) * 1e-6,
               (double)example_percentile(samples[st], n, 0.99) * 1e-6, (double)max_out[st] * 1e-6);
    }
}

int main(int argc, char **argv) {
    static const uint32_t layouts[2] = {KPBEV_LAYOUT_SPREAD, KPBEV_LAYOUT_PACKED};
    static const char *const layout_names[2] = {"spread (every conv tile active)", "packed (full neighbour lists)"};
    const char *args[4] = {NULL, NULL, NULL, NULL};
    const char *dir;
    unsigned count = 50, first = 0, i, nargs = 0;
    int worst = 0, a;
    uint8_t *model = NULL;
    size_t model_len = 0, arena_len = 0, n_out = 0, st, l;
    void *arena = NULL;
    kpbev_detector *det = NULL;
    kpbev_capacities caps;
    kpbev_radar_point *points = NULL;
    kpbev_detection boxes[MAX_DETECTIONS];
    kpbev_pose identity = example_identity();
    struct kpbev_model_info info;
    struct kpbev_stage_times tm;
    uint64_t *samples[STAGES] = {NULL};
    uint64_t typical_max[STAGES], worst_max[2][STAGES], bound = 0, t = 0;
    size_t kept = 0, total_boxes = 0;
    kpbev_status s;
    int rc = 1;

    for (a = 1; a < argc; a++) {
        if (strcmp(argv[a], "--worst-case") == 0) {
            worst = 1;
        } else if (nargs < 4) {
            args[nargs++] = argv[a];
        } else {
            nargs = 5; /* too many */
        }
    }
    if (nargs < 2 || nargs > 4) {
        fprintf(stderr, "usage: %s MODEL.safetensors ASTYX_RADAR_DIR [COUNT [FIRST]] [--worst-case]\n", argv[0]);
        return 2;
    }
    dir = args[1];
    if (nargs > 2) {
        count = (unsigned)strtoul(args[2], NULL, 10);
    }
    if (nargs > 3) {
        first = (unsigned)strtoul(args[3], NULL, 10);
    }
    if (count == 0) {
        fprintf(stderr, "bench: COUNT must be at least 1\n");
        return 2;
    }
    if (!example_is_dir(dir)) {
        printf("bench: skipping: %s is absent (no Astyx frames to run on)\n", dir);
        return 0;
    }
    model = example_read_file(args[0], &model_len);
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
        long n;
        t = (uint64_t)(i + 1) * 100000u;
        n = example_read_astyx(dir, id, points, MAX_POINTS);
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
        record(samples, kept, &tm);
        total_boxes += n_out;
        kept++;
    }

    printf("bench: %s (%s renderer, %u scales) over %lu Astyx frames %06u..%06u (after %u warm-up), "
           "%.1f boxes/frame\n",
           info.preset, info.renderer, info.scales, (unsigned long)kept, first + WARMUP, first + WARMUP + count - 1,
           WARMUP, (double)total_boxes / (double)kept);
    report(samples, kept, info.scales, typical_max);

    for (l = 0; worst && l < 2; l++) {
        for (i = 0; i < count + WARMUP; i++) {
            if ((s = example_push_worst_case(det, &caps, layouts[l], points, &t)) != KPBEV_OK ||
                (s = kpbev_detect(det, t, &identity, boxes, MAX_DETECTIONS, &n_out)) != KPBEV_OK ||
                (s = kpbev_stage_times(det, &tm)) != KPBEV_OK) {
                fprintf(stderr, "bench: worst case: %s\n", kpbev_status_str((uint32_t)s));
                goto done;
            }
            if (i >= WARMUP) {
                record(samples, i - WARMUP, &tm);
            }
        }
        printf("bench: worst case, %s: %u frames of %u sweeps x %u points (after %u warm-up)\n", layout_names[l],
               count, caps.sweeps_per_sensor, caps.max_points_per_sweep, WARMUP);
        report(samples, count, info.scales, worst_max[l]);
    }
    if (worst) {
        for (st = 0; st < EXAMPLE_STAGE_SUMS; st++) {
            bound += worst_max[0][st] > worst_max[1][st] ? worst_max[0][st] : worst_max[1][st];
        }
        printf("bench: worst-case bound %.3f ms (the sum over stages of the larger maximum); real frames' max %.3f ms\n",
               (double)bound * 1e-6, (double)typical_max[STAGES - 1] * 1e-6);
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
