/*
 * Equations of the wheeled mobile robot with DC motors (plant FMU "WMR").
 *
 * Paper eqs. (2)-(11) with the matrices of eq. (26); see DESIGN.md. This file knows
 * nothing about FMI so that the same equations can be compiled and tested alone.
 * All quantities are SI: m, rad, s, kg, kg m^2, V, A, ohm, H, N, N m.
 */
#ifndef WMR_MODEL_H
#define WMR_MODEL_H

#include <stddef.h>

/* Physical parameters plus the initial state and the largest RK4 step. */
typedef struct {
    double r, b, d;               /* wheel radius, half axle, axle-to-CoM distance (m) */
    double m_c, m_w;              /* platform mass, one wheel mass (kg) */
    double I_c, I_m;              /* platform yaw inertia, wheel diameter inertia (kg m^2) */
    double K1, K2;                /* motor constants: tau = K1 u - K2 w (N m/V, N m s/rad) */
    double R_a, L_a;              /* armature resistance (ohm) and inductance (H) */
    double F_v_lin, F_c_lin;      /* viscous (N s/m) and Coulomb (N) linear friction */
    double F_v_ang, F_c_ang;      /* viscous (N m s/rad) and Coulomb (N m) angular friction */
    double eps_sgn;               /* sgn(s) ~ tanh(s/eps_sgn) */
    double x0, y0, theta0, v0, omega0; /* initial pose (m, m, rad) and velocities */
    double h_max;                 /* largest internal RK4 step (s) */
} WmrParams;

/* Indices into the state vector. With L_a == 0 the currents are not integrated. */
enum { WMR_X, WMR_Y, WMR_THETA, WMR_V, WMR_OMEGA, WMR_IR, WMR_IL, WMR_NSTATES };

/* Inputs held over one communication step. */
typedef struct {
    double u_r, u_l;       /* motor voltages (V) */
    double tau_d_v;        /* disturbance force on v (N) */
    double tau_d_w;        /* disturbance torque on omega (N m) */
} WmrInputs;

/* Outputs: pose, velocities, motor currents and wheel speeds. */
typedef struct {
    double x, y, theta, v, omega, i_r, i_l, w_r, w_l;
} WmrOutputs;

/* Defaults of DESIGN.md (Table 3 of the paper). */
void wmr_default_params(WmrParams *p);

/* Name and position of each parameter, in the order of WmrParams (and of the value
 * references 0..WMR_NPARAMS-1 of the FMU). */
#define WMR_NPARAMS 22
typedef struct {
    const char *name;
    size_t offset;
} WmrParamInfo;
extern const WmrParamInfo wmr_param_table[WMR_NPARAMS];

/* Address of parameter k (0 <= k < WMR_NPARAMS) inside p. */
double *wmr_param_ptr(WmrParams *p, int k);

/* Returns 1 when p is usable; otherwise 0 with a message naming the offending
 * parameter and the requirement written into msg (caller's buffer, so no globals). */
int wmr_check_params(const WmrParams *p, char *msg, size_t msg_size);

/* Initial state from x0..omega0; currents start at 0. */
void wmr_initial_state(const WmrParams *p, double s[WMR_NSTATES]);

/* ds/dt for state s and inputs u. */
void wmr_derivatives(const WmrParams *p, const double s[WMR_NSTATES], const WmrInputs *u,
                     double ds[WMR_NSTATES]);

/* One classical RK4 step of length h (s), in place. */
void wmr_rk4_step(const WmrParams *p, double s[WMR_NSTATES], const WmrInputs *u, double h);

/* Number of equal substeps for an interval T so that each is <= h_max. */
long wmr_substeps(double T, double h_max);

/* Integrate s over T (s) with inputs held, in wmr_substeps(T, h_max) RK4 steps. */
void wmr_integrate(const WmrParams *p, double s[WMR_NSTATES], const WmrInputs *u, double T);

/* Outputs for state s and inputs u (currents are algebraic when L_a == 0). */
void wmr_outputs(const WmrParams *p, const double s[WMR_NSTATES], const WmrInputs *u,
                 WmrOutputs *y);

#endif
