/* Equations of the wheeled mobile robot with DC motors; see model.h. */
#include "model.h"

#include <math.h>
#include <stdio.h>

void wmr_default_params(WmrParams *p) {
#define WMR_SET_DEFAULT(name, vr, start, bound, tunable) p->name = start;
    WMR_PARAMETERS(WMR_SET_DEFAULT)
#undef WMR_SET_DEFAULT
}

const WmrParamInfo wmr_param_table[WMR_NPARAMS] = {
#define WMR_PARAM_INFO(name, vr, start, bound, tunable) \
    {#name, offsetof(WmrParams, name), bound, tunable},
    WMR_PARAMETERS(WMR_PARAM_INFO)
#undef WMR_PARAM_INFO
};

double *wmr_param_ptr(WmrParams *p, int k) {
    return (double *)((char *)p + wmr_param_table[k].offset);
}

int wmr_check_param(int k, double x, char *msg, size_t msg_size) {
    const char *name = wmr_param_table[k].name;
    /* A NaN passes no comparison, so finiteness is checked first and separately. */
    if (!isfinite(x)) {
        snprintf(msg, msg_size, "parameter %s = %g is not finite", name, x);
        return 0;
    }
    if (wmr_param_table[k].bound == WMR_BOUND_POSITIVE && !(x > 0)) {
        snprintf(msg, msg_size, "parameter %s = %g must be > 0", name, x);
        return 0;
    }
    if (wmr_param_table[k].bound == WMR_BOUND_NONNEGATIVE && !(x >= 0)) {
        snprintf(msg, msg_size, "parameter %s = %g must be >= 0", name, x);
        return 0;
    }
    return 1;
}

int wmr_check_params(const WmrParams *p, char *msg, size_t msg_size) {
    WmrParams copy = *p;
    for (int k = 0; k < WMR_NPARAMS; k++)
        if (!wmr_check_param(k, *wmr_param_ptr(&copy, k), msg, msg_size)) return 0;
    if (msg_size > 0) msg[0] = '\0';
    return 1;
}

void wmr_initial_state(const WmrParams *p, double s[WMR_NSTATES]) {
    s[WMR_X] = p->x0;
    s[WMR_Y] = p->y0;
    s[WMR_THETA] = p->theta0;
    s[WMR_V] = p->v0;
    s[WMR_OMEGA] = p->omega0;
    s[WMR_IR] = 0.0;
    s[WMR_IL] = 0.0;
}

static double mass(const WmrParams *p) { return p->m_c + 2.0 * p->m_w; }

static double inertia(const WmrParams *p) {
    return p->I_c + 2.0 * p->I_m + p->m_c * p->d * p->d + 2.0 * p->m_w * p->b * p->b;
}

/* K2/K1 converts wheel speed to back-EMF. K1 > 0 is checked when initialization ends;
 * the guard keeps outputs read during initialization (parameters not yet checked) finite. */
static double emf_ratio(const WmrParams *p) { return p->K1 > 0 ? p->K2 / p->K1 : 0.0; }

void wmr_derivatives(const WmrParams *p, const double s[WMR_NSTATES], const WmrInputs *u,
                     double ds[WMR_NSTATES]) {
    const double theta = s[WMR_THETA], v = s[WMR_V], w = s[WMR_OMEGA];
    const double w_r = (v + p->b * w) / p->r;
    const double w_l = (v - p->b * w) / p->r;
    double tau_r, tau_l;
    if (p->L_a > 0) {
        tau_r = p->K1 * p->R_a * s[WMR_IR];
        tau_l = p->K1 * p->R_a * s[WMR_IL];
    } else {
        tau_r = p->K1 * u->u_r - p->K2 * w_r;
        tau_l = p->K1 * u->u_l - p->K2 * w_l;
    }
    const double fric_v = p->F_v_lin * v + p->F_c_lin * tanh(v / p->eps_sgn);
    const double fric_w = p->F_v_ang * w + p->F_c_ang * tanh(w / p->eps_sgn);
    /* Same operation order as components/robot_model.py so both agree to rounding. */
    ds[WMR_X] = v * cos(theta);
    ds[WMR_Y] = v * sin(theta);
    ds[WMR_THETA] = w;
    ds[WMR_V] = ((tau_r + tau_l) / p->r - p->m_c * p->d * w * w - fric_v - u->tau_d_v) / mass(p);
    ds[WMR_OMEGA] = (p->b * (tau_r - tau_l) / p->r + p->m_c * p->d * w * v - fric_w - u->tau_d_w)
                    / inertia(p);
    if (p->L_a > 0) {
        const double k = emf_ratio(p);
        ds[WMR_IR] = (u->u_r - p->R_a * s[WMR_IR] - k * w_r) / p->L_a;
        ds[WMR_IL] = (u->u_l - p->R_a * s[WMR_IL] - k * w_l) / p->L_a;
    } else {
        ds[WMR_IR] = 0.0;
        ds[WMR_IL] = 0.0;
    }
}

void wmr_rk4_step(const WmrParams *p, double s[WMR_NSTATES], const WmrInputs *u, double h) {
    double k1[WMR_NSTATES], k2[WMR_NSTATES], k3[WMR_NSTATES], k4[WMR_NSTATES];
    double tmp[WMR_NSTATES];
    int j;
    wmr_derivatives(p, s, u, k1);
    for (j = 0; j < WMR_NSTATES; j++) tmp[j] = s[j] + 0.5 * h * k1[j];
    wmr_derivatives(p, tmp, u, k2);
    for (j = 0; j < WMR_NSTATES; j++) tmp[j] = s[j] + 0.5 * h * k2[j];
    wmr_derivatives(p, tmp, u, k3);
    for (j = 0; j < WMR_NSTATES; j++) tmp[j] = s[j] + h * k3[j];
    wmr_derivatives(p, tmp, u, k4);
    for (j = 0; j < WMR_NSTATES; j++)
        s[j] = s[j] + (h / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
}

long wmr_substeps(double T, double h_max) {
    /* The 1e-9 slack keeps T = k*h_max (up to rounding) at k substeps, as the numpy
     * reference does, instead of k+1. */
    double n = ceil(T / h_max - 1e-9);
    if (!(n >= 1.0)) return 1;
    if (n > 1e12) return (long)1e12;
    return (long)n;
}

void wmr_integrate(const WmrParams *p, double s[WMR_NSTATES], const WmrInputs *u, double T) {
    const long n = wmr_substeps(T, p->h_max);
    const double h = T / (double)n;
    for (long k = 0; k < n; k++) wmr_rk4_step(p, s, u, h);
}

void wmr_outputs(const WmrParams *p, const double s[WMR_NSTATES], const WmrInputs *u,
                 WmrOutputs *y) {
    y->x = s[WMR_X];
    y->y = s[WMR_Y];
    y->theta = s[WMR_THETA];
    y->v = s[WMR_V];
    y->omega = s[WMR_OMEGA];
    y->w_r = (s[WMR_V] + p->b * s[WMR_OMEGA]) / p->r;
    y->w_l = (s[WMR_V] - p->b * s[WMR_OMEGA]) / p->r;
    if (p->L_a > 0) {
        y->i_r = s[WMR_IR];
        y->i_l = s[WMR_IL];
    } else {
        const double k = emf_ratio(p);
        y->i_r = (u->u_r - k * y->w_r) / p->R_a;
        y->i_l = (u->u_l - k * y->w_l) / p->R_a;
    }
}
