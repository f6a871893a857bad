/* Compiled fast path of the partial update (partial.py, partial_estep.py): optional.
 *
 * The numpy path is the reference and the fallback (used when this module is not built, and for
 * every case these kernels do not take). The update's numpy path is a few hundred calls, half
 * of them on arrays of K or K x D x D numbers, where a call's microsecond of overhead is the
 * whole cost; these two kernels do that part of the work in two calls:
 *
 * moments  the pruned E-step of eq. (3) on the features of the batch (the rows [1, z] of Phi
 *          given, the quadratic ones formed here) for the kept components, the coefficients W
 *          of their log-terms formed from the model (coefficients()), a vector of points at a
 *          time with everything for it in L1:
 *              e_r(n)  = sum_f W[r, f] Phi[f, n] (+ a run's shift correction, see below)
 *              c_k(n)  = 2^max(e_k(n), -1000) + 2^max(e_{K+k}(n), -1000)
 *              G[k, f] = sum_n c_k(n) / Z(n) Phi[f, n],   Z(n) = sum_k c_k(n)
 *          returning the smallest and largest Z(n) for the caller's checks; a component
 *          whose bound on c_k is below tau Z on a whole vector of points is left out there
 *          (the pruning of partial_estep, point by point);
 * blend    the seed's M-step from those feature sums (partial._blend), then the new model's
 *          Cholesky factors, precisions and log-determinants.
 *
 * exp2 is a polynomial within 1.5 ulp of 2^x (1.0 with FMA; exp2_vec), so the two paths agree
 * to rounding (tests/test_kernels.py). The kernels take plain buffers (no numpy headers) and
 * release the GIL while they compute, so the control loop's thread runs meanwhile.
 */
#ifdef __FAST_MATH__
/* exp2's rounding by (x + 1.5 2^52) - 1.5 2^52 and the isfinite checks need IEEE arithmetic:
 * -ffast-math folds the one and drops the others (then setup.py's optional build fails, and the
 * numpy path is used) */
#error "liveteach._kernels must be built without -ffast-math"
#endif
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#include <immintrin.h>
#endif

/* The vector kernels, once per instruction set (see _kernels_impl.h), and the set this CPU
 * runs, chosen when the module is imported. */
#define INLINE static inline __attribute__((always_inline))
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#define BLOCK 8
#define SFX(n) n##_v4
#define TARGET __attribute__((target("arch=x86-64-v4")))
#include "_kernels_impl.h"
#undef BLOCK
#undef SFX
#undef TARGET
#define BLOCK 4
#define SFX(n) n##_v3
#define TARGET __attribute__((target("arch=x86-64-v3")))
#include "_kernels_impl.h"
#undef BLOCK
#undef SFX
#undef TARGET
#define HAVE_X86_LEVELS 1
#endif
#define BLOCK 2
#define SFX(n) n##_base
#define TARGET
#include "_kernels_impl.h"
#undef BLOCK
#undef SFX
#undef TARGET

typedef void (*moments_fn)(const double *, const double *, Py_ssize_t, Py_ssize_t, Py_ssize_t,
                           Py_ssize_t, Py_ssize_t, const int64_t *, const double *,
                           const double *, const double *, double, double *, double *,
                           double *);
typedef void (*exp2_fn)(const double *, double *, Py_ssize_t);
static moments_fn moments = moments_base;
static exp2_fn exp2_array = exp2_array_base;
static int lanes = 2;
static const char *instruction_set = "baseline (2 lanes)";

static int use_lanes(int n)
{
    if (n == 2) {
        moments = moments_base;
        exp2_array = exp2_array_base;
        instruction_set = "baseline (2 lanes)";
#ifdef HAVE_X86_LEVELS
    } else if (n == 4 && __builtin_cpu_supports("x86-64-v3")) {
        moments = moments_v3;
        exp2_array = exp2_array_v3;
        instruction_set = "x86-64-v3 (AVX2, 4 lanes)";
    } else if (n == 8 && __builtin_cpu_supports("x86-64-v4")) {
        moments = moments_v4;
        exp2_array = exp2_array_v4;
        instruction_set = "x86-64-v4 (AVX-512, 8 lanes)";
#endif
    } else {
        return 0;
    }
    lanes = n;
    return 1;
}

static void choose_kernels(void)
{
#ifdef HAVE_X86_LEVELS
    __builtin_cpu_init();
    if (__builtin_cpu_supports("x86-64-v4")) {
        moments = moments_v4;
        exp2_array = exp2_array_v4;
        lanes = 8;
        instruction_set = "x86-64-v4 (AVX-512, 8 lanes)";
    } else if (__builtin_cpu_supports("x86-64-v3")) {
        moments = moments_v3;
        exp2_array = exp2_array_v3;
        lanes = 4;
        instruction_set = "x86-64-v3 (AVX2, 4 lanes)";
    }
#endif
}

/* Cholesky factor L (lower, D x D) of S; 0 if S is not positive definite or not finite. */
static int cholesky(const double *S, double *L, Py_ssize_t D)
{
    for (Py_ssize_t j = 0; j < D; j++) {
        double d = S[j * D + j];
        for (Py_ssize_t p = 0; p < j; p++)
            d -= L[j * D + p] * L[j * D + p];
        if (!(d > 0.0) || !isfinite(d))
            return 0;
        double ljj = sqrt(d);
        L[j * D + j] = ljj;
        for (Py_ssize_t i = j + 1; i < D; i++) {
            double s = S[i * D + j];
            for (Py_ssize_t p = 0; p < j; p++)
                s -= L[i * D + p] * L[j * D + p];
            L[i * D + j] = s / ljj;
        }
        for (Py_ssize_t i = 0; i < j; i++)
            L[i * D + j] = 0.0;
    }
    return 1;
}

/* The M-step of partial._blend for the K' components keep[] from their feature sums G (K', F)
 * and local means m (K', D); the others keep their means and get eps I on their covariances.
 * Then every covariance is factorised: precisions P (K, D, D) = inv(S) and
 * log_det_half (K,) = log det(S)^(-1/2). Returns -1, or the first component whose mean is not
 * finite (K + k) or whose covariance is not positive definite (k). */
static Py_ssize_t blend(const double *G, const double *m, const int64_t *keep, Py_ssize_t Kk,
                        const double *mu, const double *S, Py_ssize_t K, Py_ssize_t D,
                        double alpha, double eps, int shifted, double *means, double *cov,
                        double *prec, double *log_det_half)
{
    const Py_ssize_t F = 1 + D + D * (D + 1) / 2, DD = D * D;
    double zbar[16], d[16], L[256], Li[256];
    int64_t row[256]; /* feature row of entry (a, b) */
    Py_ssize_t r = 1 + D;
    for (Py_ssize_t a = 0; a < D; a++)
        for (Py_ssize_t b = a; b < D; b++, r++)
            row[a * D + b] = row[b * D + a] = r;
    memcpy(means, mu, sizeof(double) * K * D);
    memcpy(cov, S, sizeof(double) * K * DD);
    for (Py_ssize_t k = 0; k < K; k++)
        for (Py_ssize_t a = 0; a < D; a++)
            cov[k * DD + a * D + a] += eps;
    for (Py_ssize_t i = 0; i < Kk; i++) {
        Py_ssize_t k = keep[i];
        const double *g = G + i * F, *Sk = S + k * DD;
        double S0 = g[0], denom = S0 + alpha, w = S0 / denom, rr = alpha / denom;
        if (!(S0 > 0.0))
            continue; /* left out of every block of the E-step (w = 0): as the unkept */
        double *C = cov + k * DD;
        for (Py_ssize_t a = 0; a < D; a++) {
            zbar[a] = g[1 + a] / S0;
            d[a] = zbar[a] - m[i * D + a];
            means[k * D + a] += w * d[a];
        }
        double sc = shifted ? sqrt(w * rr * (rr + w)) : rr * sqrt(w);
        for (Py_ssize_t a = 0; a < D; a++)
            d[a] *= sc;
        for (Py_ssize_t a = 0; a < D; a++)
            for (Py_ssize_t b = a; b < D; b++) {
                double v = g[row[a * D + b]] / S0;
                v -= zbar[a] * zbar[b];
                v *= w;
                v += d[a] * d[b];
                v += rr * Sk[a * D + b];
                if (a == b)
                    v += eps;
                C[a * D + b] = C[b * D + a] = v;
            }
    }
    for (Py_ssize_t k = 0; k < K; k++)
        for (Py_ssize_t a = 0; a < D; a++)
            if (!isfinite(means[k * D + a]))
                return K + k;
    for (Py_ssize_t k = 0; k < K; k++) {
        if (!cholesky(cov + k * DD, L, D))
            return k;
        /* Li = inv(L), lower; P = Li^T Li */
        double ld = 0.0;
        for (Py_ssize_t j = 0; j < D; j++) {
            ld -= log(L[j * D + j]);
            for (Py_ssize_t i = 0; i < D; i++)
                Li[i * D + j] = 0.0;
            Li[j * D + j] = 1.0 / L[j * D + j];
            for (Py_ssize_t i = j + 1; i < D; i++) {
                double s = 0.0;
                for (Py_ssize_t p = j; p < i; p++)
                    s -= L[i * D + p] * Li[p * D + j];
                Li[i * D + j] = s / L[i * D + i];
            }
        }
        log_det_half[k] = ld;
        double *P = prec + k * DD;
        for (Py_ssize_t a = 0; a < D; a++)
            for (Py_ssize_t b = a; b < D; b++) {
                double s = 0.0;
                for (Py_ssize_t p = b; p < D; p++)
                    s += Li[p * D + a] * Li[p * D + b];
                P[a * D + b] = P[b * D + a] = s;
            }
        for (Py_ssize_t a = 0; a < DD; a++)
            if (!isfinite(P[a]))
                return k;
    }
    return -1;
}

/* ------------------------------------------------------------------------ Python interface */

static int check_len(Py_buffer *b, Py_ssize_t n, Py_ssize_t item, const char *what)
{
    if (b->len != n * item) {
        PyErr_Format(PyExc_ValueError, "%s: a buffer of %zd bytes, expected %zd", what, b->len,
                     n * item);
        return 0;
    }
    return 1;
}

#define LOG2E 1.4426950408889634074

/* The coefficients of the kept components' log-terms in log2 units (partial_estep: the rows of
 * W and _shift_delta): row i the joint Gaussian of component keep[i],
 *     [log_const - m.Pm / 2, Pm, P_ab (-1/2 if a = b, else -1)],
 * row Kk + i its input marginal, [log_norm - prec_in m_q^2 / 2, prec_in m_q e_q, -prec_in / 2]
 * (zero elsewhere); and for a run shifted by s along q, the change of each, linear in [1, z]:
 *     [s (Pm)_q - s^2 P_qq / 2, -s P[:, q]]. */
static void coefficients(const double *prec, const double *log_const, const double *log_norm,
                         const double *prec_in, const double *m, const int64_t *keep,
                         Py_ssize_t Kk, Py_ssize_t D, Py_ssize_t q, const double *shift,
                         const double *lift_log, double *W, double *delta, double *lift)
{
    const Py_ssize_t F = 1 + D + D * (D + 1) / 2, D1 = 1 + D;
    double Lm[16];
    memset(W, 0, sizeof(double) * 2 * Kk * F);
    for (Py_ssize_t i = 0; i < Kk; i++) {
        Py_ssize_t k = keep[i];
        const double *P = prec + k * D * D, *mk = m + k * D;
        double *wj = W + i * F, *wm = W + (Kk + i) * F;
        double mLm = 0.0;
        for (Py_ssize_t a = 0; a < D; a++) {
            double t = 0.0;
            for (Py_ssize_t b = 0; b < D; b++)
                t += P[a * D + b] * mk[b];
            Lm[a] = t;
            mLm += mk[a] * t;
        }
        wj[0] = (log_const[k] - 0.5 * mLm) * LOG2E;
        for (Py_ssize_t a = 0; a < D; a++)
            wj[1 + a] = Lm[a] * LOG2E;
        for (Py_ssize_t a = 0, r = D1; a < D; a++)
            for (Py_ssize_t b = a; b < D; b++, r++)
                wj[r] = P[a * D + b] * (a == b ? -0.5 : -1.0) * LOG2E;
        double pq = prec_in[k], mq = mk[q];
        Py_ssize_t qq = D1;
        for (Py_ssize_t a = 0; a < q; a++)
            qq += D - a;
        wm[0] = (log_norm[k] - 0.5 * (mq * (pq * mq))) * LOG2E;
        wm[1 + q] = pq * mq * LOG2E;
        wm[qq] = pq * -0.5 * LOG2E;
        double s = shift[i], *dj = delta + i * D1, *dm = delta + (Kk + i) * D1;
        dj[0] = s * (Lm[q] - 0.5 * s * P[q * D + q]) * LOG2E;
        for (Py_ssize_t a = 0; a < D; a++) {
            dj[1 + a] = P[a * D + q] * -s * LOG2E;
            dm[1 + a] = 0.0;
        }
        dm[0] = s * (pq * mq - 0.5 * s * pq) * LOG2E;
        dm[1 + q] = pq * -s * LOG2E;
        lift[i] = exp(lift_log[k]); /* c_k <= (its input term) lift_k (inf: never left out) */
    }
}

static PyObject *py_moments(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer prec, lc, ln, pin, m, keep, Phi, lohi, shift, lift, G;
    Py_ssize_t K, D, q, N;
    double tau;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*nnnny*y*y*dw*", &prec, &lc, &ln, &pin, &m, &keep,
                          &Phi, &K, &D, &q, &N, &lohi, &shift, &lift, &tau, &G))
        return NULL;
    PyObject *out = NULL;
    double *work = NULL;
    Py_ssize_t F = 1 + D + D * (D + 1) / 2, Kk = keep.len / 8, nq;
    if (K < 1 || D < 1 || D > 15 || q < 0 || q >= D || N < 1 || Kk < 1 || Kk > K
            || keep.len % 8) {
        PyErr_Format(PyExc_ValueError, "moments: need 1 <= K' <= K, 1 <= D <= 15, 0 <= q < D "
                     "and N >= 1, got K'=%zd K=%zd D=%zd q=%zd N=%zd", Kk, K, D, q, N);
        goto done;
    }
    if (!check_len(&prec, K * D * D, 8, "moments precisions (K, D, D)")
            || !check_len(&lc, K, 8, "moments log_const (K,)")
            || !check_len(&ln, K, 8, "moments log_norm (K,)")
            || !check_len(&pin, K, 8, "moments prec_in (K,)")
            || !check_len(&m, K * D, 8, "moments local means (K, D)")
            || !check_len(&Phi, (1 + D) * N, 8, "moments Phi (1 + D, N)")
            || !check_len(&lohi, 2 * Kk, 8, "moments runs (K', 2)")
            || !check_len(&shift, Kk, 8, "moments shift (K',)")
            || !check_len(&lift, K, 8, "moments lift (K,)")
            || !check_len(&G, Kk * F, 8, "moments G (K', F)"))
        goto done;
    const int64_t *kp = keep.buf;
    for (Py_ssize_t i = 0; i < Kk; i++)
        if (kp[i] < 0 || kp[i] >= K) {
            PyErr_Format(PyExc_ValueError, "moments: keep[%zd] = %lld is not a component", i,
                         (long long)kp[i]);
            goto done;
        }
    nq = 1 + D; /* then the feature row of z_q^2, then the one after it */
    for (Py_ssize_t a = 0; a < q; a++)
        nq += D - a;
    nq += 1;
    /* the vectors (64-byte aligned, for up to 8 doubles), then W and delta */
    Py_ssize_t nvec = 8 * (2 * F + 2 * Kk + Kk * F + Kk * (1 + D) + (2 * Kk + 15) / 16);
    Py_ssize_t ndouble = nvec + 2 * Kk * F + 2 * Kk * (1 + D) + Kk;
    work = aligned_alloc(64, sizeof(double) * 8 * ((ndouble + 7) / 8)); /* (a multiple of 64) */
    if (work == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    double zrange[2], *W = work + nvec, *delta = W + 2 * Kk * F;
    double *lift_k = delta + 2 * Kk * (1 + D);
    Py_BEGIN_ALLOW_THREADS
    coefficients(prec.buf, lc.buf, ln.buf, pin.buf, m.buf, kp, Kk, D, q, shift.buf, lift.buf, W,
                 delta, lift_k);
    moments(W, Phi.buf, Kk, D, q, nq, N, lohi.buf, shift.buf, delta, lift_k, tau, G.buf, zrange,
            work);
    Py_END_ALLOW_THREADS
    out = Py_BuildValue("(dd)", zrange[0], zrange[1]);
done:
    free(work);
    PyBuffer_Release(&prec);
    PyBuffer_Release(&lc);
    PyBuffer_Release(&ln);
    PyBuffer_Release(&pin);
    PyBuffer_Release(&m);
    PyBuffer_Release(&keep);
    PyBuffer_Release(&Phi);
    PyBuffer_Release(&lohi);
    PyBuffer_Release(&shift);
    PyBuffer_Release(&lift);
    PyBuffer_Release(&G);
    return out;
}

static PyObject *py_blend(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer G, m, keep, mu, S, means, cov, prec, ldh;
    Py_ssize_t Kk, K, D;
    double alpha, eps;
    int shifted;
    if (!PyArg_ParseTuple(args, "y*y*y*ny*y*nnddpw*w*w*w*", &G, &m, &keep, &Kk, &mu, &S, &K, &D,
                          &alpha, &eps, &shifted, &means, &cov, &prec, &ldh))
        return NULL;
    PyObject *out = NULL;
    Py_ssize_t F = 1 + D + D * (D + 1) / 2, bad = -1;
    if (K < 1 || Kk < 0 || Kk > K || D < 1 || D > 15 || !(alpha > 0.0) || !(eps >= 0.0)) {
        PyErr_Format(PyExc_ValueError, "blend: need 0 <= K' <= K, 1 <= D <= 15, alpha > 0 and "
                     "eps >= 0, got K'=%zd K=%zd D=%zd alpha=%g eps=%g", Kk, K, D, alpha, eps);
        goto done;
    }
    if (!check_len(&G, Kk * F, 8, "blend G (K', F)") || !check_len(&m, Kk * D, 8, "blend m")
            || !check_len(&keep, Kk, 8, "blend keep (K',)")
            || !check_len(&mu, K * D, 8, "blend means (K, D)")
            || !check_len(&S, K * D * D, 8, "blend covariances (K, D, D)")
            || !check_len(&means, K * D, 8, "blend out means")
            || !check_len(&cov, K * D * D, 8, "blend out covariances")
            || !check_len(&prec, K * D * D, 8, "blend out precisions")
            || !check_len(&ldh, K, 8, "blend out log_det_half"))
        goto done;
    const int64_t *kp = keep.buf;
    for (Py_ssize_t i = 0; i < Kk; i++)
        if (kp[i] < 0 || kp[i] >= K) {
            PyErr_Format(PyExc_ValueError, "blend: keep[%zd] = %lld is not a component", i,
                         (long long)kp[i]);
            goto done;
        }
    Py_BEGIN_ALLOW_THREADS
    bad = blend(G.buf, m.buf, kp, Kk, mu.buf, S.buf, K, D, alpha, eps, shifted, means.buf,
                cov.buf, prec.buf, ldh.buf);
    Py_END_ALLOW_THREADS
    out = PyLong_FromSsize_t(bad);
done:
    PyBuffer_Release(&G);
    PyBuffer_Release(&m);
    PyBuffer_Release(&keep);
    PyBuffer_Release(&mu);
    PyBuffer_Release(&S);
    PyBuffer_Release(&means);
    PyBuffer_Release(&cov);
    PyBuffer_Release(&prec);
    PyBuffer_Release(&ldh);
    return out;
}

static PyObject *py_exp2(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer x, y;
    if (!PyArg_ParseTuple(args, "y*w*", &x, &y))
        return NULL;
    PyObject *out = NULL;
    if (x.len != y.len || x.len % 8) {
        PyErr_SetString(PyExc_ValueError, "exp2: x and out must be float64 buffers of one size");
    } else {
        exp2_array(x.buf, y.buf, x.len / 8);
        out = Py_None;
        Py_INCREF(out);
    }
    PyBuffer_Release(&x);
    PyBuffer_Release(&y);
    return out;
}

static PyObject *py_use_lanes(PyObject *self, PyObject *args)
{
    (void)self;
    int n;
    if (!PyArg_ParseTuple(args, "i", &n))
        return NULL;
    int before = lanes;
    if (!use_lanes(n))
        return PyErr_Format(PyExc_ValueError, "use_lanes: this CPU has no %d-lane kernels", n);
    return PyLong_FromLong(before);
}

static PyObject *py_info(PyObject *self, PyObject *args)
{
    (void)self;
    (void)args;
    return Py_BuildValue("(is)", lanes, instruction_set);
}

static PyMethodDef methods[] = {
    {"use_lanes", py_use_lanes, METH_VARARGS,
     "use_lanes(n) -> the lanes used before: run the kernels compiled for n doubles a vector (2,\n"
     "and on x86-64 4 with AVX2, 8 with AVX-512) instead of the widest this CPU has (tests)."},
    {"info", py_info, METH_NOARGS, "info() -> (lanes, instruction set) of the kernels in use."},
    {"moments", py_moments, METH_VARARGS,
     "moments(prec, log_const, log_norm, prec_in, m, keep, Phi, K, D, q, N, runs, shift, lift,\n"
     "tau, G) -> (Z min, Z max)\n\n"
     "The pruned E-step's feature sums G (K', F) of the components keep (K',) int64, from the\n"
     "model's precisions (K, D, D), log_const (K,), the input marginals' log_norm and prec_in\n"
     "(K,), the local means m (K, D) and the linear features Phi (1 + D, N), rows [1, z];\n"
     "runs (K', 2) int64 [lo, hi) of the points kept component i sees shifted by shift[i]\n"
     "along q; a component is left out of a vector of points where its c_k <= (input term)\n"
     "e^lift[k] is below tau times the sum of the input terms. C-contiguous float64."},
    {"blend", py_blend, METH_VARARGS,
     "blend(G, m, keep, K', means, covariances, K, D, alpha, eps, shifted, out_means, out_cov,\n"
     "out_prec, out_log_det_half) -> -1, or the first bad component (k: covariance not\n"
     "positive definite; K + k: mean not finite)."},
    {"exp2", py_exp2, METH_VARARGS,
     "exp2(x, out): 2^x of x clipped to [-1000, 1000], the kernels' exp (for their tests)."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_kernels", "Compiled fast path of the partial update (optional).",
    -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__kernels(void)
{
    choose_kernels();
    return PyModule_Create(&module);
}
