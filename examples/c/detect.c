/*
 * detect.c (C99): loads a model file, runs it over real Astyx HiRes2019 frames and prints
 * the boxes.
 *
 *   detect MODEL.safetensors ASTYX_RADAR_DIR [FIRST [COUNT [cpu|wgpu]]]
 *
 * ASTYX_RADAR_DIR is .../astyx-hires2019/radar_6455. When it is absent the program prints why
 * and exits 0 (nothing to run on). Exit status 1 on any error.
 */
#define _POSIX_C_SOURCE 200809L

#include <stdio.h>
#include <stdlib.h>

#include "example_util.h"
#include "kpbev.h"

#define MAX_POINTS 10000u
#define MAX_DETECTIONS 100u
#define PRINT_BOXES 10u

static int fail(const char *what, kpbev_status s) {
    fprintf(stderr, "detect: %s failed: %s (%d)\n", what, kpbev_status_str((uint32_t)s), (int)s);
    return 1;
}

int main(int argc, char **argv) {
    const char *model_path, *dir;
    unsigned first = 0, count = 5, i;
    int use_wgpu = 0;
    uint8_t *model = NULL;
    size_t model_len = 0, arena_len = 0, n_out = 0;
    void *arena = NULL;
    kpbev_detector *det = NULL;
    kpbev_capacities caps;
    struct kpbev_model_info info;
    kpbev_radar_point *points = NULL;
    kpbev_detection boxes[MAX_DETECTIONS];
    kpbev_pose identity = example_identity();
    kpbev_status s;
    int rc = 1;

    if (argc < 3) {
        fprintf(stderr, "usage: %s MODEL.safetensors ASTYX_RADAR_DIR [FIRST [COUNT [cpu|wgpu]]]\n", argv[0]);
        return 2;
    }
    model_path = argv[1];
    dir = argv[2];
    if (argc > 3) {
        first = (unsigned)strtoul(argv[3], NULL, 10);
    }
    if (argc > 4) {
        count = (unsigned)strtoul(argv[4], NULL, 10);
    }
    if (argc > 5) {
        use_wgpu = strcmp(argv[5], "wgpu") == 0;
    }
    if (!example_is_dir(dir)) {
        printf("detect: skipping: %s is absent (no Astyx frames to run on)\n", dir);
        return 0;
    }

    model = example_read_file(model_path, &model_len);
    if (model == NULL) {
        return 1;
    }
    caps.max_sensors = 1;
    caps.sweeps_per_sensor = 1;
    caps.max_points_per_sweep = MAX_POINTS;
    caps.max_detections = MAX_DETECTIONS;

    s = kpbev_arena_size(model, model_len, &caps, &arena_len);
    if (s != KPBEV_OK) {
        rc = fail("kpbev_arena_size", s);
        goto done;
    }
    arena = malloc(arena_len);
    points = (kpbev_radar_point *)malloc(MAX_POINTS * sizeof *points);
    if (arena == NULL || points == NULL) {
        fprintf(stderr, "detect: out of memory (%lu arena bytes)\n", (unsigned long)arena_len);
        goto done;
    }
    if (use_wgpu) {
        /* The CNN on the GPU (WGPU_BACKEND / WGPU_ADAPTER_NAME pick the adapter). */
        s = kpbev_init_wgpu(model, model_len, &caps, arena, arena_len, &det);
        if (s == KPBEV_BACKEND_UNAVAILABLE && getenv("KPBEV_EXPECT_GPU") == NULL) {
            printf("detect: skipping: no GPU adapter (%s)\n", kpbev_status_str((uint32_t)s));
            rc = 0;
            goto done;
        }
    } else {
        s = kpbev_init(model, model_len, &caps, arena, arena_len, &det);
    }
    if (s != KPBEV_OK) {
        rc = fail(use_wgpu ? "kpbev_init_wgpu" : "kpbev_init", s);
        goto done;
    }
    /* The detector keeps nothing of the model bytes. */
    free(model);
    model = NULL;

    s = kpbev_model_info(det, &info);
    if (s != KPBEV_OK) {
        rc = fail("kpbev_model_info", s);
        goto done;
    }
    printf("kpbev %u.%u.%u: model %s (%s renderer, %u scale%s, %u class%s), grid x %.1f..%.1f y %.1f..%.1f "
           "cell %.2f m, arena %lu bytes\n",
           kpbev_version() >> 16, (kpbev_version() >> 8) & 0xffu, kpbev_version() & 0xffu, info.preset,
           info.renderer, info.scales, info.scales == 1 ? "" : "s", info.num_classes,
           info.num_classes == 1 ? "" : "es", (double)info.x_min, (double)info.x_max, (double)info.y_min,
           (double)info.y_max, (double)info.cell, (unsigned long)arena_len);

    for (i = first; i < first + count; i++) {
        /* Astyx frames are independent scenes: one sweep each, at its own time. */
        uint64_t t = (uint64_t)i * 100000u;
        long n = example_read_astyx(dir, i, points, MAX_POINTS);
        struct kpbev_frame_stats stats;
        size_t b;
        if (n < 0) {
            goto done;
        }
        s = kpbev_reset(det);
        if (s != KPBEV_OK) {
            rc = fail("kpbev_reset", s);
            goto done;
        }
        s = kpbev_push_sweep(det, 0, t, &identity, &identity, points, (size_t)n);
        if (s != KPBEV_OK) {
            rc = fail("kpbev_push_sweep", s);
            goto done;
        }
        s = kpbev_detect(det, t, &identity, boxes, MAX_DETECTIONS, &n_out);
        if (s != KPBEV_OK) {
            rc = fail("kpbev_detect", s);
            goto done;
        }
        s = kpbev_frame_stats(det, &stats);
        if (s != KPBEV_OK) {
            rc = fail("kpbev_frame_stats", s);
            goto done;
        }
        printf("frame %06u: %ld points (%u in the grid), %lu boxes\n", i, n, stats.points_used,
               (unsigned long)n_out);
        for (b = 0; b < n_out && b < PRINT_BOXES; b++) {
            const char *name = "?";
            if (kpbev_class_name(det, boxes[b].class_id, &name) != KPBEV_OK) {
                name = "?";
            }
            printf("  %-4s score %.3f  x %7.2f  y %7.2f  yaw %6.3f  length %5.2f  width %5.2f\n", name,
                   (double)boxes[b].score, (double)boxes[b].x, (double)boxes[b].y, (double)boxes[b].yaw,
                   (double)boxes[b].length, (double)boxes[b].width);
        }
        if (n_out > PRINT_BOXES) {
            printf("  ... and %lu more\n", (unsigned long)(n_out - PRINT_BOXES));
        }
    }
    rc = 0;

done:
    if (det != NULL) {
        /* Frees the GPU backend after kpbev_init_wgpu (optional on the CPU path); ends the handle. */
        (void)kpbev_release(det);
    }
    free(points);
    free(arena);
    free(model);
    return rc;
}
