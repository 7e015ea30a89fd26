/* Compiled batched kernels for kinchain's forward kinematics and Jacobians.
 *
 * The chain is pre-factored (in kinchain/kinematics/_fast.py) as
 *     T_sf(θ) = X_1 Z_1(θ_1) X_2 Z_2(θ_2) ... X_m Z_m(θ_m) D_f
 * where each X_i is a constant rigid transform, Z_i(θ) is a rotation about z by θ (revolute)
 * with a translation tr_i θ along z (pitch, or 1 for a prismatic joint), and D_f is the
 * constant offset of frame f after its m-th joint. Poses are carried as (R, p) in
 * structure-of-arrays scratch, a chunk of configurations at a time, so that the inner loops
 * over configurations vectorise; sin/cos are evaluated once per joint with a branch-free
 * polynomial (Cody-Waite reduction, minimax kernels) that vectorises too.
 *
 * Every entry point works on flat, C-contiguous float64 or float32 buffers, on rows
 * [i0, i1) only (the Python side splits large batches over threads), releases the GIL for
 * large ranges, and returns -1 or the flat index of the first non-finite element of q.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* On x86-64 with gcc the kernel is compiled three times (baseline SSE2, AVX2+FMA,
 * AVX-512 with 512-bit vectors) and the best one the CPU supports is picked at import. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && !defined(KC_NO_DISPATCH)
#define KC_DISPATCH 1
#endif

typedef struct {
    Py_ssize_t n, dof, k;
    int coupled;
    double *X;   /* n x 12: R (row-major) then p */
    double *rot; /* n: 1 for a rotation about z, 0 for none */
    double *tr;  /* n: translation along z per unit θ */
    double *D;   /* k x 12 */
    Py_ssize_t *fm; /* k: number of joints that move frame f */
    double *A;   /* n x dof coupling (if coupled) */
    double *off; /* n offsets (if coupled) */
    double *mem;
} chain_t;

#define CAPSULE_NAME "kinchain._ckernels.chain"
#define MAX_CHUNK 64
#define STACK_DOUBLES 8192
#define BIG_ANGLE 1.0e5

/* ------------------------------------------------------------------ kernels, per ISA */
/* Split of π/2 (33 + 33 + 53 bits), as in the classic Cody-Waite reduction. */
static const double PIO2_1 = 1.57079632673412561417e+00;
static const double PIO2_2 = 6.07710050630396597660e-11;
static const double PIO2_3 = 2.02226624871116645580e-21;
static const double TWO_OVER_PI = 6.36619772367581382433e-01;
static const double ROUND_MAGIC = 6755399441055744.0; /* 1.5 * 2^52 */

enum { MODE_FK = 0, MODE_ALL = 1, MODE_JS = 2, MODE_JB = 3, MODE_JW = 4 };

static Py_ssize_t kc_scratch_doubles(const chain_t *c, int mode, Py_ssize_t CH) {
    Py_ssize_t per = 12 + 3 * c->n + 6; /* A, θ/sin/cos, one Jacobian column */
    if (mode == MODE_JB || mode == MODE_JW || (mode == MODE_JS && c->coupled)) per += 12 + 6 * c->n;
    return per * CH;
}

#define KC_CAT2(a, b) a##b
#define KC_CAT(a, b) KC_CAT2(a, b)
#define KC(name) KC_CAT(name, KC_SFX)

#define KC_SFX _base
#include "_ckernels_impl.h"
#undef KC_SFX

#ifdef KC_DISPATCH
#pragma GCC push_options
#pragma GCC target("arch=haswell")
#define KC_SFX _avx2
#include "_ckernels_impl.h"
#undef KC_SFX
#pragma GCC pop_options

#pragma GCC push_options
#pragma GCC target("arch=skylake-avx512,prefer-vector-width=512")
#define KC_SFX _avx512
#include "_ckernels_impl.h"
#undef KC_SFX
#pragma GCC pop_options
#endif

#define KC_RUN_ARGS                                                                        \
    const chain_t *, const void *, int, void *, Py_ssize_t, Py_ssize_t, int, Py_ssize_t,    \
        double *, Py_ssize_t

typedef Py_ssize_t (*kc_run_fn)(KC_RUN_ARGS);
static kc_run_fn kc_run = kc_run_impl_base;
static const char *kc_isa = "baseline";

static void kc_pick(void) {
#ifdef KC_DISPATCH
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") &&
        __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512bw")) {
        kc_run = kc_run_impl_avx512;
        kc_isa = "avx512";
    } else if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) {
        kc_run = kc_run_impl_avx2;
        kc_isa = "avx2";
    }
#endif
}

/* One configuration, scalar code in registers: (R, p) (R row-major) of
 * X_1 Z_1(θ_1) ... X_m Z_m(θ_m), the first m joints from the base; with z and o (3 m each),
 * also the world axis z_i and origin o_i of each of those joints (for the Jacobian). */
static inline void kc_walk(const chain_t *c, Py_ssize_t m, const double *q, double *R, double *p,
                           double *z, double *o) {
    const Py_ssize_t dof = c->dof;
    for (int a = 0; a < 9; a++) R[a] = (a % 4 == 0) ? 1.0 : 0.0;
    p[0] = p[1] = p[2] = 0.0;
    for (Py_ssize_t i = 0; i < m; i++) {
        double th;
        if (c->coupled) {
            th = c->off[i];
            for (Py_ssize_t kk = 0; kk < dof; kk++)
                if (c->A[i * dof + kk] != 0.0) th += c->A[i * dof + kk] * q[kk];
        } else {
            th = q[i];
        }
        const double *x = c->X + 12 * i;
        double r[9], t[3];
        if (i == 0) {
            memcpy(r, x, sizeof r);
            memcpy(t, x + 9, sizeof t);
        } else {
            for (int a = 0; a < 3; a++) {
                const double b0 = R[3 * a], b1 = R[3 * a + 1], b2 = R[3 * a + 2];
                r[3 * a] = b0 * x[0] + b1 * x[3] + b2 * x[6];
                r[3 * a + 1] = b0 * x[1] + b1 * x[4] + b2 * x[7];
                r[3 * a + 2] = b0 * x[2] + b1 * x[5] + b2 * x[8];
                t[a] = b0 * x[9] + b1 * x[10] + b2 * x[11] + p[a];
            }
        }
        const double tz = c->tr[i] * th;
        for (int a = 0; a < 3; a++) {
            if (z) {
                z[3 * i + a] = r[3 * a + 2];
                o[3 * i + a] = t[a];
            }
            p[a] = t[a] + tz * r[3 * a + 2];
            R[3 * a + 2] = r[3 * a + 2];
        }
        if (c->rot[i] != 0.0) {
            double sv, cv;
            kc_sincos_base(&th, &sv, &cv, 1);
            for (int a = 0; a < 3; a++) {
                const double u = r[3 * a], w = r[3 * a + 1];
                R[3 * a] = cv * u + sv * w;
                R[3 * a + 1] = cv * w - sv * u;
            }
        } else {
            for (int a = 0; a < 3; a++) {
                R[3 * a] = r[3 * a];
                R[3 * a + 1] = r[3 * a + 1];
            }
        }
    }
}

/* (Rout, pout) = (R, p) composed with the constant offset d (R row-major, then p) of a frame. */
static inline void kc_offset(const double *R, const double *p, const double *d, double *Rout, double *pout) {
    for (int a = 0; a < 3; a++) {
        const double b0 = R[3 * a], b1 = R[3 * a + 1], b2 = R[3 * a + 2];
        Rout[3 * a] = b0 * d[0] + b1 * d[3] + b2 * d[6];
        Rout[3 * a + 1] = b0 * d[1] + b1 * d[4] + b2 * d[7];
        Rout[3 * a + 2] = b0 * d[2] + b1 * d[5] + b2 * d[8];
        pout[a] = b0 * d[9] + b1 * d[10] + b2 * d[11] + p[a];
    }
}

/* The 4 x 4 row-major homogeneous matrix of (R, p). */
static inline void kc_pack(const double *R, const double *p, double *out) {
    for (int a = 0; a < 3; a++) {
        out[4 * a] = R[3 * a];
        out[4 * a + 1] = R[3 * a + 1];
        out[4 * a + 2] = R[3 * a + 2];
        out[4 * a + 3] = p[a];
    }
    out[12] = 0.0; out[13] = 0.0; out[14] = 0.0; out[15] = 1.0;
}

/* The tip pose of one configuration (the latency path of `fk1`). */
static void kc_fk_one(const chain_t *c, const double *q, double *out) {
    double R[9], p[3], Rf[9], pf[3];
    kc_walk(c, c->n, q, R, p, NULL, NULL);
    kc_offset(R, p, c->D + 12 * (c->k - 1), Rf, pf);
    kc_pack(Rf, pf, out);
}

/* ------------------------------------------------------------------ Python glue */
static void chain_free(PyObject *cap) {
    chain_t *c = (chain_t *)PyCapsule_GetPointer(cap, CAPSULE_NAME);
    if (c) {
        free(c->mem);
        free(c->fm);
        free(c);
    }
}

/* prepare(params: float64 buffer) -> capsule. Layout: n, dof, k, coupled, X (n*12),
 * rot (n), tr (n), D (k*12), fm (k), then A (n*dof) and off (n) when coupled. */
static PyObject *py_prepare(PyObject *self, PyObject *arg) {
    Py_buffer v;
    if (PyObject_GetBuffer(arg, &v, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    if (!v.format || strcmp(v.format, "d") != 0 || v.len < 4 * (Py_ssize_t)sizeof(double)) {
        PyBuffer_Release(&v);
        PyErr_SetString(PyExc_ValueError, "prepare: expected a float64 parameter vector");
        return NULL;
    }
    const double *p = (const double *)v.buf;
    Py_ssize_t len = v.len / (Py_ssize_t)sizeof(double);
    Py_ssize_t n = (Py_ssize_t)p[0], dof = (Py_ssize_t)p[1], k = (Py_ssize_t)p[2];
    int coupled = p[3] != 0.0;
    Py_ssize_t need = 4 + 14 * n + 13 * k + (coupled ? n * dof + n : 0);
    if (n < 0 || dof < 0 || k < 1 || len != need) {
        PyBuffer_Release(&v);
        PyErr_SetString(PyExc_ValueError, "prepare: inconsistent parameter vector");
        return NULL;
    }
    chain_t *c = (chain_t *)calloc(1, sizeof(chain_t));
    double *mem = (double *)malloc(sizeof(double) * (size_t)(need + 1));
    Py_ssize_t *fm = (Py_ssize_t *)malloc(sizeof(Py_ssize_t) * (size_t)k);
    if (!c || !mem || !fm) {
        free(c); free(mem); free(fm);
        PyBuffer_Release(&v);
        return PyErr_NoMemory();
    }
    memcpy(mem, p, sizeof(double) * (size_t)need);
    PyBuffer_Release(&v);
    c->n = n; c->dof = dof; c->k = k; c->coupled = coupled; c->mem = mem; c->fm = fm;
    double *w = mem + 4;
    c->X = w; w += 12 * n;
    c->rot = w; w += n;
    c->tr = w; w += n;
    c->D = w; w += 12 * k;
    for (Py_ssize_t f = 0; f < k; f++) fm[f] = (Py_ssize_t)w[f];
    w += k;
    if (coupled) {
        c->A = w; w += n * dof;
        c->off = w;
    }
    PyObject *cap = PyCapsule_New(c, CAPSULE_NAME, chain_free);
    if (!cap) {
        free(mem); free(fm); free(c);
    }
    return cap;
}

typedef struct {
    void *buf;
    Py_ssize_t len; /* bytes */
    int f32;
    int is_view;
    Py_buffer view;
} kc_buf;

/* Data of a C-contiguous float64/float32 array: straight from an ndarray, else through
 * the buffer protocol. */
static int get_buf(PyObject *o, kc_buf *b, int writable) {
    b->is_view = 0;
    if (PyArray_Check(o)) {
        PyArrayObject *a = (PyArrayObject *)o;
        int t = PyArray_TYPE(a);
        if ((t != NPY_DOUBLE && t != NPY_FLOAT) || !PyArray_IS_C_CONTIGUOUS(a) ||
            (writable && !PyArray_ISWRITEABLE(a)) || !PyArray_ISALIGNED(a) ||
            PyArray_ISBYTESWAPPED(a)) {
            PyErr_SetString(PyExc_TypeError, "expected an aligned C-contiguous float64 or float32 array");
            return -1;
        }
        b->buf = PyArray_DATA(a);
        b->len = PyArray_NBYTES(a);
        b->f32 = t == NPY_FLOAT;
        return 0;
    }
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(o, &b->view, flags) < 0) return -1;
    const char *f = b->view.format;
    if (f && f[0] == 'd' && f[1] == 0) b->f32 = 0;
    else if (f && f[0] == 'f' && f[1] == 0) b->f32 = 1;
    else {
        PyBuffer_Release(&b->view);
        PyErr_SetString(PyExc_TypeError, "expected a float64 or float32 buffer");
        return -1;
    }
    b->buf = b->view.buf;
    b->len = b->view.len;
    b->is_view = 1;
    return 0;
}

static void rel_buf(kc_buf *b) {
    if (b->is_view) PyBuffer_Release(&b->view);
}

/* The float64 buffers args[idx[j]], j < n, into b[j] (writable where bit j of `writable` is
 * set), for the kernels that take float64 only. Returns 0 with all n held; 1 when one cannot be
 * had (a Python error is set) and 2 when one is float32 (the caller names the mismatch), with
 * none held. */
static int get_f64_bufs(PyObject *const *args, const int *idx, int n, unsigned long writable, kc_buf *b) {
    for (int j = 0; j < n; j++) {
        int f32 = 0;
        if (get_buf(args[idx[j]], &b[j], (int)((writable >> j) & 1ul)) < 0 || (f32 = b[j].f32)) {
            for (int i = 0; i < j + f32; i++) rel_buf(&b[i]);
            return f32 ? 2 : 1;
        }
    }
    return 0;
}

/* ------------------------------------------------------------------ inverse kinematics */
/* Levenberg-Marquardt per target (scalar code; see kinchain/kinematics/ik.py for the method,
 * which the numpy path there implements for whole batches): the same error, damping,
 * active-set limit handling, restarts and stall test, so that both paths agree. */
#define IK_MAX 64

/* Pose (R row-major, p) of frame f and, with J, the geometric Jacobian (6 x dof, row-major,
 * rows ω then the velocity of the frame's origin) at coordinates q. */
static void kc_fk_jac(const chain_t *c, Py_ssize_t f, const double *q, double *Rout, double *pout,
                      double *J) {
    const Py_ssize_t n = c->n, dof = c->dof, m = c->fm[f];
    double z[3 * IK_MAX], o[3 * IK_MAX], R[9], p[3];
    kc_walk(c, m, q, R, p, z, o);
    kc_offset(R, p, c->D + 12 * f, Rout, pout);
    if (!J) return;
    double Jt[6 * IK_MAX]; /* per joint: ω (3), v (3) */
    for (Py_ssize_t i = 0; i < n; i++) {
        double *col = Jt + 6 * i;
        if (i >= m) {
            for (int a = 0; a < 6; a++) col[a] = 0.0;
            continue;
        }
        const double *zi = z + 3 * i, *oi = o + 3 * i;
        if (c->rot[i] != 0.0) {
            const double dx = pout[0] - oi[0], dy = pout[1] - oi[1], dz = pout[2] - oi[2];
            col[0] = zi[0]; col[1] = zi[1]; col[2] = zi[2];
            col[3] = zi[1] * dz - zi[2] * dy + c->tr[i] * zi[0];
            col[4] = zi[2] * dx - zi[0] * dz + c->tr[i] * zi[1];
            col[5] = zi[0] * dy - zi[1] * dx + c->tr[i] * zi[2];
        } else {
            col[0] = col[1] = col[2] = 0.0;
            col[3] = c->tr[i] * zi[0]; col[4] = c->tr[i] * zi[1]; col[5] = c->tr[i] * zi[2];
        }
    }
    for (int a = 0; a < 6; a++) {
        for (Py_ssize_t j = 0; j < dof; j++) {
            double v;
            if (c->coupled) {
                v = 0.0;
                for (Py_ssize_t i = 0; i < n; i++) v += Jt[6 * i + a] * c->A[i * dof + j];
            } else {
                v = Jt[6 * j + a];
            }
            J[a * dof + j] = v;
        }
    }
}

/* log of R_d R^T as a rotation vector, through the quaternion (Shepperd's branch choice). */
static void kc_rotvec(const double *Rd, const double *R, double *w) {
    double M[9];
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++)
            M[3 * a + b] = Rd[3 * a] * R[3 * b] + Rd[3 * a + 1] * R[3 * b + 1] + Rd[3 * a + 2] * R[3 * b + 2];
    const double tr = M[0] + M[4] + M[8];
    double qw, qx, qy, qz;
    if (tr >= M[0] && tr >= M[4] && tr >= M[8]) {
        qw = 0.5 * sqrt(1.0 + tr);
        const double k = 0.25 / qw;
        qx = (M[7] - M[5]) * k; qy = (M[2] - M[6]) * k; qz = (M[3] - M[1]) * k;
    } else if (M[0] >= M[4] && M[0] >= M[8]) {
        qx = 0.5 * sqrt(1.0 + M[0] - M[4] - M[8]);
        const double k = 0.25 / qx;
        qw = (M[7] - M[5]) * k; qy = (M[1] + M[3]) * k; qz = (M[2] + M[6]) * k;
    } else if (M[4] >= M[8]) {
        qy = 0.5 * sqrt(1.0 - M[0] + M[4] - M[8]);
        const double k = 0.25 / qy;
        qw = (M[2] - M[6]) * k; qx = (M[1] + M[3]) * k; qz = (M[5] + M[7]) * k;
    } else {
        qz = 0.5 * sqrt(1.0 - M[0] - M[4] + M[8]);
        const double k = 0.25 / qz;
        qw = (M[3] - M[1]) * k; qx = (M[2] + M[6]) * k; qy = (M[5] + M[7]) * k;
    }
    if (qw < 0) { qw = -qw; qx = -qx; qy = -qy; qz = -qz; }
    const double s = sqrt(qx * qx + qy * qy + qz * qz);
    const double scale = s > 0.0 ? 2.0 * atan2(s, qw) / s : 2.0;
    w[0] = scale * qx; w[1] = scale * qy; w[2] = scale * qz;
}

typedef struct {
    const chain_t *c;
    Py_ssize_t f, S, max_iter;
    int posonly;
    const double *lo, *hi, *per, *restarts;
    double tolp, tolr;
} ik_prob;

/* error e (3 or 6), J (m x dof) at q; returns E = ½|e|², sets |p_e|, |ω_e| */
static double kc_ik_eval(const ik_prob *P, const double *tgt, const double *q, double *e, double *J,
                         double *pe, double *re) {
    const Py_ssize_t dof = P->c->dof;
    double R[9], p[3], Jf[6 * IK_MAX];
    kc_fk_jac(P->c, P->f, q, R, p, J ? Jf : NULL);
    double ep[3], ew[3] = {0, 0, 0};
    if (P->posonly) {
        for (int a = 0; a < 3; a++) ep[a] = tgt[a] - p[a];
    } else {
        double Rd[9];
        for (int a = 0; a < 9; a++) Rd[a] = tgt[a];
        for (int a = 0; a < 3; a++) ep[a] = tgt[9 + a] - p[a];
        kc_rotvec(Rd, R, ew);
    }
    *pe = sqrt(ep[0] * ep[0] + ep[1] * ep[1] + ep[2] * ep[2]);
    *re = sqrt(ew[0] * ew[0] + ew[1] * ew[1] + ew[2] * ew[2]);
    if (P->posonly) {
        for (int a = 0; a < 3; a++) e[a] = ep[a];
        if (J) memcpy(J, Jf + 3 * dof, sizeof(double) * 3 * (size_t)dof);
    } else {
        for (int a = 0; a < 3; a++) { e[a] = ew[a]; e[3 + a] = ep[a]; }
        if (J) memcpy(J, Jf, sizeof(double) * 6 * (size_t)dof);
    }
    double E = 0.0;
    for (int a = 0; a < (P->posonly ? 3 : 6); a++) E += e[a] * e[a];
    return 0.5 * E;
}

/* q within the limits: wrapped by whole turns where per > 0 (as ik.py's _project), else clipped */
static void kc_clip(const ik_prob *P, double *q) {
    for (Py_ssize_t j = 0; j < P->c->dof; j++) {
        double v = q[j];
        const double per = P->per[j];
        if (per > 0 && (v < P->lo[j] || v > P->hi[j])) {
            double r = fmod(v - P->lo[j], per);
            if (r < 0) r += per;
            v = P->lo[j] + r;
        }
        q[j] = fmin(fmax(v, P->lo[j]), P->hi[j]);
    }
}

/* Solve A x = b in place (b <- x) for a symmetric positive definite n x n A (row-major; its
 * lower triangle is overwritten by the Cholesky factor L, A = L Lᵀ). */
static void kc_chol_solve(double *A, double *b, Py_ssize_t n) {
    for (Py_ssize_t j = 0; j < n; j++) {
        double d = A[j * n + j];
        for (Py_ssize_t k = 0; k < j; k++) d -= A[j * n + k] * A[j * n + k];
        d = d > 1e-300 ? sqrt(d) : 1e-150;
        A[j * n + j] = d;
        for (Py_ssize_t i = j + 1; i < n; i++) {
            double v = A[i * n + j];
            for (Py_ssize_t k = 0; k < j; k++) v -= A[i * n + k] * A[j * n + k];
            A[i * n + j] = v / d;
        }
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        double v = b[i];
        for (Py_ssize_t k = 0; k < i; k++) v -= A[i * n + k] * b[k];
        b[i] = v / A[i * n + i];
    }
    for (Py_ssize_t i = n - 1; i >= 0; i--) {
        double v = b[i];
        for (Py_ssize_t k = i + 1; k < n; k++) v -= A[k * n + i] * b[k];
        b[i] = v / A[i * n + i];
    }
}

/* y <- Jᵀ (J Jᵀ + 1e-12 I)⁻¹ r for J (m x dof): the minimum-norm solution of J y = r */
static void kc_min_norm(const double *J, const double *r, Py_ssize_t m, Py_ssize_t dof, double *y) {
    double G[36], t[6];
    for (Py_ssize_t a = 0; a < m; a++) {
        t[a] = r[a];
        for (Py_ssize_t b = 0; b <= a; b++) {
            double v = 0.0;
            for (Py_ssize_t j = 0; j < dof; j++) v += J[a * dof + j] * J[b * dof + j];
            G[a * m + b] = v + (a == b ? 1e-12 : 0.0);
        }
    }
    kc_chol_solve(G, t, m);
    for (Py_ssize_t j = 0; j < dof; j++) {
        double v = 0.0;
        for (Py_ssize_t a = 0; a < m; a++) v += J[a * dof + j] * t[a];
        y[j] = v;
    }
}

/* One target. res: success, |p_e|, |ω_e|, iterations, seeds used. */
static void kc_ik_one(const ik_prob *P, const double *tgt, const double *q0, double *qout, double *res) {
    const Py_ssize_t dof = P->c->dof;
    const int m = P->posonly ? 3 : 6;
    double q[IK_MAX], qb[IK_MAX], e[6], J[6 * IK_MAX], A[IK_MAX * IK_MAX], g[IK_MAX];
    memcpy(q, q0, sizeof(double) * (size_t)dof);
    kc_clip(P, q);
    double pe, re;
    double E = kc_ik_eval(P, tgt, q, e, J, &pe, &re);
    double bE = E, bp = pe, br = re;
    memcpy(qb, q, sizeof(double) * (size_t)dof);
    Py_ssize_t iters = 0, since = 0, seed = 1;
    double Echeck = E;
    int ok = pe <= P->tolp && re <= P->tolr;
    while (!ok) {
        /* step: (JᵀJ + λI) Δq = Jᵀe, joints at a limit pushed outwards held */
        for (Py_ssize_t j = 0; j < dof; j++) {
            double v = 0.0;
            for (int a = 0; a < m; a++) v += J[a * dof + j] * e[a];
            int blocked = P->per[j] == 0.0 && ((q[j] <= P->lo[j] && v < 0) || (q[j] >= P->hi[j] && v > 0));
            if (blocked) {
                for (int a = 0; a < m; a++) J[a * dof + j] = 0.0;
                v = 0.0;
            }
            g[j] = v;
        }
        const double lam = 0.1 * E + 1e-9;
        for (Py_ssize_t i = 0; i < dof; i++) {
            for (Py_ssize_t j = 0; j <= i; j++) {
                double v = 0.0;
                for (int a = 0; a < m; a++) v += J[a * dof + i] * J[a * dof + j];
                A[i * dof + j] = v + (i == j ? lam : 0.0);
            }
        }
        kc_chol_solve(A, g, dof);
        for (Py_ssize_t j = 0; j < dof; j++) q[j] += g[j];
        kc_clip(P, q);
        E = kc_ik_eval(P, tgt, q, e, J, &pe, &re);
        iters++;
        since++;
        ok = pe <= P->tolp && re <= P->tolr;
        if (E < bE || ok) {
            bE = E; bp = pe; br = re;
            memcpy(qb, q, sizeof(double) * (size_t)dof);
        }
        if (ok) break;
        int stalled = 0;
        if (since % 10 == 0) {
            stalled = E > 0.1 * Echeck;
            Echeck = E;
        }
        if (since >= P->max_iter || stalled) {
            if (seed > P->S) break;
            memcpy(q, P->restarts + (seed - 1) * dof, sizeof(double) * (size_t)dof);
            kc_clip(P, q);
            seed++;
            since = 0;
            E = kc_ik_eval(P, tgt, q, e, J, &pe, &re);
            Echeck = E;
            ok = pe <= P->tolp && re <= P->tolr;
            if (ok) {
                bE = E; bp = pe; br = re;
                memcpy(qb, q, sizeof(double) * (size_t)dof);
            }
        }
    }
    memcpy(qout, qb, sizeof(double) * (size_t)dof);
    res[0] = ok ? 1.0 : 0.0;
    res[1] = bp; res[2] = br;
    res[3] = (double)iters; res[4] = (double)seed;
}

/* ik(cap, frame, posonly, targets, q0, restarts, lo, hi, per, tolp, tolr, max_iter, q_out,
 * res_out, i0, i1): rows [i0, i1) of a batch (float64 buffers; targets B x 12 (R row-major, p) or B x 3) */
static PyObject *py_ik(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 16) {
        PyErr_SetString(PyExc_TypeError, "ik expects 16 arguments");
        return NULL;
    }
    chain_t *c = (chain_t *)PyCapsule_GetPointer(args[0], CAPSULE_NAME);
    if (!c) return NULL;
    ik_prob P;
    P.c = c;
    P.f = PyLong_AsSsize_t(args[1]);
    P.posonly = (int)PyLong_AsLong(args[2]);
    P.tolp = PyFloat_AsDouble(args[9]);
    P.tolr = PyFloat_AsDouble(args[10]);
    P.max_iter = PyLong_AsSsize_t(args[11]);
    Py_ssize_t i0 = PyLong_AsSsize_t(args[14]), i1 = PyLong_AsSsize_t(args[15]);
    if (PyErr_Occurred()) return NULL;
    if (P.f < 0 || P.f >= c->k || c->n > IK_MAX || c->dof > IK_MAX || c->dof < 1) {
        PyErr_SetString(PyExc_ValueError, "ik: bad frame or chain too large");
        return NULL;
    }
    kc_buf b[8];
    const int idx[8] = {3, 4, 5, 6, 7, 12, 13, 8};
    int bad = get_f64_bufs(args, idx, 8, (1ul << 5) | (1ul << 6), b);
    const int got = bad ? 0 : 8;
    Py_ssize_t dof = c->dof, tw = P.posonly ? 3 : 12;
    if (!bad) {
        Py_ssize_t B = b[1].len / 8 / dof;
        P.S = b[2].len / 8 / dof;
        if (b[0].len / 8 != B * tw || b[3].len / 8 != dof || b[4].len / 8 != dof || b[7].len / 8 != dof ||
            b[5].len / 8 != B * dof || b[6].len / 8 != B * 5 || i0 < 0 || i1 < i0 || i1 > B)
            bad = 2;
    }
    if (bad) {
        for (int j = 0; j < got; j++) rel_buf(&b[j]);
        if (bad == 2) PyErr_SetString(PyExc_ValueError, "ik: buffers do not match the chain or the range");
        return NULL;
    }
    P.lo = (const double *)b[3].buf;
    P.hi = (const double *)b[4].buf;
    P.restarts = (const double *)b[2].buf;
    P.per = (const double *)b[7].buf;
    const double *T = (const double *)b[0].buf, *Q0 = (const double *)b[1].buf;
    double *QO = (double *)b[5].buf, *RO = (double *)b[6].buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = i0; r < i1; r++)
        kc_ik_one(&P, T + r * tw, Q0 + r * dof, QO + r * dof, RO + 5 * r);
    Py_END_ALLOW_THREADS
    for (int j = 0; j < 8; j++) rel_buf(&b[j]);
    Py_RETURN_NONE;
}


/* Null-space phase for one solved target (as ik.py's _nullspace): move towards qref in the null
 * space of J, each move followed by 4 Gauss-Newton corrections and kept only while the target
 * is met and q gets closer to qref. res: |p_e|, |ω_e|. */
static void kc_ns_one(const ik_prob *P, const double *tgt, const double *qref, double *q, double gain,
                      Py_ssize_t iters, double *res) {
    const Py_ssize_t dof = P->c->dof;
    const Py_ssize_t m = P->posonly ? 3 : 6;
    double e[6], J[6 * IK_MAX], z[IK_MAX], Jz[6], y[IK_MAX], qn[IK_MAX], en[6], Jn[6 * IK_MAX];
    double pe, re, pn, rn;
    kc_ik_eval(P, tgt, q, e, J, &pe, &re);
    for (Py_ssize_t it = 0; it < iters; it++) {
        for (Py_ssize_t j = 0; j < dof; j++) z[j] = gain * (qref[j] - q[j]);
        for (Py_ssize_t a = 0; a < m; a++) {
            double v = 0.0;
            for (Py_ssize_t j = 0; j < dof; j++) v += J[a * dof + j] * z[j];
            Jz[a] = v;
        }
        kc_min_norm(J, Jz, m, dof, y);
        double size = 0.0;
        for (Py_ssize_t j = 0; j < dof; j++) {
            z[j] -= y[j];
            size += z[j] * z[j];
        }
        size = sqrt(size);
        if (!(size > 1e-6)) break;
        const double sc = size > 0.3 ? 0.3 / size : 1.0;
        for (Py_ssize_t j = 0; j < dof; j++) qn[j] = q[j] + sc * z[j];
        kc_clip(P, qn);
        for (int k = 0; k < 4; k++) {
            kc_ik_eval(P, tgt, qn, en, Jn, &pn, &rn);
            kc_min_norm(Jn, en, m, dof, y);
            for (Py_ssize_t j = 0; j < dof; j++) qn[j] += y[j];
            kc_clip(P, qn);
        }
        kc_ik_eval(P, tgt, qn, en, Jn, &pn, &rn);
        double d0 = 0.0, d1 = 0.0;
        for (Py_ssize_t j = 0; j < dof; j++) {
            d0 += (qref[j] - q[j]) * (qref[j] - q[j]);
            d1 += (qref[j] - qn[j]) * (qref[j] - qn[j]);
        }
        if (!(pn <= P->tolp && rn <= P->tolr && d1 < d0)) break;
        memcpy(q, qn, sizeof(double) * (size_t)dof);
        memcpy(J, Jn, sizeof(double) * (size_t)(m * dof));
        pe = pn;
        re = rn;
    }
    res[0] = pe;
    res[1] = re;
}

/* ik_null(cap, frame, posonly, targets, q (in/out), qref, lo, hi, per, tolp, tolr, gain, iters,
 * res_out (B x 2), i0, i1) */
static PyObject *py_ik_null(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 16) {
        PyErr_SetString(PyExc_TypeError, "ik_null expects 16 arguments");
        return NULL;
    }
    chain_t *c = (chain_t *)PyCapsule_GetPointer(args[0], CAPSULE_NAME);
    if (!c) return NULL;
    ik_prob P;
    memset(&P, 0, sizeof P);
    P.c = c;
    P.f = PyLong_AsSsize_t(args[1]);
    P.posonly = (int)PyLong_AsLong(args[2]);
    P.tolp = PyFloat_AsDouble(args[9]);
    P.tolr = PyFloat_AsDouble(args[10]);
    const double gain = PyFloat_AsDouble(args[11]);
    const Py_ssize_t iters = PyLong_AsSsize_t(args[12]);
    Py_ssize_t i0 = PyLong_AsSsize_t(args[14]), i1 = PyLong_AsSsize_t(args[15]);
    if (PyErr_Occurred()) return NULL;
    if (P.f < 0 || P.f >= c->k || c->n > IK_MAX || c->dof > IK_MAX || c->dof < 1) {
        PyErr_SetString(PyExc_ValueError, "ik_null: bad frame or chain too large");
        return NULL;
    }
    kc_buf b[7];
    const int idx[7] = {3, 4, 5, 6, 7, 8, 13};
    int bad = get_f64_bufs(args, idx, 7, (1ul << 1) | (1ul << 6), b);
    const int got = bad ? 0 : 7;
    const Py_ssize_t dof = c->dof, tw = P.posonly ? 3 : 12;
    if (!bad) {
        Py_ssize_t B = b[1].len / 8 / dof;
        if (b[0].len / 8 != B * tw || b[2].len / 8 != B * dof || b[3].len / 8 != dof || b[4].len / 8 != dof ||
            b[5].len / 8 != dof || b[6].len / 8 != B * 2 || i0 < 0 || i1 < i0 || i1 > B)
            bad = 2;
    }
    if (bad) {
        for (int j = 0; j < got; j++) rel_buf(&b[j]);
        if (bad == 2) PyErr_SetString(PyExc_ValueError, "ik_null: buffers do not match the chain or the range");
        return NULL;
    }
    P.lo = (const double *)b[3].buf;
    P.hi = (const double *)b[4].buf;
    P.per = (const double *)b[5].buf;
    const double *T = (const double *)b[0].buf, *QR = (const double *)b[2].buf;
    double *Q = (double *)b[1].buf, *RO = (double *)b[6].buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = i0; r < i1; r++)
        kc_ns_one(&P, T + r * tw, QR + r * dof, Q + r * dof, gain, iters, RO + 2 * r);
    Py_END_ALLOW_THREADS
    for (int j = 0; j < 7; j++) rel_buf(&b[j]);
    Py_RETURN_NONE;
}

/* run(cap, mode, frame, q, out, i0, i1) -> -1 or the flat index of a non-finite q entry */
static PyObject *py_run(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 7) {
        PyErr_SetString(PyExc_TypeError, "run expects 7 arguments");
        return NULL;
    }
    chain_t *c = (chain_t *)PyCapsule_GetPointer(args[0], CAPSULE_NAME);
    if (!c) return NULL;
    int mode = (int)PyLong_AsLong(args[1]);
    Py_ssize_t frame = PyLong_AsSsize_t(args[2]);
    Py_ssize_t i0 = PyLong_AsSsize_t(args[5]), i1 = PyLong_AsSsize_t(args[6]);
    if (PyErr_Occurred()) return NULL;
    if (mode < 0 || mode > MODE_JW || frame < 0 || frame >= c->k) {
        PyErr_SetString(PyExc_ValueError, "run: bad mode or frame");
        return NULL;
    }
    kc_buf qv, ov;
    if (get_buf(args[3], &qv, 0) < 0) return NULL;
    if (get_buf(args[4], &ov, 1) < 0) {
        rel_buf(&qv);
        return NULL;
    }
    Py_ssize_t isz = qv.f32 ? 4 : 8;
    Py_ssize_t rows = c->dof ? qv.len / isz / c->dof : 0;
    Py_ssize_t per = (mode == MODE_FK) ? 16 : (mode == MODE_ALL) ? 16 * c->k : 6 * c->dof;
    if (qv.f32 != ov.f32 || i0 < 0 || i1 < i0 || i1 > rows || ov.len / isz < rows * per) {
        rel_buf(&qv);
        rel_buf(&ov);
        PyErr_SetString(PyExc_ValueError, "run: buffers do not match the chain or the range");
        return NULL;
    }
    Py_ssize_t cnt = i1 - i0;
    Py_ssize_t CH = cnt < MAX_CHUNK ? (cnt > 0 ? cnt : 1) : MAX_CHUNK;
    while (CH > 1 && kc_scratch_doubles(c, mode, CH) > STACK_DOUBLES) CH /= 2;
    double stackbuf[STACK_DOUBLES];
    double *work = stackbuf;
    Py_ssize_t need = kc_scratch_doubles(c, mode, CH);
    if (need > STACK_DOUBLES) {
        work = (double *)malloc(sizeof(double) * (size_t)need);
        if (!work) {
            rel_buf(&qv);
            rel_buf(&ov);
            return PyErr_NoMemory();
        }
    }
    Py_ssize_t res;
    if (cnt >= 256) {
        Py_BEGIN_ALLOW_THREADS
        res = kc_run(c, qv.buf, qv.f32, ov.buf, i0, i1, mode, frame, work, CH);
        Py_END_ALLOW_THREADS
    } else {
        res = kc_run(c, qv.buf, qv.f32, ov.buf, i0, i1, mode, frame, work, CH);
    }
    if (work != stackbuf) free(work);
    rel_buf(&qv);
    rel_buf(&ov);
    return PyLong_FromSsize_t(res);
}

/* one(cap, mode, frame, q) -> the result for one configuration ((4, 4), (k, 4, 4) or (6, n)),
 * or None when q is not a finite float64 vector (or a list or tuple of numbers) of length
 * dof: the caller then takes its general, validating path. */
static PyObject *py_one(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "one expects 4 arguments");
        return NULL;
    }
    chain_t *c = (chain_t *)PyCapsule_GetPointer(args[0], CAPSULE_NAME);
    if (!c) return NULL;
    const long mode = PyLong_AsLong(args[1]);
    const Py_ssize_t frame = PyLong_AsSsize_t(args[2]);
    if (PyErr_Occurred()) return NULL;
    if (mode < 0 || mode > MODE_JW || frame < 0 || frame >= c->k) {
        PyErr_SetString(PyExc_ValueError, "one: bad mode or frame");
        return NULL;
    }
    double qbuf[64];
    const double *q = qbuf;
    const Py_ssize_t dof = c->dof;
    PyObject *qo = args[3];
    if (PyArray_CheckExact(qo)) {
        PyArrayObject *qa = (PyArrayObject *)qo;
        if (PyArray_TYPE(qa) != NPY_DOUBLE || PyArray_NDIM(qa) != 1 ||
            PyArray_DIM(qa, 0) != dof || !PyArray_IS_C_CONTIGUOUS(qa) || !PyArray_ISALIGNED(qa) ||
            PyArray_ISBYTESWAPPED(qa))
            Py_RETURN_NONE;
        q = (const double *)PyArray_DATA(qa);
    } else if (PyList_CheckExact(qo) || PyTuple_CheckExact(qo)) {
        if (PySequence_Fast_GET_SIZE(qo) != dof || dof > 64) Py_RETURN_NONE;
        PyObject **items = PySequence_Fast_ITEMS(qo);
        for (Py_ssize_t j = 0; j < dof; j++) {
            PyObject *it = items[j];
            if (PyFloat_CheckExact(it)) qbuf[j] = PyFloat_AS_DOUBLE(it);
            else if (PyLong_CheckExact(it)) {
                qbuf[j] = PyLong_AsDouble(it);
                if (qbuf[j] == -1.0 && PyErr_Occurred()) {
                    PyErr_Clear();
                    Py_RETURN_NONE;
                }
            } else Py_RETURN_NONE;
        }
    } else {
        Py_RETURN_NONE;
    }
    int ok = 1;
    for (Py_ssize_t j = 0; j < dof; j++) ok &= (q[j] - q[j]) == 0.0;
    if (!ok) Py_RETURN_NONE;
    npy_intp dims[3];
    int nd;
    if (mode == MODE_FK) { nd = 2; dims[0] = 4; dims[1] = 4; }
    else if (mode == MODE_ALL) { nd = 3; dims[0] = c->k; dims[1] = 4; dims[2] = 4; }
    else { nd = 2; dims[0] = 6; dims[1] = c->dof; }
    PyObject *out = PyArray_SimpleNew(nd, dims, NPY_DOUBLE);
    if (!out) return NULL;
    double *o = (double *)PyArray_DATA((PyArrayObject *)out);
    if (mode == MODE_FK && frame == c->k - 1) {
        kc_fk_one(c, q, o);
        return out;
    }
    double stackbuf[STACK_DOUBLES];
    double *work = stackbuf;
    const Py_ssize_t need = kc_scratch_doubles(c, (int)mode, 1);
    if (need > STACK_DOUBLES) {
        work = (double *)malloc(sizeof(double) * (size_t)need);
        if (!work) {
            Py_DECREF(out);
            return PyErr_NoMemory();
        }
    }
    kc_run(c, q, 0, o, 0, 1, (int)mode, frame, work, 1);
    if (work != stackbuf) free(work);
    return out;
}

/* ------------------------------------------------------------------ Jacobian derivatives */
/* ad(a) b = [ω_a × ω_b; v_a × ω_b + ω_a × v_b] for 6-vectors [ω; v]. */
static inline void kc_cross3(const double *a, const double *b, double *o) {
    o[0] = a[1] * b[2] - a[2] * b[1];
    o[1] = a[2] * b[0] - a[0] * b[2];
    o[2] = a[0] * b[1] - a[1] * b[0];
}

static inline void kc_ad(const double *a, const double *b, double *o) {
    double t[3], u[3];
    kc_cross3(a, b, o);
    kc_cross3(a + 3, b, t);
    kc_cross3(a, b + 3, u);
    o[3] = t[0] + u[0]; o[4] = t[1] + u[1]; o[5] = t[2] + u[2];
}

/* One configuration. J: 6 x n space Jacobian (row-major), T: 4 x 4 frame pose, qd: n or NULL
 * (NULL: the Hessian 6 x n x n into out, else J̇ 6 x n), kind 0 space, 1 body, 2 world. C is
 * scratch for 3 n 6-vectors. Formulas: kinchain/kinematics/derivatives.py. */
static void kc_jderiv_one(const double *J, const double *T, const double *qd, int kind, Py_ssize_t n,
                          double *out, double *C) {
    double *Cw = C + 6 * n, *acc = C + 12 * n;
    const double p[3] = {T[3], T[7], T[11]};
    for (Py_ssize_t i = 0; i < n; i++) {
        double *c = C + 6 * i;
        for (int a = 0; a < 6; a++) c[a] = J[a * n + i];
        if (kind == 2) { /* world: v_w = v + ω × p */
            double t[3];
            kc_cross3(c, p, t);
            for (int a = 0; a < 3; a++) { Cw[6 * i + a] = c[a]; Cw[6 * i + 3 + a] = c[3 + a] + t[a]; }
        } else if (kind == 1) { /* body: [Rᵀ ω; Rᵀ (v + ω × p)] */
            double t[3], w[3], v[3];
            kc_cross3(c, p, t);
            for (int a = 0; a < 3; a++) { w[a] = c[a]; v[a] = c[3 + a] + t[a]; }
            for (int a = 0; a < 3; a++) {
                c[a] = T[a] * w[0] + T[4 + a] * w[1] + T[8 + a] * w[2];
                c[3 + a] = T[a] * v[0] + T[4 + a] * v[1] + T[8 + a] * v[2];
            }
        }
    }
    double h[6], t[3], u[3];
    if (!qd) {
        const Py_ssize_t nn = n * n;
        for (Py_ssize_t i = 0; i < n; i++) {
            for (Py_ssize_t j = 0; j < n; j++) {
                int on = kind == 1 ? (i < j) : (j < i);
                if (on) {
                    if (kind == 1) kc_ad(C + 6 * i, C + 6 * j, h);
                    else kc_ad(C + 6 * j, C + 6 * i, h);
                } else {
                    for (int a = 0; a < 6; a++) h[a] = 0.0;
                }
                if (kind == 2) { /* move to p, plus ω_i × ṗ_j */
                    kc_cross3(h, p, t);
                    kc_cross3(Cw + 6 * i, Cw + 6 * j + 3, u);
                    for (int a = 0; a < 3; a++) h[3 + a] += t[a] + u[a];
                }
                for (int a = 0; a < 6; a++) out[a * nn + i * n + j] = h[a];
            }
        }
        return;
    }
    double s[6] = {0, 0, 0, 0, 0, 0};
    if (kind == 1) { /* body: D_i = ad(C_i) Σ_{j>i} C_j q̇_j */
        for (Py_ssize_t i = n - 1; i >= 0; i--) {
            kc_ad(C + 6 * i, s, acc + 6 * i);
            for (int a = 0; a < 6; a++) s[a] += C[6 * i + a] * qd[i];
        }
    } else { /* space: D_i = ad(Σ_{j<i} C_j q̇_j) C_i */
        double pd[3] = {0, 0, 0};
        if (kind == 2)
            for (Py_ssize_t i = 0; i < n; i++)
                for (int a = 0; a < 3; a++) pd[a] += Cw[6 * i + 3 + a] * qd[i];
        for (Py_ssize_t i = 0; i < n; i++) {
            kc_ad(s, C + 6 * i, acc + 6 * i);
            for (int a = 0; a < 6; a++) s[a] += C[6 * i + a] * qd[i];
            if (kind == 2) {
                double *d = acc + 6 * i;
                kc_cross3(d, p, t);
                kc_cross3(Cw + 6 * i, pd, u);
                for (int a = 0; a < 3; a++) d[3 + a] += t[a] + u[a];
            }
        }
    }
    for (Py_ssize_t i = 0; i < n; i++)
        for (int a = 0; a < 6; a++) out[a * n + i] = acc[6 * i + a];
}

/* jderiv(J, T, qd or None, kind, out) -> None: per configuration, J (rows, 6, n), T (rows, 4, 4),
 * qd (rows, n), out (rows, 6, n, n) (Hessian, qd None) or (rows, 6, n) (J̇); float64,
 * C-contiguous (checked by the caller, `kinchain.kinematics.derivatives`). */
static PyObject *py_jderiv(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError, "jderiv expects 5 arguments");
        return NULL;
    }
    PyArrayObject *arrs[4];
    PyObject *objs[4] = {args[0], args[1], args[2], args[4]};
    for (int k = 0; k < 4; k++) {
        if (k == 2 && objs[k] == Py_None) { arrs[k] = NULL; continue; }
        if (!PyArray_Check(objs[k]) || PyArray_TYPE((PyArrayObject *)objs[k]) != NPY_DOUBLE ||
            !PyArray_IS_C_CONTIGUOUS((PyArrayObject *)objs[k]) || !PyArray_ISALIGNED((PyArrayObject *)objs[k])) {
            PyErr_SetString(PyExc_TypeError, "jderiv: expected C-contiguous float64 arrays");
            return NULL;
        }
        arrs[k] = (PyArrayObject *)objs[k];
    }
    int kind = (int)PyLong_AsLong(args[3]);
    if (PyErr_Occurred()) return NULL;
    PyArrayObject *Ja = arrs[0];
    int nd = PyArray_NDIM(Ja);
    if (nd < 2 || kind < 0 || kind > 2 || !PyArray_ISWRITEABLE(arrs[3])) {
        PyErr_SetString(PyExc_ValueError, "jderiv: bad arguments");
        return NULL;
    }
    const Py_ssize_t n = PyArray_DIM(Ja, nd - 1);
    const Py_ssize_t rows = n ? PyArray_SIZE(Ja) / (6 * n) : 0;
    const int hess = arrs[2] == NULL;
    const Py_ssize_t per = hess ? 6 * n * n : 6 * n;
    if (PyArray_DIM(Ja, nd - 2) != 6 || PyArray_SIZE(arrs[1]) != 16 * rows ||
        (!hess && PyArray_SIZE(arrs[2]) != n * rows) || PyArray_SIZE(arrs[3]) != per * rows) {
        PyErr_SetString(PyExc_ValueError, "jderiv: sizes do not match");
        return NULL;
    }
    double stackbuf[18 * 64];
    double *C = stackbuf;
    if (n > 64) {
        C = (double *)malloc(sizeof(double) * (size_t)(18 * n));
        if (!C) return PyErr_NoMemory();
    }
    const double *J = (const double *)PyArray_DATA(Ja), *T = (const double *)PyArray_DATA(arrs[1]);
    const double *qd = hess ? NULL : (const double *)PyArray_DATA(arrs[2]);
    double *o = (double *)PyArray_DATA(arrs[3]);
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = 0; r < rows; r++)
        kc_jderiv_one(J + 6 * n * r, T + 16 * r, hess ? NULL : qd + n * r, kind, n, o + per * r, C);
    Py_END_ALLOW_THREADS
    if (C != stackbuf) free(C);
    Py_RETURN_NONE;
}

/* posevjp(J, T, G, out) -> None: the backward of a pose T(q) (rows, 4, 4) for ∂L/∂T = G: with
 * ∂T/∂θ_i = [J_i] T, ∂L/∂θ_i = J_iᵀ g, g = ([G Tᵀ]_21 - [G Tᵀ]_12, [G Tᵀ]_02 - [G Tᵀ]_20,
 * [G Tᵀ]_10 - [G Tᵀ]_01, G_03, G_13, G_23) (T's last row is [0 0 0 1]). J (rows, 6, n), out
 * (rows, n); all float64 or all float32 (accumulated in double), C-contiguous (checked by the
 * caller, kinchain.kinematics._torch). */
#define KC_POSEVJP_BODY(TY)                                                                     \
    for (Py_ssize_t r = 0; r < rows; r++) {                                                     \
        const TY *t = (const TY *)Tv + 16 * r, *g = (const TY *)Gv + 16 * r,                    \
                 *j = (const TY *)Jv + 6 * n * r;                                               \
        double A[3][3];                                                                         \
        for (int a = 0; a < 3; a++)                                                             \
            for (int b = 0; b < 3; b++)                                                         \
                A[a][b] = (double)g[4 * a] * t[4 * b] + (double)g[4 * a + 1] * t[4 * b + 1] +   \
                          (double)g[4 * a + 2] * t[4 * b + 2] + (double)g[4 * a + 3] * t[4 * b + 3]; \
        const double v[6] = {A[2][1] - A[1][2], A[0][2] - A[2][0], A[1][0] - A[0][1],           \
                             (double)g[3], (double)g[7], (double)g[11]};                        \
        for (Py_ssize_t i = 0; i < n; i++) {                                                    \
            double acc = 0.0;                                                                   \
            for (int a = 0; a < 6; a++) acc += (double)j[a * n + i] * v[a];                     \
            ((TY *)ov)[n * r + i] = (TY)acc;                                                    \
        }                                                                                       \
    }

static PyObject *py_posevjp(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "posevjp expects 4 arguments");
        return NULL;
    }
    int type = PyArray_Check(args[0]) ? PyArray_TYPE((PyArrayObject *)args[0]) : -1;
    for (int k = 0; k < 4; k++) {
        if (!PyArray_Check(args[k]) || PyArray_TYPE((PyArrayObject *)args[k]) != type ||
            (type != NPY_DOUBLE && type != NPY_FLOAT) ||
            !PyArray_IS_C_CONTIGUOUS((PyArrayObject *)args[k]) || !PyArray_ISALIGNED((PyArrayObject *)args[k])) {
            PyErr_SetString(PyExc_TypeError, "posevjp: expected C-contiguous arrays, all float64 or all float32");
            return NULL;
        }
    }
    PyArrayObject *Ja = (PyArrayObject *)args[0], *oa = (PyArrayObject *)args[3];
    int nd = PyArray_NDIM(Ja);
    if (nd < 2 || PyArray_DIM(Ja, nd - 2) != 6 || !PyArray_ISWRITEABLE(oa)) {
        PyErr_SetString(PyExc_ValueError, "posevjp: bad arguments");
        return NULL;
    }
    const Py_ssize_t n = PyArray_DIM(Ja, nd - 1);
    const Py_ssize_t rows = n ? PyArray_SIZE(Ja) / (6 * n) : 0;
    if (PyArray_SIZE((PyArrayObject *)args[1]) != 16 * rows || PyArray_SIZE((PyArrayObject *)args[2]) != 16 * rows ||
        PyArray_SIZE(oa) != n * rows) {
        PyErr_SetString(PyExc_ValueError, "posevjp: sizes do not match");
        return NULL;
    }
    const void *Jv = PyArray_DATA(Ja), *Tv = PyArray_DATA((PyArrayObject *)args[1]);
    const void *Gv = PyArray_DATA((PyArrayObject *)args[2]);
    void *ov = PyArray_DATA(oa);
    Py_BEGIN_ALLOW_THREADS
    if (type == NPY_DOUBLE) {
        KC_POSEVJP_BODY(double)
    } else {
        KC_POSEVJP_BODY(float)
    }
    Py_END_ALLOW_THREADS
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------------ pose with its backward */
/* The latency path of torch's FK + backward (kinchain/kinematics/_torch.py): the tensors'
 * memory comes as data_ptr() integers, with the shape and dtype, from a caller that has
 * checked them (C-contiguous, float64 or float32, on the CPU, alive during the call):
 * a torch tensor has no buffer protocol, and `Tensor.numpy()` costs more than this whole pass.
 * Large batches take `run` (vectorised, threaded) instead. */

/* Element e of a float32 (f32) or float64 array at v, as a double; memcpy: v need not be
 * aligned (a tensor from `torch.frombuffer` may not be). */
static inline double kc_load(const void *v, Py_ssize_t e, int f32) {
    if (f32) {
        float x;
        memcpy(&x, (const char *)v + 4 * e, 4);
        return (double)x;
    }
    double x;
    memcpy(&x, (const char *)v + 8 * e, 8);
    return x;
}

static int kc_batch_shape(PyObject *shape, Py_ssize_t last, npy_intp *dims, int *nd, Py_ssize_t *rows) {
    if (!PyTuple_Check(shape) || PyTuple_GET_SIZE(shape) < 1 || PyTuple_GET_SIZE(shape) > 30) {
        PyErr_SetString(PyExc_ValueError, "fkgrad: bad shape");
        return -1;
    }
    *nd = (int)PyTuple_GET_SIZE(shape);
    *rows = 1;
    for (int a = 0; a < *nd; a++) {
        const Py_ssize_t d = PyLong_AsSsize_t(PyTuple_GET_ITEM(shape, a));
        if (d < 0) {
            if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "fkgrad: bad shape");
            return -1;
        }
        dims[a] = (npy_intp)d;
        if (a < *nd - 1) *rows *= d;
    }
    if (dims[*nd - 1] != last) {
        PyErr_SetString(PyExc_ValueError, "fkgrad: shape does not match the chain");
        return -1;
    }
    return 0;
}

/* The pass itself, on raw memory (also kinchain's C API, `_ckernels_api.h`): for q (rows x
 * dof, float32 if f32 else float64, C order, any alignment) writes the poses T (rows x 16, q's
 * dtype) of frame f and the record S (rows x (9 + 6 dof), float64) of, per configuration,
 * R_sf (row-major) and the world-aligned Jacobian J = [ω_i; ∂p/∂q_i] (6 x dof, row-major) of
 * kc_fk_jac. Returns -1, or the flat index of the first non-finite entry of q (then nothing
 * is written). The caller has checked f < c->k and 1 <= c->dof, c->n <= IK_MAX. */
static Py_ssize_t kc_fkgrad_raw(const void *cv, Py_ssize_t f, const void *qv, Py_ssize_t rows, int f32, void *tv,
                                double *sv) {
    const chain_t *c = (const chain_t *)cv;
    const Py_ssize_t dof = c->dof;
    for (Py_ssize_t e = 0; e < rows * dof; e++) { /* refuse non-finite q before any output */
        const double v = kc_load(qv, e, f32);
        if (!((v - v) == 0.0)) return e;
    }
    double qbuf[IK_MAX];
    for (Py_ssize_t r = 0; r < rows; r++) {
        for (Py_ssize_t j = 0; j < dof; j++) qbuf[j] = kc_load(qv, r * dof + j, f32);
        double *s = sv + r * (9 + 6 * dof), p[3];
        kc_fk_jac(c, f, qbuf, s, p, s + 9);
        double t[16];
        kc_pack(s, p, t);
        if (f32) {
            for (int a = 0; a < 16; a++) ((float *)tv)[16 * r + a] = (float)t[a];
        } else {
            memcpy((double *)tv + 16 * r, t, sizeof t);
        }
    }
    return -1;
}

/* The backward of kc_fkgrad_raw (also in the C API): ∂L/∂q (rows x dof, written to ov in the
 * dtype f32 says) for ∂L/∂T = G (rows x 16, that dtype, C order, at gv) and the record S.
 * With Ṙ = [ω_i] R and ṗ = ∂p/∂q_i: ∂L/∂q_i = J_iᵀ g, g = (A_21 - A_12, A_02 - A_20,
 * A_10 - A_01, G_03, G_13, G_23), A = G_R Rᵀ (G_R: the rotation block of G); accumulated in
 * double. */
static void kc_fkgrad_vjp_raw(Py_ssize_t dof, const double *sv, Py_ssize_t rows, const void *gv, int f32, void *ov) {
    const Py_ssize_t width = 9 + 6 * dof;
    for (Py_ssize_t r = 0; r < rows; r++) {
        double g[16];
        for (int a = 0; a < 16; a++) g[a] = kc_load(gv, 16 * r + a, f32);
        const double *R = sv + r * width, *J = R + 9;
        double A[3][3];
        for (int a = 0; a < 3; a++)
            for (int b = 0; b < 3; b++)
                A[a][b] = g[4 * a] * R[3 * b] + g[4 * a + 1] * R[3 * b + 1] + g[4 * a + 2] * R[3 * b + 2];
        const double v[6] = {A[2][1] - A[1][2], A[0][2] - A[2][0], A[1][0] - A[0][1], g[3], g[7], g[11]};
        for (Py_ssize_t j = 0; j < dof; j++) {
            double acc = 0.0;
            for (int a = 0; a < 6; a++) acc += J[a * dof + j] * v[a];
            if (f32) ((float *)ov)[dof * r + j] = (float)acc;
            else ((double *)ov)[dof * r + j] = acc;
        }
    }
}

/* The C API's chain look-up: the chain of capsule `cap` with its dof and frame count, or NULL
 * with a Python error set (the caller holds the GIL); NULL too (ValueError) for a chain that
 * the raw passes above do not take. */
static const void *kc_api_chain(PyObject *cap, Py_ssize_t *dof, Py_ssize_t *frames) {
    chain_t *c = (chain_t *)PyCapsule_GetPointer(cap, CAPSULE_NAME);
    if (!c) return NULL;
    if (c->dof < 1 || c->dof > IK_MAX || c->n > IK_MAX) {
        PyErr_SetString(PyExc_ValueError, "kinchain C API: chain outside the raw passes' limits");
        return NULL;
    }
    *dof = c->dof;
    *frames = c->k;
    return c;
}

#include "_ckernels_api.h"

static const kc_api_t kc_api = {KC_API_VERSION, sizeof(kc_api_t), kc_api_chain, kc_fkgrad_raw, kc_fkgrad_vjp_raw};

/* fkgrad(cap, frame, q_ptr, shape, f32) -> (T, rec), or the flat index (an int) of the first
 * non-finite entry of q (..., dof) = `shape`: poses T (..., 4, 4) of frame f as an ndarray of
 * q's dtype, and the private record rec = (S, f32, shape) that `fkgrad_vjp` contracts, S the
 * float64 array (rows, 9 + 6 dof) of kc_fkgrad_raw, in one pass. */
static PyObject *py_fkgrad(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError, "fkgrad expects 5 arguments");
        return NULL;
    }
    Py_ssize_t dof, frames;
    const void *c = kc_api_chain(args[0], &dof, &frames); /* the capsule and the passes' limits */
    if (!c) return NULL;
    const Py_ssize_t f = PyLong_AsSsize_t(args[1]);
    const void *qv = PyLong_AsVoidPtr(args[2]);
    const int f32 = PyObject_IsTrue(args[4]);
    if (PyErr_Occurred() || f32 < 0) return NULL;
    if (f < 0 || f >= frames) {
        PyErr_SetString(PyExc_ValueError, "fkgrad: bad frame");
        return NULL;
    }
    npy_intp dims[32];
    int nd;
    Py_ssize_t rows;
    if (kc_batch_shape(args[3], dof, dims, &nd, &rows) < 0) return NULL;
    if (rows > 0 && !qv) {
        PyErr_SetString(PyExc_ValueError, "fkgrad: null data");
        return NULL;
    }
    dims[nd - 1] = 4;
    dims[nd] = 4;
    npy_intp sdims[2] = {(npy_intp)rows, (npy_intp)(9 + 6 * dof)};
    PyObject *T = PyArray_SimpleNew(nd + 1, dims, f32 ? NPY_FLOAT : NPY_DOUBLE);
    if (!T) return NULL;
    PyObject *S = PyArray_SimpleNew(2, sdims, NPY_DOUBLE);
    if (!S) {
        Py_DECREF(T);
        return NULL;
    }
    const Py_ssize_t bad = kc_fkgrad_raw(c, f, qv, rows, f32, PyArray_DATA((PyArrayObject *)T),
                                         (double *)PyArray_DATA((PyArrayObject *)S));
    if (bad >= 0) {
        Py_DECREF(T);
        Py_DECREF(S);
        return PyLong_FromSsize_t(bad);
    }
    PyObject *rec = PyTuple_Pack(3, S, f32 ? Py_True : Py_False, args[3]);
    Py_DECREF(S);
    if (!rec) {
        Py_DECREF(T);
        return NULL;
    }
    PyObject *res = PyTuple_Pack(2, T, rec);
    Py_DECREF(T);
    Py_DECREF(rec);
    return res;
}

/* fkgrad_vjp(rec, g_ptr) -> ∂L/∂q as an ndarray of q's shape (..., dof) and dtype (G's), for
 * ∂L/∂T = G (rows x 4 x 4, C-contiguous, at g_ptr) and the record rec = (S, f32, shape) of
 * `fkgrad` (kc_fkgrad_vjp_raw). */
static PyObject *py_fkgrad_vjp(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2 || !PyTuple_CheckExact(args[0]) || PyTuple_GET_SIZE(args[0]) != 3 ||
        !PyArray_Check(PyTuple_GET_ITEM(args[0], 0))) {
        PyErr_SetString(PyExc_TypeError, "fkgrad_vjp expects (record, g_ptr)");
        return NULL;
    }
    PyArrayObject *Sa = (PyArrayObject *)PyTuple_GET_ITEM(args[0], 0);
    PyObject *shape = PyTuple_GET_ITEM(args[0], 2);
    const void *gv = PyLong_AsVoidPtr(args[1]);
    const int f32 = PyObject_IsTrue(PyTuple_GET_ITEM(args[0], 1));
    if (PyErr_Occurred() || f32 < 0) return NULL;
    if (PyArray_TYPE(Sa) != NPY_DOUBLE || PyArray_NDIM(Sa) != 2 || !PyArray_IS_C_CONTIGUOUS(Sa)) {
        PyErr_SetString(PyExc_ValueError, "fkgrad_vjp: bad record");
        return NULL;
    }
    const Py_ssize_t rows = PyArray_DIM(Sa, 0), width = PyArray_DIM(Sa, 1), dof = (width - 9) / 6;
    npy_intp dims[32];
    int nd;
    Py_ssize_t qrows;
    if (dof < 1 || width != 9 + 6 * dof || (rows > 0 && !gv)) {
        PyErr_SetString(PyExc_ValueError, "fkgrad_vjp: bad record or data");
        return NULL;
    }
    if (kc_batch_shape(shape, dof, dims, &nd, &qrows) < 0) return NULL;
    if (qrows != rows) {
        PyErr_SetString(PyExc_ValueError, "fkgrad_vjp: shape does not match the record");
        return NULL;
    }
    PyObject *out = PyArray_SimpleNew(nd, dims, f32 ? NPY_FLOAT : NPY_DOUBLE);
    if (!out) return NULL;
    kc_fkgrad_vjp_raw(dof, (const double *)PyArray_DATA(Sa), rows, gv, f32, PyArray_DATA((PyArrayObject *)out));
    return out;
}

#include "_ckernels_closed.h"

static PyMethodDef methods[] = {
    {"prepare", (PyCFunction)py_prepare, METH_O, "prepare(params) -> chain capsule"},
    {"run", (PyCFunction)(void (*)(void))py_run, METH_FASTCALL,
     "run(chain, mode, frame, q, out, i0, i1) -> -1 or index of a non-finite q entry"},
    {"one", (PyCFunction)(void (*)(void))py_one, METH_FASTCALL,
     "one(chain, mode, frame, q) -> the result for one configuration, or None"},
    {"ik", (PyCFunction)(void (*)(void))py_ik, METH_FASTCALL,
     "ik(chain, frame, posonly, targets, q0, restarts, lo, hi, per, tolp, tolr, max_iter, q_out, "
     "res_out, i0, i1) -> None (Levenberg-Marquardt inverse kinematics per row)"},
    {"ik_null", (PyCFunction)(void (*)(void))py_ik_null, METH_FASTCALL,
     "ik_null(chain, frame, posonly, targets, q, qref, lo, hi, per, tolp, tolr, gain, iters, res_out, "
     "i0, i1) -> None (null-space phase of the inverse kinematics per row; q updated in place)"},
    {"posevjp", (PyCFunction)(void (*)(void))py_posevjp, METH_FASTCALL,
     "posevjp(J, T, G, out) -> None: backward of poses, J_iᵀ g per configuration"},
    {"fkgrad", (PyCFunction)(void (*)(void))py_fkgrad, METH_FASTCALL,
     "fkgrad(chain, frame, q_ptr, shape, f32) -> (T, record) or the flat index of a non-finite q entry: "
     "poses and the record of their backward"},
    {"fkgrad_vjp", (PyCFunction)(void (*)(void))py_fkgrad_vjp, METH_FASTCALL,
     "fkgrad_vjp(record, g_ptr) -> dL/dq of q's shape: the backward of fkgrad's poses for dL/dT = G"},
    {"closed6", (PyCFunction)(void (*)(void))py_closed6, METH_FASTCALL,
     "closed6(geom, targets, chain or None, frame, iters, rtol, tol, dup, q_out, keep_out, marg_out, pe_out, "
     "re_out, i0, i1) -> None (closed-form 6R IK candidates per row, refined and de-duplicated with a chain)"},
    {"closed6_gather", (PyCFunction)(void (*)(void))py_closed6_gather, METH_FASTCALL,
     "closed6_gather(q, keep, marg, pe, re, ref, lo, hi, sing_tol, count, kmax, Q, F, Br, PE, RE, i0, i1) -> None "
     "(closed6's kept solutions wrapped into the limits, sorted and padded; kmax 0: the counts only)"},
    {"closed6_cal", (PyCFunction)(void (*)(void))py_closed6_cal, METH_FASTCALL,
     "closed6_cal(geom, targets, chain, frame, params, seeds, shifts, ref, lo, hi, per, q_out, keep_out, marg_out, "
     "pe_out, re_out, i0, i1) -> None (a near-class 6R: idealised candidates, self-motion and numerical seeds, "
     "refined on the chain, filtered and de-duplicated per row)"},
    {"srs7", (PyCFunction)(void (*)(void))py_srs7, METH_FASTCALL,
     "srs7(geom, targets, psi, chain, frame, params, shifts, q_out, keep_out, marg_out, pe_out, re_out, i0, i1) "
     "-> None (S-R-S 7R closed-form IK at an arm angle per row, refined, filtered and de-duplicated)"},
    {"jderiv", (PyCFunction)(void (*)(void))py_jderiv, METH_FASTCALL,
     "jderiv(J, T, qd or None, kind, out) -> None: kinematic Hessian or J̇ from the space Jacobian"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef moddef = {
    PyModuleDef_HEAD_INIT, "_ckernels",
    "Compiled batched FK and Jacobian kernels (internal; use kinchain.Chain).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__ckernels(void) {
    import_array();
    kc_pick();
    PyObject *m = PyModule_Create(&moddef);
    if (m && PyModule_AddStringConstant(m, "ISA", kc_isa) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    /* the C API (`_ckernels_api.h`) for kinchain's optional torch extension */
    PyObject *api = m ? PyCapsule_New((void *)&kc_api, KC_API_CAPSULE, NULL) : NULL;
    if (m && (!api || PyModule_AddObject(m, "_C_API", api) < 0)) {
        Py_XDECREF(api);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
