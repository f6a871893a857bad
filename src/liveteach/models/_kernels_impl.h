/* The vector kernels of _kernels.c, included once per instruction set with
 *   BLOCK   the lanes of a vector of doubles (8: AVX-512, 4: AVX2, 2: SSE2 or NEON),
 *   SFX(n)  the name of each function for that set, TARGET its target attribute.
 * A vector of BLOCK doubles is then one machine register: GCC's generic vectors wider than the
 * machine's are lowered through memory, ten times slower (measured). */

typedef double SFX(vec) __attribute__((vector_size(BLOCK * sizeof(double))));
typedef int64_t SFX(ivec) __attribute__((vector_size(BLOCK * sizeof(double))));
#define vec SFX(vec)
#define ivec SFX(ivec)

INLINE TARGET vec SFX(vselect)(ivec m, vec a, vec b)
{
    return (vec)((m & (ivec)a) | (~m & (ivec)b));
}

/* whether every lane of a comparison's result is true */
INLINE TARGET int SFX(all_lanes)(ivec m)
{
#if BLOCK == 8 && defined(__x86_64__)
    return _mm512_movepi64_mask((__m512i)m) == 0xFF;
#elif BLOCK == 4 && defined(__x86_64__)
    return _mm256_movemask_pd((__m256d)m) == 0xF;
#else
    int64_t all = -1;
    for (int b = 0; b < BLOCK; b++)
        all &= m[b];
    return all != 0;
#endif
}

/* 2^x of x clipped to [-1000, 1000] (the clip keeps the result out of the subnormal range, as
 * the numpy path's fmax): x = k + f with k an integer and |f| <= 1/2, 2^f from its Taylor series
 * in f ln 2 to degree 13 (truncation below 1e-17 relative), 2^k from the exponent bits. */
/* x clipped to [-1000, 1000] */
INLINE TARGET vec SFX(clip)(vec x)
{
    const vec lo = (vec){0} - 1000.0, hi = (vec){0} + 1000.0;
    x = SFX(vselect)(x > lo, x, lo);
    return SFX(vselect)(x < hi, x, hi);
}

INLINE TARGET vec SFX(exp2_vec)(vec x)
{
    const vec shifter = (vec){0} + 0x1.8p52;
    x = SFX(clip)(x);
    vec t = x + shifter; /* rounds x to an integer, held in the low bits of t */
    vec k = t - shifter;
    vec f = x - k;
    /* (ln 2)^j / j!, j = 13 .. 0 */
    vec p = (vec){0} + 0x1.816193166d0f9p-40;
    p = p * f + 0x1.c3bd650fc2986p-36;
    p = p * f + 0x1.e8cac7351bb25p-32;
    p = p * f + 0x1.e4cf5158b8ecap-28;
    p = p * f + 0x1.b5253d395e7c4p-24;
    p = p * f + 0x1.62c0223a5c824p-20;
    p = p * f + 0x1.ffcbfc588b0c7p-17;
    p = p * f + 0x1.430912f86c787p-13;
    p = p * f + 0x1.5d87fe78a6731p-10;
    p = p * f + 0x1.3b2ab6fba4e77p-7;
    p = p * f + 0x1.c6b08d704a0c0p-5;
    p = p * f + 0x1.ebfbdff82c58fp-3;
    p = p * f + 0x1.62e42fefa39efp-1;
    p = p * f + 1.0;
    ivec bits = ((ivec)t - (int64_t)0x4338000000000000LL + 1023) << 52;
    return p * (vec)bits;
}

/* The E-step. W (2K, F): coefficients in log2 units, rows K.. (the input terms) non-zero only on
 * the first nq features. A component k with lohi[2k] < lohi[2k+1] sees the points of that run
 * shifted by shift[k] along dimension q: its two rows get delta (2K, 1 + D) . [1, z] added there,
 * and its feature sums are those of the shifted points. */
/* One vector of points from n0 (nb of them real, the rest padding): its features ph (F), the
 * sums c (K) of each component's two exps, and 1 / Z (0 on the padding); zmin and zmax updated. */
INLINE TARGET void SFX(block_terms)(const double *restrict W, const double *restrict Phi,
                                    Py_ssize_t K, Py_ssize_t D, Py_ssize_t q, Py_ssize_t nq,
                                    Py_ssize_t N, Py_ssize_t n0, Py_ssize_t nb,
                                    const int64_t *restrict lohi, const double *restrict delta,
                                    const double *restrict lift, double tau,
                                    vec *restrict ph, vec *restrict c, int *restrict live,
                                    vec *restrict iz, double *restrict zmin,
                                    double *restrict zmax, ivec idx)
{
    const Py_ssize_t F = 1 + D + D * (D + 1) / 2, D1 = 1 + D;
    if (nb == BLOCK) {
        for (Py_ssize_t f = 0; f < D1; f++)
            memcpy(&ph[f], Phi + f * N + n0, sizeof(vec));
    } else {
        for (Py_ssize_t f = 0; f < D1; f++) {
            ph[f] = (vec){0};
            for (Py_ssize_t b = 0; b < nb; b++)
                ph[f][b] = Phi[f * N + n0 + b];
        }
    }
    /* the quadratic features z_a z_b, a <= b, in the order of quadratic._pairs */
    for (Py_ssize_t a = 0, r = D1; a < D; a++)
        for (Py_ssize_t b = a; b < D; b++, r++)
            ph[r] = ph[1 + a] * ph[1 + b];
    /* The input terms first (a quadratic in z_q: their other coefficients are 0), and their
     * sum zlo <= Z. A component whose bound c_k <= 2^(input term) lift_k is below tau zlo on
     * every lane is left out of this block, as the pruning leaves out whole components
     * (partial_estep: tau = PRUNE_EPS alpha / (N (1 + R^2)) relative to Z): its joint term is
     * not formed and c_k is 0. */
    vec zlo = (vec){0};
    for (Py_ssize_t k = 0; k < K; k++) {
        const double *wm = W + (K + k) * F;
        vec sm = wm[0] * ph[0] + wm[1 + q] * ph[1 + q] + wm[nq - 1] * ph[nq - 1];
        int64_t lo = lohi[2 * k], hi = lohi[2 * k + 1];
        if (lo < hi && lo < n0 + BLOCK && hi > n0) {
            const double *dm = delta + (K + k) * D1;
            vec am = dm[0] * ph[0];
            for (Py_ssize_t f = 1; f < D1; f++)
                am += dm[f] * ph[f];
            sm += (vec)((ivec)am & ((idx >= lo) & (idx < hi)));
        }
        c[k] = SFX(exp2_vec)(sm);
        zlo += c[k];
    }
    vec thr = zlo * tau, z = (vec){0};
    for (Py_ssize_t k = 0; k < K; k++) {
        if (SFX(all_lanes)(c[k] * lift[k] < thr)) {
            live[k] = 0;
            c[k] = (vec){0};
            continue;
        }
        live[k] = 1;
        const double *wj = W + k * F;
        vec sj = wj[0] * ph[0];
        for (Py_ssize_t f = 1; f < F; f++)
            sj += wj[f] * ph[f];
        int64_t lo = lohi[2 * k], hi = lohi[2 * k + 1];
        if (lo < hi && lo < n0 + BLOCK && hi > n0) {
            const double *dj = delta + k * D1;
            vec aj = dj[0] * ph[0];
            for (Py_ssize_t f = 1; f < D1; f++)
                aj += dj[f] * ph[f];
            sj += (vec)((ivec)aj & ((idx >= lo) & (idx < hi)));
        }
        c[k] += SFX(exp2_vec)(sj);
        z += c[k];
    }
    for (Py_ssize_t b = 0; b < nb; b++) {
        *zmin = z[b] < *zmin ? z[b] : *zmin;
        *zmax = z[b] > *zmax ? z[b] : *zmax;
    }
    *iz = 1.0 / z;
    for (Py_ssize_t b = nb; b < BLOCK; b++)
        (*iz)[b] = 0.0;
}

/* h [1, z] summed over the lanes of a run */
INLINE TARGET void SFX(run_sums)(Py_ssize_t K, Py_ssize_t D1, Py_ssize_t n0,
                                 const int64_t *restrict lohi, const vec *restrict ph,
                                 const vec *restrict c, vec iz, vec *restrict racc, ivec idx)
{
    for (Py_ssize_t k = 0; k < K; k++) {
        int64_t lo = lohi[2 * k], hi = lohi[2 * k + 1];
        if (lo < hi && lo < n0 + BLOCK && hi > n0) {
            vec hr = (vec)((ivec)(c[k] * iz) & ((idx >= lo) & (idx < hi)));
            vec *ra = racc + k * D1;
            for (Py_ssize_t f = 0; f < D1; f++)
                ra[f] += hr * ph[f];
        }
    }
}

TARGET static void SFX(moments)(const double *restrict W, const double *restrict Phi, Py_ssize_t K,
                           Py_ssize_t D, Py_ssize_t q, Py_ssize_t nq, Py_ssize_t N,
                           const int64_t *restrict lohi, const double *restrict shift,
                           const double *restrict delta, const double *restrict lift,
                           double tau, double *restrict G, double *restrict zrange,
                           double *restrict work_d)
{
    vec *restrict work = (vec *)work_d; /* 64-byte aligned */
    const Py_ssize_t F = 1 + D + D * (D + 1) / 2, D1 = 1 + D;
    /* two vectors of points at a time, A and B: each sum of G is loaded and stored once for
     * both (the loads and stores of the sums, not the arithmetic, bound this loop) */
    vec *phA = work, *phB = phA + F; /* F each: features */
    vec *cA = phB + F, *cB = cA + K; /* K each: joint plus input exps */
    vec *acc = cB + K;               /* K x F: per-lane sums of G */
    vec *racc = acc + K * F;         /* K x (1 + D): per-lane sums of h [1, z] over each run */
    int *liveA = (int *)(racc + K * D1), *liveB = liveA + K; /* K each: c_k formed or 0 */
    double zmin = INFINITY, zmax = -INFINITY;
    int any_run = 0;
    ivec lane;
    for (int b = 0; b < BLOCK; b++)
        lane[b] = b;
    for (Py_ssize_t i = 0; i < K * F; i++)
        acc[i] = (vec){0};
    for (Py_ssize_t i = 0; i < K * D1; i++)
        racc[i] = (vec){0};
    for (Py_ssize_t k = 0; k < K; k++)
        any_run |= lohi[2 * k] < lohi[2 * k + 1];
    for (Py_ssize_t n0 = 0; n0 < N; n0 += 2 * BLOCK) {
        Py_ssize_t nA = N - n0 < BLOCK ? N - n0 : BLOCK;
        Py_ssize_t nB = N - n0 - BLOCK;
        nB = nB < 0 ? 0 : nB > BLOCK ? BLOCK : nB;
        ivec idxA = lane + (int64_t)n0, idxB = idxA + (int64_t)BLOCK;
        vec izA, izB;
        SFX(block_terms)(W, Phi, K, D, q, nq, N, n0, nA, lohi, delta, lift, tau, phA, cA,
                         liveA, &izA, &zmin, &zmax, idxA);
        SFX(block_terms)(W, Phi, K, D, q, nq, N, n0 + BLOCK, nB, lohi, delta, lift, tau, phB,
                         cB, liveB, &izB, &zmin, &zmax, idxB);
        for (Py_ssize_t k = 0; k < K; k++) {
            if (!(liveA[k] | liveB[k]))
                continue;
            vec hA = cA[k] * izA, hB = cB[k] * izB;
            vec *a = acc + k * F;
            for (Py_ssize_t f = 0; f < F; f++)
                a[f] += hA * phA[f] + hB * phB[f];
        }
        if (any_run) {
            SFX(run_sums)(K, D1, n0, lohi, phA, cA, izA, racc, idxA);
            SFX(run_sums)(K, D1, n0 + BLOCK, lohi, phB, cB, izB, racc, idxB);
        }
    }
    for (Py_ssize_t i = 0; i < K * F; i++) {
        double s = 0.0;
        for (int b = 0; b < BLOCK; b++)
            s += acc[i][b];
        G[i] = s;
    }
    /* feature sums of z + s e_q instead of z over a run: z_a gains s [a = q]; z_a z_b gains
     * s ([a = q] z_b + [b = q] z_a) + s^2 [a = b = q] (partial_estep._shift_matrix) */
    for (Py_ssize_t k = 0; k < K; k++) {
        if (lohi[2 * k] >= lohi[2 * k + 1])
            continue;
        double g[64] = {0}, s = shift[k];
        for (Py_ssize_t f = 0; f < D1; f++) {
            double t = 0.0;
            for (int b = 0; b < BLOCK; b++)
                t += racc[k * D1 + f][b];
            g[f] = t;
        }
        double *Gk = G + k * F;
        Gk[1 + q] += s * g[0];
        Py_ssize_t r = 1 + D;
        for (Py_ssize_t a = 0; a < D; a++)
            for (Py_ssize_t bb = a; bb < D; bb++, r++) {
                double add = 0.0;
                if (a == q)
                    add += s * g[1 + bb];
                if (bb == q)
                    add += s * g[1 + a];
                if (a == q && bb == q)
                    add += s * s * g[0];
                Gk[r] += add;
            }
    }
    zrange[0] = zmin;
    zrange[1] = zmax;
}

TARGET static void SFX(exp2_array)(const double *x, double *y, Py_ssize_t n)
{
    Py_ssize_t i = 0;
    for (; i + BLOCK <= n; i += BLOCK) {
        vec v;
        memcpy(&v, x + i, sizeof v);
        v = SFX(exp2_vec)(v);
        memcpy(y + i, &v, sizeof v);
    }
    if (i < n) {
        vec v = (vec){0};
        for (Py_ssize_t j = i; j < n; j++)
            v[j - i] = x[j];
        v = SFX(exp2_vec)(v);
        for (Py_ssize_t j = i; j < n; j++)
            y[j] = v[j - i];
    }
}


#undef vec
#undef ivec
