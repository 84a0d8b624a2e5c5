/*
 * Equations of the wheeled mobile robot with DC motors (plant FMU "WMR").
 *
 * Paper eqs. (2)-(11) with the matrices of eq. (26); see docs/equations.md. This file knows
 * nothing about FMI so that the same equations can be compiled and tested alone.
 * All quantities are SI: m, rad, s, kg, kg m^2, V, A, ohm, H, N, N m.
 */
#ifndef WMR_MODEL_H
#define WMR_MODEL_H

#include <stddef.h>

/* Value references, start values and bounds: generated from fmus/wmr/variables.toml. */
#include "config.h"

#define WMR_DOUBLE_FIELD(name, ...) double name;

/* Physical parameters, the initial state and the largest RK4 step, in the order (and with
 * the value references 0..WMR_NPARAMS-1) of the table; units in the table. */
typedef struct {
    WMR_PARAMETERS(WMR_DOUBLE_FIELD)
} WmrParams;

/* Indices into the state vector (the order of the variable table's derivatives: model
 * exchange's continuous states). With L_a == 0 the currents are not integrated: their
 * derivatives are 0 and the output currents are algebraic (see instance.h). */
enum { WMR_X, WMR_Y, WMR_THETA, WMR_V, WMR_OMEGA, WMR_IR, WMR_IL, WMR_NSTATES };

/* Inputs held over one communication step: u_r, u_l (V), tau_d_v (N), tau_d_w (N m). */
typedef struct {
    WMR_INPUTS(WMR_DOUBLE_FIELD)
} WmrInputs;

/* Outputs: pose, velocities, motor currents and wheel speeds. */
typedef struct {
    WMR_OUTPUTS(WMR_DOUBLE_FIELD)
} WmrOutputs;

/* The start values of the table (Table 3 of the paper). */
void wmr_default_params(WmrParams *p);

/* Name, position, bound (WMR_BOUND_*) and tunability of each parameter, in the order of
 * WmrParams (and of the value references 0..WMR_NPARAMS-1 of the FMU). */
typedef struct {
    const char *name;
    size_t offset;
    int bound;
    int tunable;
} WmrParamInfo;
extern const WmrParamInfo wmr_param_table[WMR_NPARAMS];

/* Address of parameter k (0 <= k < WMR_NPARAMS) inside p. */
double *wmr_param_ptr(WmrParams *p, int k);

/* Returns 1 when p is usable; otherwise 0 with a message naming the offending
 * parameter and the requirement written into msg (caller's buffer, so no globals). */
int wmr_check_params(const WmrParams *p, char *msg, size_t msg_size);

/* wmr_check_params for parameter k with value x alone. */
int wmr_check_param(int k, double x, char *msg, size_t msg_size);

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
