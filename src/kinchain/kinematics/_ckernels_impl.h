/* Kernel bodies of _ckernels.c, included once per instruction set with KC(name) adding a
 * suffix to every name (see the dispatch in _ckernels.c). Not a public header. */

/* ------------------------------------------------------------------ sin and cos */
/* Minimax kernels on [-π/4, π/4] (coefficients of the fdlibm kernels, error < 1 ulp). */
#if defined(_OPENMP) || defined(KC_OMP_SIMD)
#define KC_SIMD _Pragma("omp simd")
#else
#define KC_SIMD
#endif

#define KC_INLINE static inline __attribute__((always_inline))

KC_INLINE double KC(kc_sin_kernel)(double x, double z) {
    const double S1 = -1.66666666666666324348e-01, S2 = 8.33333333332248946124e-03,
                 S3 = -1.98412698298579493134e-04, S4 = 2.75573137070700676789e-06,
                 S5 = -2.50507602534068634195e-08, S6 = 1.58969099521155010221e-10;
    double r = S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)));
    return x + (z * x) * (S1 + z * r);
}

KC_INLINE double KC(kc_cos_kernel)(double z) {
    const double C1 = 4.16666666666666019037e-02, C2 = -1.38888888888741095749e-03,
                 C3 = 2.48015872894767294178e-05, C4 = -2.75573143513906633035e-07,
                 C5 = 2.08757232129817482790e-09, C6 = -1.13596475577881948265e-11;
    double r = z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * C6)))));
    double hz = 0.5 * z;
    double w = 1.0 - hz;
    return w + (((1.0 - w) - hz) + z * r);
}

/* s[i], c[i] = sin, cos of th[i] for i < len; |th| > BIG_ANGLE are redone with libm. */
KC_INLINE void KC(kc_sincos)(const double *restrict th, double *restrict s, double *restrict c,
                      Py_ssize_t len) {
    int big = 0;
    for (Py_ssize_t i = 0; i < len; i++) {
        double x = th[i];
        int ok = fabs(x) <= BIG_ANGLE;
        double kd = (x * TWO_OVER_PI + ROUND_MAGIC) - ROUND_MAGIC;
        kd = ok ? kd : 0.0; /* keeps the int conversion in range; redone below */
        double r = ((x - kd * PIO2_1) - kd * PIO2_2) - kd * PIO2_3;
        double z = r * r;
        double sr = KC(kc_sin_kernel)(r, z), cr = KC(kc_cos_kernel)(z);
        int qk = (int)kd;
        int odd = qk & 1;
        double sv = odd ? cr : sr;
        double cv = odd ? sr : cr;
        double ss = (double)(1 - (qk & 2));       /* +1 or -1 */
        double cs = (double)(1 - ((qk + 1) & 2));
        s[i] = ss * sv;
        c[i] = cs * cv;
        big |= !ok;
    }
    if (big) {
        for (Py_ssize_t i = 0; i < len; i++) {
            if (!(fabs(th[i]) <= BIG_ANGLE)) {
                s[i] = sin(th[i]);
                c[i] = cos(th[i]);
            }
        }
    }
}

/* ------------------------------------------------------------------ chunk kernels */
/* A (12 x CH, SoA) <- A * X (or X itself when first), then the joint motion Z(θ). When
 * jcol is given, the joint's space-Jacobian column (taken before Z) goes to jcol (6 x CH). */
KC_INLINE void KC(kc_joint)(double *restrict Am, const double *restrict X, int first, int rot,
                     double tr, const double *restrict s, const double *restrict c,
                     const double *restrict th, double *restrict jcol, int dojac,
                     Py_ssize_t cb, Py_ssize_t CH) {
    const double x0 = X[0], x1 = X[1], x2 = X[2], x3 = X[3], x4 = X[4], x5 = X[5], x6 = X[6],
                 x7 = X[7], x8 = X[8], x9 = X[9], x10 = X[10], x11 = X[11];
    double *restrict a0 = Am, *restrict a1 = Am + CH, *restrict a2 = Am + 2 * CH,
                     *restrict a3 = Am + 3 * CH, *restrict a4 = Am + 4 * CH,
                     *restrict a5 = Am + 5 * CH, *restrict a6 = Am + 6 * CH,
                     *restrict a7 = Am + 7 * CH, *restrict a8 = Am + 8 * CH,
                     *restrict a9 = Am + 9 * CH, *restrict a10 = Am + 10 * CH,
                     *restrict a11 = Am + 11 * CH;
    KC_SIMD
    for (Py_ssize_t b = 0; b < cb; b++) {
        double r0, r1, r2, r3, r4, r5, r6, r7, r8, p0, p1, p2;
        if (first) {
            r0 = x0; r1 = x1; r2 = x2; r3 = x3; r4 = x4; r5 = x5; r6 = x6; r7 = x7; r8 = x8;
            p0 = x9; p1 = x10; p2 = x11;
        } else {
            double b0 = a0[b], b1 = a1[b], b2 = a2[b], b3 = a3[b], b4 = a4[b], b5 = a5[b],
                   b6 = a6[b], b7 = a7[b], b8 = a8[b];
            r0 = b0 * x0 + b1 * x3 + b2 * x6;
            r1 = b0 * x1 + b1 * x4 + b2 * x7;
            r2 = b0 * x2 + b1 * x5 + b2 * x8;
            r3 = b3 * x0 + b4 * x3 + b5 * x6;
            r4 = b3 * x1 + b4 * x4 + b5 * x7;
            r5 = b3 * x2 + b4 * x5 + b5 * x8;
            r6 = b6 * x0 + b7 * x3 + b8 * x6;
            r7 = b6 * x1 + b7 * x4 + b8 * x7;
            r8 = b6 * x2 + b7 * x5 + b8 * x8;
            p0 = b0 * x9 + b1 * x10 + b2 * x11 + a9[b];
            p1 = b3 * x9 + b4 * x10 + b5 * x11 + a10[b];
            p2 = b6 * x9 + b7 * x10 + b8 * x11 + a11[b];
        }
        if (dojac) { /* ω = rot ? z : 0; v = rot ? p × z + tr z : z */
            double v0 = p1 * r8 - p2 * r5, v1 = p2 * r2 - p0 * r8, v2 = p0 * r5 - p1 * r2;
            jcol[b] = rot * r2;
            jcol[CH + b] = rot * r5;
            jcol[2 * CH + b] = rot * r8;
            jcol[3 * CH + b] = rot * v0 + tr * r2;
            jcol[4 * CH + b] = rot * v1 + tr * r5;
            jcol[5 * CH + b] = rot * v2 + tr * r8;
        }
        double t = tr * th[b];
        p0 += t * r2;
        p1 += t * r5;
        p2 += t * r8;
        if (rot) {
            double sv = s[b], cv = c[b], u;
            u = r0; r0 = cv * u + sv * r1; r1 = cv * r1 - sv * u;
            u = r3; r3 = cv * u + sv * r4; r4 = cv * r4 - sv * u;
            u = r6; r6 = cv * u + sv * r7; r7 = cv * r7 - sv * u;
        }
        a0[b] = r0; a1[b] = r1; a2[b] = r2; a3[b] = r3; a4[b] = r4; a5[b] = r5;
        a6[b] = r6; a7[b] = r7; a8[b] = r8; a9[b] = p0; a10[b] = p1; a11[b] = p2;
    }
}

/* out rows (stride `stride` elements per configuration, first element at offset `o`) <-
 * the 4x4 of A * D (A = identity when Am is NULL). */
#define KC_EMIT_BODY(T)                                                                     \
    for (Py_ssize_t b = 0; b < cb; b++) {                                                   \
        T *restrict o_ = out + b * stride + o;                                              \
        double r0, r1, r2, r3, r4, r5, r6, r7, r8, p0, p1, p2;                              \
        if (Am) {                                                                           \
            double b0 = Am[b], b1 = Am[CH + b], b2 = Am[2 * CH + b], b3 = Am[3 * CH + b],   \
                   b4 = Am[4 * CH + b], b5 = Am[5 * CH + b], b6 = Am[6 * CH + b],           \
                   b7 = Am[7 * CH + b], b8 = Am[8 * CH + b];                                \
            r0 = b0 * d[0] + b1 * d[3] + b2 * d[6];                                         \
            r1 = b0 * d[1] + b1 * d[4] + b2 * d[7];                                         \
            r2 = b0 * d[2] + b1 * d[5] + b2 * d[8];                                         \
            r3 = b3 * d[0] + b4 * d[3] + b5 * d[6];                                         \
            r4 = b3 * d[1] + b4 * d[4] + b5 * d[7];                                         \
            r5 = b3 * d[2] + b4 * d[5] + b5 * d[8];                                         \
            r6 = b6 * d[0] + b7 * d[3] + b8 * d[6];                                         \
            r7 = b6 * d[1] + b7 * d[4] + b8 * d[7];                                         \
            r8 = b6 * d[2] + b7 * d[5] + b8 * d[8];                                         \
            p0 = b0 * d[9] + b1 * d[10] + b2 * d[11] + Am[9 * CH + b];                      \
            p1 = b3 * d[9] + b4 * d[10] + b5 * d[11] + Am[10 * CH + b];                     \
            p2 = b6 * d[9] + b7 * d[10] + b8 * d[11] + Am[11 * CH + b];                     \
        } else {                                                                            \
            r0 = d[0]; r1 = d[1]; r2 = d[2]; r3 = d[3]; r4 = d[4]; r5 = d[5];               \
            r6 = d[6]; r7 = d[7]; r8 = d[8]; p0 = d[9]; p1 = d[10]; p2 = d[11];             \
        }                                                                                   \
        o_[0] = (T)r0; o_[1] = (T)r1; o_[2] = (T)r2; o_[3] = (T)p0;                         \
        o_[4] = (T)r3; o_[5] = (T)r4; o_[6] = (T)r5; o_[7] = (T)p1;                         \
        o_[8] = (T)r6; o_[9] = (T)r7; o_[10] = (T)r8; o_[11] = (T)p2;                       \
        o_[12] = 0; o_[13] = 0; o_[14] = 0; o_[15] = 1;                                     \
    }

KC_INLINE void KC(kc_emit64)(const double *restrict Am, const double *restrict d, double *restrict out,
                      Py_ssize_t stride, Py_ssize_t o, Py_ssize_t cb, Py_ssize_t CH) {
    KC_EMIT_BODY(double)
}

KC_INLINE void KC(kc_emit32)(const double *restrict Am, const double *restrict d, float *restrict out,
                      Py_ssize_t stride, Py_ssize_t o, Py_ssize_t cb, Py_ssize_t CH) {
    KC_EMIT_BODY(float)
}

/* Jacobian column i (6 x CH SoA in jc) into out (..., 6, n). For the body Jacobian the
 * column is first mapped by Ad(T⁻¹), T = (R, p) the frame's pose in Tm (12 x CH); for the
 * world-aligned one (`world`) only its linear part is moved to the frame's origin p. */
#define KC_JSTORE_BODY(T)                                                                   \
    for (Py_ssize_t b = 0; b < cb; b++) {                                                   \
        double w0 = jc[b], w1 = jc[CH + b], w2 = jc[2 * CH + b];                            \
        double v0 = jc[3 * CH + b], v1 = jc[4 * CH + b], v2 = jc[5 * CH + b];               \
        if (Tm && world) { /* ṗ = v + ω × p: the velocity of the point at the origin */     \
            double q0 = Tm[9 * CH + b], q1 = Tm[10 * CH + b], q2 = Tm[11 * CH + b];         \
            v0 -= q1 * w2 - q2 * w1;                                                        \
            v1 -= q2 * w0 - q0 * w2;                                                        \
            v2 -= q0 * w1 - q1 * w0;                                                        \
        } else if (Tm) {                                                                    \
            double t0 = Tm[b], t1 = Tm[CH + b], t2 = Tm[2 * CH + b], t3 = Tm[3 * CH + b],   \
                   t4 = Tm[4 * CH + b], t5 = Tm[5 * CH + b], t6 = Tm[6 * CH + b],           \
                   t7 = Tm[7 * CH + b], t8 = Tm[8 * CH + b];                                \
            double q0 = Tm[9 * CH + b], q1 = Tm[10 * CH + b], q2 = Tm[11 * CH + b];         \
            double u0 = v0 - (q1 * w2 - q2 * w1), u1 = v1 - (q2 * w0 - q0 * w2),            \
                   u2 = v2 - (q0 * w1 - q1 * w0);                                           \
            double e0 = t0 * w0 + t3 * w1 + t6 * w2, e1 = t1 * w0 + t4 * w1 + t7 * w2,      \
                   e2 = t2 * w0 + t5 * w1 + t8 * w2;                                        \
            v0 = t0 * u0 + t3 * u1 + t6 * u2;                                               \
            v1 = t1 * u0 + t4 * u1 + t7 * u2;                                               \
            v2 = t2 * u0 + t5 * u1 + t8 * u2;                                               \
            w0 = e0; w1 = e1; w2 = e2;                                                      \
        }                                                                                   \
        T *restrict o_ = out + b * 6 * n + i;                                               \
        o_[0] = (T)w0; o_[n] = (T)w1; o_[2 * n] = (T)w2;                                    \
        o_[3 * n] = (T)v0; o_[4 * n] = (T)v1; o_[5 * n] = (T)v2;                            \
    }

KC_INLINE void KC(kc_jstore64)(const double *restrict jc, const double *restrict Tm, int world,
                        double *restrict out, Py_ssize_t n, Py_ssize_t i, Py_ssize_t cb,
                        Py_ssize_t CH) {
    KC_JSTORE_BODY(double)
}

KC_INLINE void KC(kc_jstore32)(const double *restrict jc, const double *restrict Tm, int world,
                        float *restrict out, Py_ssize_t n, Py_ssize_t i, Py_ssize_t cb,
                        Py_ssize_t CH) {
    KC_JSTORE_BODY(float)
}

/* The work of one call on rows [i0, i1). Returns -1, or the flat index into q of the first
 * non-finite entry. */
KC_INLINE Py_ssize_t KC(kc_run_impl)(const chain_t *c, const void *qv, int f32, void *outv, Py_ssize_t i0,
                         Py_ssize_t i1, int mode, Py_ssize_t frame, double *work, Py_ssize_t CH) {
    const Py_ssize_t n = c->n, dof = c->dof, k = c->k;
    const Py_ssize_t m = (mode == MODE_FK || mode == MODE_JW) ? c->fm[frame] : n;
    double *Am = work;
    double *th = Am + 12 * CH, *sn = th + n * CH, *cs = sn + n * CH, *jc = cs + n * CH;
    double *Tm = jc + 6 * CH, *Js = Tm + 12 * CH;
    const double *q64 = (const double *)qv;
    const float *q32 = (const float *)qv;
    for (Py_ssize_t b0 = i0; b0 < i1; b0 += CH) {
        const Py_ssize_t cb = (i1 - b0 < CH) ? i1 - b0 : CH;
        /* joint values θ and the finiteness check of q */
        int bad = 0;
        const Py_ssize_t base = b0 * dof;
        if (!c->coupled) {
            for (Py_ssize_t j = 0; j < m; j++) {
                double *restrict tj = th + j * CH;
                if (f32)
                    for (Py_ssize_t b = 0; b < cb; b++) tj[b] = (double)q32[base + b * dof + j];
                else
                    for (Py_ssize_t b = 0; b < cb; b++) tj[b] = q64[base + b * dof + j];
            }
        } else {
            for (Py_ssize_t j = 0; j < m; j++) {
                double *restrict tj = th + j * CH;
                const double *Aj = c->A + j * dof;
                for (Py_ssize_t b = 0; b < cb; b++) tj[b] = c->off[j];
                for (Py_ssize_t kk = 0; kk < dof; kk++) {
                    double a = Aj[kk];
                    if (a == 0.0) continue;
                    if (f32)
                        for (Py_ssize_t b = 0; b < cb; b++)
                            tj[b] += a * (double)q32[base + b * dof + kk];
                    else
                        for (Py_ssize_t b = 0; b < cb; b++) tj[b] += a * q64[base + b * dof + kk];
                }
            }
        }
        const Py_ssize_t cnt = cb * dof;
        if (f32)
            for (Py_ssize_t e = 0; e < cnt; e++) bad |= ((q32[base + e] - q32[base + e]) != 0.0f);
        else
            for (Py_ssize_t e = 0; e < cnt; e++) bad |= ((q64[base + e] - q64[base + e]) != 0.0);
        if (bad) {
            for (Py_ssize_t e = 0; e < cnt; e++) {
                double x = f32 ? (double)q32[base + e] : q64[base + e];
                if (!isfinite(x)) return base + e;
            }
        }
        /* sin and cos of every joint value of the chunk (CH-strided rows, cb used) */
        for (Py_ssize_t j = 0; j < m; j++) KC(kc_sincos)(th + j * CH, sn + j * CH, cs + j * CH, cb);
        /* frames fixed to the base (mode all) */
        if (mode == MODE_ALL) {
            for (Py_ssize_t f = 0; f < k && c->fm[f] == 0; f++) {
                if (f32) KC(kc_emit32)(NULL, c->D + 12 * f, (float *)outv, 16 * k, b0 * 16 * k + 16 * f, cb, CH);
                else KC(kc_emit64)(NULL, c->D + 12 * f, (double *)outv, 16 * k, b0 * 16 * k + 16 * f, cb, CH);
            }
        }
        if (mode == MODE_FK && m == 0) {
            const double *d = c->D + 12 * frame;
            if (f32) KC(kc_emit32)(NULL, d, (float *)outv, 16, b0 * 16, cb, CH);
            else KC(kc_emit64)(NULL, d, (double *)outv, 16, b0 * 16, cb, CH);
            continue;
        }
        Py_ssize_t f = 0;
        while (mode == MODE_ALL && f < k && c->fm[f] == 0) f++;
        /* space Jacobian of an uncoupled chain: each column goes straight to the output;
         * otherwise the columns wait in Js for Ad(T⁻¹) and/or the coupling */
        const int direct = mode == MODE_JS && !c->coupled;
        const int jac = mode == MODE_JS || mode == MODE_JB || mode == MODE_JW;
        const Py_ssize_t nc = c->coupled ? dof : n; /* output columns of a Jacobian */
        for (Py_ssize_t i = 0; i < m; i++) {
            double *col = direct ? jc : jac ? Js + 6 * i * CH : NULL;
            const double *Xi = c->X + 12 * i, *si = sn + i * CH, *ci = cs + i * CH;
            const double *ti = th + i * CH, tri = c->tr[i];
            const int rot = c->rot[i] != 0.0, dj = col != NULL;
#define KC_J(FIRST, ROT, DJ) KC(kc_joint)(Am, Xi, FIRST, ROT, tri, si, ci, ti, col, DJ, cb, CH)
            if (i == 0) {
                if (rot) { if (dj) KC_J(1, 1, 1); else KC_J(1, 1, 0); }
                else { if (dj) KC_J(1, 0, 1); else KC_J(1, 0, 0); }
            } else {
                if (rot) { if (dj) KC_J(0, 1, 1); else KC_J(0, 1, 0); }
                else { if (dj) KC_J(0, 0, 1); else KC_J(0, 0, 0); }
            }
#undef KC_J
            if (direct) {
                if (f32) KC(kc_jstore32)(jc, NULL, 0, (float *)outv + b0 * 6 * n, n, i, cb, CH);
                else KC(kc_jstore64)(jc, NULL, 0, (double *)outv + b0 * 6 * n, n, i, cb, CH);
            }
            if (mode == MODE_ALL) {
                for (; f < k && c->fm[f] == i + 1; f++) {
                    if (f32) KC(kc_emit32)(Am, c->D + 12 * f, (float *)outv, 16 * k, b0 * 16 * k + 16 * f, cb, CH);
                    else KC(kc_emit64)(Am, c->D + 12 * f, (double *)outv, 16 * k, b0 * 16 * k + 16 * f, cb, CH);
                }
            }
        }
        if (mode == MODE_FK) {
            const double *d = c->D + 12 * frame;
            if (f32) KC(kc_emit32)(Am, d, (float *)outv, 16, b0 * 16, cb, CH);
            else KC(kc_emit64)(Am, d, (double *)outv, 16, b0 * 16, cb, CH);
        } else if (jac && !direct) {
            const double *Tp = NULL;
            if (mode == MODE_JB || mode == MODE_JW) { /* the frame's pose (R, p) = A * D into Tm, SoA */
                const double *d = c->D + 12 * (mode == MODE_JB ? k - 1 : frame);
                for (Py_ssize_t b = 0; b < cb; b++) {
                    for (int r = 0; r < 3; r++) {
                        if (m == 0) { /* a frame fixed to the base: A is the identity */
                            for (int cc = 0; cc < 3; cc++) Tm[(3 * r + cc) * CH + b] = d[3 * r + cc];
                            Tm[(9 + r) * CH + b] = d[9 + r];
                            continue;
                        }
                        double a0 = Am[(3 * r) * CH + b], a1 = Am[(3 * r + 1) * CH + b],
                               a2 = Am[(3 * r + 2) * CH + b];
                        for (int cc = 0; cc < 3; cc++)
                            Tm[(3 * r + cc) * CH + b] = a0 * d[cc] + a1 * d[3 + cc] + a2 * d[6 + cc];
                        Tm[(9 + r) * CH + b] = a0 * d[9] + a1 * d[10] + a2 * d[11] + Am[(9 + r) * CH + b];
                    }
                }
                Tp = Tm;
            }
            for (Py_ssize_t i = m; i < n; i++) /* joints after the frame (world): zero columns */
                for (Py_ssize_t e = 0; e < 6 * CH; e++) Js[6 * i * CH + e] = 0.0;
            for (Py_ssize_t cc = 0; cc < nc; cc++) {
                const double *src = Js + 6 * cc * CH;
                if (c->coupled) { /* column cc of J_θ @ coupling, joints in order */
                    for (int r = 0; r < 6; r++)
                        for (Py_ssize_t b = 0; b < cb; b++) jc[r * CH + b] = 0.0;
                    for (Py_ssize_t i = 0; i < n; i++) {
                        const double a = c->A[i * dof + cc];
                        if (a == 0.0) continue;
                        const double *Ji = Js + 6 * i * CH;
                        for (int r = 0; r < 6; r++)
                            for (Py_ssize_t b = 0; b < cb; b++) jc[r * CH + b] += a * Ji[r * CH + b];
                    }
                    src = jc;
                }
                if (f32) KC(kc_jstore32)(src, Tp, mode == MODE_JW, (float *)outv + b0 * 6 * nc, nc, cc, cb, CH);
                else KC(kc_jstore64)(src, Tp, mode == MODE_JW, (double *)outv + b0 * 6 * nc, nc, cc, cb, CH);
            }
        }
    }
    return -1;
}

