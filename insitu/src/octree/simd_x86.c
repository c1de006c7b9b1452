/* octree/simd_x86.c -- the passes the build and the update spend their time in, each with its
 * AVX2 and AVX-512 versions next to the scalar one, and the one place that decides which runs.
 * Every vector version computes exactly what the scalar one does (the same IEEE operations in
 * the same order, lane by lane): the trees are the same bit for bit whichever ran, and the
 * tests compare them (insitu__octree_set_simd, testing.h).
 */
#include "octree/octree_int.h"

#if OCTREE_AVX2
#include <immintrin.h>
#endif

/* ------------------------------------------------------------------ which level */

/* 2: the widest pass the CPU has (AVX-512, else AVX2; the default); 1: AVX2 at most; 0:
 * scalar only (tests). */
_Atomic int insitu__octree_simd = 2;

#if OCTREE_AVX512
static bool have_avx512(void)
{
    return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
           __builtin_cpu_supports("avx512vl");
}
#endif

/* The AVX-512 versions run: the CPU has them and the tests allow them. */
static inline bool use_avx512(void)
{
#if OCTREE_AVX512
    return insitu__octree_simd >= 2 && have_avx512();
#else
    return false;
#endif
}

#if OCTREE_AVX2
/* The AVX2 versions run (where no AVX-512 one does). */
static inline bool use_avx2(void)
{
    return insitu__octree_simd && __builtin_cpu_supports("avx2");
}
#endif

bool insitu__octree_use_avx512(void)
{
    return use_avx512();
}

/* ------------------------------------------------------------------ child masks (the build) */

/* The 4 bits of a nibble spread to 4 16-bit counters of a word: the child counts of a node are
 * summed 4 at a time, two adds per particle instead of 8 (flushed before a field can wrap). */
static const uint64_t nibble_spread[16] = {
#define SP(v) ((uint64_t)((v) & 1) | (uint64_t)(((v) >> 1) & 1) << 16 | \
               (uint64_t)(((v) >> 2) & 1) << 32 | (uint64_t)(((v) >> 3) & 1) << 48)
    SP(0), SP(1), SP(2), SP(3), SP(4), SP(5), SP(6), SP(7),
    SP(8), SP(9), SP(10), SP(11), SP(12), SP(13), SP(14), SP(15)
#undef SP
};

static inline void flush_counts(uint64_t *lo4, uint64_t *hi4, size_t cnt[8])
{
    for (unsigned ch = 0; ch < 4; ++ch) {
        cnt[ch] += (size_t)((*lo4 >> (16 * ch)) & 0xffffu);
        cnt[ch + 4] += (size_t)((*hi4 >> (16 * ch)) & 0xffffu);
    }
    *lo4 = *hi4 = 0;
}

/* One pass over a node's list: each particle's child_mask (mask[j]) and the children's
 * counts. */
static void mask_pass_scalar(const prel *P, const uint32_t *list, size_t n, const double lo[3],
                             const double mid[3], const double hi[3], uint8_t *mask,
                             size_t cnt[8])
{
    uint64_t lo4 = 0, hi4 = 0;
    for (size_t j0 = 0; j0 < n; j0 += 65535) {
        size_t j1 = n - j0 > 65535 ? j0 + 65535 : n;
        for (size_t j = j0; j < j1; ++j) {
            const prel *q = &P[list[j]];
            unsigned mk = child_mask(q->p, q->r, lo, mid, hi);
            mask[j] = (uint8_t)mk;
            lo4 += nibble_spread[mk & 15u];
            hi4 += nibble_spread[mk >> 4];
        }
        flush_counts(&lo4, &hi4, cnt);
    }
}

/* The same pass with AVX2, where the CPU has it (chosen at run time), a particle at a time
 * in one register (x, y, z, r): the per-axis distances of both halves in two vectors, the
 * eight sums (x + y) + z as two vectors of four. Every lane computes exactly what
 * child_mask computes (the same IEEE operations in the same order: no FMA, max_pd picks as
 * dmax does; axis_dist's (a + |a|) / 2 is max(a, 0) exactly, but for the sign of a zero,
 * which squaring drops), so the masks are bit for bit the scalar ones; the tests compare
 * trees built with both (insitu__octree_set_simd). The pass is a large part of a build
 * (docs/octree_notes.md). */
#if OCTREE_AVX2
__attribute__((target("avx2")))
static void mask_pass_avx2(const prel *P, const uint32_t *list, size_t n, const double lo[3],
                           const double mid[3], const double hi[3], uint8_t *mask,
                           size_t cnt[8])
{
    const __m256d vlo = _mm256_setr_pd(lo[0], lo[1], lo[2], 0.0);
    const __m256d vmid = _mm256_setr_pd(mid[0], mid[1], mid[2], 0.0);
    const __m256d vhi = _mm256_setr_pd(hi[0], hi[1], hi[2], 0.0);
    const __m256d zero = _mm256_setzero_pd();
    __m256i c0 = _mm256_setzero_si256(), c1 = _mm256_setzero_si256();
    for (size_t j = 0; j < n; ++j) {
        __m256d v = _mm256_loadu_pd((const double *)&P[list[j]]);
        __m256d al = _mm256_max_pd(_mm256_sub_pd(vlo, v), _mm256_sub_pd(v, vmid));
        __m256d au = _mm256_max_pd(_mm256_sub_pd(vmid, v), _mm256_sub_pd(v, vhi));
        __m256d dl = _mm256_max_pd(al, zero), du = _mm256_max_pd(au, zero);
        __m256d sl = _mm256_mul_pd(dl, dl), su = _mm256_mul_pd(du, du);
        __m256d t0 = _mm256_unpacklo_pd(sl, su);             /* sl0 su0 sl2 su2 */
        __m256d t1 = _mm256_unpackhi_pd(sl, su);             /* sl1 su1 . . */
        __m256d x = _mm256_permute4x64_pd(t0, 0x44);         /* sl0 su0 sl0 su0 */
        __m256d y = _mm256_permute4x64_pd(t1, 0x50);         /* sl1 sl1 su1 su1 */
        __m256d xy = _mm256_add_pd(x, y);                    /* xy0 xy1 xy2 xy3 */
        __m256d zl = _mm256_permute4x64_pd(t0, 0xaa), zu = _mm256_permute4x64_pd(t0, 0xff);
        __m256d r = _mm256_permute4x64_pd(v, 0xff);
        __m256d r2 = _mm256_mul_pd(r, r);
        __m256d k0 = _mm256_cmp_pd(_mm256_add_pd(xy, zl), r2, _CMP_LE_OQ);
        __m256d k1 = _mm256_cmp_pd(_mm256_add_pd(xy, zu), r2, _CMP_LE_OQ);
        mask[j] = (uint8_t)(_mm256_movemask_pd(k0) | _mm256_movemask_pd(k1) << 4);
        c0 = _mm256_sub_epi64(c0, _mm256_castpd_si256(k0));
        c1 = _mm256_sub_epi64(c1, _mm256_castpd_si256(k1));
    }
    uint64_t w[8];
    _mm256_storeu_si256((__m256i *)w, c0);
    _mm256_storeu_si256((__m256i *)(w + 4), c1);
    for (int ch = 0; ch < 8; ++ch)
        cnt[ch] += (size_t)w[ch];
}
#endif

#if OCTREE_AVX2
/* Four particles at a time: their (x, y, z, r) loaded and transposed to one vector per
 * coordinate, so that each lane does one particle's child_mask with no shuffles in between
 * (the pass above spends most of its time in the permutations that line up one particle's
 * eight sums). The same IEEE operations in the same order as child_mask, lane by lane. A
 * child's 4 result bits (one per particle) become bit ch of 4 mask bytes by a table
 * (spread_ch); the counts come after, from the mask bytes, 32 at a time (a movemask and a
 * popcount per child). The last n % 4 by mask_pass_avx2. */
static const uint32_t spread_nibble[16] = {
#define SN(v) ((uint32_t)((v) & 1) | (uint32_t)(((v) >> 1) & 1) << 8 | \
               (uint32_t)(((v) >> 2) & 1) << 16 | (uint32_t)(((v) >> 3) & 1) << 24)
    SN(0), SN(1), SN(2), SN(3), SN(4), SN(5), SN(6), SN(7),
    SN(8), SN(9), SN(10), SN(11), SN(12), SN(13), SN(14), SN(15)
#undef SN
};

/* The children's counts from mask[j0 .. j1) (a multiple of 8 bytes), 8 mask bytes at a time. */
__attribute__((target("popcnt")))
static inline void count_mask8(const uint8_t *mask, size_t j0, size_t j1, size_t cnt[8])
{
    for (size_t j = j0; j < j1; j += 8) {
        uint64_t w;
        memcpy(&w, mask + j, sizeof w);
        for (int ch = 0; ch < 8; ++ch)
            cnt[ch] += (size_t)__builtin_popcountll(w & (0x0101010101010101ull << ch));
    }
}

__attribute__((target("avx2,popcnt")))
static void mask_pass_avx2x4(const prel *P, const uint32_t *list, size_t n, const double lo[3],
                             const double mid[3], const double hi[3], uint8_t *mask,
                             size_t cnt[8])
{
    const __m256d zero = _mm256_setzero_pd();
    const __m256d lo0 = _mm256_set1_pd(lo[0]), lo1 = _mm256_set1_pd(lo[1]), lo2 = _mm256_set1_pd(lo[2]);
    const __m256d mi0 = _mm256_set1_pd(mid[0]), mi1 = _mm256_set1_pd(mid[1]), mi2 = _mm256_set1_pd(mid[2]);
    const __m256d hi0 = _mm256_set1_pd(hi[0]), hi1 = _mm256_set1_pd(hi[1]), hi2 = _mm256_set1_pd(hi[2]);
    size_t n4 = n & ~(size_t)3;
    for (size_t j = 0; j < n4; j += 4) {
        __m256d v0 = _mm256_loadu_pd((const double *)&P[list[j]]);
        __m256d v1 = _mm256_loadu_pd((const double *)&P[list[j + 1]]);
        __m256d v2 = _mm256_loadu_pd((const double *)&P[list[j + 2]]);
        __m256d v3 = _mm256_loadu_pd((const double *)&P[list[j + 3]]);
        __m256d t0 = _mm256_unpacklo_pd(v0, v1);              /* x0 x1 z0 z1 */
        __m256d t1 = _mm256_unpackhi_pd(v0, v1);              /* y0 y1 r0 r1 */
        __m256d t2 = _mm256_unpacklo_pd(v2, v3);
        __m256d t3 = _mm256_unpackhi_pd(v2, v3);
        __m256d cx = _mm256_permute2f128_pd(t0, t2, 0x20);
        __m256d cz = _mm256_permute2f128_pd(t0, t2, 0x31);
        __m256d cy = _mm256_permute2f128_pd(t1, t3, 0x20);
        __m256d r = _mm256_permute2f128_pd(t1, t3, 0x31);
        /* per axis: squared distances to the lower (sl) and upper (su) half */
#define AXIS(c, vl, vm, vh, sl, su)                                                        \
        __m256d sl, su;                                                                    \
        {                                                                                  \
            __m256d dl = _mm256_max_pd(_mm256_max_pd(_mm256_sub_pd(vl, c),                 \
                                                     _mm256_sub_pd(c, vm)), zero);         \
            __m256d du = _mm256_max_pd(_mm256_max_pd(_mm256_sub_pd(vm, c),                 \
                                                     _mm256_sub_pd(c, vh)), zero);         \
            sl = _mm256_mul_pd(dl, dl);                                                    \
            su = _mm256_mul_pd(du, du);                                                    \
        }
        AXIS(cx, lo0, mi0, hi0, sl0, su0)
        AXIS(cy, lo1, mi1, hi1, sl1, su1)
        AXIS(cz, lo2, mi2, hi2, sl2, su2)
#undef AXIS
        __m256d r2 = _mm256_mul_pd(r, r);
        __m256d xy0 = _mm256_add_pd(sl0, sl1), xy1 = _mm256_add_pd(su0, sl1);
        __m256d xy2 = _mm256_add_pd(sl0, su1), xy3 = _mm256_add_pd(su0, su1);
#define BITS(xy, z, ch) (spread_nibble[_mm256_movemask_pd(_mm256_cmp_pd(_mm256_add_pd(xy, z), r2, _CMP_LE_OQ))] << (ch))
        uint32_t w = BITS(xy0, sl2, 0) | BITS(xy1, sl2, 1) | BITS(xy2, sl2, 2) |
                     BITS(xy3, sl2, 3) | BITS(xy0, su2, 4) | BITS(xy1, su2, 5) |
                     BITS(xy2, su2, 6) | BITS(xy3, su2, 7);
#undef BITS
        memcpy(mask + j, &w, sizeof w);
    }
    size_t j = 0;
    for (; j + 32 <= n4; j += 32) {
        __m256i v = _mm256_loadu_si256((const __m256i *)(mask + j));
        for (int ch = 0; ch < 8; ++ch) {
            unsigned mm = (unsigned)_mm256_movemask_epi8(_mm256_slli_epi16(v, 7 - ch));
            cnt[ch] += (size_t)__builtin_popcount(mm);
        }
    }
    size_t j8 = j + ((n4 - j) & ~(size_t)7);
    count_mask8(mask, j, j8, cnt);
    for (j = j8; j < n4; ++j)
        for (int ch = 0; ch < 8; ++ch)
            cnt[ch] += (mask[j] >> ch) & 1u;
    if (n4 < n)
        mask_pass_avx2(P, list + n4, n - n4, lo, mid, hi, mask + n4, cnt);
}
#endif

#if OCTREE_AVX512
/* Eight particles at a time with AVX-512, where the CPU has it (F, BW, VL; chosen at run
 * time): their (x, y, z, r) loaded in pairs and transposed to one 8-lane vector per
 * coordinate by permutations, then lane by lane the same IEEE operations in the same order
 * as child_mask (as mask_pass_avx2x4). A child's compare gives a mask register of 8
 * particles; the 8 of them are turned into the 8 mask bytes by masked byte moves, and the
 * counts come after from the mask bytes, 64 (then 8) at a time. The last n % 8 by
 * mask_pass_avx2x4. */
__attribute__((target("avx512f,avx512bw,avx512vl,avx2,popcnt")))
static void mask_pass_avx512(const prel *P, const uint32_t *list, size_t n, const double lo[3],
                             const double mid[3], const double hi[3], uint8_t *mask,
                             size_t cnt[8])
{
    const __m512d zero = _mm512_setzero_pd();
    const __m512d lo0 = _mm512_set1_pd(lo[0]), lo1 = _mm512_set1_pd(lo[1]), lo2 = _mm512_set1_pd(lo[2]);
    const __m512d mi0 = _mm512_set1_pd(mid[0]), mi1 = _mm512_set1_pd(mid[1]), mi2 = _mm512_set1_pd(mid[2]);
    const __m512d hi0 = _mm512_set1_pd(hi[0]), hi1 = _mm512_set1_pd(hi[1]), hi2 = _mm512_set1_pd(hi[2]);
    /* two pairs (x0 y0 z0 r0 x1 y1 z1 r1 | x2 .. r3) to x0 x1 x2 x3 y0 .. y3 and z0 .. r3 */
    const __m512i pick_xy = _mm512_setr_epi64(0, 4, 8, 12, 1, 5, 9, 13);
    const __m512i pick_zr = _mm512_setr_epi64(2, 6, 10, 14, 3, 7, 11, 15);
    /* the lower or upper halves of two such vectors: particles 0-3 then 4-7 */
    const __m512i low4 = _mm512_setr_epi64(0, 1, 2, 3, 8, 9, 10, 11);
    const __m512i high4 = _mm512_setr_epi64(4, 5, 6, 7, 12, 13, 14, 15);
    const __m128i one = _mm_set1_epi8(1);
    size_t n8 = n & ~(size_t)7;
    for (size_t j = 0; j < n8; j += 8) {
#define PAIR(k) _mm512_insertf64x4(_mm512_castpd256_pd512(_mm256_loadu_pd((const double *)&P[list[j + (k)]])), \
                                   _mm256_loadu_pd((const double *)&P[list[j + (k) + 1]]), 1)
        __m512d a01 = PAIR(0), a23 = PAIR(2), a45 = PAIR(4), a67 = PAIR(6);
#undef PAIR
        __m512d b0 = _mm512_permutex2var_pd(a01, pick_xy, a23);
        __m512d b1 = _mm512_permutex2var_pd(a01, pick_zr, a23);
        __m512d c0 = _mm512_permutex2var_pd(a45, pick_xy, a67);
        __m512d c1 = _mm512_permutex2var_pd(a45, pick_zr, a67);
        __m512d cx = _mm512_permutex2var_pd(b0, low4, c0);
        __m512d cy = _mm512_permutex2var_pd(b0, high4, c0);
        __m512d cz = _mm512_permutex2var_pd(b1, low4, c1);
        __m512d r = _mm512_permutex2var_pd(b1, high4, c1);
#define AXIS(c, vl, vm, vh, sl, su)                                                        \
        __m512d sl, su;                                                                    \
        {                                                                                  \
            __m512d dl = _mm512_max_pd(_mm512_max_pd(_mm512_sub_pd(vl, c),                 \
                                                     _mm512_sub_pd(c, vm)), zero);         \
            __m512d du = _mm512_max_pd(_mm512_max_pd(_mm512_sub_pd(vm, c),                 \
                                                     _mm512_sub_pd(c, vh)), zero);         \
            sl = _mm512_mul_pd(dl, dl);                                                    \
            su = _mm512_mul_pd(du, du);                                                    \
        }
        AXIS(cx, lo0, mi0, hi0, sl0, su0)
        AXIS(cy, lo1, mi1, hi1, sl1, su1)
        AXIS(cz, lo2, mi2, hi2, sl2, su2)
#undef AXIS
        __m512d r2 = _mm512_mul_pd(r, r);
        __m512d xy0 = _mm512_add_pd(sl0, sl1), xy1 = _mm512_add_pd(su0, sl1);
        __m512d xy2 = _mm512_add_pd(sl0, su1), xy3 = _mm512_add_pd(su0, su1);
#define BITS(xy, z, ch) _mm_maskz_mov_epi8(_mm512_cmp_pd_mask(_mm512_add_pd(xy, z), r2, _CMP_LE_OQ), \
                                           _mm_slli_epi16(one, ch))
        __m128i w = _mm_or_si128(_mm_or_si128(_mm_or_si128(BITS(xy0, sl2, 0), BITS(xy1, sl2, 1)),
                                              _mm_or_si128(BITS(xy2, sl2, 2), BITS(xy3, sl2, 3))),
                                 _mm_or_si128(_mm_or_si128(BITS(xy0, su2, 4), BITS(xy1, su2, 5)),
                                              _mm_or_si128(BITS(xy2, su2, 6), BITS(xy3, su2, 7))));
#undef BITS
        _mm_storel_epi64((__m128i *)(mask + j), w);
    }
    size_t j = 0;
    for (; j + 64 <= n8; j += 64) {
        __m512i v = _mm512_loadu_si512((const void *)(mask + j));
        for (int ch = 0; ch < 8; ++ch)
            cnt[ch] += (size_t)__builtin_popcountll(
                _mm512_test_epi8_mask(v, _mm512_set1_epi8((char)(1 << ch))));
    }
    count_mask8(mask, j, n8, cnt);
    if (n8 < n)
        mask_pass_avx2x4(P, list + n8, n - n8, lo, mid, hi, mask + n8, cnt);
}
#endif

void insitu__octree_mask_pass(const prel *P, const uint32_t *list, size_t n, const double lo[3],
                              const double mid[3], const double hi[3], uint8_t *mask, size_t cnt[8])
{
#if OCTREE_AVX512
    if (use_avx512()) {
        mask_pass_avx512(P, list, n, lo, mid, hi, mask, cnt);
        return;
    }
#endif
#if OCTREE_AVX2
    if (use_avx2()) {
        mask_pass_avx2x4(P, list, n, lo, mid, hi, mask, cnt);
        return;
    }
#endif
    mask_pass_scalar(P, list, n, lo, mid, hi, mask, cnt);
}

/* ------------------------------------------------------------------ the split's scatter */

/* The split's scatter: particle list[j] goes to the end of child ch's list (dst + pos[ch])
 * for every bit ch of mask[j], in list order (stable: see builder, octree_int.h). The
 * branch-free scalar version stores to every child and advances the ones the bit is set for:
 * a store past a list's end lands in its spare slots, later overwritten. The AVX2 version
 * goes a child at a time through chunks of the list, 8 entries per store:
 * bit ch of 16 mask bytes by one movemask, the set lanes packed to the front by a
 * permutation from pack_lanes (lane numbers of the set bits of the byte, 4 bits each), the
 * stores' junk lanes again in the child's spare slots. Both need SCATTER_PAD spare slots per
 * child list, mask[n .. n + SCATTER_PAD) zero and list[n .. n + SCATTER_PAD) readable. */

static void scatter_scalar(const uint32_t *list, const uint8_t *mask, size_t n, uint32_t *dst,
                           size_t pos[8])
{
    for (size_t j = 0; j < n; ++j) {
        unsigned bits = mask[j];
        uint32_t idx = list[j];
        for (unsigned ch = 0; ch < 8; ++ch) {
            dst[pos[ch]] = idx;
            pos[ch] += (bits >> ch) & 1u;
        }
    }
}

#if OCTREE_AVX2
static const uint32_t pack_lanes[256] = {
    0x00000000u, 0x00000000u, 0x00000001u, 0x00000010u, 0x00000002u, 0x00000020u, 0x00000021u, 0x00000210u,
    0x00000003u, 0x00000030u, 0x00000031u, 0x00000310u, 0x00000032u, 0x00000320u, 0x00000321u, 0x00003210u,
    0x00000004u, 0x00000040u, 0x00000041u, 0x00000410u, 0x00000042u, 0x00000420u, 0x00000421u, 0x00004210u,
    0x00000043u, 0x00000430u, 0x00000431u, 0x00004310u, 0x00000432u, 0x00004320u, 0x00004321u, 0x00043210u,
    0x00000005u, 0x00000050u, 0x00000051u, 0x00000510u, 0x00000052u, 0x00000520u, 0x00000521u, 0x00005210u,
    0x00000053u, 0x00000530u, 0x00000531u, 0x00005310u, 0x00000532u, 0x00005320u, 0x00005321u, 0x00053210u,
    0x00000054u, 0x00000540u, 0x00000541u, 0x00005410u, 0x00000542u, 0x00005420u, 0x00005421u, 0x00054210u,
    0x00000543u, 0x00005430u, 0x00005431u, 0x00054310u, 0x00005432u, 0x00054320u, 0x00054321u, 0x00543210u,
    0x00000006u, 0x00000060u, 0x00000061u, 0x00000610u, 0x00000062u, 0x00000620u, 0x00000621u, 0x00006210u,
    0x00000063u, 0x00000630u, 0x00000631u, 0x00006310u, 0x00000632u, 0x00006320u, 0x00006321u, 0x00063210u,
    0x00000064u, 0x00000640u, 0x00000641u, 0x00006410u, 0x00000642u, 0x00006420u, 0x00006421u, 0x00064210u,
    0x00000643u, 0x00006430u, 0x00006431u, 0x00064310u, 0x00006432u, 0x00064320u, 0x00064321u, 0x00643210u,
    0x00000065u, 0x00000650u, 0x00000651u, 0x00006510u, 0x00000652u, 0x00006520u, 0x00006521u, 0x00065210u,
    0x00000653u, 0x00006530u, 0x00006531u, 0x00065310u, 0x00006532u, 0x00065320u, 0x00065321u, 0x00653210u,
    0x00000654u, 0x00006540u, 0x00006541u, 0x00065410u, 0x00006542u, 0x00065420u, 0x00065421u, 0x00654210u,
    0x00006543u, 0x00065430u, 0x00065431u, 0x00654310u, 0x00065432u, 0x00654320u, 0x00654321u, 0x06543210u,
    0x00000007u, 0x00000070u, 0x00000071u, 0x00000710u, 0x00000072u, 0x00000720u, 0x00000721u, 0x00007210u,
    0x00000073u, 0x00000730u, 0x00000731u, 0x00007310u, 0x00000732u, 0x00007320u, 0x00007321u, 0x00073210u,
    0x00000074u, 0x00000740u, 0x00000741u, 0x00007410u, 0x00000742u, 0x00007420u, 0x00007421u, 0x00074210u,
    0x00000743u, 0x00007430u, 0x00007431u, 0x00074310u, 0x00007432u, 0x00074320u, 0x00074321u, 0x00743210u,
    0x00000075u, 0x00000750u, 0x00000751u, 0x00007510u, 0x00000752u, 0x00007520u, 0x00007521u, 0x00075210u,
    0x00000753u, 0x00007530u, 0x00007531u, 0x00075310u, 0x00007532u, 0x00075320u, 0x00075321u, 0x00753210u,
    0x00000754u, 0x00007540u, 0x00007541u, 0x00075410u, 0x00007542u, 0x00075420u, 0x00075421u, 0x00754210u,
    0x00007543u, 0x00075430u, 0x00075431u, 0x00754310u, 0x00075432u, 0x00754320u, 0x00754321u, 0x07543210u,
    0x00000076u, 0x00000760u, 0x00000761u, 0x00007610u, 0x00000762u, 0x00007620u, 0x00007621u, 0x00076210u,
    0x00000763u, 0x00007630u, 0x00007631u, 0x00076310u, 0x00007632u, 0x00076320u, 0x00076321u, 0x00763210u,
    0x00000764u, 0x00007640u, 0x00007641u, 0x00076410u, 0x00007642u, 0x00076420u, 0x00076421u, 0x00764210u,
    0x00007643u, 0x00076430u, 0x00076431u, 0x00764310u, 0x00076432u, 0x00764320u, 0x00764321u, 0x07643210u,
    0x00000765u, 0x00007650u, 0x00007651u, 0x00076510u, 0x00007652u, 0x00076520u, 0x00076521u, 0x00765210u,
    0x00007653u, 0x00076530u, 0x00076531u, 0x00765310u, 0x00076532u, 0x00765320u, 0x00765321u, 0x07653210u,
    0x00007654u, 0x00076540u, 0x00076541u, 0x00765410u, 0x00076542u, 0x00765420u, 0x00765421u, 0x07654210u,
    0x00076543u, 0x00765430u, 0x00765431u, 0x07654310u, 0x00765432u, 0x07654320u, 0x07654321u, 0x76543210u,
};

__attribute__((target("avx2,popcnt")))
static void scatter_avx2(const uint32_t *list, const uint8_t *mask, size_t n, uint32_t *dst,
                         size_t pos[8], const size_t cnt[8])
{
    const __m256i shifts = _mm256_setr_epi32(0, 4, 8, 12, 16, 20, 24, 28);
    for (size_t j0 = 0; j0 < n; j0 += 1024) {
        size_t j1 = n - j0 > 1024 ? j0 + 1024 : n;
        for (unsigned ch = 0; ch < 8; ++ch) {
            if (cnt[ch] == 0)
                continue;
            const __m128i sh = _mm_cvtsi32_si128(7 - (int)ch);
            uint32_t *d = dst + pos[ch];
            for (size_t j = j0; j < j1; j += 16) {
                __m128i v = _mm_loadu_si128((const __m128i *)(mask + j));
                unsigned mm = (unsigned)_mm_movemask_epi8(_mm_sll_epi16(v, sh));
                if (mm == 0)
                    continue;
                unsigned lo = mm & 0xffu, hi = mm >> 8;
                __m256i a = _mm256_loadu_si256((const __m256i *)(list + j));
                __m256i pa = _mm256_srlv_epi32(_mm256_set1_epi32((int)pack_lanes[lo]), shifts);
                _mm256_storeu_si256((__m256i *)d, _mm256_permutevar8x32_epi32(a, pa));
                d += __builtin_popcount(lo);
                __m256i c = _mm256_loadu_si256((const __m256i *)(list + j + 8));
                __m256i pc = _mm256_srlv_epi32(_mm256_set1_epi32((int)pack_lanes[hi]), shifts);
                _mm256_storeu_si256((__m256i *)d, _mm256_permutevar8x32_epi32(c, pc));
                d += __builtin_popcount(hi);
            }
            pos[ch] = (size_t)(d - dst);
        }
    }
}
#endif

void insitu__octree_scatter(const uint32_t *list, const uint8_t *mask, size_t n, uint32_t *dst,
                            size_t pos[8], const size_t cnt[8])
{
#if OCTREE_AVX2
    if (use_avx2()) {
        scatter_avx2(list, mask, n, dst, pos, cnt);
        return;
    }
#endif
    (void)cnt;
    scatter_scalar(list, mask, n, dst, pos);
}

/* ------------------------------------------------------------------ a dense list's edits */

/* Word L[q] matched some edit (insitu__octree_scan_edits): a removal's place, or a disagreement. */
static inline bool scan_match(const uint32_t *L, size_t q, const uint32_t *E, size_t ne, size_t kr,
                              uint32_t *pos, uint32_t *bad, bool *found)
{
    for (size_t e = 0; e < ne; ++e)
        if (L[q] == E[e]) {
            if (e >= kr || pos[e] != UINT32_MAX) {   /* an addition there, or a slot twice */
                *bad = E[e];
                *found = true;
                return false;
            }
            pos[e] = (uint32_t)q;
        }
    return true;
}

/* The words L[j + b] for the set bits b of hit, each looked at alone (scan_match); false when
 * one disagrees. */
static inline bool scan_hits(uint64_t hit, const uint32_t *L, size_t j, const uint32_t *E,
                             size_t ne, size_t kr, uint32_t *pos, uint32_t *bad, bool *found)
{
    for (; hit; hit &= hit - 1)
        if (!scan_match(L, j + (size_t)__builtin_ctzll(hit), E, ne, kr, pos, bad, found))
            return false;
    return true;
}

#if OCTREE_AVX512
/* insitu__octree_scan_edits' loop, 16 words a step: a compare with every edit, the masks or'd. */
__attribute__((target("avx512f,avx512bw,avx512vl,avx2,popcnt")))
static size_t scan_avx512(const uint32_t *L, size_t cnt, const uint32_t *E, size_t ne, size_t kr,
                          uint32_t *pos, uint32_t *bad, bool *found, bool *ok)
{
    size_t j = 0;
    /* 64 words a step, each edit's key broadcast once for four compares (the compiler had
     * kept the keys in memory, a load and a loop step per compare) */
    for (; j + 64 <= cnt; j += 64) {
        __m512i w0 = _mm512_loadu_si512((const void *)(L + j));
        __m512i w1 = _mm512_loadu_si512((const void *)(L + j + 16));
        __m512i w2 = _mm512_loadu_si512((const void *)(L + j + 32));
        __m512i w3 = _mm512_loadu_si512((const void *)(L + j + 48));
        __mmask16 h0 = 0, h1 = 0, h2 = 0, h3 = 0;
        for (size_t e = 0; e < ne; ++e) {
            __m512i k = _mm512_set1_epi32((int)E[e]);
            h0 |= _mm512_cmpeq_epi32_mask(w0, k);
            h1 |= _mm512_cmpeq_epi32_mask(w1, k);
            h2 |= _mm512_cmpeq_epi32_mask(w2, k);
            h3 |= _mm512_cmpeq_epi32_mask(w3, k);
        }
        uint64_t hit = (uint64_t)h0 | (uint64_t)h1 << 16 | (uint64_t)h2 << 32 | (uint64_t)h3 << 48;
        if (hit && !scan_hits(hit, L, j, E, ne, kr, pos, bad, found)) {
            *ok = false;
            return j;
        }
    }
    for (; j + 16 <= cnt; j += 16) {
        __m512i w = _mm512_loadu_si512((const void *)(L + j));
        __mmask16 hit = 0;
        for (size_t e = 0; e < ne; ++e)
            hit |= _mm512_cmpeq_epi32_mask(w, _mm512_set1_epi32((int)E[e]));
        if (hit && !scan_hits(hit, L, j, E, ne, kr, pos, bad, found)) {
            *ok = false;
            return j;
        }
    }
    return j;
}
#endif

#if OCTREE_AVX2
/* insitu__octree_scan_edits' loop, 8 words a step (AVX2). */
__attribute__((target("avx2,popcnt")))
static size_t scan_avx2(const uint32_t *L, size_t cnt, const uint32_t *E, size_t ne, size_t kr,
                        uint32_t *pos, uint32_t *bad, bool *found, bool *ok)
{
    __m256i key[DENSE_SEARCH_MAX];
    for (size_t e = 0; e < ne; ++e)
        key[e] = _mm256_set1_epi32((int)E[e]);
    size_t j = 0;
    for (; j + 8 <= cnt; j += 8) {
        __m256i w = _mm256_loadu_si256((const __m256i *)(L + j));
        __m256i acc = _mm256_setzero_si256();
        for (size_t e = 0; e < ne; ++e)
            acc = _mm256_or_si256(acc, _mm256_cmpeq_epi32(w, key[e]));
        unsigned hit = (unsigned)_mm256_movemask_ps(_mm256_castsi256_ps(acc));
        if (hit && !scan_hits(hit, L, j, E, ne, kr, pos, bad, found)) {
            *ok = false;
            return j;
        }
    }
    return j;
}
#endif

/* One pass over a dense list L[0 .. cnt) for its edits E[0 .. ne) (ne <= DENSE_SEARCH_MAX):
 * the removals E[0 .. kr) must each be there once (pos[i]: its place), the additions not at
 * all. A step of 64, then 16 words (AVX-512; 8 with AVX2, 4 without) is compared with every
 * edit at once; the few words that match are then looked at alone. False, with *bad and
 * *found (whether it was there), when the list disagrees. */
bool insitu__octree_scan_edits(const uint32_t *L, size_t cnt, const uint32_t *E, size_t ne,
                               size_t kr, uint32_t *pos, uint32_t *bad, bool *found)
{
    for (size_t i = 0; i < kr; ++i)
        pos[i] = UINT32_MAX;
    size_t j = 0;
    bool ok = true;
#if OCTREE_AVX512
    if (use_avx512())
        j = scan_avx512(L, cnt, E, ne, kr, pos, bad, found, &ok);
    else
#endif
#if OCTREE_AVX2
    if (use_avx2())
        j = scan_avx2(L, cnt, E, ne, kr, pos, bad, found, &ok);
    else
#endif
    {
#ifdef __SSE2__
        __m128i key[DENSE_SEARCH_MAX];
        for (size_t e = 0; e < ne; ++e)
            key[e] = _mm_set1_epi32((int)E[e]);
        for (; j + 4 <= cnt && ok; j += 4) {
            __m128i w = _mm_loadu_si128((const __m128i *)(L + j));
            __m128i acc = _mm_setzero_si128();
            for (size_t e = 0; e < ne; ++e)
                acc = _mm_or_si128(acc, _mm_cmpeq_epi32(w, key[e]));
            if (_mm_movemask_epi8(acc) == 0)
                continue;
            for (size_t q = j; q < j + 4 && ok; ++q)
                ok = scan_match(L, q, E, ne, kr, pos, bad, found);
        }
#endif
    }
    for (; j < cnt && ok; ++j)
        ok = scan_match(L, j, E, ne, kr, pos, bad, found);
    if (!ok)
        return false;
    for (size_t i = 0; i < kr; ++i)
        if (pos[i] == UINT32_MAX) {
            *bad = E[i];
            *found = false;
            return false;
        }
    return true;
}
