/* Soak: FRAMES frames (default 10,000) of real Astyx radar through the C API, cycling over
 * 40 frames held in memory (every k-th point, at most 100 a sweep, so a frame takes a few ms),
 * 2 sensors, each frame pushed and detected at 13 Hz timestamps.
 * Checks that process memory does not grow after warm-up, that the arena is never written
 * past its end (a guard zone after it stays intact), and that a replay after kpbev_reset gives
 * bit-identical boxes frame by frame; prints p50 / p99 / max latency of push + detect.
 * Usage: soak MODEL ASTYX_DIR [FRAMES]. Exit 0 on success. */
#define _POSIX_C_SOURCE 200809L
#include <inttypes.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "example_util.h"

#define CYCLE 40u
#define MAX_POINTS 10000u
#define SWEEP_POINTS 100u
#define GUARD 4096u
#define REPLAY 1000u

static uint64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

static long rss_kib(void) {
    long pages = 0, resident = 0;
    FILE *f = fopen("/proc/self/statm", "r");
    if (f == NULL) {
        return -1;
    }
    if (fscanf(f, "%ld %ld", &pages, &resident) != 2) {
        resident = -1;
    }
    fclose(f);
    return resident * 4;
}

static int cmp_u64(const void *a, const void *b) {
    uint64_t x = *(const uint64_t *)a, y = *(const uint64_t *)b;
    return (x > y) - (x < y);
}

/* FNV-1a over the boxes' bytes. */
static uint64_t hash_boxes(const kpbev_detection *d, size_t n) {
    uint64_t h = 1469598103934665603u;
    const unsigned char *p = (const unsigned char *)d;
    size_t i;
    for (i = 0; i < n * sizeof *d; i++) {
        h = (h ^ p[i]) * 1099511628211u;
    }
    return h ^ n;
}

static int run_frame(kpbev_detector *det, uint32_t i, kpbev_radar_point *const *frames, const long *counts,
                     kpbev_detection *out, uint64_t *hash, size_t *boxes) {
    kpbev_pose mount[2] = {{{0, 0, 0}, {1, 0, 0, 0}}, {{0.3, -0.2, 0}, {0.99995, 0, 0, 0.01}}};
    kpbev_pose ego = {{0.5 * (double)(i % 200), 0, 0}, {1, 0, 0, 0}};
    uint64_t t = 1000000u + (uint64_t)i * 76923u;
    uint32_t s;
    size_t n = 0;
    kpbev_status st;
    for (s = 0; s < 2; s++) {
        const uint32_t f = (i + 7 * s) % CYCLE;
        st = kpbev_push_sweep(det, s, t, &mount[s], &ego, frames[f], (size_t)counts[f]);
        if (st != KPBEV_OK) {
            fprintf(stderr, "frame %u: push_sweep: %s\n", i, kpbev_status_str(st));
            return 1;
        }
    }
    st = kpbev_detect(det, t, &ego, out, 50, &n);
    if (st != KPBEV_OK) {
        fprintf(stderr, "frame %u: detect: %s\n", i, kpbev_status_str(st));
        return 1;
    }
    *hash = hash_boxes(out, n);
    *boxes = n;
    return 0;
}

int main(int argc, char **argv) {
    uint32_t frames_n = argc > 3 ? (uint32_t)strtoul(argv[3], NULL, 10) : 10000u;
    kpbev_capacities caps = {2, 2, SWEEP_POINTS, 50};
    kpbev_radar_point *frames[CYCLE];
    long counts[CYCLE];
    kpbev_detection out[50];
    uint64_t *lat, *hashes;
    size_t model_len = 0, need = 0, total_boxes = 0, n = 0;
    uint8_t *model, *arena;
    kpbev_detector *det = NULL;
    long rss_warm = 0, rss_end = 0;
    uint32_t i;
    int bad = 0;
    kpbev_status st;
    if (argc < 3 || frames_n < REPLAY) {
        fprintf(stderr, "usage: soak MODEL ASTYX_DIR [FRAMES >= %u]\n", REPLAY);
        return 2;
    }
    model = example_read_file(argv[1], &model_len);
    if (model == NULL) {
        return 1;
    }
    for (i = 0; i < CYCLE; i++) {
        frames[i] = malloc(MAX_POINTS * sizeof(kpbev_radar_point));
        counts[i] = frames[i] ? example_read_astyx(argv[2], i, frames[i], MAX_POINTS) : -1;
        if (counts[i] < 0) {
            return 1;
        }
        if (counts[i] > (long)SWEEP_POINTS) {
            /* Thin out evenly: keep every k-th point. */
            long k = (counts[i] + SWEEP_POINTS - 1) / SWEEP_POINTS, j, m = 0;
            for (j = 0; j < counts[i]; j += k) {
                frames[i][m++] = frames[i][j];
            }
            counts[i] = m;
        }
    }
    st = kpbev_arena_size(model, model_len, &caps, &need);
    if (st != KPBEV_OK) {
        fprintf(stderr, "arena_size: %s\n", kpbev_status_str(st));
        return 1;
    }
    arena = malloc(need + GUARD);
    lat = malloc(frames_n * sizeof *lat);
    hashes = malloc(REPLAY * sizeof *hashes);
    if (arena == NULL || lat == NULL || hashes == NULL) {
        return 1;
    }
    /* Touch the latency log now, so that its pages do not show up as growth later. */
    memset(lat, 0, frames_n * sizeof *lat);
    memset(hashes, 0, REPLAY * sizeof *hashes);
    memset(arena + need, 0xA5, GUARD);
    st = kpbev_init(model, model_len, &caps, arena, need, &det);
    free(model); /* the model bytes may go after init */
    if (st != KPBEV_OK) {
        fprintf(stderr, "init: %s\n", kpbev_status_str(st));
        return 1;
    }
    for (i = 0; i < frames_n; i++) {
        uint64_t h = 0, t0 = now_ns();
        if (run_frame(det, i, frames, counts, out, &h, &n)) {
            return 1;
        }
        lat[i] = now_ns() - t0;
        total_boxes += n;
        if (i < REPLAY) {
            hashes[i] = h;
        }
        if (i == REPLAY) {
            rss_warm = rss_kib();
        }
    }
    rss_end = rss_kib();
    for (i = 0; i < GUARD; i++) {
        if (arena[need + i] != 0xA5) {
            fprintf(stderr, "the arena was written past its end (byte %u after it)\n", i);
            return 1;
        }
    }
    /* Replay: the same calls after a reset give the same bits. */
    kpbev_reset(det);
    for (i = 0; i < REPLAY; i++) {
        uint64_t h = 0;
        if (run_frame(det, i, frames, counts, out, &h, &n)) {
            return 1;
        }
        if (h != hashes[i]) {
            fprintf(stderr, "replay differs at frame %u\n", i);
            bad = 1;
            break;
        }
    }
    qsort(lat, frames_n, sizeof *lat, cmp_u64);
    printf("soak: %u frames, %zu boxes (%.1f a frame), arena %zu bytes\n", frames_n, total_boxes,
           (double)total_boxes / frames_n, need);
    printf("soak: latency push+detect ms: p50 %.3f  p99 %.3f  max %.3f\n", lat[frames_n / 2] / 1e6,
           lat[(size_t)(frames_n * 0.99)] / 1e6, lat[frames_n - 1] / 1e6);
    printf("soak: resident memory KiB: after %u frames %ld, at the end %ld\n", REPLAY, rss_warm, rss_end);
    if (total_boxes < 20u * frames_n) {
        fprintf(stderr, "too few boxes for a meaningful soak\n");
        bad = 1;
    }
    /* No growth; 64 KiB of slack only for the kernel paging in code of a rarely taken branch. */
    if (rss_warm <= 0 || rss_end > rss_warm + 64) {
        fprintf(stderr, "process memory grew: %ld -> %ld KiB\n", rss_warm, rss_end);
        bad = 1;
    }
    kpbev_release(det);
    free(arena);
    free(lat);
    free(hashes);
    for (i = 0; i < CYCLE; i++) {
        free(frames[i]);
    }
    if (!bad) {
        printf("soak: ok (no memory growth, arena bound held, replay bit-identical)\n");
    }
    return bad;
}
