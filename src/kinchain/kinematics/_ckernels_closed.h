/* Closed-form inverse kinematics of the pose classes of kinchain/kinematics/ik_closed.py, one
 * target at a time: the Paden–Kahan subproblem chain of `_solve_wrist6` / `_solve_parallel6` /
 * `_solve_srs` (the numpy reference, whose docstrings give the method and its sources), then
 * the refinement of `_refine` and the de-duplication of `_dedupe` (`closed6`: exact 6R classes;
 * `closed6_cal`: 6R chains near a class, with `_wrist_seeds` and `_numeric_seeds` first; `srs7`:
 * S-R-S chains, the arm angle a seventh equation of the refinement), and the 2π copies and
 * sorting of `_gather` (`closed6_gather`). Every step follows the numpy code operation by
 * operation (same formulas, same order of the roots, slots and candidate columns), so that the
 * two agree to rounding; included by _ckernels.c (kc_ik_one, kc_ik_eval, kc_fk_jac and
 * kc_chol_solve come from there). */

#define CF_PI 3.14159265358979323846
#define CF_WORK ((12 + 3 * IK_MAX + 6) * 8) /* kc_run's FK scratch for 8 configurations */
#define CF_TWO_PI 6.28318530717958647692

/* the constants of ik_closed.py (passed in by the caller where they are tunable) */
typedef struct {
    double W[21], P[21], a[3], b[3]; /* axis directions and points (idealised; 6 or 7), point_a, point_b */
    double Minv[12];                 /* the home pose's inverse: R (row-major), p */
    int kind;                        /* 0: spherical wrist, 1: three parallel axes, 2: S-R-S */
    int arm;                         /* 0 "2 ∥ 3", 1 "1 ∥ 2", 2 "1 ∩ 2", 3 "2 ∩ 3" */
    double slack;                    /* ROOT_SLACK */
} cf_geom;

static inline double cf_dot(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

static inline void cf_cross(const double *a, const double *b, double *o) {
    const double o0 = a[1] * b[2] - a[2] * b[1], o1 = a[2] * b[0] - a[0] * b[2], o2 = a[0] * b[1] - a[1] * b[0];
    o[0] = o0; o[1] = o1; o[2] = o2;
}

static inline void cf_sub(const double *a, const double *b, double *o) {
    o[0] = a[0] - b[0]; o[1] = a[1] - b[1]; o[2] = a[2] - b[2];
}

/* Rodrigues (as _rotate): v c + (k × v) s + k (k·v)(1 - c) */
static void cf_rotate(const double *k, double th, const double *v, double *o) {
    const double c = cos(th), s = sin(th), kv = cf_dot(k, v);
    double kx[3];
    cf_cross(k, v, kx);
    for (int i = 0; i < 3; i++) o[i] = v[i] * c + kx[i] * s + k[i] * (kv * (1.0 - c));
}

/* R(k, θ) = I + s K + (1 - c) K² (as _rotmat), row-major */
static void cf_rotmat(const double *k, double th, double *R) {
    const double K[9] = {0.0, -k[2], k[1], k[2], 0.0, -k[0], -k[1], k[0], 0.0};
    const double s = sin(th), c = cos(th);
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            double kk = 0.0;
            for (int l = 0; l < 3; l++) kk += K[3 * i + l] * K[3 * l + j];
            R[3 * i + j] = (i == j ? 1.0 : 0.0) + s * K[3 * i + j] + (1.0 - c) * kk;
        }
}

static void cf_mm(const double *A, const double *B, double *C) { /* C = A B (3 x 3) */
    double T[9];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) T[3 * i + j] = A[3 * i] * B[j] + A[3 * i + 1] * B[3 + j] + A[3 * i + 2] * B[6 + j];
    memcpy(C, T, sizeof T);
}

static void cf_mtm(const double *A, const double *B, double *C) { /* C = Aᵀ B */
    double T[9];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) T[3 * i + j] = A[i] * B[j] + A[3 + i] * B[3 + j] + A[6 + i] * B[6 + j];
    memcpy(C, T, sizeof T);
}

static void cf_mv(const double *A, const double *v, double *o) {
    const double o0 = cf_dot(A, v), o1 = cf_dot(A + 3, v), o2 = cf_dot(A + 6, v);
    o[0] = o0; o[1] = o1; o[2] = o2;
}

static void cf_mtv(const double *A, const double *v, double *o) {
    const double o0 = A[0] * v[0] + A[3] * v[1] + A[6] * v[2];
    const double o1 = A[1] * v[0] + A[4] * v[1] + A[7] * v[2];
    const double o2 = A[2] * v[0] + A[5] * v[1] + A[8] * v[2];
    o[0] = o0; o[1] = o1; o[2] = o2;
}

/* subproblem 1 (as _sp1) */
static double cf_sp1(const double *k, const double *p, const double *q) {
    double pq[3];
    cf_cross(p, q, pq);
    return atan2(cf_dot(k, pq), cf_dot(p, q) - cf_dot(k, p) * cf_dot(k, q));
}

/* the cosine equation h·R(k, θ) p = d (as _cos_eq): th[2], ok, margin */
static void cf_cos_eq(const cf_geom *g, const double *h, const double *k, const double *p, double d, int mirror,
                      double *th, int *ok, double *margin) {
    const double kp = cf_dot(k, p);
    double pk[3] = {p[0] - kp * k[0], p[1] - kp * k[1], p[2] - kp * k[2]}, kx[3];
    cf_cross(k, p, kx);
    const double a = cf_dot(h, pk), b = cf_dot(h, kx), c = d - cf_dot(h, k) * kp;
    const double A = hypot(a, b);
    double scale = sqrt(cf_dot(h, h) * cf_dot(p, p));
    if (!(scale >= 1e-300)) scale = 1e-300;
    const int flat = A <= 1e-12 * scale;
    const double ratio = c / (flat ? 1.0 : A);
    *ok = flat ? fabs(c) <= 1e-9 * scale : fabs(ratio) <= 1.0 + g->slack;
    const double r = fmin(fmax(ratio, -1.0), 1.0);
    const double phi = atan2(b, a);
    const int far = fabs(ratio) > 1.0 && mirror;
    const double sg = ratio > 0 ? 1.0 : (ratio < 0 ? -1.0 : 0.0);
    const double delta = acos(fmin(fmax(far ? 2.0 * sg - ratio : ratio, -1.0), 1.0));
    th[0] = flat ? 0.0 : phi + delta;
    th[1] = flat ? 0.0 : phi - delta;
    const double m = 1.0 - r * r;
    *margin = flat ? 0.0 : sqrt(m > 0.0 ? m : 0.0);
}

/* subproblem 3 (as _sp3): |R(k, θ)(x - P) + P - c| = δ */
static void cf_sp3(const cf_geom *g, const double *k, const double *P, const double *x, const double *c, double delta,
                   int mirror, double *th, int *ok, double *margin) {
    double p[3], q[3];
    cf_sub(x, P, p);
    cf_sub(c, P, q);
    cf_cos_eq(g, q, k, p, 0.5 * (cf_dot(p, p) + cf_dot(q, q) - delta * delta), mirror, th, ok, margin);
}

/* subproblem 2 (as _sp2): th1[i], th2[i] for the two roots i */
static void cf_sp2(const cf_geom *g, const double *k1, const double *k2, const double *p, const double *q,
                   double *th1, double *th2, int *ok, double *margin) {
    cf_cos_eq(g, k1, k2, p, cf_dot(k1, q), 1, th2, ok, margin);
    for (int i = 0; i < 2; i++) {
        double p2[3];
        cf_rotate(k2, th2[i], p, p2);
        th1[i] = cf_sp1(k1, p2, q);
    }
}

static void cf_perp(const double *v, double *o) { /* as _perp */
    int i = 0;
    double best = fabs(v[0]);
    for (int j = 1; j < 3; j++)
        if (fabs(v[j]) < best) { best = fabs(v[j]); i = j; }
    double e[3] = {0.0, 0.0, 0.0};
    e[i] = 1.0;
    cf_cross(v, e, o);
    const double n = sqrt(cf_dot(o, o));
    o[0] /= n; o[1] /= n; o[2] /= n;
}

/* joints 1-3 moving x0 to pt (as _position3): q[4][3] (slot 2 s + e), ok[4], ms[4], me[4] */
static void cf_position3(const cf_geom *g, const double *x0, const double *pt, double *q, int *ok, double *ms,
                         double *me) {
    const double *W = g->W, *P = g->P, *c12 = g->b;
    double d[3], x[3], c[3], y[3], u[3], v[3], th[2], t3[2], m1, m3;
    int ok1, ok3;
    if (g->arm == 0) { /* 2 ∥ 3 */
        const double *h = W + 3;
        cf_sub(pt, P, d);
        double e0[3];
        cf_sub(x0, P, e0);
        cf_cos_eq(g, h, W, d, cf_dot(h, e0), 1, th, &ok1, &m1);
        for (int s = 0; s < 2; s++) {
            cf_rotate(W, th[s], d, x);
            for (int i = 0; i < 3; i++) x[i] += P[i];
            cf_sub(x, P + 3, u);
            const double hu = cf_dot(u, h);
            for (int i = 0; i < 3; i++) c[i] = P[3 + i] + h[i] * hu;
            cf_sub(x, c, u);
            cf_sp3(g, W + 6, P + 6, x0, c, sqrt(cf_dot(u, u)), 1, t3, &ok3, &m3);
            for (int e = 0; e < 2; e++) {
                double x0p[3];
                cf_sub(x0, P + 6, x0p);
                cf_rotate(W + 6, t3[e], x0p, y);
                for (int i = 0; i < 3; i++) y[i] += P[6 + i];
                cf_sub(y, c, v);
                const int k = 2 * s + e;
                q[3 * k] = -th[s];
                q[3 * k + 1] = cf_sp1(W + 3, v, u);
                q[3 * k + 2] = t3[e];
                ok[k] = ok1 && ok3;
                ms[k] = m1;
                me[k] = m3;
            }
        }
    } else if (g->arm == 1) { /* 1 ∥ 2 */
        const double *h = W;
        double x0p[3], ptp[3];
        cf_sub(x0, P + 6, x0p);
        cf_sub(pt, P + 6, ptp);
        cf_cos_eq(g, h, W + 6, x0p, cf_dot(ptp, h), 1, t3, &ok3, &m3);
        cf_sub(pt, P, d);
        const double hd = cf_dot(d, h);
        for (int i = 0; i < 3; i++) c[i] = P[i] + h[i] * hd;
        cf_sub(pt, c, v);
        const double dist = sqrt(cf_dot(v, v));
        for (int s = 0; s < 2; s++) {
            cf_rotate(W + 6, t3[s], x0p, y);
            for (int i = 0; i < 3; i++) y[i] += P[6 + i];
            double t2[2], m2, yp[3], z[3];
            int ok2;
            cf_sp3(g, W + 3, P + 3, y, c, dist, 1, t2, &ok2, &m2);
            cf_sub(y, P + 3, yp);
            for (int e = 0; e < 2; e++) {
                cf_rotate(W + 3, t2[e], yp, z);
                for (int i = 0; i < 3; i++) z[i] += P[3 + i];
                cf_sub(z, c, u);
                const int k = 2 * s + e;
                q[3 * k] = cf_sp1(W, u, v);
                q[3 * k + 1] = t2[e];
                q[3 * k + 2] = t3[s];
                ok[k] = ok3 && ok2;
                ms[k] = m3;
                me[k] = m2;
            }
        }
    } else if (g->arm == 2) { /* 1 ∩ 2 */
        cf_sub(pt, c12, d);
        cf_sp3(g, W + 6, P + 6, x0, c12, sqrt(cf_dot(d, d)), 1, t3, &ok3, &m3);
        double x0p[3];
        cf_sub(x0, P + 6, x0p);
        for (int e = 0; e < 2; e++) {
            cf_rotate(W + 6, t3[e], x0p, y);
            for (int i = 0; i < 3; i++) y[i] += P[6 + i];
            cf_sub(y, c12, u);
            double t1[2], t2[2], m2;
            int ok2;
            cf_sp2(g, W, W + 3, u, d, t1, t2, &ok2, &m2);
            for (int s = 0; s < 2; s++) {
                const int k = 2 * s + e;
                q[3 * k] = t1[s];
                q[3 * k + 1] = t2[s];
                q[3 * k + 2] = t3[e];
                ok[k] = ok3 && ok2;
                ms[k] = m2;
                me[k] = m3;
            }
        }
    } else { /* 2 ∩ 3 */
        cf_sub(x0, c12, u);
        cf_sp3(g, W, P, pt, c12, sqrt(cf_dot(u, u)), 1, th, &ok1, &m1);
        cf_sub(pt, P, d);
        for (int s = 0; s < 2; s++) {
            cf_rotate(W, th[s], d, x);
            for (int i = 0; i < 3; i++) x[i] += P[i];
            cf_sub(x, c12, v);
            double t2[2], t3b[2], m2;
            int ok2;
            cf_sp2(g, W + 3, W + 6, u, v, t2, t3b, &ok2, &m2);
            for (int e = 0; e < 2; e++) {
                const int k = 2 * s + e;
                q[3 * k] = -th[s];
                q[3 * k + 1] = t2[e];
                q[3 * k + 2] = t3b[e];
                ok[k] = ok1 && ok2;
                ms[k] = m1;
                me[k] = m2;
            }
        }
    }
}

/* three rotations about intersecting axes W (3 x 3) giving R (as _orient3): q[2][3], ok, margin */
static void cf_orient3(const cf_geom *g, const double *W, const double *R, double *q, int *ok, double *m) {
    double t[3], a[2], b[2], v[3];
    cf_mv(R, W + 6, t);
    cf_sp2(g, W, W + 3, W + 6, t, a, b, ok, m);
    cf_perp(W + 6, v);
    for (int i = 0; i < 2; i++) {
        double R1[9], R0[9], M[9], rv[3];
        cf_rotmat(W + 3, -b[i], R1);
        cf_rotmat(W, -a[i], R0);
        cf_mm(R1, R0, M);
        cf_mm(M, R, M);
        cf_mv(M, v, rv);
        q[3 * i] = a[i];
        q[3 * i + 1] = b[i];
        q[3 * i + 2] = cf_sp1(W + 6, v, rv);
    }
}

/* G = T M⁻¹ as (R row-major, p) from a packed target (R row-major, p) */
static void cf_target(const cf_geom *g, const double *T, double *GR, double *Gp) {
    const double *MR = g->Minv, *Mp = g->Minv + 9;
    cf_mm(T, MR, GR);
    for (int i = 0; i < 3; i++) Gp[i] = T[3 * i] * Mp[0] + T[3 * i + 1] * Mp[1] + T[3 * i + 2] * Mp[2] + T[9 + i];
}

/* spherical wrist (as _solve_wrist6): q[8][6], ok[8], marg[8][3] */
static void cf_wrist6(const cf_geom *g, const double *GR, const double *Gp, double *q, int *ok, double *marg) {
    const double *W = g->W;
    double pt[3], q3[12], ms[4], me[4];
    int ok3[4];
    cf_mv(GR, g->a, pt);
    for (int i = 0; i < 3; i++) pt[i] += Gp[i];
    cf_position3(g, g->a, pt, q3, ok3, ms, me);
    for (int k = 0; k < 4; k++) {
        double R0[9], R1[9], R2[9], Rs[9], Rw[9], qw[6], mw;
        int okw;
        cf_rotmat(W, q3[3 * k], R0);
        cf_rotmat(W + 3, q3[3 * k + 1], R1);
        cf_rotmat(W + 6, q3[3 * k + 2], R2);
        cf_mm(R0, R1, Rs);
        cf_mm(Rs, R2, Rs);
        cf_mtm(Rs, GR, Rw);
        cf_orient3(g, W + 9, Rw, qw, &okw, &mw);
        for (int w = 0; w < 2; w++) {
            const int s = 2 * k + w;
            for (int j = 0; j < 3; j++) {
                q[6 * s + j] = q3[3 * k + j];
                q[6 * s + 3 + j] = qw[3 * w + j];
            }
            ok[s] = ok3[k] && okw;
            marg[3 * s] = ms[k];
            marg[3 * s + 1] = me[k];
            marg[3 * s + 2] = mw;
        }
    }
}

/* the rotation about the line (k, P) by θ: x ↦ R x + t (as _motion) */
static void cf_motion(const double *k, const double *P, double th, double *R, double *t) {
    double RP[3];
    cf_rotmat(k, th, R);
    cf_mv(R, P, RP);
    cf_sub(P, RP, t);
}

/* (R, t)⁻¹ composed on the right: (A, a) ← (A, a) (R, t)⁻¹ = (A Rᵀ, a - A Rᵀ t) */
static void cf_mul_inv(double *A, double *a, const double *R, const double *t) {
    double ARt[9], v[3];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) ARt[3 * i + j] = A[3 * i] * R[3 * j] + A[3 * i + 1] * R[3 * j + 1] + A[3 * i + 2] * R[3 * j + 2];
    /* the numpy reference forms the inverse first: (Rᵀ, -Rᵀ t), then the product */
    double Rtt[3];
    cf_mtv(R, t, Rtt);
    for (int i = 0; i < 3; i++) Rtt[i] = -Rtt[i];
    cf_mv(A, Rtt, v);
    for (int i = 0; i < 3; i++) a[i] = v[i] + a[i];
    memcpy(A, ARt, sizeof ARt);
}

/* three parallel axes (as _solve_parallel6): q[8][6], ok[8], marg[8][3] (slots 4 s + 2 e + w) */
static void cf_parallel6(const cf_geom *g, const double *GR, const double *Gp, double *q, int *ok, double *marg) {
    const double *W = g->W, *P = g->P, *u = g->a, *h = W + 3;
    double x[3], up[3], th[2], m1;
    int ok1;
    cf_mv(GR, u, x);
    for (int i = 0; i < 3; i++) x[i] = x[i] + Gp[i] - P[i];
    cf_sub(u, P, up);
    cf_cos_eq(g, h, W, x, cf_dot(h, up), 1, th, &ok1, &m1);
    double v4[3];
    cf_perp(W + 9, v4);
    double t21[3], t32[3];
    cf_sub(P + 6, P + 3, t21);
    cf_sub(P + 9, P + 6, t32);
    cf_cross(t21, h, t21);
    cf_cross(t32, h, t32);
    const double l2 = sqrt(cf_dot(t21, t21)), l3 = sqrt(cf_dot(t32, t32)), lmax = l2 > l3 ? l2 : l3;
    for (int s = 0; s < 2; s++) {
        double R1i[9], d1i[3], A[9], Ah[3], Gmp[3], t5[2], m5, AW5[3];
        int ok5;
        cf_motion(W, P, th[s], R1i, d1i);
        cf_mm(R1i, GR, A);
        cf_mv(A, W + 15, AW5);
        cf_cos_eq(g, h, W + 12, W + 15, cf_dot(h, AW5), 1, t5, &ok5, &m5);
        cf_mtv(A, h, Ah);
        cf_mv(R1i, Gp, Gmp);
        for (int i = 0; i < 3; i++) Gmp[i] += d1i[i];
        double AhW6[3];
        cf_cross(Ah, W + 15, AhW6);
        const int lost = sqrt(cf_dot(AhW6, AhW6)) < 1e-10;
        for (int w = 0; w < 2; w++) {
            double r5h[3], R5i[9], d5i[3], z[3];
            cf_rotate(W + 12, -t5[w], h, r5h);
            double t6 = cf_sp1(W + 15, Ah, r5h);
            cf_motion(W + 12, P + 12, -t5[w], R5i, d5i);
            cf_mv(R5i, P + 9, z);
            for (int i = 0; i < 3; i++) z[i] += d5i[i];
            if (lost) {
                double x0[3], c0[3], cp[3], dd[3], alt[2], mm;
                int oo;
                cf_mv(A, z, x0);
                for (int i = 0; i < 3; i++) x0[i] += Gmp[i];
                cf_sub(x0, P + 3, dd);
                const double hd = cf_dot(dd, h);
                for (int i = 0; i < 3; i++) c0[i] = P[3 + i] + h[i] * hd;
                cf_sub(c0, Gmp, dd);
                cf_mtv(A, dd, cp);
                cf_sp3(g, W + 15, P + 15, z, cp, lmax, 0, alt, &oo, &mm);
                t6 = -alt[0];
            }
            /* H = Gm e6⁻¹ e5⁻¹ (e2 e3 e4) */
            double HR[9], Hp[3], Rm[9], tm[3];
            memcpy(HR, A, sizeof HR);
            memcpy(Hp, Gmp, sizeof Hp);
            cf_motion(W + 15, P + 15, t6, Rm, tm);
            cf_mul_inv(HR, Hp, Rm, tm);
            cf_motion(W + 12, P + 12, t5[w], Rm, tm);
            cf_mul_inv(HR, Hp, Rm, tm);
            double xx[3], c[3], dd[3], t3[2], m3;
            int ok3;
            cf_mv(HR, P + 9, xx);
            for (int i = 0; i < 3; i++) xx[i] += Hp[i];
            cf_sub(xx, P + 3, dd);
            const double hd = cf_dot(dd, h);
            for (int i = 0; i < 3; i++) c[i] = P[3 + i] + h[i] * hd;
            cf_sub(xx, c, dd);
            cf_sp3(g, W + 6, P + 6, P + 9, c, sqrt(cf_dot(dd, dd)), 1, t3, &ok3, &m3);
            double p43[3];
            cf_sub(P + 9, P + 6, p43);
            for (int e = 0; e < 2; e++) {
                double y[3], yc[3], R2[9], R3[9], R23[9], M[9], rv[3];
                cf_rotate(W + 6, t3[e], p43, y);
                for (int i = 0; i < 3; i++) y[i] += P[6 + i];
                cf_sub(y, c, yc);
                const double t2 = cf_sp1(W + 3, yc, dd);
                cf_rotmat(W + 3, t2, R2);
                cf_rotmat(W + 6, t3[e], R3);
                cf_mm(R2, R3, R23);
                cf_mtm(R23, HR, M);
                cf_mv(M, v4, rv);
                const int k = 4 * s + 2 * e + w;
                q[6 * k] = -th[s];
                q[6 * k + 1] = t2;
                q[6 * k + 2] = t3[e];
                q[6 * k + 3] = cf_sp1(W + 9, v4, rv);
                q[6 * k + 4] = t5[w];
                q[6 * k + 5] = t6;
                ok[k] = ok1 && ok5 && ok3;
                marg[3 * k] = m1;
                marg[3 * k + 1] = m3;
                marg[3 * k + 2] = m5;
            }
        }
    }
}

static void cf_candidates(const cf_geom *g, const double *T, double *q, int *ok, double *marg) {
    double GR[9], Gp[3];
    cf_target(g, T, GR, Gp);
    if (g->kind == 0) cf_wrist6(g, GR, Gp, q, ok, marg);
    else cf_parallel6(g, GR, Gp, q, ok, marg);
}

/* The numpy `_refine`'s iteration (compiled=False) on one row from q: Δq = Jᵀ(JJᵀ + λI)⁻¹e,
 * λ = 0.1·½|e|² + 1e-15, every step taken, the best iterate kept (by |p_e| + |ω_e|). */
static void cf_refine_np(const ik_prob *Pr, const double *tgt, double *q, Py_ssize_t iters, double tol,
                         double *pe_out, double *re_out) {
    const Py_ssize_t dof = Pr->c->dof;
    double e[6], J[6 * IK_MAX], G[36], t[6], qb[IK_MAX], pe, re;
    double E = kc_ik_eval(Pr, tgt, q, e, J, &pe, &re);
    double bp = pe, br = re;
    memcpy(qb, q, sizeof(double) * (size_t)dof);
    for (Py_ssize_t it = 0; it < iters && (pe > tol || re > tol); it++) {
        const double lam = 0.1 * E + 1e-15;
        for (int a = 0; a < 6; a++) {
            t[a] = e[a];
            for (int b = 0; b <= a; b++) {
                double v = 0.0;
                for (Py_ssize_t j = 0; j < dof; j++) v += J[a * dof + j] * J[b * dof + j];
                G[a * 6 + b] = v + (a == b ? lam : 0.0);
            }
        }
        kc_chol_solve(G, t, 6);
        for (Py_ssize_t j = 0; j < dof; j++) {
            double v = 0.0;
            for (int a = 0; a < 6; a++) v += J[a * dof + j] * t[a];
            q[j] += v;
        }
        E = kc_ik_eval(Pr, tgt, q, e, J, &pe, &re);
        if (pe + re < bp + br) {
            bp = pe; br = re;
            memcpy(qb, q, sizeof(double) * (size_t)dof);
        }
    }
    memcpy(q, qb, sizeof(double) * (size_t)dof);
    *pe_out = bp;
    *re_out = br;
}

static double cf_wrap(double d) { /* as _wrapped_delta: mod(d + π, 2π) - π */
    double r = fmod(d + CF_PI, CF_TWO_PI);
    if (r < 0) r += CF_TWO_PI;
    return r - CF_PI;
}

/* `_dedupe`: of the kept columns (K x n joint vectors q), drop each that equals an earlier kept
 * one, every wrapped joint difference below dup. */
static void cf_dedupe(const double *q, double *keep, Py_ssize_t K, int n, double dup) {
    for (Py_ssize_t j = 1; j < K; j++) {
        if (keep[j] == 0.0) continue;
        for (Py_ssize_t i = 0; i < j; i++) {
            if (keep[i] == 0.0) continue;
            int same = 1; /* the largest wrapped difference below dup: every one below it */
            for (int l = 0; l < n && same; l++) same = fabs(cf_wrap(q[n * i + l] - q[n * j + l])) < dup;
            if (same) { keep[j] = 0.0; break; }
        }
    }
}

/* One target: candidates; with a chain (Pr) also refined (`_refine`: the compiled damped
 * iteration, then the numpy one for the rows left above `rtol`), filtered by `tol` and
 * de-duplicated (`_dedupe`). keep[k]: candidates only: ok and finite; else a kept solution. */
static void cf_one(const cf_geom *g, const ik_prob *Pr, const double *T, Py_ssize_t iters, double rtol, double tol,
                   double dup, double *q, double *keep, double *marg, double *pe, double *re) {
    int ok[8];
    cf_candidates(g, T, q, ok, marg);
    for (int k = 0; k < 8; k++) {
        int fin = 1;
        for (int j = 0; j < 6; j++) fin &= isfinite(q[6 * k + j]) != 0;
        ok[k] = ok[k] && fin;
        pe[k] = INFINITY;
        re[k] = INFINITY;
        keep[k] = ok[k] ? 1.0 : 0.0;
    }
    if (!Pr) return;
    /* an exact closed form's candidate is usually converged already: the poses of all the
     * candidates at once by the vectorised FK kernel (the residuals that kc_ik_one would find
     * first, without the Jacobian); the others are refined */
    double qq[48], Tf[128], work[CF_WORK];
    int rows[8], nr = 0;
    for (int k = 0; k < 8; k++)
        if (ok[k]) {
            memcpy(qq + 6 * nr, q + 6 * k, sizeof(double) * 6);
            rows[nr++] = k;
        }
    if (nr) kc_run(Pr->c, qq, 0, Tf, 0, nr, MODE_FK, Pr->f, work, nr);
    for (int r = 0; r < nr; r++) {
        const int k = rows[r];
        double res[5], qo[IK_MAX], Rf[9], ew[3], ep[3];
        const double *X = Tf + 16 * r;
        for (int a = 0; a < 3; a++) {
            Rf[3 * a] = X[4 * a]; Rf[3 * a + 1] = X[4 * a + 1]; Rf[3 * a + 2] = X[4 * a + 2];
            ep[a] = T[9 + a] - X[4 * a + 3];
        }
        kc_rotvec(T, Rf, ew);
        pe[k] = sqrt(ep[0] * ep[0] + ep[1] * ep[1] + ep[2] * ep[2]);
        re[k] = sqrt(ew[0] * ew[0] + ew[1] * ew[1] + ew[2] * ew[2]);
        if (pe[k] <= rtol && re[k] <= rtol) {
            keep[k] = pe[k] <= tol && re[k] <= tol ? 1.0 : 0.0;
            continue;
        }
        kc_ik_one(Pr, T, q + 6 * k, qo, res);
        memcpy(q + 6 * k, qo, sizeof(double) * 6);
        pe[k] = res[1];
        re[k] = res[2];
        if (pe[k] > rtol || re[k] > rtol) cf_refine_np(Pr, T, q + 6 * k, iters, rtol, pe + k, re + k);
        keep[k] = pe[k] <= tol && re[k] <= tol ? 1.0 : 0.0;
    }
    cf_dedupe(q, keep, 8, 6, dup);
}

/* The 6R geometry vector of `_geom6` (57 float64: W, P (6 x 3 each), point_a, point_b, M⁻¹ (12),
 * kind, arm, ROOT_SLACK) into g. */
static void cf_geom6_unpack(const double *gp, cf_geom *g) {
    memcpy(g->W, gp, sizeof(double) * 18);
    memcpy(g->P, gp + 18, sizeof(double) * 18);
    memcpy(g->a, gp + 36, sizeof g->a);
    memcpy(g->b, gp + 39, sizeof g->b);
    memcpy(g->Minv, gp + 42, sizeof g->Minv);
    g->kind = (int)gp[54];
    g->arm = (int)gp[55];
    g->slack = gp[56];
}

/* closed6(geom, targets, cap or None, frame, iters, rtol, tol, dup, q_out (B x 48), keep_out (B x 8),
 * marg_out (B x 24), pe_out (B x 8), re_out (B x 8), i0, i1); geom: W (18), P (18), point_a (3),
 * point_b (3), M⁻¹ (12: R row-major, p), kind, arm, ROOT_SLACK; targets B x 12 (R row-major, p). */
static PyObject *py_closed6(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 15) {
        PyErr_SetString(PyExc_TypeError, "closed6 expects 15 arguments");
        return NULL;
    }
    const int refine = args[2] != Py_None;
    ik_prob Pr;
    static const double zeros[6] = {0, 0, 0, 0, 0, 0};
    static const double ninf[6] = {-INFINITY, -INFINITY, -INFINITY, -INFINITY, -INFINITY, -INFINITY};
    static const double pinf[6] = {INFINITY, INFINITY, INFINITY, INFINITY, INFINITY, INFINITY};
    Py_ssize_t iters = PyLong_AsSsize_t(args[4]);
    const double rtol = PyFloat_AsDouble(args[5]), tol = PyFloat_AsDouble(args[6]), dup = PyFloat_AsDouble(args[7]);
    Py_ssize_t i0 = PyLong_AsSsize_t(args[13]), i1 = PyLong_AsSsize_t(args[14]);
    if (PyErr_Occurred()) return NULL;
    if (refine) {
        chain_t *c = (chain_t *)PyCapsule_GetPointer(args[2], CAPSULE_NAME);
        if (!c) return NULL;
        Pr.c = c;
        Pr.f = PyLong_AsSsize_t(args[3]);
        if (PyErr_Occurred()) return NULL;
        if (Pr.f < 0 || Pr.f >= c->k || c->dof != 6 || c->n != 6) {
            PyErr_SetString(PyExc_ValueError, "closed6: bad frame or not a 6-joint chain");
            return NULL;
        }
        Pr.posonly = 0;
        Pr.S = 0;
        Pr.max_iter = iters;
        Pr.lo = ninf; Pr.hi = pinf; Pr.per = zeros; Pr.restarts = zeros;
        Pr.tolp = rtol; Pr.tolr = rtol;
    }
    kc_buf b[7];
    const int idx[7] = {0, 1, 8, 9, 10, 11, 12};
    int bad = get_f64_bufs(args, idx, 7, ~0ul << 2, b);
    const int got = bad ? 0 : 7;
    if (!bad) {
        Py_ssize_t B = b[1].len / 8 / 12;
        if (b[0].len / 8 != 57 || b[2].len / 8 != B * 48 || b[3].len / 8 != B * 8 || b[4].len / 8 != B * 24 ||
            b[5].len / 8 != B * 8 || b[6].len / 8 != B * 8 || i0 < 0 || i1 < i0 || i1 > B)
            bad = 2;
    }
    if (bad) {
        for (int j = 0; j < got; j++) rel_buf(&b[j]);
        if (bad == 2) PyErr_SetString(PyExc_ValueError, "closed6: buffers do not match the range");
        return NULL;
    }
    const double *gp = (const double *)b[0].buf;
    cf_geom g;
    cf_geom6_unpack(gp, &g);
    const double *T = (const double *)b[1].buf;
    double *Q = (double *)b[2].buf, *K = (double *)b[3].buf, *M = (double *)b[4].buf;
    double *PE = (double *)b[5].buf, *RE = (double *)b[6].buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = i0; r < i1; r++)
        cf_one(&g, refine ? &Pr : NULL, T + 12 * r, iters, rtol, tol, dup, Q + 48 * r, K + 8 * r, M + 24 * r,
               PE + 8 * r, RE + 8 * r);
    Py_END_ALLOW_THREADS
    for (int j = 0; j < 7; j++) rel_buf(&b[j]);
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------------ calibrated (near-class) 6R */
/* One target of a chain near a class (`ik_all`'s path for `not cf.exact`, numpy: `_candidates`
 * on the idealised geometry, `_wrist_seeds`, `_numeric_seeds`, then `_assemble`'s refinement,
 * filtering and de-duplication): the K = 8 + 8·nshift + nseed candidate
 * columns in the numpy order, keep[k] the kept ones. Columns that are no candidate are not
 * written (keep 0). Pr: the refinement on the true chain (unbounded, `_refine`'s tolerance);
 * Pn: the numerical solver within the limits (`solve_ik`'s defaults, one seed per row). */
#define CF_KMAX 1024 /* candidate columns per target */

typedef struct {
    Py_ssize_t iters, nmax, nseed, nshift;
    double rtol, tol, dup, ntolp, ntolr, near_sing, near_num;
    const double *seeds, *shifts, *lo, *hi;
} cf_cal;

static void cf_refine_col(const ik_prob *Pr, const double *T, Py_ssize_t iters, double rtol, double *q, double *pe,
                          double *re) {
    double qo[IK_MAX], res[5];
    kc_ik_one(Pr, T, q, qo, res); /* `_refine`: the compiled damped iteration, unbounded */
    memcpy(q, qo, sizeof(double) * 6);
    *pe = res[1];
    *re = res[2];
    if (*pe > rtol || *re > rtol) cf_refine_np(Pr, T, q, iters, rtol, pe, re); /* then numpy's, no floor */
}

/* Three parallel axes near the wrist singularity (as `_parallel_wrist_seeds`): the seed of
 * candidate qk (slot k) with q6 + shift and joints 2, 3, 4 re-solved on the geometry g. */
static void cf_par_seed(const cf_geom *g, const double *GR, const double *Gp, const double *qk, int k, double shift,
                        double *out) {
    const double *W = g->W, *P = g->P, *h = W + 3;
    memcpy(out, qk, sizeof(double) * 6);
    out[5] += shift;
    double HR[9], Hp[3], R[9], t[3];
    cf_motion(W, P, -out[0], R, t); /* e1⁻¹ */
    cf_mm(R, GR, HR);
    cf_mv(R, Gp, Hp);
    for (int i = 0; i < 3; i++) Hp[i] += t[i];
    for (int j = 5; j >= 4; j--) { /* (HR, Hp) e6⁻¹ e5⁻¹ */
        double HRt[9], v[3];
        cf_motion(W + 3 * j, P + 3 * j, out[j], R, t);
        for (int a = 0; a < 3; a++)
            for (int b = 0; b < 3; b++)
                HRt[3 * a + b] = HR[3 * a] * R[3 * b] + HR[3 * a + 1] * R[3 * b + 1] + HR[3 * a + 2] * R[3 * b + 2];
        cf_mv(HRt, t, v);
        for (int i = 0; i < 3; i++) Hp[i] -= v[i];
        memcpy(HR, HRt, sizeof HR);
    }
    double x[3], c[3], dd[3], t3[2], m3, p43[3], y[3], yc[3], R2[9], R3[9], R23[9], M[9], v4[3], rv[3];
    int ok3;
    cf_mv(HR, P + 9, x);
    for (int i = 0; i < 3; i++) x[i] += Hp[i];
    cf_sub(x, P + 3, dd);
    const double hd = cf_dot(dd, h);
    for (int i = 0; i < 3; i++) c[i] = P[3 + i] + h[i] * hd;
    cf_sub(x, c, dd);
    cf_sp3(g, W + 6, P + 6, P + 9, c, sqrt(cf_dot(dd, dd)), 1, t3, &ok3, &m3);
    const double th3 = t3[(k >> 1) & 1]; /* the candidate's elbow root (slot 4 s + 2 e + w) */
    cf_sub(P + 9, P + 6, p43);
    cf_rotate(W + 6, th3, p43, y);
    for (int i = 0; i < 3; i++) y[i] += P[6 + i];
    cf_sub(y, c, yc);
    const double th2 = cf_sp1(W + 3, yc, dd);
    cf_rotmat(W + 3, th2, R2);
    cf_rotmat(W + 6, th3, R3);
    cf_mm(R2, R3, R23);
    cf_mtm(R23, HR, M);
    cf_perp(W + 9, v4);
    cf_mv(M, v4, rv);
    out[1] = th2;
    out[2] = th3;
    out[3] = cf_sp1(W + 9, v4, rv);
}

static void cf_cal_one(const cf_geom *g, const ik_prob *Pr, const ik_prob *Pn, const cf_cal *C, const double *T,
                       const double *ref, Py_ssize_t K, double *q, double *keep, double *marg, double *pe,
                       double *re) {
    int ok8[8];
    char ok[CF_KMAX];
    memset(ok, 0, (size_t)K);
    cf_candidates(g, T, q, ok8, marg);
    int any = 0, near = 0;
    for (int k = 0; k < 8; k++) {
        int fin = 1;
        for (int j = 0; j < 6; j++) fin &= isfinite(q[6 * k + j]) != 0;
        ok[k] = (char)(ok8[k] && fin);
        if (ok[k]) {
            any = 1;
            if (fmin(marg[3 * k], marg[3 * k + 1]) < C->near_num) near = 1;
        }
    }
    Py_ssize_t col = 8;
    if (g->kind == 0) { /* `_wrist_seeds`: along the wrist's self-motion (q4 + Δ, q6 ∓ Δ) */
        for (int k = 0; k < 8; k++) {
            if (ok[k] && marg[3 * k + 2] < C->near_sing) {
                double R[9], p[3], J[36];
                kc_fk_jac(Pr->c, Pr->f, q + 6 * k, R, p, J); /* rows ω: the axes' directions */
                const double d = J[3] * J[5] + J[6 + 3] * J[6 + 5] + J[12 + 3] * J[12 + 5];
                const double sg = d > 0 ? 1.0 : (d < 0 ? -1.0 : 0.0);
                for (Py_ssize_t m = 0; m < C->nshift; m++) {
                    const Py_ssize_t c = col + 8 * m + k; /* column % 8: its candidate's slot */
                    memcpy(q + 6 * c, q + 6 * k, sizeof(double) * 6);
                    q[6 * c + 3] += C->shifts[m];
                    q[6 * c + 5] -= sg * C->shifts[m];
                    memcpy(marg + 3 * c, marg + 3 * k, sizeof(double) * 3);
                    ok[c] = 1;
                }
            }
        }
        col += 8 * C->nshift;
    } else if (C->nshift) { /* three parallel axes: along the self-motion, every finite candidate */
        double GR[9], Gp[3];
        cf_target(g, T, GR, Gp);
        for (int k = 0; k < 8; k++) {
            int fin = 1;
            for (int j = 0; j < 6; j++) fin &= isfinite(q[6 * k + j]) != 0;
            if (!(fin && marg[3 * k + 2] < C->near_sing)) continue;
            for (Py_ssize_t m = 0; m < C->nshift; m++) {
                const Py_ssize_t c = col + 8 * m + k;
                cf_par_seed(g, GR, Gp, q + 6 * k, k, C->shifts[m], q + 6 * c);
                memcpy(marg + 3 * c, marg + 3 * k, sizeof(double) * 3);
                fin = 1;
                for (int j = 0; j < 6; j++) fin &= isfinite(q[6 * c + j]) != 0;
                ok[c] = (char)fin;
            }
        }
        col += 8 * C->nshift;
    }
    if (!any || near) { /* `_numeric_seeds`: q_ref (clipped), then the scrambled Halton seeds */
        for (Py_ssize_t s = 0; s < C->nseed; s++) {
            const Py_ssize_t c = col + s;
            double q0[6], res[5];
            for (int j = 0; j < 6; j++)
                q0[j] = s == 0 ? fmin(fmax(ref[j], C->lo[j]), C->hi[j]) : C->seeds[6 * s + j];
            kc_ik_one(Pn, T, q0, q + 6 * c, res);
            ok[c] = res[0] > 0.5;
            for (int a = 0; a < 3; a++) marg[3 * c + a] = INFINITY;
        }
    }
    for (Py_ssize_t k = 0; k < K; k++) {
        keep[k] = 0.0;
        if (!ok[k]) continue;
        cf_refine_col(Pr, T, C->iters, C->rtol, q + 6 * k, pe + k, re + k);
        keep[k] = pe[k] <= C->tol && re[k] <= C->tol ? 1.0 : 0.0;
    }
    cf_dedupe(q, keep, K, 6, C->dup);
}

/* closed6_cal(geom, targets, chain, frame, params, seeds, shifts, ref, lo, hi, per, q_out (B x K x 6),
 * keep_out (B x K), marg_out (B x K x 3), pe_out (B x K), re_out (B x K), i0, i1); params: iters,
 * rtol, tol, dup, numerical tol_position, tol_rotation, max_iter, NEAR_SINGULAR, NUMERIC_NEAR;
 * seeds (nseed x 6, row 0 replaced by each target's clipped ref), shifts (nshift); lo, hi, per (6):
 * the limits and periods of the numerical solver. All float64. */
static PyObject *py_closed6_cal(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 18) {
        PyErr_SetString(PyExc_TypeError, "closed6_cal expects 18 arguments");
        return NULL;
    }
    chain_t *c = (chain_t *)PyCapsule_GetPointer(args[2], CAPSULE_NAME);
    if (!c) return NULL;
    const Py_ssize_t f = PyLong_AsSsize_t(args[3]);
    const Py_ssize_t i0 = PyLong_AsSsize_t(args[16]), i1 = PyLong_AsSsize_t(args[17]);
    if (PyErr_Occurred()) return NULL;
    if (f < 0 || f >= c->k || c->dof != 6 || c->n != 6) {
        PyErr_SetString(PyExc_ValueError, "closed6_cal: bad frame or not a 6-joint chain");
        return NULL;
    }
    kc_buf b[14];
    const int idx[14] = {0, 1, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15};
    int bad = get_f64_bufs(args, idx, 14, ~0ul << 9, b);
    const int got = bad ? 0 : 14;
    Py_ssize_t B = 0, K = 0, nseed = 0, nshift = 0;
    if (!bad) {
        B = b[1].len / 8 / 12;
        nseed = b[3].len / 8 / 6;
        nshift = b[4].len / 8;
        K = 8 + 8 * nshift + nseed;
        if (b[0].len / 8 != 57 || b[2].len / 8 != 9 || b[5].len / 8 != B * 6 || b[6].len / 8 != 6 ||
            b[7].len / 8 != 6 || b[8].len / 8 != 6 || b[9].len / 8 != B * K * 6 || b[10].len / 8 != B * K ||
            b[11].len / 8 != B * K * 3 || b[12].len / 8 != B * K || b[13].len / 8 != B * K || i0 < 0 ||
            i1 < i0 || i1 > B || K > CF_KMAX)
            bad = 2;
    }
    if (bad) {
        for (int j = 0; j < got; j++) rel_buf(&b[j]);
        if (bad == 2) PyErr_SetString(PyExc_ValueError, "closed6_cal: buffers do not match the range");
        return NULL;
    }
    const double *gp = (const double *)b[0].buf, *pr = (const double *)b[2].buf;
    cf_geom g;
    cf_geom6_unpack(gp, &g);
    cf_cal C;
    C.iters = (Py_ssize_t)pr[0];
    C.rtol = pr[1];
    C.tol = pr[2];
    C.dup = pr[3];
    C.ntolp = pr[4];
    C.ntolr = pr[5];
    C.nmax = (Py_ssize_t)pr[6];
    C.near_sing = pr[7];
    C.near_num = pr[8];
    C.nseed = nseed;
    C.nshift = nshift;
    C.seeds = (const double *)b[3].buf;
    C.shifts = (const double *)b[4].buf;
    C.lo = (const double *)b[6].buf;
    C.hi = (const double *)b[7].buf;
    static const double zeros[6] = {0, 0, 0, 0, 0, 0};
    static const double ninf[6] = {-INFINITY, -INFINITY, -INFINITY, -INFINITY, -INFINITY, -INFINITY};
    static const double pinf[6] = {INFINITY, INFINITY, INFINITY, INFINITY, INFINITY, INFINITY};
    ik_prob Pr, Pn;
    Pr.c = c; Pr.f = f; Pr.posonly = 0; Pr.S = 0; Pr.max_iter = C.iters;
    Pr.lo = ninf; Pr.hi = pinf; Pr.per = zeros; Pr.restarts = zeros; Pr.tolp = C.rtol; Pr.tolr = C.rtol;
    Pn = Pr;
    Pn.max_iter = C.nmax; Pn.lo = C.lo; Pn.hi = C.hi; Pn.per = (const double *)b[8].buf;
    Pn.tolp = C.ntolp; Pn.tolr = C.ntolr;
    const double *T = (const double *)b[1].buf, *ref = (const double *)b[5].buf;
    double *Q = (double *)b[9].buf, *KP = (double *)b[10].buf, *M = (double *)b[11].buf;
    double *PE = (double *)b[12].buf, *RE = (double *)b[13].buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = i0; r < i1; r++)
        cf_cal_one(&g, &Pr, &Pn, &C, T + 12 * r, ref + 6 * r, K, Q + 6 * K * r, KP + K * r, M + 3 * K * r,
                   PE + K * r, RE + K * r);
    Py_END_ALLOW_THREADS
    for (int j = 0; j < 14; j++) rel_buf(&b[j]);
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------------ S-R-S 7R */
/* `_srs_frame`: u = unit(W_t - S), v1 = axis 1 made perpendicular to u (another direction where
 * u lies along axis 1) */
static void cf_srs_frame(const double *W0, const double *s, const double *wt, double *u, double *v1) {
    cf_sub(wt, s, u);
    double n = sqrt(cf_dot(u, u));
    for (int i = 0; i < 3; i++) u[i] /= n;
    double d = cf_dot(W0, u);
    for (int i = 0; i < 3; i++) v1[i] = W0[i] - d * u[i];
    if (sqrt(cf_dot(v1, v1)) < 1e-9) {
        double alt[3];
        cf_perp(W0, alt);
        d = cf_dot(alt, u);
        for (int i = 0; i < 3; i++) v1[i] = alt[i] - d * u[i];
    }
    n = sqrt(cf_dot(v1, v1));
    for (int i = 0; i < 3; i++) v1[i] /= n;
}

/* 7R S-R-S at arm angle psi (as _solve_srs): q[8][7], ok[8], marg[8][3], slots 4 s + 2 e + w */
static void cf_srs(const cf_geom *g, const double *GR, const double *Gp, double psi, double *q, int *ok,
                   double *marg) {
    const double *W = g->W, *P = g->P, *w = g->a, *s = g->b;
    double wt[3], d[3], t4[2], m4, E[3], e[3], u[3], v1[3], uv[3], nv[3], un[3], wP[3];
    int ok4;
    cf_mv(GR, w, wt);
    for (int i = 0; i < 3; i++) wt[i] += Gp[i];
    cf_sub(wt, s, d);
    cf_sp3(g, W + 9, P + 9, w, s, sqrt(cf_dot(d, d)), 1, t4, &ok4, &m4);
    cf_sub(s, P + 9, d);
    const double sw = cf_dot(d, W + 9);
    for (int i = 0; i < 3; i++) E[i] = P[9 + i] + W[9 + i] * sw; /* the foot of S on axis 4 */
    cf_sub(E, s, e);
    cf_srs_frame(W, s, wt, u, v1);
    cf_cross(u, v1, uv);
    const double cp = cos(psi), sp = sin(psi);
    for (int i = 0; i < 3; i++) nv[i] = cp * v1[i] + sp * uv[i];
    cf_cross(u, nv, un);
    cf_sub(w, P + 9, wP);
    for (int ei = 0; ei < 2; ei++) {
        double wp[3], xh[3], ep[3], eh[3], xe[3], Rt[9], qs[6], ms;
        int oks;
        cf_rotate(W + 9, t4[ei], wP, wp);
        for (int i = 0; i < 3; i++) wp[i] += P[9 + i];
        cf_sub(wp, s, xh);
        double n = sqrt(cf_dot(xh, xh));
        for (int i = 0; i < 3; i++) xh[i] /= n;
        double de = cf_dot(e, xh);
        for (int i = 0; i < 3; i++) ep[i] = e[i] - de * xh[i];
        if (sqrt(cf_dot(ep, ep)) < 1e-12) { /* elbow on the line S-W */
            double alt[3];
            cf_perp(W + 9, alt);
            de = cf_dot(alt, xh);
            for (int i = 0; i < 3; i++) ep[i] = alt[i] - de * xh[i];
        }
        n = sqrt(cf_dot(ep, ep));
        for (int i = 0; i < 3; i++) eh[i] = ep[i] / n;
        cf_cross(xh, eh, xe);
        /* Rt = Ft Fhᵀ, columns of Ft (u, n, u × n) and of Fh (xh, eh, xh × eh) */
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) Rt[3 * i + j] = u[i] * xh[j] + nv[i] * eh[j] + un[i] * xe[j];
        cf_orient3(g, W, Rt, qs, &oks, &ms);
        for (int si = 0; si < 2; si++) {
            double R0[9], R1[9], R2[9], R3[9], Rsh[9], Rw[9], qw[6], mw;
            int okw;
            cf_rotmat(W, qs[3 * si], R0);
            cf_rotmat(W + 3, qs[3 * si + 1], R1);
            cf_rotmat(W + 6, qs[3 * si + 2], R2);
            cf_rotmat(W + 9, t4[ei], R3);
            cf_mm(R0, R1, Rsh);
            cf_mm(Rsh, R2, Rsh);
            cf_mm(Rsh, R3, Rsh);
            cf_mtm(Rsh, GR, Rw);
            cf_orient3(g, W + 12, Rw, qw, &okw, &mw);
            for (int wi = 0; wi < 2; wi++) {
                const int k = 4 * si + 2 * ei + wi;
                for (int j = 0; j < 3; j++) {
                    q[7 * k + j] = qs[3 * si + j];
                    q[7 * k + 4 + j] = qw[3 * wi + j];
                }
                q[7 * k + 3] = t4[ei];
                ok[k] = ok4 && oks && okw;
                marg[3 * k] = ms;
                marg[3 * k + 1] = m4;
                marg[3 * k + 2] = mw;
            }
        }
    }
}

/* the arm angle of q (as `arm_angle`, on the geometry g) */
static double cf_arm_angle(const cf_geom *g, const double *q) {
    const double *W = g->W, *P = g->P, *w = g->a, *s = g->b;
    double d[3], E[3], R0[9], R1[9], R2[9], Rs[9], et[3], wp[3], wt[3], u[3], v1[3], v2[3];
    cf_sub(s, P + 9, d);
    const double sw = cf_dot(d, W + 9);
    for (int i = 0; i < 3; i++) E[i] = P[9 + i] + W[9 + i] * sw - s[i];
    cf_rotmat(W, q[0], R0);
    cf_rotmat(W + 3, q[1], R1);
    cf_rotmat(W + 6, q[2], R2);
    cf_mm(R0, R1, Rs);
    cf_mm(Rs, R2, Rs);
    cf_mv(Rs, E, et);
    cf_sub(w, P + 9, d);
    cf_rotate(W + 9, q[3], d, wp);
    for (int i = 0; i < 3; i++) wp[i] += P[9 + i] - s[i];
    cf_mv(Rs, wp, wt);
    for (int i = 0; i < 3; i++) wt[i] += s[i];
    cf_srs_frame(W, s, wt, u, v1);
    cf_cross(u, v1, v2);
    return atan2(cf_dot(et, v2), cf_dot(et, v1));
}

/* `_refine` with the arm angle as a seventh equation (psi NaN: none), on one row q (7): damped
 * Gauss–Newton, Δq = Jᵀ(JJᵀ + λI)⁻¹e, λ = 0.1·½|e|² + 1e-15, the arm angle's gradient by central
 * differences (h = 1e-6), every step taken, the best iterate kept; re: the rotation residual, or
 * the arm angle's where it is above tol. */
static void cf_refine_srs(const ik_prob *Pr, const cf_geom *g, const double *tgt, double *q, double psi,
                          Py_ssize_t iters, double tol, double *pe_out, double *re_out) {
    const int free_ = isnan(psi) != 0;
    double e[7], J[7 * 7], G[49], t[7], qb[7], pe, re, ae;
    kc_ik_eval(Pr, tgt, q, e, NULL, &pe, &re); /* an exact class's candidate is usually converged */
    e[6] = free_ ? 0.0 : cf_wrap(psi - cf_arm_angle(g, q));
    ae = fabs(e[6]);
    double bp = pe, br = re, ba = ae;
    memcpy(qb, q, sizeof qb);
    if (iters > 0 && (pe > tol || re > tol || ae > tol)) kc_ik_eval(Pr, tgt, q, e, J, &pe, &re);
    for (Py_ssize_t it = 0; it < iters && (pe > tol || re > tol || ae > tol); it++) {
        const double h = 1e-6;
        for (int j = 0; j < 7; j++) {
            if (j >= 4) { /* the arm angle depends on joints 1-4 only: numpy's differences are 0 */
                J[42 + j] = 0.0;
                continue;
            }
            double qp[7], qm[7];
            memcpy(qp, q, sizeof qp);
            memcpy(qm, q, sizeof qm);
            qp[j] += h;
            qm[j] -= h;
            J[42 + j] = free_ ? 0.0 : cf_wrap(cf_arm_angle(g, qp) - cf_arm_angle(g, qm)) / (2 * h);
        }
        double E2 = 0.0;
        for (int a = 0; a < 7; a++) E2 += e[a] * e[a];
        const double lam = 0.1 * 0.5 * E2 + 1e-15;
        for (int a = 0; a < 7; a++) {
            t[a] = e[a];
            for (int b = 0; b <= a; b++) {
                double v = 0.0;
                for (int j = 0; j < 7; j++) v += J[a * 7 + j] * J[b * 7 + j];
                G[a * 7 + b] = v + (a == b ? lam : 0.0);
            }
        }
        kc_chol_solve(G, t, 7);
        for (int j = 0; j < 7; j++) {
            double v = 0.0;
            for (int a = 0; a < 7; a++) v += J[a * 7 + j] * t[a];
            q[j] += v;
        }
        kc_ik_eval(Pr, tgt, q, e, J, &pe, &re);
        e[6] = free_ ? 0.0 : cf_wrap(psi - cf_arm_angle(g, q));
        ae = fabs(e[6]);
        if (pe + re + ae < bp + br + ba) {
            bp = pe; br = re; ba = ae;
            memcpy(qb, q, sizeof qb);
        }
    }
    memcpy(q, qb, sizeof qb);
    *pe_out = bp;
    *re_out = fmax(br, ba > tol ? ba : 0.0);
}

/* One target of an S-R-S chain (`ik_all`'s numpy path: `_candidates`, for a near-class chain
 * `_wrist_seeds` (the wrist's joints 5, 7, then the shoulder's 1, 3: columns 8 + 8 nshift b +
 * 8 m + k), `_assemble`'s refinement with the arm angle, filtering and `_dedupe`). */
static void cf_srs_one(const cf_geom *g, const ik_prob *Pr, const double *T, double psi, Py_ssize_t nshift,
                       const double *shifts, Py_ssize_t iters, double rtol, double tol, double dup, double near_sing,
                       double sing, Py_ssize_t K, double *q, double *keep, double *marg, double *pe, double *re) {
    int ok8[8];
    char ok[CF_KMAX];
    memset(ok, 0, (size_t)K);
    double GR[9], Gp[3];
    cf_target(g, T, GR, Gp);
    cf_srs(g, GR, Gp, psi, q, ok8, marg);
    for (int k = 0; k < 8; k++) {
        int fin = 1;
        for (int j = 0; j < 7; j++) fin &= isfinite(q[7 * k + j]) != 0;
        ok[k] = (char)(ok8[k] && fin);
    }
    if (nshift) {
        static const int pairs[2][3] = {{2, 4, 6}, {0, 0, 2}}; /* (margin, joint a, joint c) */
        for (int b = 0; b < 2; b++) {
            const int mc = pairs[b][0], ja = pairs[b][1], jc = pairs[b][2];
            for (int k = 0; k < 8; k++) {
                if (!(ok[k] && marg[3 * k + mc] < near_sing)) continue;
                double R[9], p[3], J[42];
                kc_fk_jac(Pr->c, Pr->f, q + 7 * k, R, p, J); /* rows ω: the axes' directions */
                const double d = J[ja] * J[jc] + J[7 + ja] * J[7 + jc] + J[14 + ja] * J[14 + jc];
                const double sg = d > 0 ? 1.0 : (d < 0 ? -1.0 : 0.0);
                for (Py_ssize_t m = 0; m < nshift; m++) {
                    const Py_ssize_t c = 8 + 8 * nshift * b + 8 * m + k;
                    memcpy(q + 7 * c, q + 7 * k, sizeof(double) * 7);
                    q[7 * c + ja] += shifts[m];
                    q[7 * c + jc] -= sg * shifts[m];
                    memcpy(marg + 3 * c, marg + 3 * k, sizeof(double) * 3);
                    ok[c] = 1;
                }
            }
        }
    }
    for (Py_ssize_t k = 0; k < K; k++) {
        keep[k] = 0.0;
        if (!ok[k]) continue;
        /* no arm angle where the elbow is straight (S, E, W on a line) */
        cf_refine_srs(Pr, g, T, q + 7 * k, marg[3 * k + 1] < sing ? NAN : psi, iters, rtol, pe + k, re + k);
        keep[k] = pe[k] <= tol && re[k] <= tol ? 1.0 : 0.0;
    }
    cf_dedupe(q, keep, K, 7, dup);
}

/* srs7(geom, targets, psi, chain, frame, params, shifts, q_out (B x K x 7), keep_out (B x K),
 * marg_out (B x K x 3), pe_out (B x K), re_out (B x K), i0, i1); geom: W (21), P (21), point_a (the
 * wrist point), point_b (the shoulder point), M⁻¹ (12), ROOT_SLACK (61); params: iters, rtol, tol,
 * dup, NEAR_SINGULAR, SINGULAR_TOL; shifts: WRIST_SHIFTS (a near-class chain) or none; K = 8 + 16
 * nshift. All float64. */
static PyObject *py_srs7(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 14) {
        PyErr_SetString(PyExc_TypeError, "srs7 expects 14 arguments");
        return NULL;
    }
    chain_t *c = (chain_t *)PyCapsule_GetPointer(args[3], CAPSULE_NAME);
    if (!c) return NULL;
    const Py_ssize_t f = PyLong_AsSsize_t(args[4]);
    const Py_ssize_t i0 = PyLong_AsSsize_t(args[12]), i1 = PyLong_AsSsize_t(args[13]);
    if (PyErr_Occurred()) return NULL;
    if (f < 0 || f >= c->k || c->dof != 7 || c->n != 7) {
        PyErr_SetString(PyExc_ValueError, "srs7: bad frame or not a 7-joint chain");
        return NULL;
    }
    kc_buf b[11];
    const int idx[11] = {0, 1, 2, 5, 6, 7, 8, 9, 10, 11};
    int bad = get_f64_bufs(args, idx, 10, ~0ul << 5, b);
    const int got = bad ? 0 : 10;
    Py_ssize_t B = 0, K = 0, nshift = 0;
    if (!bad) {
        B = b[1].len / 8 / 12;
        nshift = b[4].len / 8;
        K = 8 + 16 * nshift;
        if (b[0].len / 8 != 61 || b[2].len / 8 != B || b[3].len / 8 != 6 || b[5].len / 8 != B * K * 7 ||
            b[6].len / 8 != B * K || b[7].len / 8 != B * K * 3 || b[8].len / 8 != B * K || b[9].len / 8 != B * K ||
            i0 < 0 || i1 < i0 || i1 > B || K > CF_KMAX)
            bad = 2;
    }
    if (bad) {
        for (int j = 0; j < got; j++) rel_buf(&b[j]);
        if (bad == 2) PyErr_SetString(PyExc_ValueError, "srs7: buffers do not match the range");
        return NULL;
    }
    const double *gp = (const double *)b[0].buf, *pr = (const double *)b[3].buf;
    cf_geom g;
    memcpy(g.W, gp, sizeof g.W);
    memcpy(g.P, gp + 21, sizeof g.P);
    memcpy(g.a, gp + 42, sizeof g.a);
    memcpy(g.b, gp + 45, sizeof g.b);
    memcpy(g.Minv, gp + 48, sizeof g.Minv);
    g.kind = 2;
    g.arm = 0;
    g.slack = gp[60];
    static const double zeros[7] = {0, 0, 0, 0, 0, 0, 0};
    static const double ninf[7] = {-INFINITY, -INFINITY, -INFINITY, -INFINITY, -INFINITY, -INFINITY, -INFINITY};
    static const double pinf[7] = {INFINITY, INFINITY, INFINITY, INFINITY, INFINITY, INFINITY, INFINITY};
    ik_prob Pr;
    Pr.c = c; Pr.f = f; Pr.posonly = 0; Pr.S = 0; Pr.max_iter = 0;
    Pr.lo = ninf; Pr.hi = pinf; Pr.per = zeros; Pr.restarts = zeros; Pr.tolp = pr[1]; Pr.tolr = pr[1];
    const Py_ssize_t iters = (Py_ssize_t)pr[0];
    const double rtol = pr[1], tol = pr[2], dup = pr[3], near_sing = pr[4], sing = pr[5];
    const double *T = (const double *)b[1].buf, *psi = (const double *)b[2].buf, *shifts = (const double *)b[4].buf;
    double *Q = (double *)b[5].buf, *KP = (double *)b[6].buf, *M = (double *)b[7].buf;
    double *PE = (double *)b[8].buf, *RE = (double *)b[9].buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = i0; r < i1; r++)
        cf_srs_one(&g, &Pr, T + 12 * r, psi[r], nshift, shifts, iters, rtol, tol, dup, near_sing, sing, K,
                   Q + 7 * K * r, KP + K * r, M + 3 * K * r, PE + K * r, RE + K * r);
    Py_END_ALLOW_THREADS
    for (int j = 0; j < 10; j++) rel_buf(&b[j]);
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------------ wrapping and sorting */
static double cf_npmod(double a, double b) { /* numpy's float mod: the sign of the divisor */
    double m = fmod(a, b);
    if (m != 0.0) {
        if ((b < 0) != (m < 0)) m += b;
    } else {
        m = copysign(0.0, b);
    }
    return m;
}

/* The 2π copies of joint value x within [lo, hi] (as `_copies`, revolute joints): n values. */
static int cf_joint_copies(double x, double lo, double hi, double ref, double *vals, int cap) {
    const double eps = 1e-10;
    if (isfinite(lo) && isfinite(hi)) {
        const double base = lo + cf_npmod(x - lo + eps, CF_TWO_PI) - eps;
        if (!(base <= hi + eps)) return 0;
        const long long n = (long long)floor((hi + eps - base) / CF_TWO_PI) + 1;
        int m = 0;
        for (long long k = 0; k < n; k++) {
            if (m < cap) vals[m] = fmin(fmax(base + CF_TWO_PI * (double)k, lo), hi);
            m++;
        }
        return m;
    }
    double v = ref + cf_wrap(x - ref);
    if (v < lo) v = v + CF_TWO_PI * ceil((lo - v) / CF_TWO_PI);
    if (v > hi) v = v - CF_TWO_PI * ceil((v - hi) / CF_TWO_PI);
    if (!(v >= lo - eps && v <= hi + eps)) return 0;
    if (cap > 0) vals[0] = v;
    return 1;
}

#define CF_MAXC 64 /* copies of one joint kept (a range of up to 64 turns) */

typedef struct {
    double d;
    Py_ssize_t i;
} cf_key;

static int cf_cmp(const void *x, const void *y) {
    const cf_key *a = (const cf_key *)x, *b = (const cf_key *)y;
    if (a->d < b->d) return -1;
    if (a->d > b->d) return 1;
    return a->i < b->i ? -1 : (a->i > b->i ? 1 : 0);
}

/* Copies of one target's kept solutions: their count; with out != NULL also written, sorted
 * by the distance to ref (stable, as np.lexsort), into out rows [0, count). */
static Py_ssize_t cf_gather_one(const double *q, const double *keep, const double *marg, const double *pe,
                                const double *re, const double *ref, const double *lo, const double *hi,
                                double sing, Py_ssize_t kmax, double *Q, double *F, double *Br, double *PE,
                                double *RE, cf_key *keys, double *rows, int *slots, Py_ssize_t K, int dof) {
    double vals[8][CF_MAXC];
    int n[8];
    Py_ssize_t total = 0;
    for (Py_ssize_t k = 0; k < K; k++) {
        if (keep[k] == 0.0) continue;
        Py_ssize_t prod = 1;
        for (int j = 0; j < dof; j++) {
            n[j] = cf_joint_copies(q[dof * k + j], lo[j], hi[j], ref[j], vals[j], CF_MAXC);
            if (n[j] > CF_MAXC) n[j] = CF_MAXC;
            prod *= n[j];
        }
        if (Q && prod) {
            int idx[8] = {0, 0, 0, 0, 0, 0, 0, 0};
            for (Py_ssize_t c = 0; c < prod; c++) {
                double *row = rows + dof * (total + c), d = 0.0;
                for (int j = 0; j < dof; j++) {
                    row[j] = vals[j][idx[j]];
                    d += (row[j] - ref[j]) * (row[j] - ref[j]);
                }
                keys[total + c].d = sqrt(d);
                keys[total + c].i = total + c;
                slots[total + c] = (int)k;
                for (int j = dof - 1; j >= 0; j--) { /* joint 0 most significant */
                    if (++idx[j] < n[j]) break;
                    idx[j] = 0;
                }
            }
        }
        total += prod;
    }
    if (!Q) return total;
    qsort(keys, (size_t)total, sizeof(cf_key), cf_cmp);
    for (Py_ssize_t p = 0; p < kmax; p++) {
        if (p < total) {
            const Py_ssize_t i = keys[p].i;
            const int k = slots[i];
            memcpy(Q + dof * p, rows + dof * i, sizeof(double) * (size_t)dof);
            for (int a = 0; a < 3; a++) F[3 * p + a] = marg[3 * k + a] < sing ? 1.0 : 0.0;
            Br[p] = isfinite(marg[3 * k]) ? (double)(k % 8) : -1.0; /* numerical ones: no slot */
            PE[p] = pe[k];
            RE[p] = re[k];
        } else {
            for (int a = 0; a < dof; a++) Q[dof * p + a] = NAN;
            for (int a = 0; a < 3; a++) F[3 * p + a] = 0.0;
            Br[p] = -1.0;
            PE[p] = NAN;
            RE[p] = NAN;
        }
    }
    return total;
}

/* closed6_gather(q, keep, marg, pe, re, ref, lo, hi, sing_tol, count (B, in/out), kmax, Q, F, Br, PE, RE,
 * i0, i1): the kept solutions of `closed6`, `closed6_cal` or `srs7` (K candidate columns of dof
 * joints per target, B x K x ...; branch: the column modulo 8, -1 for a numerical one, whose
 * margins are inf) wrapped into the limits, sorted and padded (as `_gather`); kmax = 0: only the counts (B) are written, else the padded outputs (B x kmax x ...)
 * from the counts of the first pass. All float64. */
static PyObject *py_closed6_gather(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 18) {
        PyErr_SetString(PyExc_TypeError, "closed6_gather expects 18 arguments");
        return NULL;
    }
    const Py_ssize_t kmax = PyLong_AsSsize_t(args[10]);
    const Py_ssize_t i0 = PyLong_AsSsize_t(args[16]), i1 = PyLong_AsSsize_t(args[17]);
    if (PyErr_Occurred()) return NULL;
    const double sing = PyFloat_AsDouble(args[8]);
    if (PyErr_Occurred()) return NULL;
    const int nb = kmax > 0 ? 14 : 9;
    kc_buf b[14];
    const int idx[14] = {0, 1, 2, 3, 4, 5, 6, 7, 9, 11, 12, 13, 14, 15};
    int bad = get_f64_bufs(args, idx, nb, ~0ul << 8, b);
    const int got = bad ? 0 : nb;
    Py_ssize_t B = 0, K = 0;
    int dof = 0;
    if (!bad) {
        dof = (int)(b[6].len / 8);
        B = dof ? b[5].len / 8 / dof : 0;
        K = B ? b[1].len / 8 / B : 0;
        if (dof < 1 || dof > 8 || b[0].len / 8 != B * K * dof || b[2].len / 8 != B * K * 3 || b[3].len / 8 != B * K || b[4].len / 8 != B * K ||
            b[5].len / 8 != B * dof || b[7].len / 8 != dof || b[8].len / 8 != B || i0 < 0 ||
            i1 < i0 || i1 > B)
            bad = 2;
        if (kmax > 0 && (b[9].len / 8 != B * kmax * dof || b[10].len / 8 != B * kmax * 3 ||
                         b[11].len / 8 != B * kmax || b[12].len / 8 != B * kmax || b[13].len / 8 != B * kmax))
            bad = 2;
    }
    if (bad) {
        for (int j = 0; j < got; j++) rel_buf(&b[j]);
        if (bad == 2) PyErr_SetString(PyExc_ValueError, "closed6_gather: buffers do not match the range");
        return NULL;
    }
    const double *q = (const double *)b[0].buf, *keep = (const double *)b[1].buf, *marg = (const double *)b[2].buf;
    const double *pe = (const double *)b[3].buf, *re = (const double *)b[4].buf, *ref = (const double *)b[5].buf;
    const double *lo = (const double *)b[6].buf, *hi = (const double *)b[7].buf;
    double *cnt = (double *)b[8].buf;
    int nomem = 0;
    Py_BEGIN_ALLOW_THREADS
    if (kmax == 0) {
        for (Py_ssize_t r = i0; r < i1; r++)
            cnt[r] = (double)cf_gather_one(q + dof * K * r, keep + K * r, marg + 3 * K * r, pe + K * r, re + K * r,
                                           ref + dof * r, lo, hi, sing, 0, NULL, NULL, NULL, NULL, NULL, NULL, NULL,
                                           NULL, K, dof);
    } else {
        Py_ssize_t most = 1;
        for (Py_ssize_t r = i0; r < i1; r++) most = (Py_ssize_t)cnt[r] > most ? (Py_ssize_t)cnt[r] : most;
        cf_key *keys = (cf_key *)malloc(sizeof(cf_key) * (size_t)most);
        double *rows = (double *)malloc(sizeof(double) * (size_t)dof * (size_t)most);
        int *slots = (int *)malloc(sizeof(int) * (size_t)most);
        if (!keys || !rows || !slots) {
            nomem = 1;
        } else {
            double *Q = (double *)b[9].buf, *F = (double *)b[10].buf, *Br = (double *)b[11].buf;
            double *PE = (double *)b[12].buf, *RE = (double *)b[13].buf;
            for (Py_ssize_t r = i0; r < i1; r++)
                cf_gather_one(q + dof * K * r, keep + K * r, marg + 3 * K * r, pe + K * r, re + K * r, ref + dof * r,
                              lo, hi, sing, kmax, Q + dof * kmax * r, F + 3 * kmax * r, Br + kmax * r, PE + kmax * r,
                              RE + kmax * r, keys, rows, slots, K, dof);
        }
        free(keys);
        free(rows);
        free(slots);
    }
    Py_END_ALLOW_THREADS
    for (int j = 0; j < nb; j++) rel_buf(&b[j]);
    if (nomem) return PyErr_NoMemory();
    Py_RETURN_NONE;
}
