/* Soak: FRAMES frames (default 10,000) of real Astyx radar through the C API, cycling over
 * 40 frames held in memory (every k-th point, at most 100 a sweep: p50 16–22 ms a frame on 2026-12-19's VM),
 * 2 sensors, each frame pushed and detected at 13 Hz timestamps.
 * Checks that process memory does not grow after warm-up, that the arena is never written
 * past its end (a guard zone after it stays intact), and that a replay after kpbev_reset gives
 * bit-identical boxes frame by frame; prints p50 / p99 / max latency of push + detect.
 * Before the soak it measures the worst-case bound on the frames that fill every capacity
 * (kpbev_worst_case_sweep, both layouts, WORST_RUNS each): the sum over stages of the larger
 * maximum, plus the slowest push of a whole frame, in the thread's CPU time (the C API runs a
 * frame on the calling thread), so that a machine's scheduler cannot make a frame look slow. The
 * inputs repeat every PERIOD frames; for none of the PERIOD inputs may the median CPU time of its
 * repetitions pass the bound plus ALLOWANCE_NS (cache and page effects). A single frame beyond it
 * is counted and printed, not failed: one frame's CPU time also holds what the machine does to
 * the thread (an interrupt, a busy neighbour on the core or its cache: 44.4 ms against a 35.3 ms
 * bound on 2026-12-25 beside a training run), while an input the bound misses is slow every time.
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
#define WORST_RUNS 20u
#define ALLOWANCE_NS 1000000u
/* The ego pose's period in frames; with CYCLE (a divisor of it) the inputs repeat every PERIOD frames. */
#define PERIOD 200u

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

/* CPU time of the calling thread (ns): what the bound and its check count. */
static uint64_t cpu_ns(void *ctx) {
    struct timespec ts;
    (void)ctx;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

/* The worst-case bound (ns) of det: see the top of the file. 0 on failure. */
static uint64_t worst_case_bound(kpbev_detector *det, const kpbev_capacities *caps, kpbev_radar_point *pts,
                                 kpbev_detection *out) {
    static const uint32_t layouts[2] = {KPBEV_LAYOUT_SPREAD, KPBEV_LAYOUT_PACKED};
    kpbev_pose id = example_identity();
    uint64_t stage_max[EXAMPLE_STAGE_SUMS] = {0}, stages[EXAMPLE_STAGES], push_max = 0, bound = 0, t = 0;
    struct kpbev_stage_times tm;
    uint32_t l, r, s;
    size_t n = 0;
    for (l = 0; l < 2; l++) {
        for (r = 0; r <= WORST_RUNS; r++) { /* run 0 warms up */
            uint64_t t0 = cpu_ns(NULL), push;
            if (example_push_worst_case(det, caps, layouts[l], pts, &t) != KPBEV_OK) {
                return 0;
            }
            push = cpu_ns(NULL) - t0;
            if (kpbev_detect(det, t, &id, out, caps->max_detections, &n) != KPBEV_OK ||
                kpbev_stage_times(det, &tm) != KPBEV_OK) {
                return 0;
            }
            if (r == 0) {
                continue;
            }
            example_stage_list(&tm, stages);
            for (s = 0; s < EXAMPLE_STAGE_SUMS; s++) {
                stage_max[s] = stages[s] > stage_max[s] ? stages[s] : stage_max[s];
            }
            push_max = push > push_max ? push : push_max;
        }
    }
    for (s = 0; s < EXAMPLE_STAGE_SUMS; s++) {
        bound += stage_max[s];
    }
    printf("soak: worst-case bound %.3f ms CPU time (stages %.3f + push %.3f; %u frames of each layout, %u sweeps x %u "
           "points)\n",
           (bound + push_max) / 1e6, bound / 1e6, push_max / 1e6, WORST_RUNS, caps->max_sensors * caps->sweeps_per_sensor,
           caps->max_points_per_sweep);
    return bound + push_max;
}

/* The largest over the PERIOD inputs of the median CPU time (ns) of an input's repetitions in
 * cpu[0..frames_n) (frames_n >= PERIOD); its input to *slowest. 0 when the scratch fails. */
static uint64_t slowest_input_median(const uint64_t *cpu, uint32_t frames_n, uint32_t *slowest) {
    const uint32_t reps_max = (frames_n + PERIOD - 1) / PERIOD;
    uint64_t *reps = malloc(reps_max * sizeof *reps), worst = 0;
    uint32_t p, r, n;
    if (reps == NULL) {
        return 0;
    }
    for (p = 0; p < PERIOD; p++) {
        for (n = 0, r = p; r < frames_n; r += PERIOD) {
            reps[n++] = cpu[r];
        }
        qsort(reps, n, sizeof *reps, example_cmp_u64);
        if (reps[n / 2] > worst) {
            worst = reps[n / 2];
            *slowest = p;
        }
    }
    free(reps);
    return worst;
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
    kpbev_pose ego = {{0.5 * (double)(i % PERIOD), 0, 0}, {1, 0, 0, 0}};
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
    kpbev_radar_point *frames[CYCLE], *worst = malloc(SWEEP_POINTS * sizeof(kpbev_radar_point));
    long counts[CYCLE];
    kpbev_detection out[50];
    uint64_t *lat, *cpu, *hashes, bound, input_median;
    size_t model_len = 0, need = 0, total_boxes = 0, n = 0;
    uint8_t *model, *arena;
    kpbev_detector *det = NULL;
    long rss_warm = 0, rss_end = 0;
    uint32_t i, slowest = 0, beyond = 0;
    int bad = 0;
    kpbev_status st;
    if (argc < 3 || frames_n <= REPLAY || frames_n < PERIOD || PERIOD % CYCLE != 0) {
        fprintf(stderr, "usage: soak MODEL ASTYX_DIR [FRAMES > %u]\n", REPLAY);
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
    cpu = malloc(frames_n * sizeof *cpu);
    hashes = malloc(REPLAY * sizeof *hashes);
    if (arena == NULL || lat == NULL || cpu == NULL || hashes == NULL) {
        return 1;
    }
    /* Touch the latency log now, so that its pages do not show up as growth later. */
    memset(lat, 0, frames_n * sizeof *lat);
    memset(cpu, 0, frames_n * sizeof *cpu);
    memset(hashes, 0, REPLAY * sizeof *hashes);
    memset(arena + need, 0xA5, GUARD);
    st = kpbev_init(model, model_len, &caps, arena, need, &det);
    free(model); /* the model bytes may go after init */
    if (st != KPBEV_OK) {
        fprintf(stderr, "init: %s\n", kpbev_status_str(st));
        return 1;
    }
    /* The bound first, then the soak from an empty detector. */
    if (worst == NULL || kpbev_set_clock(det, cpu_ns, NULL) != KPBEV_OK ||
        (bound = worst_case_bound(det, &caps, worst, out)) == 0 || kpbev_reset(det) != KPBEV_OK) {
        fprintf(stderr, "the worst-case frames failed\n");
        return 1;
    }
    for (i = 0; i < frames_n; i++) {
        uint64_t h = 0, t0 = now_ns(), c0 = cpu_ns(NULL);
        if (run_frame(det, i, frames, counts, out, &h, &n)) {
            return 1;
        }
        cpu[i] = cpu_ns(NULL) - c0;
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
    input_median = slowest_input_median(cpu, frames_n, &slowest);
    for (i = 0; i < frames_n; i++) {
        beyond += cpu[i] > bound + ALLOWANCE_NS;
    }
    qsort(lat, frames_n, sizeof *lat, example_cmp_u64);
    qsort(cpu, frames_n, sizeof *cpu, example_cmp_u64);
    printf("soak: %u frames, %zu boxes (%.1f a frame), arena %zu bytes\n", frames_n, total_boxes,
           (double)total_boxes / frames_n, need);
    printf("soak: latency push+detect ms: p50 %.3f  p99 %.3f  max %.3f\n",
           example_percentile(lat, frames_n, 0.50) / 1e6, example_percentile(lat, frames_n, 0.99) / 1e6,
           lat[frames_n - 1] / 1e6);
    printf("soak: resident memory KiB: after %u frames %ld, at the end %ld\n", REPLAY, rss_warm, rss_end);
    printf("soak: CPU time push+detect ms: p50 %.3f  p99 %.3f  max %.3f\n",
           example_percentile(cpu, frames_n, 0.50) / 1e6, example_percentile(cpu, frames_n, 0.99) / 1e6,
           cpu[frames_n - 1] / 1e6);
    printf("soak: CPU time of the slowest of the %u inputs (median of its %u or more repetitions) %.3f ms (input %u); "
           "%u single frames beyond the bound + %.1f ms\n",
           PERIOD, frames_n / PERIOD, input_median / 1e6, slowest, beyond, ALLOWANCE_NS / 1e6);
    if (input_median == 0) {
        fprintf(stderr, "no memory for the per-input medians\n");
        bad = 1;
    } else if (input_median > bound + ALLOWANCE_NS) {
        fprintf(stderr, "input %u took a median %.3f ms of CPU time: beyond the worst-case bound %.3f ms + %.1f ms\n",
                slowest, input_median / 1e6, bound / 1e6, ALLOWANCE_NS / 1e6);
        bad = 1;
    }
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
    free(cpu);
    free(hashes);
    free(worst);
    for (i = 0; i < CYCLE; i++) {
        free(frames[i]);
    }
    if (!bad) {
        printf("soak: ok (no memory growth, arena bound held, replay bit-identical, every input's median "
               "within the worst-case bound + %.1f ms)\n",
               ALLOWANCE_NS / 1e6);
    }
    return bad;
}
