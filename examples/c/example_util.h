/*
 * Helpers shared by the C examples and tests (C99): reading a model file and Astyx HiRes2019
 * radar frames (radar_6455/NNNNNN.txt: an optional blank line, the header `X Y Z V_r Mag`,
 * then `x y z v_r mag` per line; z is dropped and Mag is used as the RCS feature).
 * Also: sorting and percentiles of latency samples, and pushing the frame that fills every
 * capacity (kpbev_worst_case_sweep). Everything here is `static inline`, so each program uses
 * what it needs.
 */
#ifndef KPBEV_EXAMPLE_UTIL_H
#define KPBEV_EXAMPLE_UTIL_H

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "kpbev.h"

/* Reads a whole file into malloc'ed memory; NULL (and a message) on failure. */
static inline uint8_t *example_read_file(const char *path, size_t *len) {
    FILE *f = fopen(path, "rb");
    uint8_t *buf = NULL;
    long n;
    if (f == NULL) {
        fprintf(stderr, "%s: %s\n", path, strerror(errno));
        return NULL;
    }
    if (fseek(f, 0, SEEK_END) != 0 || (n = ftell(f)) < 0 || fseek(f, 0, SEEK_SET) != 0) {
        fprintf(stderr, "%s: cannot size the file\n", path);
        fclose(f);
        return NULL;
    }
    buf = (uint8_t *)malloc(n > 0 ? (size_t)n : 1u);
    if (buf == NULL || fread(buf, 1, (size_t)n, f) != (size_t)n) {
        fprintf(stderr, "%s: cannot read %ld bytes\n", path, n);
        free(buf);
        fclose(f);
        return NULL;
    }
    fclose(f);
    *len = (size_t)n;
    return buf;
}

/* 1 when `path` is a directory. */
static inline int example_is_dir(const char *path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISDIR(st.st_mode);
}

/* The path of Astyx frame `id` in `dir` (radar_6455). */
static inline void example_astyx_path(char *out, size_t cap, const char *dir, unsigned id) {
    snprintf(out, cap, "%s/%06u.txt", dir, id);
}

/* Reads Astyx frame `id` of `dir` into `pts` (room for `cap` points). Returns the number of
 * points, or -1 (and a message naming the file and the reason). */
static inline long example_read_astyx(const char *dir, unsigned id, kpbev_radar_point *pts, size_t cap) {
    char path[4096];
    char line[512];
    FILE *f;
    long n = 0;
    long lineno = 0;
    int header = 0;
    example_astyx_path(path, sizeof path, dir, id);
    f = fopen(path, "r");
    if (f == NULL) {
        fprintf(stderr, "%s: %s\n", path, strerror(errno));
        return -1;
    }
    while (fgets(line, sizeof line, f) != NULL) {
        double x, y, z, v_r, mag;
        char *p = line;
        lineno++;
        while (*p == ' ' || *p == '\t' || *p == '\r' || *p == '\n') {
            p++;
        }
        if (*p == '\0') {
            continue;
        }
        if (!header) {
            if (strncmp(p, "X Y Z V_r Mag", 13) != 0) {
                fprintf(stderr, "%s:%ld: expected the header 'X Y Z V_r Mag'\n", path, lineno);
                fclose(f);
                return -1;
            }
            header = 1;
            continue;
        }
        if (sscanf(p, "%lf %lf %lf %lf %lf", &x, &y, &z, &v_r, &mag) != 5) {
            fprintf(stderr, "%s:%ld: expected 5 numbers\n", path, lineno);
            fclose(f);
            return -1;
        }
        if ((size_t)n >= cap) {
            fprintf(stderr, "%s: more than %lu points\n", path, (unsigned long)cap);
            fclose(f);
            return -1;
        }
        (void)z;
        pts[n].x = (float)x;
        pts[n].y = (float)y;
        pts[n].v_r = (float)v_r;
        pts[n].rcs = (float)mag;
        n++;
    }
    fclose(f);
    if (!header) {
        fprintf(stderr, "%s: empty file\n", path);
        return -1;
    }
    return n;
}

/* The identity pose. */
static inline kpbev_pose example_identity(void) {
    kpbev_pose p;
    memset(&p, 0, sizeof p);
    p.rotation[0] = 1.0;
    return p;
}

/* qsort comparator of uint64_t values. */
static inline int example_cmp_u64(const void *a, const void *b) {
    uint64_t x = *(const uint64_t *)a, y = *(const uint64_t *)b;
    return (x > y) - (x < y);
}

/* Nearest-rank percentile `p` (0..1) of `n >= 1` sorted values. */
static inline uint64_t example_percentile(const uint64_t *sorted, size_t n, double p) {
    size_t rank = (size_t)(p * (double)n + 0.999999);
    if (rank < 1) {
        rank = 1;
    }
    if (rank > n) {
        rank = n;
    }
    return sorted[rank - 1];
}

/* Stages of kpbev_stage_times in report order: aggregation, preprocessing, rendering per scale,
 * backbone + FPN, heads, decode + NMS (the first EXAMPLE_STAGE_SUMS sum to the total), total. */
#define EXAMPLE_STAGES 10
#define EXAMPLE_STAGE_SUMS 9
static inline void example_stage_list(const struct kpbev_stage_times *tm, uint64_t *out) {
    size_t s;
    out[0] = tm->aggregation_ns;
    out[1] = tm->preprocessing_ns;
    for (s = 0; s < KPBEV_MAX_SCALES; s++) {
        out[2 + s] = tm->rendering_ns[s];
    }
    out[6] = tm->backbone_ns;
    out[7] = tm->heads_ns;
    out[8] = tm->nms_ns;
    out[9] = tm->total_ns;
}

/* After a kpbev_reset, pushes every sweep of the frame that fills every capacity of `det`
 * (`layout`: KPBEV_LAYOUT_SPREAD or KPBEV_LAYOUT_PACKED), oldest first, with identity poses;
 * `pts` holds `caps->max_points_per_sweep` points. Writes the frame's time (detect at it) to
 * `*t`. Returns the first failing status, else KPBEV_OK. */
static inline kpbev_status example_push_worst_case(kpbev_detector *det, const kpbev_capacities *caps, uint32_t layout,
                                                   kpbev_radar_point *pts, uint64_t *t) {
    kpbev_pose id = example_identity();
    uint32_t k, sensor;
    size_t n = 0;
    kpbev_status s = kpbev_reset(det);
    for (k = 0; k < caps->sweeps_per_sensor && s == KPBEV_OK; k++) {
        for (sensor = 0; sensor < caps->max_sensors && s == KPBEV_OK; sensor++) {
            s = kpbev_worst_case_sweep(det, layout, k, sensor, pts, caps->max_points_per_sweep, &n, t);
            if (s == KPBEV_OK) {
                s = kpbev_push_sweep(det, sensor, *t, &id, &id, pts, n);
            }
        }
    }
    return s;
}

#endif /* KPBEV_EXAMPLE_UTIL_H */
