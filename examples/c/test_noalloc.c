/*
 * test_noalloc.c (C99): the CPU path allocates nothing. Counts malloc, calloc, realloc, free
 * (and posix_memalign, aligned_alloc, memalign) across kpbev_arena_size, kpbev_init, 100
 * frames of kpbev_push_sweep + kpbev_detect (with a clock and the per-frame queries), and
 * kpbev_reset, and asserts zero.
 *
 *   test_noalloc MODEL.safetensors [ASTYX_RADAR_DIR]
 *
 * Two ways to count, one per library kind:
 * - static library: linked with -Wl,--wrap=malloc,... so that every call the library's
 *   objects make goes to the __wrap_ functions below (the default build);
 * - shared library (KPBEV_NOALLOC_INTERPOSE): the program defines malloc & co. itself, which
 *   interposes them for every shared object, the library included; they forward to glibc's
 *   __libc_ functions.
 * The frames are Astyx ones read before counting starts (the first 100 of the folder); when
 * the folder is absent, synthetic points are used instead (and the program says so).
 */
#define _POSIX_C_SOURCE 200809L

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "example_util.h"
#include "kpbev.h"

static volatile int armed;
static volatile unsigned long allocs, frees;

#define COUNT_ALLOC()                                                                                                  \
    do {                                                                                                               \
        if (armed) {                                                                                                   \
            allocs++;                                                                                                  \
        }                                                                                                              \
    } while (0)
#define COUNT_FREE()                                                                                                   \
    do {                                                                                                               \
        if (armed) {                                                                                                   \
            frees++;                                                                                                   \
        }                                                                                                              \
    } while (0)

#ifdef KPBEV_NOALLOC_INTERPOSE
void *__libc_malloc(size_t n);
void *__libc_calloc(size_t n, size_t size);
void *__libc_realloc(void *p, size_t n);
void __libc_free(void *p);
void *__libc_memalign(size_t align, size_t n);

void *malloc(size_t n) {
    COUNT_ALLOC();
    return __libc_malloc(n);
}
void *calloc(size_t n, size_t size) {
    COUNT_ALLOC();
    return __libc_calloc(n, size);
}
void *realloc(void *p, size_t n) {
    COUNT_ALLOC();
    return __libc_realloc(p, n);
}
void free(void *p) {
    if (p != NULL) {
        COUNT_FREE();
    }
    __libc_free(p);
}
int posix_memalign(void **out, size_t align, size_t n) {
    void *p;
    COUNT_ALLOC();
    p = __libc_memalign(align, n);
    if (p == NULL) {
        return 12; /* ENOMEM */
    }
    *out = p;
    return 0;
}
void *aligned_alloc(size_t align, size_t n) {
    COUNT_ALLOC();
    return __libc_memalign(align, n);
}
void *memalign(size_t align, size_t n) {
    COUNT_ALLOC();
    return __libc_memalign(align, n);
}
#define COUNTING_HOW "interposed malloc & co. (shared library)"
#else
void *__real_malloc(size_t n);
void *__real_calloc(size_t n, size_t size);
void *__real_realloc(void *p, size_t n);
void __real_free(void *p);
int __real_posix_memalign(void **out, size_t align, size_t n);
void *__real_aligned_alloc(size_t align, size_t n);
void *__real_memalign(size_t align, size_t n);
void *__wrap_malloc(size_t n);
void *__wrap_calloc(size_t n, size_t size);
void *__wrap_realloc(void *p, size_t n);
void __wrap_free(void *p);
int __wrap_posix_memalign(void **out, size_t align, size_t n);
void *__wrap_aligned_alloc(size_t align, size_t n);
void *__wrap_memalign(size_t align, size_t n);

void *__wrap_malloc(size_t n) {
    COUNT_ALLOC();
    return __real_malloc(n);
}
void *__wrap_calloc(size_t n, size_t size) {
    COUNT_ALLOC();
    return __real_calloc(n, size);
}
void *__wrap_realloc(void *p, size_t n) {
    COUNT_ALLOC();
    return __real_realloc(p, n);
}
void __wrap_free(void *p) {
    if (p != NULL) {
        COUNT_FREE();
    }
    __real_free(p);
}
int __wrap_posix_memalign(void **out, size_t align, size_t n) {
    COUNT_ALLOC();
    return __real_posix_memalign(out, align, n);
}
void *__wrap_aligned_alloc(size_t align, size_t n) {
    COUNT_ALLOC();
    return __real_aligned_alloc(align, n);
}
void *__wrap_memalign(size_t align, size_t n) {
    COUNT_ALLOC();
    return __real_memalign(align, n);
}
#define COUNTING_HOW "-Wl,--wrap (static library)"
#endif

#define FRAMES 100u
#define MAX_POINTS 10000u
#define MAX_DET 100u

static uint64_t monotonic_ns(void *ctx) {
    struct timespec ts;
    (void)ctx;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

int main(int argc, char **argv) {
    uint8_t *model;
    size_t len = 0, need = 0, need2 = 0, n = 0, total = 0;
    void *arena;
    kpbev_detector *det = NULL;
    kpbev_capacities caps = {1, 2, MAX_POINTS, MAX_DET};
    kpbev_pose id = example_identity(), ego = example_identity();
    kpbev_radar_point *frames;
    size_t counts[FRAMES];
    kpbev_detection boxes[MAX_DET];
    struct kpbev_frame_stats stats;
    struct kpbev_stage_times times;
    struct kpbev_model_info info;
    const char *name = NULL;
    unsigned i, j;
    int real = 0, bad = 0;

    if (argc < 2) {
        fprintf(stderr, "usage: %s MODEL.safetensors [ASTYX_RADAR_DIR]\n", argv[0]);
        return 2;
    }
    model = example_read_file(argv[1], &len);
    frames = (kpbev_radar_point *)malloc((size_t)FRAMES * MAX_POINTS * sizeof *frames);
    if (model == NULL || frames == NULL) {
        return 1;
    }
    if (argc > 2 && example_is_dir(argv[2])) {
        real = 1;
        for (i = 0; i < FRAMES; i++) {
            long k = example_read_astyx(argv[2], i, frames + (size_t)i * MAX_POINTS, MAX_POINTS);
            if (k < 0) {
                return 1;
            }
            counts[i] = (size_t)k;
        }
    } else {
        printf("test_noalloc: %s is absent: synthetic points instead of Astyx frames\n", argc > 2 ? argv[2] : "(none)");
        for (i = 0; i < FRAMES; i++) {
            counts[i] = 300;
            for (j = 0; j < 300; j++) {
                kpbev_radar_point *p = frames + (size_t)i * MAX_POINTS + j;
                p->x = 2.0f + (float)((j * 37u + i) % 900u) * 0.1f;
                p->y = -40.0f + (float)((j * 53u + i) % 800u) * 0.1f;
                p->v_r = (float)(j % 7u) - 3.0f;
                p->rcs = 30.0f + (float)(j % 20u);
            }
        }
    }
    if (kpbev_arena_size(model, len, &caps, &need) != KPBEV_OK) {
        fprintf(stderr, "test_noalloc: kpbev_arena_size failed\n");
        return 1;
    }
    arena = malloc(need);
    if (arena == NULL) {
        return 1;
    }

    armed = 1;
    bad |= kpbev_arena_size(model, len, &caps, &need2) != KPBEV_OK || need2 != need;
    bad |= kpbev_init(model, len, &caps, arena, need, &det) != KPBEV_OK;
    bad |= kpbev_set_clock(det, monotonic_ns, NULL) != KPBEV_OK;
    bad |= kpbev_model_info(det, &info) != KPBEV_OK;
    bad |= kpbev_class_name(det, 0, &name) != KPBEV_OK;
    for (i = 0; i < FRAMES && !bad; i++) {
        uint64_t t = 1000000u + (uint64_t)i * 100000u;
        ego.translation[0] = 1.5 * (double)i;
        bad |= kpbev_push_sweep(det, 0, t, &id, &ego, frames + (size_t)i * MAX_POINTS, counts[i]) != KPBEV_OK;
        bad |= kpbev_detect(det, t, &ego, boxes, MAX_DET, &n) != KPBEV_OK;
        bad |= kpbev_frame_stats(det, &stats) != KPBEV_OK;
        bad |= kpbev_stage_times(det, &times) != KPBEV_OK;
        total += n;
    }
    bad |= kpbev_reset(det) != KPBEV_OK;
    bad |= kpbev_release(det) != KPBEV_OK;
    armed = 0;

    printf("test_noalloc: %s, %u %s frames, %lu boxes, counted by %s: %lu allocations, %lu frees\n", info.preset,
           FRAMES, real ? "Astyx" : "synthetic", (unsigned long)total, COUNTING_HOW, allocs, frees);
    free(arena);
    free(frames);
    free(model);
    if (bad) {
        fprintf(stderr, "test_noalloc: a call failed\n");
        return 1;
    }
    if (allocs != 0 || frees != 0) {
        fprintf(stderr, "test_noalloc: FAILED: the CPU path used the heap\n");
        return 1;
    }
    if (total == 0) {
        fprintf(stderr, "test_noalloc: FAILED: no boxes at all (nothing was exercised)\n");
        return 1;
    }
    printf("test_noalloc: 1 passed, 0 failed\n");
    return 0;
}
