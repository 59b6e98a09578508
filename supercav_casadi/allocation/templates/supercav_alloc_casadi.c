/*
 * supercav_alloc_casadi.c -- the allocator as a CasADi external function, so
 * that a CasADi graph (the closed loop, a generated controller) can call the C
 * solver: casadi.external("supercav_alloc_ext", "libsupercav_alloc.so").
 *
 *   supercav_alloc_ext(x[12], tau_d[4], delta_prev[6], roll_d) -> (delta[6], status, iterations)
 *
 * status and iterations are returned as doubles (0..3, see supercav_alloc.h).
 * supercav_alloc_solve_ext (below) is the one solve entry point: run-time limits,
 * the real-time mode and the free model parameters p_free (empty in a build without
 * them). supercav_alloc_ext, supercav_alloc_opt_ext and supercav_alloc_theta_ext /*@theta*/
 * supercav_alloc_ext and supercav_alloc_opt_ext /*@nominal*/
 * are thin wrappers calling it, kept for the ABI (bundles, MEX, embedded callers).
 * The workspace is a local variable, zeroed at each call (no state between
 * calls, reentrant; the solver writes every entry before it reads it, and the
 * zeros keep a call from ever seeing what the stack held before); the CasADi
 * work vectors are not used.  casadi_int is long long, as in CasADi's
 * Python builds.
 */
#include "supercav_alloc.h"

#include <string.h>

typedef long long ext_int;

static const ext_int SP_12[3] = {12, 1, 1}; /* dense 12 x 1 (CasADi's short form) */
static const ext_int SP_6[3] = {6, 1, 1};
static const ext_int SP_4[3] = {4, 1, 1};
static const ext_int SP_1[3] = {1, 1, 1};

/* one call of the solver (theta NULL: the model file's values) with the workspace on the
 * stack; outputs as doubles (res[3], the stationarity, only with options) */
static int ext_solve(const double** arg, double** res, const supercav_alloc_options* opt, const double* theta) {
  supercav_alloc_workspace ws;
  supercav_alloc_info info;
  double delta[SUPERCAV_ALLOC_NDELTA];
  supercav_alloc_status s;
  int i;
  memset(&ws, 0, sizeof ws);
  memset(&info, 0, sizeof info);
  s = supercav_alloc_solve_full(arg[0], arg[1], arg[3] ? arg[3][0] : 0.0, arg[2], theta, opt, delta, &info, &ws);
  if (res[0]) {
    for (i = 0; i < SUPERCAV_ALLOC_NDELTA; ++i) res[0][i] = delta[i];
  }
  if (res[1]) res[1][0] = (double)s;
  if (res[2]) res[2][0] = (double)info.iterations;
  if (opt && res[3]) res[3][0] = info.stationarity;
  return 0;
}

/*
 *   supercav_alloc_solve_ext(x[12], tau_d[4], delta_prev[6], roll_d, delta_max[6], rti_iter,
 *                            p_free[SUPERCAV_ALLOC_NTHETA]) /*@theta*/
 *                            p_free[0]) /*@nominal*/
 *       -> (delta[6], status, iterations, stationarity)
 *
 * The one solve entry point. delta_max NULL: the model file's limits; rti_iter = 0
 * the converged mode, n >= 1 the real-time-iteration mode with n SQP iterations
 * (rounded down); p_free: the free model parameters of this build (supercav_alloc.h), /*@theta*/
 * NULL for their nominal values: one compiled closed loop serves every sampled vehicle. /*@theta*/
 * p_free: empty (this build has no free model parameters; the input keeps one /*@nominal*/
 * signature for every build). /*@nominal*/
 */
static const ext_int SP_PFREE[3] = {SUPERCAV_ALLOC_NTHETA, 1, 1}; /*@theta*/
static const ext_int SP_PFREE[3] = {0, 1, 1}; /*@nominal*/

int supercav_alloc_solve_ext(const double** arg, double** res, ext_int* iw, double* w, int mem) {
  supercav_alloc_options opt;
  double n = arg[5] ? arg[5][0] : 0.0;
  (void)iw;
  (void)w;
  (void)mem;
  opt.delta_max = arg[4];
  opt.rti = n >= 1.0;
  opt.max_iter = (n >= 1.0 && n < (double)SUPERCAV_ALLOC_MAX_ITER) ? (int)n : 0;
  return ext_solve(arg, res, &opt, arg[6]); /*@theta*/
  return ext_solve(arg, res, &opt, (const double*)0); /*@nominal*/
}

ext_int supercav_alloc_solve_ext_n_in(void) { return 7; }
ext_int supercav_alloc_solve_ext_n_out(void) { return 4; }

const char* supercav_alloc_solve_ext_name_in(ext_int i) {
  switch (i) {
    case 0: return "x";
    case 1: return "tau_d";
    case 2: return "delta_prev";
    case 3: return "roll_d";
    case 4: return "delta_max";
    case 5: return "rti_iter";
    case 6: return "p_free";
    default: return 0;
  }
}

const char* supercav_alloc_solve_ext_name_out(ext_int i) {
  switch (i) {
    case 0: return "delta";
    case 1: return "status";
    case 2: return "iterations";
    case 3: return "stationarity";
    default: return 0;
  }
}

const ext_int* supercav_alloc_solve_ext_sparsity_in(ext_int i) {
  switch (i) {
    case 0: return SP_12;
    case 1: return SP_4;
    case 2: return SP_6;
    case 3: return SP_1;
    case 4: return SP_6;
    case 5: return SP_1;
    case 6: return SP_PFREE;
    default: return 0;
  }
}

const ext_int* supercav_alloc_solve_ext_sparsity_out(ext_int i) {
  switch (i) {
    case 0: return SP_6;
    case 1: case 2: case 3: return SP_1;
    default: return 0;
  }
}

int supercav_alloc_solve_ext_work(ext_int* sz_arg, ext_int* sz_res, ext_int* sz_iw, ext_int* sz_w) {
  if (sz_arg) *sz_arg = 7;
  if (sz_res) *sz_res = 4;
  if (sz_iw) *sz_iw = 0;
  if (sz_w) *sz_w = 0;
  return 0;
}

/* the wrappers: their inputs as supercav_alloc_solve_ext's (the missing ones NULL: the
 * model file's limits, the converged mode, the nominal p_free), its outputs they have */
static int solve_ext_with(const double** arg, int n_arg, double** res, int n_res) {
  const double* a[7] = {0, 0, 0, 0, 0, 0, 0};
  double stationarity;
  double* r[4];
  int i;
  for (i = 0; i < n_arg; ++i) a[i] = arg[i];
  for (i = 0; i < 3; ++i) r[i] = res[i];
  r[3] = n_res > 3 ? res[3] : &stationarity;
  return supercav_alloc_solve_ext(a, r, (ext_int*)0, (double*)0, 0);
}

int supercav_alloc_ext(const double** arg, double** res, ext_int* iw, double* w, int mem) {
  (void)iw;
  (void)w;
  (void)mem;
  return solve_ext_with(arg, 4, res, 3);
}

ext_int supercav_alloc_ext_n_in(void) { return 4; }
ext_int supercav_alloc_ext_n_out(void) { return 3; }

const char* supercav_alloc_ext_name_in(ext_int i) {
  switch (i) {
    case 0: return "x";
    case 1: return "tau_d";
    case 2: return "delta_prev";
    case 3: return "roll_d";
    default: return 0;
  }
}

const char* supercav_alloc_ext_name_out(ext_int i) {
  switch (i) {
    case 0: return "delta";
    case 1: return "status";
    case 2: return "iterations";
    default: return 0;
  }
}

const ext_int* supercav_alloc_ext_sparsity_in(ext_int i) {
  switch (i) {
    case 0: return SP_12;
    case 1: return SP_4;
    case 2: return SP_6;
    case 3: return SP_1;
    default: return 0;
  }
}

const ext_int* supercav_alloc_ext_sparsity_out(ext_int i) {
  switch (i) {
    case 0: return SP_6;
    case 1: return SP_1;
    case 2: return SP_1;
    default: return 0;
  }
}

int supercav_alloc_ext_work(ext_int* sz_arg, ext_int* sz_res, ext_int* sz_iw, ext_int* sz_w) {
  if (sz_arg) *sz_arg = 4;
  if (sz_res) *sz_res = 3;
  if (sz_iw) *sz_iw = 0;
  if (sz_w) *sz_w = 0;
  return 0;
}

/*
 *   supercav_alloc_opt_ext(x[12], tau_d[4], delta_prev[6], roll_d, delta_max[6], rti_iter)
 *       -> (delta[6], status, iterations, stationarity)
 *
 * The options of supercav_alloc_solve_opt for CasADi graphs: run-time
 * deflection limits, and rti_iter = 0 for the converged mode or n >= 1 for the
 * real-time-iteration mode with n SQP iterations (rounded down).
 */
int supercav_alloc_opt_ext(const double** arg, double** res, ext_int* iw, double* w, int mem) {
  (void)iw;
  (void)w;
  (void)mem;
  return solve_ext_with(arg, 6, res, 4);
}

ext_int supercav_alloc_opt_ext_n_in(void) { return 6; }
ext_int supercav_alloc_opt_ext_n_out(void) { return 4; }

const char* supercav_alloc_opt_ext_name_in(ext_int i) {
  switch (i) {
    case 4: return "delta_max";
    case 5: return "rti_iter";
    default: return supercav_alloc_ext_name_in(i);
  }
}

const char* supercav_alloc_opt_ext_name_out(ext_int i) { return i == 3 ? "stationarity" : supercav_alloc_ext_name_out(i); }

const ext_int* supercav_alloc_opt_ext_sparsity_in(ext_int i) {
  switch (i) {
    case 4: return SP_6;
    case 5: return SP_1;
    default: return supercav_alloc_ext_sparsity_in(i);
  }
}

const ext_int* supercav_alloc_opt_ext_sparsity_out(ext_int i) { return i == 3 ? SP_1 : supercav_alloc_ext_sparsity_out(i); }

int supercav_alloc_opt_ext_work(ext_int* sz_arg, ext_int* sz_res, ext_int* sz_iw, ext_int* sz_w) {
  if (sz_arg) *sz_arg = 6;
  if (sz_res) *sz_res = 4;
  if (sz_iw) *sz_iw = 0;
  if (sz_w) *sz_w = 0;
  return 0;
}
/*@theta{*/

/*
 *   supercav_alloc_theta_ext(x[12], tau_d[4], delta_prev[6], roll_d, delta_max[6], rti_iter,
 *                            theta[SUPERCAV_ALLOC_NTHETA])
 *       -> (delta[6], status, iterations, stationarity)
 *
 * supercav_alloc_solve_ext under its earlier name (the free model parameters of this
 * build, supercav_alloc.h, as theta).
 */

int supercav_alloc_theta_ext(const double** arg, double** res, ext_int* iw, double* w, int mem) {
  (void)iw;
  (void)w;
  (void)mem;
  return solve_ext_with(arg, 7, res, 4);
}

ext_int supercav_alloc_theta_ext_n_in(void) { return 7; }
ext_int supercav_alloc_theta_ext_n_out(void) { return 4; }

const char* supercav_alloc_theta_ext_name_in(ext_int i) { return i == 6 ? "theta" : supercav_alloc_opt_ext_name_in(i); }

const char* supercav_alloc_theta_ext_name_out(ext_int i) { return supercav_alloc_opt_ext_name_out(i); }

const ext_int* supercav_alloc_theta_ext_sparsity_in(ext_int i) {
  return i == 6 ? SP_PFREE : supercav_alloc_opt_ext_sparsity_in(i);
}

const ext_int* supercav_alloc_theta_ext_sparsity_out(ext_int i) { return supercav_alloc_opt_ext_sparsity_out(i); }

int supercav_alloc_theta_ext_work(ext_int* sz_arg, ext_int* sz_res, ext_int* sz_iw, ext_int* sz_w) {
  if (sz_arg) *sz_arg = 7;
  if (sz_res) *sz_res = 4;
  if (sz_iw) *sz_iw = 0;
  if (sz_w) *sz_w = 0;
  return 0;
}
/*}@theta*/
