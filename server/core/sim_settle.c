/* sim_settle.c - the sensory stage and diffusion (MODEL.md), alone or as one job per
 * region on the strips scheduler (sim_int.h). */
#include "sim_int.h"

#include <string.h>

void sim_refresh_light(sim_t *s)
{
    uint64_t v = stim_light_version(s->stim);
    if (v != s->light_version) {
        s->lit = stim_build_light(s->stim, s->light);
        s->light_version = v;
    }
}

static inline int wrap(int v, int n)
{
    v %= n;
    return v < 0 ? v + n : v;
}

/* sample reads the trail at the sensor pointing along `angle`, weighted by light;
 * a sensor off a fixed lattice sets *outside. */
static inline float sample(const sim_t *s, const sim_particle *q, uint32_t angle, bool *outside)
{
    const int8_t *d = s->sens[angle >> DIR_SHIFT];
    int x = q->x + d[0], y = q->y + d[1];
    if ((unsigned)x >= (unsigned)s->w || (unsigned)y >= (unsigned)s->h) {
        if (!s->par.periodic) {
            *outside = true;
            return 0.0f;
        }
        x = wrap(x, s->w), y = wrap(y, s->h);
    }
    size_t i = pidx(s, x, y);
    return s->lit ? s->trail[i] * s->light[i] : s->trail[i];
}

/* turn_of applies the turning rules of MODEL.md as arithmetic rather than branches:
 * the comparisons are unpredictable, and mispredictions dominated this stage.
 * Returns +1 (rotate +RA), -1 (rotate -RA) or 0 (keep). */
static inline int turn_of(float f, float fl, float fr, int random_right)
{
    int keep = (f > fl) & (f > fr);
    if (random_right >= 0 && (f < fl) & (f < fr))
        return keep ? 0 : 2 * random_right - 1;
    /* To the larger side; when both sides are stronger and equal, -RA. With fl >= fr,
     * "both stronger" is f < fr. */
    int minus = (fr < fl) | (f < fr);
    int t = fl < fr ? 1 : -minus;
    return keep ? 0 : t;
}

/* turn_of_bits is turn_of on the bit patterns of non-negative floats, whose integer
 * order is their numeric order: integer compares are cheaper, and a negative pattern
 * (the border's -1) is "off the lattice". */
static inline int turn_of_bits(int32_t f, int32_t fl, int32_t fr)
{
    int keep = (f > fl) & (f > fr);
    int right = fl < fr, minus = (fr < fl) | (f < fr);
    int border = (f | fl | fr) < 0;
    /* Masks rather than ?: (which gcc 12 compiled to two branches, mispredicted on about
     * every second particle: the stage ran at a third of its speed). t is -1, 0 or +1,
     * so "& -bit" keeps or zeroes it. */
    int t = right | -(~right & minus);
    t &= -(~keep & 1);
    return (t & -(~border & 1)) | border;
}

static inline int32_t float_bits(float v)
{
    int32_t b;
    memcpy(&b, &v, sizeof b);
    return b;
}

static inline void sensory_one(const sim_t *s, sim_particle *q, int random_right)
{
    uint32_t h = q->heading;
    bool outside = false;
    float f = sample(s, q, h, &outside);
    float fl = sample(s, q, h - s->sa_b, &outside);
    float fr = sample(s, q, h + s->sa_b, &outside);
    int t = outside ? 1 : turn_of(f, fl, fr, random_right);
    q->heading = h + (uint32_t)t * s->ra_b;
}

static inline void prefetch_sensors(const sim_t *s, const sim_particle *q)
{
    uint32_t hd = q->heading;
    ptrdiff_t c = (ptrdiff_t)(q->y + SIM_BORDER) * s->stride + q->x + SIM_BORDER;
    __builtin_prefetch(&s->trail[c + s->sens_off[hd >> DIR_SHIFT]]);
    __builtin_prefetch(&s->trail[c + s->sens_off[(hd - s->sa_b) >> DIR_SHIFT]]);
    __builtin_prefetch(&s->trail[c + s->sens_off[(hd + s->sa_b) >> DIR_SHIFT]]);
}

/* sense_pass is the sensory stage for the common case (storage order, deterministic
 * turning, fixed boundaries) with every loop invariant in a local. It has no branch a
 * particle can mispredict and no bounds test: a sensor off the lattice lands in the
 * border, reads -1, and turn_of_bits applies the +RA rule. */
static inline __attribute__((always_inline)) void sense_pass(sim_t *s, uint32_t lo, uint32_t hi,
                                                             const bool lit, const bool far)
{
    const float *restrict trail = s->trail;
    const float *restrict light = s->light;
    const int32_t *restrict off = s->sens_off;
    const ptrdiff_t S = s->stride;
    const uint32_t sa = s->sa_b, ra = s->ra_b;
    sim_particle *p = s->p;
    for (uint32_t k = lo; k < hi; k++) {
        if (far && k + AHEAD < hi)
            prefetch_sensors(s, &p[k + AHEAD]);
        sim_particle *q = &p[k];
        uint32_t hd = q->heading;
        ptrdiff_t c = (ptrdiff_t)(q->y + SIM_BORDER) * S + q->x + SIM_BORDER;
        ptrdiff_t i0 = c + off[hd >> DIR_SHIFT], il = c + off[(hd - sa) >> DIR_SHIFT],
                  ir = c + off[(hd + sa) >> DIR_SHIFT];
        float f = trail[i0], fl = trail[il], fr = trail[ir];
        if (lit) /* weights are positive: the border stays negative */
            f *= light[i0], fl *= light[il], fr *= light[ir];
        int t = turn_of_bits(float_bits(f), float_bits(fl), float_bits(fr));
        q->heading = hd + (uint32_t)t * ra;
    }
}

/* With AVX2 the sensory stage takes eight particles at a time: their headings and cells
 * are picked out of the four vectors that hold them, the sensors' offsets and the trail
 * under them come by gathers, and turn_of_bits is the same integer arithmetic on whole
 * vectors (compares give masks of all ones, so "& 1" and andnot stand in for its
 * multiplications by bits). The weights of a light are the same IEEE multiplications, so
 * the bits are those of sense_pass (unit.avx2_baseline compares a build without it,
 * PHYSARUM_NO_CLONES). A lattice's cells fit in 32-bit indices (ARENA_MAX_SIDE 4096). */
#if defined(__x86_64__) && !defined(PHYSARUM_NO_CLONES)
#define SENSE_AVX2 1
#include <immintrin.h>

#define AVX2 __attribute__((target("avx2")))

/* put_headings writes the eight new headings h (lanes: particles 0 2 4 6, then 1 3 5 7)
 * into the particles' four vectors, in place of dwords 2 and 6, and stores them. */
static inline AVX2 void put_headings(sim_particle *q, const __m256i v[4], __m256i h)
{
    for (int i = 0; i < 4; i++) {
        __m256i at = _mm256_permutevar8x32_epi32(h, _mm256_setr_epi32(i, i, i, i, i + 4, i + 4,
                                                                       i + 4, i + 4));
        _mm256_storeu_si256((__m256i *)(q + 2 * i), _mm256_blend_epi32(v[i], at, 0x44));
    }
}

/* turn8 is turn_of_bits on eight lanes: -1, 0 or +1 each. */
static inline AVX2 __m256i turn8(__m256i f, __m256i fl, __m256i fr)
{
    const __m256i one = _mm256_set1_epi32(1);
    __m256i keep = _mm256_and_si256(_mm256_cmpgt_epi32(f, fl), _mm256_cmpgt_epi32(f, fr));
    __m256i right = _mm256_cmpgt_epi32(fr, fl);
    __m256i minus = _mm256_or_si256(_mm256_cmpgt_epi32(fl, fr), _mm256_cmpgt_epi32(fr, f));
    __m256i border = _mm256_srai_epi32(_mm256_or_si256(_mm256_or_si256(f, fl), fr), 31);
    __m256i t = _mm256_or_si256(_mm256_and_si256(right, one), _mm256_andnot_si256(right, minus));
    t = _mm256_andnot_si256(keep, t);
    return _mm256_or_si256(_mm256_and_si256(border, one), _mm256_andnot_si256(border, t));
}

/* sample8 reads the trail (weighted by light when lit) at cells c + off[d >> DIR_SHIFT]. */
static inline AVX2 __m256i sample8(const sim_t *s, __m256i c, __m256i d, bool lit)
{
    __m256i o = _mm256_i32gather_epi32(s->sens_off, _mm256_srli_epi32(d, DIR_SHIFT), 4);
    __m256i i = _mm256_add_epi32(c, o);
    __m256 f = _mm256_i32gather_ps(s->trail, i, 4);
    if (lit)
        f = _mm256_mul_ps(f, _mm256_i32gather_ps(s->light, i, 4));
    return _mm256_castps_si256(f);
}

static inline AVX2 __attribute__((always_inline)) void sense8_pass(sim_t *s, uint32_t lo,
                                                                   uint32_t hi, const bool lit)
{
    const __m256i S = _mm256_set1_epi32(s->stride);
    const __m256i corner = _mm256_set1_epi32(SIM_BORDER * (s->stride + 1));
    const __m256i sa = _mm256_set1_epi32((int32_t)s->sa_b);
    const __m256i ra = _mm256_set1_epi32((int32_t)s->ra_b);
    const __m256i low16 = _mm256_set1_epi32(0xffff);
    sim_particle *p = s->p;
    uint32_t k = lo;
    for (; k + 8 <= hi; k += 8) {
        __m256i v[4];
        for (int i = 0; i < 4; i++)
            v[i] = _mm256_loadu_si256((const __m256i *)(p + k + 2 * i));
        /* Dwords 2 and 3 of each particle (heading; x | y << 16), then apart. */
        __m256 a = _mm256_shuffle_ps(_mm256_castsi256_ps(v[0]), _mm256_castsi256_ps(v[1]), 0xee);
        __m256 b = _mm256_shuffle_ps(_mm256_castsi256_ps(v[2]), _mm256_castsi256_ps(v[3]), 0xee);
        __m256i hd = _mm256_castps_si256(_mm256_shuffle_ps(a, b, 0x88));
        __m256i xy = _mm256_castps_si256(_mm256_shuffle_ps(a, b, 0xdd));
        __m256i c = _mm256_add_epi32(
            _mm256_add_epi32(_mm256_mullo_epi32(_mm256_srli_epi32(xy, 16), S),
                             _mm256_and_si256(xy, low16)),
            corner);
        __m256i f = sample8(s, c, hd, lit);
        __m256i fl = sample8(s, c, _mm256_sub_epi32(hd, sa), lit);
        __m256i fr = sample8(s, c, _mm256_add_epi32(hd, sa), lit);
        __m256i h = _mm256_add_epi32(hd, _mm256_sign_epi32(ra, turn8(f, fl, fr)));
        put_headings(p + k, v, h);
    }
    if (k < hi)
        sense_pass(s, k, hi, lit, false);
}

static AVX2 __attribute__((noinline)) void sense8(sim_t *s, uint32_t lo, uint32_t hi)
{
    if (s->lit)
        sense8_pass(s, lo, hi, true);
    else
        sense8_pass(s, lo, hi, false);
}

static bool has_avx2(void)
{
    return __builtin_cpu_supports("avx2");
}
#endif

static void sense_fast(sim_t *s, uint32_t lo, uint32_t hi)
{
#ifdef SENSE_AVX2
    /* The AVX2 loop's gathers overlap their reads, and it needs no prefetching: a step on
     * one thread at 10^6 particles took 27.0 to 28.8 ms with it, against 31.2 to 32.3 with
     * the prefetching scalar loop, and at the paper's scale on 2 threads 163 to 187 us
     * against 199 to 207 (runs taken in turn, 2026-12-24). */
    if (has_avx2()) {
        sense8(s, lo, hi);
        return;
    }
#endif
    /* Past the caches the three reads are memory round trips: ask for them early. So
     * were they on the pool, along the regions' cuts, from the other core's cache (see
     * "regions"): 7,440 against 6,460 steps/s at the paper's scale on 2 threads. */
    bool far = s->ncells * sizeof(float) > s->cache_bytes || s->on_pool;
    if (far)
        sense_pass(s, lo, hi, s->lit, true);
    else if (s->lit)
        sense_pass(s, lo, hi, true, false);
    else
        sense_pass(s, lo, hi, false, false);
}

/* The pieces the order-free stages are cut into: one on one thread, else a few per
 * thread so that the threads end together. */
static uint32_t pieces(const sim_t *s, uint32_t most)
{
    uint32_t t = pool_threads(step_pool(s)), n = t == 1 ? 1 : 4 * t;
    return n < most ? n : most > 0 ? most : 1;
}

typedef struct {
    sim_t *s;
    uint32_t pieces;
    uint64_t key; /* the strips scheduler's random turns: particle i's is draw_at(key, i) */
    uint32_t base; /* the first particle of piece 0 (pieces go round the array) */
    bool regions;  /* the pieces are the strips scheduler's regions */
} sense_ctx;

static void sense_range(sim_t *s, const sense_ctx *x, uint32_t lo, uint32_t hi)
{
    if (s->par.turn_random) {
        for (uint32_t k = lo; k < hi; k++)
            sensory_one(s, &s->p[k], (int)(draw_at(x->key, k) >> 63));
    } else if (s->par.periodic) {
        for (uint32_t k = lo; k < hi; k++)
            sensory_one(s, &s->p[k], -1);
    } else {
        sense_fast(s, lo, hi);
    }
}

/* sense_job senses piece c of the particles, counted from x->base round the array: the
 * strips scheduler leaves the array in strip order from the step's offset, and starting
 * the pieces at the strip that holds row 0 gives the caller (front) and a worker (back)
 * the halves of the lattice whose rows they diffuse and whose strips they moved. Any cut
 * gives the same bits (the stage is order-free). */
static void sense_job(void *ctx, uint32_t c, uint32_t thread)
{
    (void)thread;
    const sense_ctx *x = ctx;
    sim_t *s = x->s;
    uint32_t n = s->n, base = x->base, lo, hi;
    if (x->regions) { /* the strips scheduler's region c (see "regions") */
        lo = base + s->sp.at[c], hi = base + s->sp.at[c + 1];
    } else {
        lo = base + (uint32_t)((uint64_t)n * c / x->pieces);
        hi = base + (uint32_t)((uint64_t)n * (c + 1) / x->pieces);
    }
    if (lo >= n)
        sense_range(s, x, lo - n, hi - n);
    else if (hi > n)
        sense_range(s, x, lo, n), sense_range(s, x, 0, hi - n);
    else
        sense_range(s, x, lo, hi);
}

/* The sensory stage visits the particles in storage order, which the motor stage has
 * just made a fresh uniformly random permutation. Its order cannot matter anyway: it
 * reads only the trail (unchanged during the stage) and writes only each particle's own
 * heading, so every order gives the identical state, bit for bit (tests/unit/sim_test.c
 * checks this against an independently shuffled run). With random turning, where each
 * particle draws from the stream, the serial scheduler shuffles it independently; the
 * strips scheduler gives particle i a draw of its own, hashed from a per-step key, so
 * that the order is free again. Order-free, the stage is cut into pieces for the pool:
 * sense_plan cuts it, and draws the strips scheduler's key of random turns. */
static sense_ctx sense_plan(sim_t *s)
{
    sense_ctx x = {s, pieces(s, s->n / 256), s->par.turn_random ? rng_u64(&s->rng) : 0,
                   s->sched == SIM_SCHED_STRIPS && s->n ? s->sp.top % s->n : 0,
                   regions_fresh(s)};
    if (x.regions)
        x.pieces = s->sp.regions;
    return x;
}

void sim_stage_sensory(sim_t *s)
{
    sim_refresh_light(s);
    bool strips = s->sched == SIM_SCHED_STRIPS && !s->literal_order;
    if (!strips && (s->par.turn_random || s->literal_order)) {
        sim_shuffle(s);
        for (uint32_t k = 0; k < s->n; k++) {
            int r = s->par.turn_random ? (int)(rng_u32(&s->rng) >> 31) : -1;
            sensory_one(s, &s->p[s->order[k]], r);
        }
    } else {
        sense_ctx x = sense_plan(s);
        pool_run(step_pool(s), sense_job, &x, x.pieces);
    }
}

void sim_set_ring(const sim_t *s, float *t, float v)
{
    int w = s->w, h = s->h;
    for (int x = -1; x <= w; x++)
        t[pidx(s, x, -1)] = t[pidx(s, x, h)] = v;
    for (int y = 0; y < h; y++)
        t[pidx(s, -1, y)] = t[pidx(s, w, y)] = v;
}

/* wrap_ring copies the opposite edges into the ring, for periodic diffusion. */
static void wrap_ring(const sim_t *s, float *t)
{
    int w = s->w, h = s->h;
    memcpy(t + pidx(s, 0, -1), t + pidx(s, 0, h - 1), sizeof(float) * w);
    memcpy(t + pidx(s, 0, h), t + pidx(s, 0, 0), sizeof(float) * w);
    for (int y = -1; y <= h; y++) {
        t[pidx(s, -1, y)] = t[pidx(s, w - 1, y)];
        t[pidx(s, w, y)] = t[pidx(s, 0, y)];
    }
}

static inline void row_sum(const float *restrict tr, float *restrict rr, int w)
{
    for (int x = 0; x < w; x++)
        rr[x] = tr[x - 1] + tr[x] + tr[x + 1];
}

/* row_sum_fixed is row_sum with 0 outside the lattice, not read from the ring: the same
 * bits, since 0 + a is a and a + 0 is a for any trail value (never negative). Writing no
 * ring matters on two threads: the ring's cells share cache lines with the first and
 * last cells of every row, and a ring written by the caller had each band's rows move
 * between the cores' caches at every step (diffusion took twice as long on two threads
 * as on one at the paper's scale). */
static inline void row_sum_fixed(const float *restrict tr, float *restrict rr, int w)
{
    if (w == 1) {
        rr[0] = tr[0];
        return;
    }
    rr[0] = tr[0] + tr[1];
    for (int x = 1; x < w - 1; x++)
        rr[x] = tr[x - 1] + tr[x] + tr[x + 1];
    rr[w - 1] = tr[w - 2] + tr[w - 1];
}

/* edge_sum is row y's sum into rr: zeros for the rows outside a fixed lattice. */
static inline void edge_sum(const sim_t *s, const float *t, int y, float *restrict rr)
{
    const int w = s->w;
    if (s->par.periodic)
        row_sum(t + y * s->stride, rr, w);
    else if (y < 0 || y >= s->h)
        memset(rr, 0, sizeof(float) * w);
    else
        row_sum_fixed(t + y * s->stride, rr, w);
}

static inline void column_sum(const float *restrict a, const float *restrict b,
                              const float *restrict c, const uint8_t *restrict cell, float keep,
                              float *restrict out, int w)
{
    for (int x = 0; x < w; x++) {
        float v = (a[x] + b[x] + c[x]) * (cell[x] == SIM_WALL ? 0.0f : keep);
        float top = v < SIM_TRAIL_MAX ? v : SIM_TRAIL_MAX; /* sim.h: no run comes near */
        out[x] = v > TRAIL_FLOOR ? top : 0.0f;
    }
}

/* Diffusion is the one stage that vectorises; AVX2 doubles its width where the CPU has
 * it. Additions and multiplications are the same IEEE operations in either clone (no
 * contraction), so the result is bit-identical whichever runs (unit.avx2_baseline
 * compares a build without the clone, PHYSARUM_NO_CLONES, to this one). Row sums live in
 * a rolling buffer of three rows, which stays in the L1 cache. */
#ifdef PHYSARUM_NO_CLONES
#define DIFFUSE_CLONES
#else
#define DIFFUSE_CLONES __attribute__((target_clones("avx2", "default")))
#endif
DIFFUSE_CLONES static void diffuse(const sim_t *s, int y0, int y1, float *scratch)
{
    const ptrdiff_t S = s->stride;
    const int w = s->w;
    const float *t = s->trail + pidx(s, 0, 0);
    const uint8_t *cell = s->cell + pidx(s, 0, 0);
    float *out = s->next + pidx(s, 0, 0);
    float *rows[3] = {scratch, scratch + w, scratch + 2 * w};
    edge_sum(s, t, y0 - 1, rows[(y0 + 2) % 3]);
    edge_sum(s, t, y0, rows[y0 % 3]);
    for (int y = y0; y < y1; y++) {
        /* rows[(y + 2) % 3] holds row y - 1 and rows[y % 3] row y; add row y + 1. */
        edge_sum(s, t, y + 1, rows[(y + 1) % 3]);
        column_sum(rows[(y + 2) % 3], rows[y % 3], rows[(y + 1) % 3], cell + y * S, s->keep,
                   out + y * S, w);
    }
}

typedef struct {
    sim_t *s;
    uint32_t bands;
    bool regions; /* the bands are the strips scheduler's regions' rows */
} diffuse_ctx;

/* diffuse_job diffuses band c of rows, with the rolling buffer of its thread: a cell's
 * value comes from the same sums in the same order in any band, so any cut is exact. */
static void diffuse_job(void *ctx, uint32_t c, uint32_t thread)
{
    const diffuse_ctx *x = ctx;
    const sim_t *s = x->s;
    int y0 = (int)((int64_t)s->h * c / x->bands), y1 = (int)((int64_t)s->h * (c + 1) / x->bands);
    if (x->regions)
        y0 = s->sp.row[c], y1 = s->sp.row[c + 1];
    diffuse(s, y0, y1, s->rowsum + rows_stride(s) * thread);
}

static void swap_trail(sim_t *s)
{
    float *tmp = s->trail;
    s->trail = s->next;
    s->next = tmp;
}

static void diffuse_step(sim_t *s)
{
    if (s->par.periodic)
        wrap_ring(s, s->trail);
    diffuse_ctx x = {s, pieces(s, (uint32_t)s->h / 8), regions_fresh(s)};
    if (x.regions)
        x.bands = s->sp.regions;
    pool_run(step_pool(s), diffuse_job, &x, x.bands);
    swap_trail(s);
}

/* sim_stage_diffuse is a plain function around the clones: clang 14 gives a
 * target_clones function with external linkage no symbol of its own name (only
 * NAME.ifunc), so callers in other files (sim_test.c) failed to link in the fuzz build. */
void sim_stage_diffuse(sim_t *s)
{
    diffuse_step(s);
}

/* ---- the sensory stage and diffusion as one job ---------------------------------------
 *
 * The two stages are independent: the sensory stage reads the trail and writes headings,
 * diffusion reads the trail (its ring included, which the sensory stage reads only on a
 * fixed lattice, where it is never wrapped) and writes the other buffer. So on the strips
 * scheduler's regions each thread senses its region's particles and then diffuses its
 * rows in one job, and the step waits for the threads once fewer (each wait moves a few
 * cache lines between the cores: about 1 us on this project's VMs). The bits are those
 * of the two stages one after the other. */
typedef struct {
    sense_ctx sense;
    diffuse_ctx diffuse;
} settle_ctx;

static void settle_job(void *ctx, uint32_t item, uint32_t thread)
{
    settle_ctx *x = ctx;
    sense_job(&x->sense, item, thread);
    diffuse_job(&x->diffuse, item, thread);
}

/* settle_at_once: whether this step's sensory stage and diffusion share one job. */
static bool settle_at_once(const sim_t *s)
{
    return s->sched == SIM_SCHED_STRIPS && !s->literal_order && step_pool(s) &&
           regions_fresh(s) && s->sp.regions > 1;
}

void sim_settle(sim_t *s)
{
    if (!settle_at_once(s)) {
        sim_stage_sensory(s);
        sim_stage_diffuse(s);
        return;
    }
    sim_refresh_light(s);
    settle_ctx x = {sense_plan(s), {s, s->sp.regions, true}};
    if (s->par.periodic)
        wrap_ring(s, s->trail);
    pool_run(step_pool(s), settle_job, &x, s->sp.regions);
    swap_trail(s);
}
