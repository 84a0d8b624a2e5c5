/*
 * The fuzzy predictor's per-sample work in C: the same formulas as the numpy paths of
 * components/fuzzy/system.py, components/fuzzy/kernels.py and
 * components/fuzzy/predictor.py, which stay the readable reference (tests pin this file
 * to them). At 45 rules and three inputs a numpy call costs more than its arithmetic;
 * here one call does a whole prediction, fixed point or adaptation step.
 *
 * Units: every system works in the predictor's normalised coordinates (velocities over
 * v_scale / w_scale, voltage sums and differences over u_scale); the prediction takes
 * and returns physical ones (m, rad, m/s, rad/s, V).
 *
 * Nothing here allocates or keeps state: the parameter arrays belong to the Python
 * objects, which this code reads (and, in wmr_fz_adapt_pair, updates in place).
 */
#include <math.h>
#include <stddef.h>
#include <string.h>

/* Inputs of each system; the Python side checks the shapes before it binds a system. */
#define N_IN 3
/* Largest rule count served here (stack buffers); larger systems stay on numpy. */
#define MAX_RULES 256
/* The numpy sinc switches to its series below this |a| (components/kinematics.py). */
#define SINC_SMALL 1e-3

/* One Gaussian fuzzy system (eq. (19)): pointers into its numpy arrays, row-major. */
typedef struct {
    int M;                  /* rules */
    double *Y;              /* (M, 2): consequents in column 0, ones in column 1 */
    double *xbar;           /* (M, 3) centres */
    double *sigma;          /* (M, 3) widths */
    double *inv;            /* (M, 3) 1 / sigma, kept current with sigma */
    const double *sig_lo;   /* (M, 3) width bounds, or NULL */
    const double *sig_hi;
    double ybar_lo, ybar_hi;    /* consequent bounds (+-inf: none) */
    double xbar_lo, xbar_hi;    /* centre bounds (+-inf: none) */
} wmr_fz_system;

size_t wmr_fz_system_size(void) { return sizeof(wmr_fz_system); }
int wmr_fz_max_rules(void) { return MAX_RULES; }

/* Normalised firing strengths phi_l = z_l / b into phi (the log-firing strengths are
 * shifted by their maximum, so they never underflow all together) and f = phi @ ybar. */
static double forward(const wmr_fz_system *s, const double x[N_IN], double *phi)
{
    const int M = s->M;
    double qmax = -INFINITY;
    for (int l = 0; l < M; ++l) {
        const double *xb = s->xbar + N_IN * l, *iv = s->inv + N_IN * l;
        double q = 0.0;
        for (int i = 0; i < N_IN; ++i) {
            const double e = (x[i] - xb[i]) * iv[i];
            q += e * e;
        }
        phi[l] = -0.5 * q;
        if (phi[l] > qmax)
            qmax = phi[l];
    }
    double b = 0.0, a = 0.0;
    for (int l = 0; l < M; ++l) {
        phi[l] = exp(phi[l] - qmax);
        b += phi[l];
        a += phi[l] * s->Y[2 * l];
    }
    const double ib = 1.0 / b;
    for (int l = 0; l < M; ++l)
        phi[l] *= ib;
    return a / b;
}

/* f(x) and df/dx (eq. (19) differentiated):
 * df/dx_i = -sum_l phi_l (ybar_l - f) (x_i - xbar_li) / sigma_li^2. */
static double eval_grad(const wmr_fz_system *s, const double x[N_IN], double g[N_IN])
{
    double phi[MAX_RULES];
    const double f = forward(s, x, phi);
    double g0 = 0.0, g1 = 0.0, g2 = 0.0;
    for (int l = 0; l < s->M; ++l) {
        const double *xb = s->xbar + N_IN * l, *iv = s->inv + N_IN * l;
        const double w = phi[l] * (s->Y[2 * l] - f);
        g0 += w * (x[0] - xb[0]) * iv[0] * iv[0];
        g1 += w * (x[1] - xb[1]) * iv[1] * iv[1];
        g2 += w * (x[2] - xb[2]) * iv[2] * iv[2];
    }
    g[0] = -g0;
    g[1] = -g1;
    g[2] = -g2;
    return f;
}

/* f(x) of one system at x (normalised); for the tests and single evaluations. */
double wmr_fz_eval(const wmr_fz_system *s, const double *x, double *grad)
{
    if (grad)
        return eval_grad(s, x, grad);
    double phi[MAX_RULES];
    return forward(s, x, phi);
}

/* The one-step velocity model of the predictor (FuzzyPredictor._velocities): next v, w
 * (m/s, rad/s) from v, w and the voltages, and with d != NULL the derivatives
 * (a00, a01, a10, a11, bv, bw) of components/fuzzy_kernels.predict_horizon. */
static void velocities(const wmr_fz_system *s1, const wmr_fz_system *s2,
                       const double sc[3], double v, double w, double ur, double ul,
                       double *v1, double *w1, double *d)
{
    const double vs = sc[0], ws = sc[1], us = sc[2];
    const double vn = v / vs, wn = w / ws;
    const double x1[N_IN] = {vn, wn, (ur + ul) / us};
    const double x2[N_IN] = {wn, vn, (ur - ul) / us};
    if (!d) {
        double phi[MAX_RULES];
        *v1 = vs * forward(s1, x1, phi);
        *w1 = ws * forward(s2, x2, phi);
        return;
    }
    double g1[N_IN], g2[N_IN];
    *v1 = vs * eval_grad(s1, x1, g1);
    *w1 = ws * eval_grad(s2, x2, g2);
    d[0] = g1[0];
    d[1] = g1[1] * vs / ws;
    d[2] = g2[1] * ws / vs;
    d[3] = g2[0];
    d[4] = g1[2] * vs / us;
    d[5] = g2[2] * ws / us;
}

static void sinc(double a, double *S, double *dS)
{
    if (fabs(a) < SINC_SMALL) {
        const double a2 = a * a;
        *S = 1.0 - a2 / 6.0 + a2 * a2 / 120.0;
        *dS = a * (-1.0 / 3.0 + a2 / 30.0);
        return;
    }
    const double s = sin(a), c = cos(a);
    *S = s / a;
    *dS = (a * c - s) / (a * a);
}

/* The states over N samples and their sensitivity to the voltages
 * (components/fuzzy_kernels.predict_horizon with the fuzzy one-step model).
 *   sc:    v_scale (m/s), w_scale (rad/s), u_scale (V)
 *   state: [x, y, theta, v, omega] at sample k
 *   u:     (N, 2) voltages [u_r, u_l] (V) for samples k .. k+N-1
 *   traj:  (N, 5) out, the states at k+1 .. k+N
 *   jac:   (N, 5, N, 2) out, d traj[j] / d u[i] (zero for i > j), or NULL
 * Non-finite values are passed on as they are: the NMPC checks what it gets. */
void wmr_fz_predict(const wmr_fz_system *s1, const wmr_fz_system *s2, const double *sc,
                   const double *state, const double *u, int N, double T, double *traj,
                   double *jac)
{
    double x = state[0], y = state[1], th = state[2], v = state[3], w = state[4];
    const int cols = 2 * N;
    if (jac)
        memset(jac, 0, sizeof(double) * (size_t)N * 5 * (size_t)cols);
    for (int j = 0; j < N; ++j) {
        const double u_r = u[2 * j], u_l = u[2 * j + 1];
        double v1, w1, d[6];
        velocities(s1, s2, sc, v, w, u_r, u_l, &v1, &w1, jac ? d : NULL);
        const double vm = 0.5 * (v + v1), wm = 0.5 * (w + w1);
        const double a = 0.5 * T * wm;
        double S, dS;
        sinc(a, &S, &dS);
        const double c = cos(th + a), s = sin(th + a);
        const double Tv = T * vm;
        if (jac) {
            const double a00 = d[0], a01 = d[1], a10 = d[2], a11 = d[3];
            const double bv = d[4], bw = d[5];
            const double hxv = 0.5 * T * c * S, hyv = 0.5 * T * s * S;
            const double hxw = 0.25 * T * Tv * (c * dS - s * S);
            const double hyw = 0.25 * T * Tv * (s * dS + c * S);
            const double hth = 0.5 * T;
            /* Phi = [[P, half (I + A)], [0, A]] (rows 0-4, columns 0-4) */
            double P[5][5] = {{0}};
            P[0][0] = P[1][1] = P[2][2] = 1.0;
            P[0][2] = -Tv * s * S;
            P[1][2] = Tv * c * S;
            P[0][3] = hxv * (1.0 + a00) + hxw * a10;
            P[0][4] = hxv * a01 + hxw * (1.0 + a11);
            P[1][3] = hyv * (1.0 + a00) + hyw * a10;
            P[1][4] = hyv * a01 + hyw * (1.0 + a11);
            P[2][3] = hth * a10;
            P[2][4] = hth * (1.0 + a11);
            P[3][3] = a00;
            P[3][4] = a01;
            P[4][3] = a10;
            P[4][4] = a11;
            double *Jj = jac + (size_t)j * 5 * cols;
            if (j) {
                const double *Jp = Jj - 5 * cols;
                /* only the columns of the voltages before sample j are non-zero */
                for (int r = 0; r < 5; ++r)
                    for (int k = 0; k < 2 * j; ++k) {
                        double acc = 0.0;
                        for (int m = 0; m < 5; ++m)
                            acc += P[r][m] * Jp[m * cols + k];
                        Jj[r * cols + k] = acc;
                    }
            }
            const double gx = hxv * bv + hxw * bw, gy = hyv * bv + hyw * bw;
            const double gt = hth * bw;
            const int cr = 2 * j, cl = 2 * j + 1;
            Jj[0 * cols + cr] += gx;
            Jj[0 * cols + cl] += gx - 2.0 * hxw * bw;
            Jj[1 * cols + cr] += gy;
            Jj[1 * cols + cl] += gy - 2.0 * hyw * bw;
            Jj[2 * cols + cr] += gt;
            Jj[2 * cols + cl] -= gt;
            Jj[3 * cols + cr] += bv;
            Jj[3 * cols + cl] += bv;
            Jj[4 * cols + cr] += bw;
            Jj[4 * cols + cl] -= bw;
        }
        x += Tv * c * S;
        y += Tv * s * S;
        th += T * wm;
        double *row = traj + 5 * j;
        row[0] = x;
        row[1] = y;
        row[2] = th;
        row[3] = v1;
        row[4] = w1;
        v = v1;
        w = w1;
    }
}

/* The input u in [-1, 1] with f((h0, h1, u)) = target
 * (components/fuzzy_predictor._fixed_point_input): Newton steps kept inside a bracket
 * that shrinks by bisection whenever a step leaves it. Returns 1 with *u set, 0 when
 * the residual has the same sign at both ends (no fixed point in range). */
static int fixed_point(const wmr_fz_system *s, double h0, double h1, double target,
                       double tol, int max_iter, double *u)
{
    double x[N_IN] = {h0, h1, -1.0}, g[N_IN];
    double lo = -1.0, hi = 1.0;
    double g_lo = eval_grad(s, x, g) - target;
    x[2] = 1.0;
    const double g_hi = eval_grad(s, x, g) - target;
    if (g_lo == 0.0) {
        *u = lo;
        return 1;
    }
    if (g_hi == 0.0) {
        *u = hi;
        return 1;
    }
    if (g_lo * g_hi > 0)
        return 0;
    double z = 0.5 * (lo + hi);
    for (int it = 0; it < max_iter; ++it) {
        x[2] = z;
        const double r = eval_grad(s, x, g) - target, dr = g[2];
        if (fabs(r) <= tol) {
            *u = z;
            return 1;
        }
        if ((r < 0) == (g_lo < 0)) {
            lo = z;
            g_lo = r;
        } else {
            hi = z;
        }
        const int has_step = dr != 0.0;
        const double step = has_step ? z - r / dr : 0.0;
        z = (has_step && lo < step && step < hi) ? step : 0.5 * (lo + hi);
    }
    *u = z;
    return 1;
}

/* The voltage inputs (normalised) that hold the normalised velocities vn, wn steady
 * (FuzzyPredictor.steady_voltages): u[0] with f1((vn, wn, u[0])) = vn and u[1] with
 * f2((wn, vn, u[1])) = wn, by fixed_point. Returns bit k set when system k + 1 has one
 * in range (else u[k] is left as it was). One call for both: the NMPC needs both at
 * every sample. */
int wmr_fz_fixed_points(const wmr_fz_system *s1, const wmr_fz_system *s2, double vn,
                        double wn, double tol, int max_iter, double u[2])
{
    return fixed_point(s1, vn, wn, vn, tol, max_iter, &u[0])
           | fixed_point(s2, wn, vn, wn, tol, max_iter, &u[1]) << 1;
}

static double clamp(double v, double lo, double hi)
{
    /* np.minimum(np.maximum(v, lo), hi) */
    v = v > lo ? v : lo;
    return v < hi ? v : hi;
}

/* One step of the normalised gradient law (GaussianFuzzySystem.adapt, eqs. (23)-(25))
 * towards f(x) = y, in place, 1 / sigma included (GaussianFuzzySystem.refresh). Returns
 * the error f(x) - y before the update, NaN (nothing changed) when it or the step's
 * norm is not finite. */
static double adapt(wmr_fz_system *s, const double *x, double y, double alpha,
                    double premise_rate, double max_step)
{
    const int M = s->M;
    double phi[MAX_RULES];
    const double f = forward(s, x, phi);
    const double r = f - y;
    if (!isfinite(r))
        return NAN;
    double G = 0.0;
    for (int l = 0; l < M; ++l)
        G += phi[l] * phi[l];
    double dfx[MAX_RULES * N_IN], dfs[MAX_RULES * N_IN];
    const int premise = premise_rate > 0;
    if (premise) {
        double sx = 0.0, ss = 0.0;
        for (int l = 0; l < M; ++l) {
            const double wl = phi[l] * (s->Y[2 * l] - f);
            for (int i = 0; i < N_IN; ++i) {
                const int k = N_IN * l + i;
                const double e = (x[i] - s->xbar[k]) * s->inv[k];
                const double fx = wl * (e * s->inv[k]);     /* d f / d xbar */
                const double fs = fx * e;                   /* d f / d sigma */
                dfx[k] = fx;
                dfs[k] = fs;
                sx += fx * fx;
                ss += fs * fs;
            }
        }
        G += premise_rate * (sx + ss);
    }
    if (!isfinite(G))
        return NAN;
    const double step = alpha * r / (G > 1.0 ? G : 1.0);
    for (int l = 0; l < M; ++l)
        s->Y[2 * l] = clamp(s->Y[2 * l] - step * phi[l], s->ybar_lo, s->ybar_hi);
    if (premise) {
        const double ps = step * premise_rate, lim = max_step;
        for (int k = 0; k < M * N_IN; ++k) {
            double dx = dfx[k] * ps, ds = dfs[k] * ps;
            if (isfinite(lim)) {
                dx = clamp(dx, -lim, lim);
                ds = clamp(ds, -lim, lim);
            }
            s->xbar[k] = clamp(s->xbar[k] - dx, s->xbar_lo, s->xbar_hi);
            double sg = s->sigma[k] - ds;
            if (s->sig_lo)
                sg = clamp(sg, s->sig_lo[k], s->sig_hi[k]);
            s->sigma[k] = sg > 1e-6 ? sg : 1e-6;
            s->inv[k] = 1.0 / s->sigma[k];
        }
    }
    return r;
}

/* One adaptation step of each system (FuzzyPredictor.observe): system 1 at x[0..2]
 * towards y[0], system 2 at x[3..5] towards y[1]; r[k] is adapt's return for system
 * k + 1 (the steps are independent: a NaN of one leaves the other's step). */
void wmr_fz_adapt_pair(wmr_fz_system *s1, wmr_fz_system *s2, const double x[6],
                       const double y[2], double alpha, double premise_rate,
                       double max_step, double r[2])
{
    r[0] = adapt(s1, x, y[0], alpha, premise_rate, max_step);
    r[1] = adapt(s2, x + N_IN, y[1], alpha, premise_rate, max_step);
}
